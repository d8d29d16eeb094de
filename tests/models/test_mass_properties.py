"""Each body's mass, centre of mass and inertia, computed independently of MuJoCo.

trimesh builds every geom of a body as a mesh (capsule, box, sphere) where the geom is,
integrates its volume's centre and second moments, and scales them to the mass the MJCF
declares for it; the body's totals follow by the parallel-axis rule. They must equal what
MuJoCo's compiler made of the same file (``body_mass``, ``body_ipos``, ``body_inertia`` in
the frame ``body_iquat``), and the numbers the model READMEs derive from them.

Tolerances: masses are declared, so they sum exactly; the meshes are inscribed polyhedra
(64 segments around a capsule, an icosphere of 5 subdivisions), whose second moments per
unit mass are within 2e-3 of the smooth shapes' (checked below: 1.6e-3 for a capsule).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import trimesh

from qdsega.sim.models import model_dir

SHAPE_RTOL = 2e-3
MM = 1000.0  # meshes are built in millimetres: trimesh merges vertices closer than 1e-8


def geom_mesh(m: mujoco.MjModel, g: int) -> trimesh.Trimesh:
    """Geom ``g`` as a closed mesh in its body's frame, in millimetres."""
    kind, size = m.geom_type[g], m.geom_size[g] * MM
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=5, radius=size[0])
    elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:  # radius, half length along the geom's z
        mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[64, 64])
    elif kind == mujoco.mjtGeom.mjGEOM_BOX:  # half sizes
        mesh = trimesh.creation.box(extents=2 * size)
    else:
        raise AssertionError(f"no mesh for geom type {kind}")
    pose = np.eye(4)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.geom_quat[g])
    pose[:3, :3], pose[:3, 3] = rot.reshape(3, 3), m.geom_pos[g] * MM
    mesh.apply_transform(pose)
    assert mesh.is_watertight
    return mesh


def declared_masses(robot: str) -> dict[str, float]:
    """Each named geom's mass as the MJCF declares it (its default classes applied)."""
    spec = mujoco.MjSpec.from_file(str(model_dir(robot) / "scene.xml"))
    return {g.name: g.mass for g in spec.geoms}


def body_properties(m: mujoco.MjModel, masses: dict[str, float], body: int
                    ) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre of mass ``(3,)`` and inertia about it ``(3, 3)``, in the body's frame."""
    parts = []
    for g in np.flatnonzero(m.geom_bodyid == body):
        mass = masses[mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)]
        if mass > 0:
            mesh = geom_mesh(m, g)
            parts.append((mass, mesh.center_mass / MM,
                          mesh.moment_inertia * mass / mesh.mass / MM**2))
    total = sum(p[0] for p in parts)
    com = sum(p[0] * p[1] for p in parts) / total
    inertia = np.zeros((3, 3))
    for mass, c, inertia_c in parts:
        r = c - com
        inertia += inertia_c + mass * (r @ r * np.eye(3) - np.outer(r, r))
    return total, com, inertia


def mujoco_inertia(m: mujoco.MjModel, body: int) -> np.ndarray:
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.body_iquat[body])
    rot = rot.reshape(3, 3)
    return rot @ np.diag(m.body_inertia[body]) @ rot.T


def test_the_meshes_are_close_to_the_smooth_shapes():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=12.0)
    per_mass = sphere.moment_inertia[0, 0] / sphere.mass
    assert per_mass == pytest.approx(0.4 * 12.0**2, rel=SHAPE_RTOL / 2)
    capsule = trimesh.creation.capsule(height=150.0, radius=10.0, count=[64, 64])
    length, r = 150.0, 10.0  # a cylinder and two half balls about the axis: 1/2 and 2/5 m r^2
    axial = (math.pi * r**2 * length * 0.5 * r**2 + 4 / 3 * math.pi * r**3 * 0.4 * r**2) / (
        math.pi * r**2 * length + 4 / 3 * math.pi * r**3)
    assert capsule.moment_inertia[2, 2] / capsule.mass == pytest.approx(axial, rel=SHAPE_RTOL)


@pytest.mark.parametrize("robot", ["arm10", "legged12"])
def test_every_body_matches_mujoco(robot):
    m = mujoco.MjModel.from_xml_path(str(model_dir(robot) / "scene.xml"))
    masses = declared_masses(robot)
    checked = 0
    for body in range(1, m.nbody):
        if m.body_mocapid[body] >= 0:  # a scene prop moved by the code: no dynamics
            continue
        mass, com, inertia = body_properties(m, masses, body)
        assert m.body_mass[body] == pytest.approx(mass, rel=1e-12), m.body(body).name
        size = math.sqrt(np.trace(inertia) / mass)  # the body's radius of gyration
        np.testing.assert_allclose(m.body_ipos[body], com, rtol=0, atol=SHAPE_RTOL * size)
        np.testing.assert_allclose(mujoco_inertia(m, body), inertia, rtol=0,
                                   atol=SHAPE_RTOL * np.abs(inertia).max())
        checked += 1
    assert checked == {"arm10": 10, "legged12": 1 + 2 * 12}[robot]


def test_arm_readme_numbers():
    """README: 0.05 kg a link; straight, the base joint sees 0.385 kg m^2, the last 0.0104
    (the links' inertia about each joint's axis, plus the joint's armature 0.01)."""
    m = mujoco.MjModel.from_xml_path(str(model_dir("arm10") / "scene.xml"))
    masses = declared_masses("arm10")
    links = [body_properties(m, masses, m.body(f"link{k}").id) for k in range(1, 11)]
    assert all(mass == pytest.approx(0.05) for mass, _, _ in links)

    def about_joint(j):  # links j..10 straight along x, each 0.15 m from the last
        total = 0.0
        for k in range(j, 10):
            mass, com, inertia = links[k]
            x = 0.15 * (k - j) + com[0]
            total += inertia[2, 2] + mass * (x * x + com[1] ** 2)
        return total + m.dof_armature[j]

    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    assert about_joint(0) == pytest.approx(full[0, 0], rel=SHAPE_RTOL)
    assert about_joint(9) == pytest.approx(full[9, 9], rel=SHAPE_RTOL)
    assert round(about_joint(0), 3) == 0.385 and round(about_joint(9), 4) == 0.0104


def test_legged_readme_numbers():
    """README: 3.32 kg in all, a leg 0.11 kg; at home the robot's centre of mass lies on
    the torso's centre line at hip height (the legs are symmetric left to right)."""
    m = mujoco.MjModel.from_xml_path(str(model_dir("legged12") / "scene.xml"))
    masses = declared_masses("legged12")
    parts = {m.body(b).name: body_properties(m, masses, b) for b in range(1, m.nbody)}
    legs = [parts[f"hip{k}"][0] + parts[f"thigh{k}"][0] for k in range(1, 13)]
    assert legs == pytest.approx([0.11] * 12)
    assert sum(p[0] for p in parts.values()) == pytest.approx(3.32)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    com = sum(p[0] * (d.xpos[m.body(n).id] + d.xmat[m.body(n).id].reshape(3, 3) @ p[1])
              for n, p in parts.items()) / sum(p[0] for p in parts.values())
    np.testing.assert_allclose(com, d.subtree_com[m.body("torso").id], atol=1e-5)
    assert abs(com[1]) < 1e-9 and com[2] < 0.092
