"""The arm's two backends side by side: a move by hand, the timing calibration, transfer."""

import math

import numpy as np
import pytest

from qdsega.tasks.arm.config import ArmConfig
from qdsega.tasks.arm.crosscheck import calibrated, errors, fit_timing, move_rows
from qdsega.tasks.arm.task import ArmTask

CFG = ArmConfig()


@pytest.fixture(scope="module")
def physics():
    from qdsega.tasks.arm.physics import ArmPhysics

    return ArmPhysics(CFG)


def test_one_joint_by_hand(physics):
    """Joint 1 from 0 to -40 deg (away from the orbit): the stepping motor takes 40 / 60 s
    and ends on the target; the servo follows the same ramp, later (it settles) and within
    its tolerance."""
    straight = np.full(10, 4)
    turned = straight.copy()
    turned[0] = 0  # -40 deg
    (row,) = move_rows(CFG, [(straight, turned, "t")], physics)
    assert row["minimal_duration_s"] == pytest.approx(40.0 / 60.0)
    assert row["physics_reason"] == "REACHED"
    assert 40.0 / 60.0 < row["physics_duration_s"] <= 40.0 / 60.0 + 0.5
    # every joint within its 0.5 deg arrival tolerance: the tip within 0.5 deg times the
    # sum of the joints' distances to the tip, l (1 + 2 + .. + 10) (measured 0.02 m: the
    # other servos give way a little to joint 1's reaction)
    assert row["physics_tip_error_m"] < math.radians(0.5) * CFG.link_length * 55
    assert 0.0 < row["physics_max_lag_deg"] < 5.0
    # far from the orbit: neither backend touches at any of the 20 phases
    assert row["minimal_touch"] == row["physics_touch"] == "0" * 20


def test_timing_calibration_recovers_known_constants():
    rng = np.random.default_rng(0)
    travel = rng.uniform(10, 80, 40)
    rows = [{"travel_deg": t, "physics_duration_s": t / 50.0 + 0.12, "physics_reason": "REACHED"}
            for t in travel]
    fit = fit_timing(rows)
    assert fit["joint_speed_deg_s"] == pytest.approx(50.0, rel=1e-9)
    assert fit["settle_time_s"] == pytest.approx(0.12, abs=1e-9)
    slow = calibrated(CFG, fit)
    assert (slow.joint_speed_deg_s, slow.settle_time_s) == pytest.approx((50.0, 0.12))


def test_calibrated_minimal_matches_the_servos_timing(physics):
    rng = np.random.default_rng(1)
    genes = rng.integers(0, 9, (40, 10))
    genes = genes[~ArmTask.minimal(CFG, evaluation_steps=1).is_lethal(genes)][:24]
    pairs = [(np.full(10, 4), g, "random") for g in genes]
    rows = move_rows(CFG, pairs, physics)
    fit = fit_timing(rows[:12])
    before, after = errors(rows[12:], CFG), errors(rows[12:], calibrated(CFG, fit))
    assert after["duration_s"]["mean"] < 0.5 * before["duration_s"]["mean"]
    assert 0.0 < fit["settle_time_s"] < 0.3


def test_a_settling_minimal_model_still_sees_the_obstacle_while_at_rest():
    """With settle_time_s the arm rests at its target while the obstacle moves on: a touch
    in that time is a touch."""
    import dataclasses

    from qdsega.layered import CONTINUE, PENALTY
    from qdsega.tasks.arm.kinematic import move
    from qdsega.tasks.arm.task import arm_params

    still = np.zeros(10)  # the straight arm, asked to stay: the move takes no time
    # an orbit whose bottom (0.45, 0.05) lies on the straight arm; the obstacle starts 0.8 rad
    # before it (3 cm clear) and touches after 0.157 rad, 0.15 s at 2 pi / 6 rad/s
    arm = dataclasses.replace(CFG, orbit_center=(0.45, 0.35), orbit_radius=0.30)
    phase = -math.pi / 2 - 0.8
    moving = move(still, still, phase, arm_params(arm))
    resting = move(still, still, phase, arm_params(dataclasses.replace(arm, settle_time_s=0.5)))
    assert moving[0] == CONTINUE and resting[0] == PENALTY
    assert resting[1] == pytest.approx((0.8 - math.acos(0.8)) / arm.obstacle_speed, abs=1e-4)
