"""The arm's servos against the stepping motors they stand in for (``qdsega.tasks.arm.servo``)."""

import math

import numpy as np
import pytest

from qdsega.layered import LowerAgentReason
from qdsega.sim.models import compile_mjcf
from qdsega.tasks.arm.config import ArmConfig, ArmPhysicsConfig
from qdsega.tasks.arm.servo import ramp, smooth_ramp, tracking_moves, tracking_table
from qdsega.tasks.arm.simulator import TransitionSimulator, scene
from qdsega.tasks.arm.task import gene_angles

CFG = ArmConfig()
OMEGA = CFG.joint_speed  # 60 deg/s
TOL = math.radians(0.5)


def simulator(profile: str) -> TransitionSimulator:
    return TransitionSimulator(compile_mjcf(scene(CFG)), CFG,
                               ArmPhysicsConfig(servo_profile=profile))


def test_the_smooth_reference_arrives_with_the_stepping_motor():
    rng = np.random.default_rng(0)
    tau = 0.014
    for _ in range(20):
        q0, q1 = rng.uniform(-0.7, 0.7, 10), rng.uniform(-0.7, 0.7, 10)
        q1[3] = q0[3]  # a joint that does not move
        end = np.abs(q1 - q0) / OMEGA
        t = np.linspace(0.0, end.max() + 0.1, 20001)
        q, v, a = smooth_ramp(q0, q1, OMEGA, tau, t)
        np.testing.assert_array_equal(q[0], q0)
        # each joint is at its target from its stepping motor's end on, and at rest
        after = t[:, None] >= end[None, :]
        np.testing.assert_allclose(np.where(after, q, q1), np.broadcast_to(q1, q.shape),
                                   atol=1e-12)
        assert np.all(v[after] == 0) and np.all(q[:, 3] == q0[3])
        # the speed is the derivative of the angle, the acceleration that of the speed
        dt = t[1] - t[0]
        # (to the midpoint rule's error where the acceleration jumps: |a| dt / 4)
        np.testing.assert_allclose(np.diff(q, axis=0) / dt, (v[1:] + v[:-1]) / 2,
                                   atol=np.abs(a).max() * dt / 4 + 1e-12)
        # ... and away from where it jumps (a joint starting, cruising, stopping), the
        # acceleration is the speed's slope, with its sign
        slope = np.diff(v, axis=0) / dt
        steady = (a[1:] == a[:-1])
        np.testing.assert_allclose(slope[steady], a[1:][steady], atol=1e-6 * np.abs(a).max())
        # never more than omega tau / 2 behind (or ahead of) the stepping motor
        assert np.abs(q - ramp(q0, q1, OMEGA, t)).max() <= OMEGA * tau / 2 + 1e-9


@pytest.mark.parametrize("profile, late", [("ramp", (0.05, 0.2)), ("tracking", (0.0, 0.02))])
def test_one_joint_by_hand(profile, late):
    # joint 3 from 0 to 30 deg: the stepping motor needs 30 / 60 = 0.5 s; the other joints
    # hold 0
    q1 = np.zeros(10)
    q1[2] = math.radians(30)
    tr = simulator(profile).simulate(np.zeros((1, 10)), q1[None])[0]
    assert tr.reason == LowerAgentReason.REACHED
    assert late[0] <= tr.duration - 0.5 <= late[1]
    np.testing.assert_allclose(tr.angles[-1], q1, atol=TOL)
    assert np.abs(tr.angles[:, np.arange(10) != 2]).max() <= TOL


@pytest.mark.parametrize("profile", ["ramp", "tracking"])
def test_a_move_to_where_the_arm_is_and_a_short_one(profile):
    # an action equal to the state (no travel) and a 10-deg move of one joint (0.17 s,
    # shorter than the feedforward's 10-step grid twice over)
    q = np.radians(np.linspace(-40, 40, 10))
    short = q.copy()
    short[4] += math.radians(10)
    still, step = simulator(profile).simulate(np.stack([q, q]), np.stack([q, short]))
    assert still.reason == step.reason == LowerAgentReason.REACHED
    np.testing.assert_allclose(still.angles, np.broadcast_to(q, still.angles.shape), atol=TOL)
    np.testing.assert_allclose(step.angles[-1], short, atol=TOL)
    assert still.duration <= 0.2 and step.duration <= 10 / 60 + 0.2


def test_tracking_servos_follow_the_stepping_motors_and_ramp_servos_lag():
    moves = tracking_moves(np.random.default_rng(1), 5, n_joints=10,
                           gene_angles=lambda g: gene_angles(g, CFG),
                           gene_symbols=CFG.gene_symbols)
    tables = {}
    for profile in ("ramp", "tracking"):
        sim = simulator(profile)
        tables[profile] = tracking_table(sim.model, sim.joint_qpos, moves, sim.setpoints,
                                         omega=OMEGA, tolerance=TOL, velocity_tolerance=0.05)
    track, lagging = tables["tracking"], tables["ramp"]
    assert track["lag_deg"].max() <= 0.5 and track["overshoot_deg"].max() <= 0.1
    assert np.all(np.abs(track["duration_error_s"]) <= 0.02)
    assert lagging["lag_deg"].max() > 2.0 and lagging["duration_error_s"].min() > 0.05
    # the ramp servos never reach the model's 40 N m in free space; the tracking ones start
    # the straight arm at the 120 N m of their range (clamped: it takes ~123 N m)
    assert lagging["force"].max() < 30.0 and track["force"].max() > 100.0


def test_a_tracking_servo_pushed_against_a_wall_fails_with_the_penalty():
    # as test_arm_physics' wall: the obstacle held still at (0.8, 0.5) meets joint 1 at ~30
    # deg. The ramp servo sits at its 40 N m there (SATURATED); the tracking servo pushes
    # the link ~4 deg further into the soft contact, where 800 N m/rad x ~6 deg stays below
    # its 120 N m: it cannot arrive (TIMEOUT), still the lower agents' penalty
    sim = simulator("tracking")
    wall = sim.model.geom("obstacle").id
    sim.model.geom_contype[wall], sim.model.geom_conaffinity[wall] = 2, 1
    q1 = np.zeros(10)
    q1[0] = math.radians(40)
    tr = sim.simulate(np.zeros((1, 10)), q1[None])[0]
    assert tr.reason == LowerAgentReason.TIMEOUT
    assert math.radians(25) < tr.angles[-1, 0] < math.radians(36)
    assert tr.duration == pytest.approx(math.radians(40) / OMEGA
                                        + ArmPhysicsConfig().settle_timeout_s, abs=0.01)


def test_servo_profile_refuses_bad_values():
    with pytest.raises(ValueError, match="servo_profile"):
        ArmPhysicsConfig(servo_profile="torque")
    with pytest.raises(ValueError, match="accel_time_s"):
        ArmPhysicsConfig(accel_time_s=0.0)
