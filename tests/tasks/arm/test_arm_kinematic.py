"""The arm's minimal model: kinematics, continuous collision, goal, lower agents, lethality."""

import dataclasses
import math

import numpy as np
import pytest

from qdsega.layered import LowerAgentReason, Outcome
from qdsega.tasks.arm.config import PRESETS, ArmConfig
from qdsega.tasks.arm.contact import joint_positions, obstacle_clearance, pose_at, self_clearance
from qdsega.tasks.arm.kinematic import move
from qdsega.tasks.arm.task import ArmTask, arm_params

CFG = ArmConfig()
STEPS = PRESETS["paper"].qdsega.max_steps_per_trial
TASK = ArmTask.minimal(CFG, evaluation_steps=STEPS)
PRM = TASK.params


def params(**changes):
    return arm_params(dataclasses.replace(CFG, **changes))


def test_straight_and_right_angle_poses():
    straight = joint_positions(np.zeros(10), 0.15)
    np.testing.assert_allclose(straight[-1], [1.5, 0.0], atol=1e-12)
    up = np.zeros(10)
    up[0] = math.pi / 2
    np.testing.assert_allclose(joint_positions(up, 0.15)[-1], [0.0, 1.5], atol=1e-12)
    # every joint at +36 deg: a regular decagon, the tip returns to the base
    closed = joint_positions(np.full(10, math.radians(36.0)), 0.15)
    np.testing.assert_allclose(closed[-1], [0.0, 0.0], atol=1e-12)


def test_gene_symbols_map_to_the_paper_angles():
    np.testing.assert_allclose(np.degrees(TASK.angles(np.arange(9))), np.arange(-40, 41, 10))
    np.testing.assert_array_equal(TASK.initial_state, np.full(10, 4))  # 0 deg: straight


def _brute_self_clearance(angles, samples=150):
    pts = joint_positions(angles, 0.15)
    t = np.linspace(0, 1, samples)[:, None]
    segs = [pts[k] + t * (pts[k + 1] - pts[k]) for k in range(10)]
    best = np.inf
    for i in range(10):
        for j in range(i + 2, 10):
            d = np.linalg.norm(segs[i][:, None] - segs[j][None], axis=2).min()
            best = min(best, d)
    return best


def test_self_clearance_matches_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(60):
        angles = np.radians(rng.integers(-4, 5, size=10) * 10.0 * rng.choice([1, 1, 2]))
        exact = self_clearance(angles, 0.15)
        brute = _brute_self_clearance(angles)
        # sampling overestimates by at most half a sample spacing per segment
        assert exact <= brute + 1e-12
        assert brute - exact <= 0.15 / 149 + 1e-12


def test_self_crossing_shape_is_lethal():
    # joints at +40 deg curl the arm through 360 deg: link 10 runs back over link 1
    curl = np.full((1, 10), 8)
    assert TASK.is_lethal(curl)[0]
    assert self_clearance(TASK.angles(curl[0]), 0.15) == 0.0
    assert not TASK.is_lethal(TASK.initial_state[None])[0]


def _brute_touch(q0, q1, phase0, prm, samples):
    """Dense time sampling of the same motion (the reference the fast test must match)."""
    omega = prm.joint_speed
    duration = np.abs(q1 - q0).max() / omega
    angles = np.empty(10)
    best = np.inf
    for t in np.linspace(0.0, duration, samples):
        pose_at(q0, q1, np.full(10, omega), t, angles)
        ph = phase0 + prm.obstacle_speed * t
        ox = prm.orbit_x + prm.orbit_radius * math.cos(ph)
        oy = prm.orbit_y + prm.orbit_radius * math.sin(ph)
        best = min(best, obstacle_clearance(angles, 0.15, prm.link_radius, prm.obstacle_radius,
                                            ox, oy))
    return best


def test_fast_obstacle_crossing_a_link_between_end_points_is_caught():
    # one full orbit during the 0.667 s move of joint 1 from 0 to 40 deg; the obstacle
    # starts and ends at the orbit's bottom, clear of the arm at both end points
    prm = params(obstacle_period_s=(40.0 / 60.0))
    q0 = np.zeros(10)
    q1 = np.zeros(10)
    q1[0] = math.radians(40.0)
    bottom = 1.5 * math.pi
    ox, oy = 0.5 + 0.3 * math.cos(bottom), 0.5 + 0.3 * math.sin(bottom)
    assert obstacle_clearance(q0, 0.15, 0.01, 0.1, ox, oy) > 0.05
    assert obstacle_clearance(q1, 0.15, 0.01, 0.1, ox, oy) > 0.05
    code, t, _, _ = move(q0, q1, bottom, prm)
    assert code == Outcome.PENALTY and 0.0 < t < 40.0 / 60.0
    assert _brute_touch(q0, q1, bottom, prm, 20_000) < 0.0  # really touched


def test_continuous_test_agrees_with_dense_sampling_on_random_steps():
    rng = np.random.default_rng(1)
    prm = params(obstacle_period_s=2.0)
    checked = 0
    for _ in range(300):
        q0 = TASK.angles(rng.integers(0, 9, size=10))
        q1 = TASK.angles(rng.integers(0, 9, size=10))
        phase = rng.random() * 2 * math.pi
        if obstacle_clearance(q0, 0.15, 0.01, 0.1, 0.5 + 0.3 * math.cos(phase),
                              0.5 + 0.3 * math.sin(phase)) <= 0:
            continue  # already touching at the start: not a motion question
        brute = _brute_touch(q0, q1, phase, prm, 4000)
        if abs(brute) < 2e-3:
            continue  # grazing: within the sampler's own resolution
        code, _, _, _ = move(q0, q1, phase, prm)
        assert (code == Outcome.PENALTY) == (brute < 0.0)
        checked += 1
    assert checked > 200


def test_goal_at_the_end_of_the_step():
    up = np.zeros(10)
    up[0] = math.radians(40.0)
    # a goal where the tip of the 40-degree pose lies, far from the obstacle's orbit
    tip = joint_positions(up, 0.15)[-1]
    prm = params(goal_center=(float(tip[0]), float(tip[1])),
                 orbit_center=(-0.5, 1.2), orbit_radius=0.2)
    code, t, _, _ = move(np.zeros(10), up, 0.0, prm)
    assert code == Outcome.GOAL and t == pytest.approx(40.0 / 60.0)


def test_goal_along_the_motion_only_with_goal_test_motion():
    up = np.zeros(10)
    up[0] = math.radians(40.0)
    mid = np.zeros(10)
    mid[0] = math.radians(20.0)
    tip = joint_positions(mid, 0.15)[-1]  # passed half-way through the motion
    common = dict(goal_center=(float(tip[0]), float(tip[1])), goal_radius=0.05,
                  orbit_center=(-0.5, 1.2), orbit_radius=0.2)
    code_end, _, _, _ = move(np.zeros(10), up, 0.0, params(goal_test="end", **common))
    code_motion, t, _, _ = move(np.zeros(10), up, 0.0, params(goal_test="motion", **common))
    assert code_end == Outcome.CONTINUE
    assert code_motion == Outcome.GOAL and t < 20.0 / 60.0


def test_lower_agent_penalty_path():
    # a motor whose range is smaller than the desired angle cannot realise it
    prm = params(joint_limit_deg=30.0)
    q1 = np.zeros(10)
    q1[3] = math.radians(40.0)
    code, _, _, reason = move(np.zeros(10), q1, 0.0, prm)
    assert code == Outcome.LOWER_AGENT_PENALTY and reason == LowerAgentReason.OUT_OF_RANGE


@pytest.mark.parametrize("changes, message", [
    (dict(goal_center=(3.0, 0.0)), "out of the arm's reach"),
    (dict(goal_center=(1.5, 0.05)), "trivial"),
    (dict(orbit_center=(0.5, 0.15), orbit_radius=0.05), "initial straight pose"),
    (dict(orbit_center=(-0.3, 0.5), orbit_radius=0.35), "base"),
])
def test_impossible_environments_are_refused(changes, message):
    with pytest.raises(ValueError, match=message):
        ArmTask.minimal(dataclasses.replace(CFG, **changes), evaluation_steps=STEPS)


def test_exterior_sectors():
    from qdsega.subset import build_closed_subset
    from qdsega.tasks.arm.task import observe_sector

    data = TASK.data(build_closed_subset(TASK.initial_state[None], TASK.initial_state,
                                         TASK.reach))
    assert observe_sector(data, np.array([0.01])) == 0
    assert observe_sector(data, np.array([2 * math.pi - 0.01])) == 19
    assert observe_sector(data, np.array([-0.01])) == 19  # phases wrap
    assert observe_sector(data, np.array([math.pi + 0.01])) == 10


def test_lower_agent_penalties_reach_the_upper_agent_with_their_reason():
    from qdsega.qlearning import run_trials
    from qdsega.subset import build_closed_subset

    task = ArmTask.minimal(dataclasses.replace(CFG, joint_limit_deg=30.0), evaluation_steps=STEPS)
    rng = np.random.default_rng(0)
    population = rng.integers(0, 9, size=(40, 10))
    population[:, 0] = 8  # every action asks joint 1 for 40 deg: beyond the 30-deg range
    subset = build_closed_subset(population, task.initial_state, task.reach)
    q = np.zeros((subset.n_states, task.n_exterior, subset.n_actions))
    stats = run_trials(task.kernels(), task.data(subset), q, subset.next_state, initial=0,
                       n_trials=50, max_steps=5, alpha=0.5, gamma=0.9, temperature=5.0,
                       env_size=1, rng=rng)
    assert stats.outcome_counts[Outcome.LOWER_AGENT_PENALTY] == 50  # every first step fails
    assert stats.reason_counts[LowerAgentReason.OUT_OF_RANGE] == 50
    assert stats.total_reward == pytest.approx(50 * CFG.lower_agent_penalty)
    assert np.all(q[0][q[0] != 0] < 0)  # the upper agent learned to avoid those actions
