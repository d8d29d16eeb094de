"""The 10-link arm's MJCF files (models/arm10/): names, determinism, the home pose."""

from __future__ import annotations

import mujoco
import numpy as np

from qdsega.sim.models import model_dir

MODEL_DIR = model_dir("arm10")


def test_both_files_compile_and_everything_is_named():
    robot = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "arm10.xml"))
    world = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene.xml"))
    assert robot.njnt == 10 and robot.nu == 10
    for m in (robot, world):
        for kind, count in (("joint", m.njnt), ("actuator", m.nu), ("geom", m.ngeom),
                            ("site", m.nsite), ("body", m.nbody)):
            names = [getattr(m, kind)(i).name for i in range(count)]
            assert all(names[1 if kind == "body" else 0:]), f"an unnamed {kind}"
        for k in range(1, 11):  # the names the code reads
            m.joint(f"joint{k}"), m.actuator(f"motor{k}"), m.sensor(f"force{k}")
            assert m.geom(f"link{k}").contype and m.geom(f"link{k}").size[0] == 0.01
    assert world.body("obstacle").mocapid[0] >= 0
    assert world.site("goal") is not None and world.camera("top") is not None


def test_two_seconds_of_deterministic_control_raise_no_warning():
    m = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene.xml"))
    runs = []
    for _ in range(2):
        d = mujoco.MjData(m)
        for _ in range(int(2.0 / m.opt.timestep)):
            d.ctrl[:] = 0.6 * np.sin(2 * np.pi * 0.5 * d.time + np.arange(10))
            mujoco.mj_step(m, d)
        assert d.warning.number.sum() == 0
        runs.append(d.qpos.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_home_is_the_straight_arm_at_rest():
    """Home: every joint at 0, so the tip lies 10 x 0.15 m along +x; the servos holding it
    feel no load (gravity is along the joints' axes), so the arm does not move at all."""
    m = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.site("tip").xpos, [1.5, 0.0, 0.05], atol=1e-12)
    for _ in range(int(1.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    assert d.warning.number.sum() == 0
    np.testing.assert_array_equal(d.qpos, m.key("home").qpos)
    assert np.abs(d.actuator_force).max() == 0.0
