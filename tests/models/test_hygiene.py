"""Both MJCF models kept as MuJoCo Menagerie keeps its models: a viewer-ready statistic,
a light, a home keyframe, visual and collision geoms apart, servo ranges from their joints,
and cameras that show the robot."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from qdsega.sim.models import model_dir

ROBOT_ROOT = {"arm10": "link1", "legged12": "torso"}  # the robot's root body in each scene
CAMERA = {"arm10": "top", "legged12": "track"}


def scene(robot: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(model_dir(robot) / "scene.xml"))


def robot_geoms(m: mujoco.MjModel, robot: str) -> list[int]:
    """Geoms of the robot's bodies (not the floor or the scene's props)."""
    root = m.body(ROBOT_ROOT[robot]).id
    inside = [b for b in range(m.nbody) if root in _ancestors(m, b)]
    return [g for g in range(m.ngeom) if m.geom_bodyid[g] in inside]


def _ancestors(m: mujoco.MjModel, body: int) -> list[int]:
    out = [body]
    while body:
        body = int(m.body_parentid[body])
        out.append(body)
    return out


def name(m: mujoco.MjModel, g: int) -> str:
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)


@pytest.mark.parametrize("robot", ["arm10", "legged12"])
def test_the_viewer_opens_on_the_robot(robot):
    """The free camera the viewer starts with (looking at stat.center from 1.5 x
    stat.extent) has every robot geom inside its field of view and beyond its near plane."""
    m = scene(robot)
    assert m.stat.extent < 5
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    cam = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(m, cam)
    scn = mujoco.MjvScene(m, maxgeom=1000)
    mujoco.mjv_updateScene(m, d, mujoco.MjvOption(), None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
    glcam = scn.camera[0]
    pos, forward, up = (np.array(v, float) for v in (glcam.pos, glcam.forward, glcam.up))
    right = np.cross(forward, up)
    half = math.tan(math.radians(m.vis.global_.fovy) / 2)  # vertical; the width is wider
    for g in robot_geoms(m, robot):
        rel = d.geom_xpos[g] - pos
        depth = rel @ forward
        assert glcam.frustum_near < depth - m.geom_rbound[g] < glcam.frustum_far, name(m, g)
        assert abs(rel @ up) / depth < half and abs(rel @ right) / depth < half, name(m, g)


@pytest.mark.parametrize("robot", ["arm10", "legged12"])
def test_each_scene_has_its_own_light(robot):
    m = scene(robot)
    assert m.nlight >= 1
    assert m.light("sun").diffuse.max() > 0


@pytest.mark.parametrize("robot", ["arm10", "legged12"])
def test_visual_and_collision_geoms_are_apart(robot):
    """Visual geoms (group 2) never collide; collision geoms (group 3) do, and each one has
    a visual twin named <name>_visual of the same shape where it is, so what collides is
    drawn. A visual geom without a twin carries its own mass only where nothing collides."""
    m = scene(robot)
    geoms = robot_geoms(m, robot)
    visual = [g for g in geoms if m.geom_group[g] == 2]
    collision = [g for g in geoms if m.geom_group[g] == 3]
    assert sorted(visual + collision) == geoms  # no robot geom in another group
    for g in visual:
        assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0, name(m, g)
    for g in collision:
        assert m.geom_contype[g] or m.geom_conaffinity[g], name(m, g)
        twin = m.geom(name(m, g) + "_visual").id
        assert m.geom_group[twin] == 2
        for field in ("geom_type", "geom_size", "geom_pos", "geom_quat", "geom_bodyid"):
            np.testing.assert_array_equal(getattr(m, field)[twin], getattr(m, field)[g])


@pytest.mark.parametrize("robot", ["arm10", "legged12"])
def test_the_cameras_show_the_robots_visual_geoms(robot):
    """What the video camera sees, by segmentation: the robot's visual geoms, never the
    collision geoms (group 3 is hidden by default), so a video shows the robot."""
    m = scene(robot)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    renderer = mujoco.Renderer(m, 240, 320)
    try:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(d, camera=CAMERA[robot])
        seg = renderer.render()
    finally:
        renderer.close()
    seen = {int(i) for i in np.unique(seg[..., 0][seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM])}
    geoms = set(robot_geoms(m, robot))
    assert not {g for g in geoms if m.geom_group[g] == 3} & seen
    names = {name(m, g) for g in seen & geoms}
    if robot == "arm10":  # from above: every link
        assert {f"link{k}_visual" for k in range(1, 11)} <= names
    else:  # from the front left: the torso, and legs with their feet
        assert "torso_visual" in names
        assert len({n for n in names if n.startswith("thigh")}) >= 6
        assert len({n for n in names if n.startswith("foot")}) >= 6


@pytest.mark.parametrize("robot", ["arm10", "legged12"])
def test_every_servo_spans_its_joints_range(robot):
    m = scene(robot)
    assert m.nu > 0
    for a in range(m.nu):
        joint = m.actuator_trnid[a, 0]
        ctrl, limits = m.actuator_ctrlrange[a], m.jnt_range[joint]
        assert m.actuator_ctrllimited[a] and m.jnt_limited[joint]
        if robot == "legged12":  # inheritrange="1": the compiler's centre +- half range
            np.testing.assert_allclose(ctrl, limits, rtol=0, atol=1e-15)
        else:  # written to 7 digits (arm10.xml says why), never outside the joint's range
            np.testing.assert_allclose(ctrl, limits, rtol=0, atol=1e-7)
            assert limits[0] <= ctrl[0] and ctrl[1] <= limits[1]


@pytest.mark.parametrize("robot", ["arm10", "legged12"])
def test_the_home_keyframe_is_the_reference_pose(robot):
    m = scene(robot)
    home = m.key("home")
    np.testing.assert_array_equal(home.qpos, m.qpos0)
    np.testing.assert_array_equal(home.ctrl, np.zeros(m.nu))
