"""The 12-legged robot's MJCF files (models/legged12/): names, leg numbering, contacts,
touch sensors, and the home stance (for the intact body and with legs removed)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from qdsega.sim.models import compile_mjcf, load_mjcf, model_dir
from qdsega.tasks.legged.config import N_LEGS, LeggedConfig

MODEL_DIR = model_dir("legged12")


def test_model_files_compile_and_everything_is_named() -> None:
    robot = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "legged12.xml"))
    scene = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene.xml"))
    for m in (robot, scene):
        assert m.nu == 2 * N_LEGS and m.njnt == 2 * N_LEGS + 1
        for leg in range(1, N_LEGS + 1):
            for kind in ("swing", "lift"):
                assert m.joint(f"{kind}{leg}").type == mujoco.mjtJoint.mjJNT_HINGE
                assert m.actuator(f"{kind}{leg}").trnid[0] == m.joint(f"{kind}{leg}").id
            m.geom(f"foot{leg}"), m.site(f"foot{leg}"), m.sensor(f"foot{leg}_force")
            m.geom(f"thigh{leg}"), m.geom(f"shank{leg}"), m.body(f"thigh{leg}")
        assert m.joint("root").type == mujoco.mjtJoint.mjJNT_FREE
        for kind, count in ((mujoco.mjtObj.mjOBJ_BODY, m.nbody), (mujoco.mjtObj.mjOBJ_JOINT,
                            m.njnt), (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu),
                            (mujoco.mjtObj.mjOBJ_SENSOR, m.nsensor),
                            (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom), (mujoco.mjtObj.mjOBJ_SITE,
                                                                  m.nsite)):
            names = [mujoco.mj_id2name(m, kind, i) for i in range(1 if kind ==
                     mujoco.mjtObj.mjOBJ_BODY else 0, count)]
            assert all(names), f"an unnamed {kind}"
    scene.camera("track"), scene.site("light")
    assert scene.site("light").pos[0] == pytest.approx(LeggedConfig().light_distance)


def test_odd_legs_left_even_right_front_to_back() -> None:
    m = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    feet = np.array([d.site(f"foot{leg}").xpos for leg in range(1, N_LEGS + 1)])
    assert np.all(feet[0::2, 1] > 0.1) and np.all(feet[1::2, 1] < -0.1)
    assert np.all(np.diff(feet[0::2, 0]) < 0) and np.all(np.diff(feet[1::2, 0]) < 0)


def test_only_feet_and_torso_touch_the_floor() -> None:
    m = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene.xml"))
    floor = m.geom("floor").id
    colliding = {f"foot{leg}" for leg in range(1, N_LEGS + 1)} | {"torso"}
    for g in range(m.ngeom):
        if g == floor:
            continue
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        touches_floor = bool(m.geom_contype[g] & m.geom_conaffinity[floor])
        touches_other = any(m.geom_contype[g] & m.geom_conaffinity[h] or
                            m.geom_contype[h] & m.geom_conaffinity[g]
                            for h in range(m.ngeom) if h not in (g, floor))
        assert touches_floor == (name in colliding), name
        assert not touches_other, name


def test_touch_sensor_is_the_contact_normal_force_below_the_foot() -> None:
    m = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene.xml"))
    d = mujoco.MjData(m)
    for _ in range(100):
        mujoco.mj_step(m, d)
    force = np.zeros(6)
    per_foot = {}
    for i in range(d.ncon):
        c = d.contact[i]
        mujoco.mj_contactForce(m, d, i, force)
        foot = c.geom2 if c.geom1 == m.geom("floor").id else c.geom1
        per_foot[foot] = per_foot.get(foot, 0.0) + force[0]
        # a sphere on the plane touches it right below its centre
        np.testing.assert_allclose(c.pos[:2], d.geom_xpos[foot][:2], atol=1e-9)
    for leg in range(1, N_LEGS + 1):
        assert d.sensor(f"foot{leg}_force").data[0] == pytest.approx(
            per_foot.get(m.geom(f"foot{leg}").id, 0.0), rel=1e-9, abs=1e-12)


def test_home_is_a_resting_stance() -> None:
    """From home the servos hold every leg straight out: the feet, exactly on the floor
    (hips 0.092 m = shank 0.08 + foot radius 0.012 above it), take the weight; the torso
    sinks by the contacts' give (under 1 mm), stays level and does not slide."""
    m = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    feet = np.array([d.geom(f"foot{leg}").xpos for leg in range(1, N_LEGS + 1)])
    np.testing.assert_allclose(feet[:, 2], 0.012, atol=1e-12)  # resting on the floor
    start = d.qpos[:3].copy()
    for _ in range(int(round(1.0 / m.opt.timestep))):
        mujoco.mj_step(m, d)
    assert all(w.number == 0 for w in d.warning)
    assert 0 < start[2] - d.qpos[2] < 1e-3
    assert np.linalg.norm(d.qpos[:2] - start[:2]) < 1e-4
    assert d.sensor("torso_up").data[2] > math.cos(math.radians(0.1))
    weight = mujoco.mj_getTotalmass(m) * -m.opt.gravity[2]
    load = sum(d.sensor(f"foot{leg}_force").data[0] for leg in range(1, N_LEGS + 1))
    assert load == pytest.approx(weight, rel=1e-3)
    assert d.sensor("torso_force").data[0] == 0.0


def test_home_compiles_with_legs_removed() -> None:
    """Breaking a leg removes its joints and servos (PyMJCF); home has no values of its own,
    so it stays the (shorter) reference pose of the body that is left."""
    root = load_mjcf("legged12")
    for leg in (1, 3):
        for kind in ("swing", "lift"):
            root.find("sensor", f"{kind}{leg}_torque").remove()
            root.find("actuator", f"{kind}{leg}").remove()
            root.find("joint", f"{kind}{leg}").remove()
    m = compile_mjcf(root)
    assert m.nq == 7 + 2 * (N_LEGS - 2) and m.nkey == 1
    np.testing.assert_array_equal(m.key("home").qpos, m.qpos0)
    assert m.key("home").ctrl.shape == (2 * (N_LEGS - 2),)
