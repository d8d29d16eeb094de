"""What an action set allows on cached physics steps: the optimum of (17) over exact headings
and the farthest trials, on step tables small enough to check by enumeration."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from qdsega.subset import ClosedSubset
from qdsega.tasks.legged import physics_ceiling as pc

H = math.radians(pc.HEADING_STEP_DEG)  # turns on the lattice: the programmes are exact


def one_state(dx, turn, penalty=None, dy=None) -> tuple[pc.PhysicsSteps, ClosedSubset]:
    """A single leg state whose actions all lead back to it."""
    n = len(dx)
    steps = pc.PhysicsSteps(np.array([dx], float), np.array([dy or [0.0] * n], float),
                            np.array([turn], float),
                            np.array([penalty or [np.nan] * n], float))
    subset = ClosedSubset(np.zeros((n, 12), np.int64), np.arange(n), np.ones(n, np.int64),
                          np.zeros((1, 12), np.int64), np.zeros(n, np.int64))
    return steps, subset


def exact_x(steps: pc.PhysicsSteps, actions) -> tuple[float, float, bool]:
    """x, heading after a sequence from state 0 of a one-state table, and whether it ended."""
    x, theta = 0.0, 0.0
    for a in actions:
        x += math.cos(theta) * steps.dx[0, a] - math.sin(theta) * steps.dy[0, a]
        if not np.isnan(steps.penalty[0, a]):
            return x, theta, True
        theta += steps.turn[0, a]
    return x, theta, False


def test_the_ceiling_is_the_best_of_every_sequence_and_the_straight_one_of_the_straight():
    rng = np.random.default_rng(3)
    dx = rng.uniform(0.03, 0.06, 3)
    turn = H * rng.integers(-40, 41, 3)
    steps, subset = one_state(list(dx), list(turn), dy=list(rng.uniform(-0.01, 0.01, 3)))
    n = 6
    every = [(exact_x(steps, seq), seq) for seq in itertools.product(range(3), repeat=n)]
    best = pc.best_trial(steps, subset, n)
    assert best["x"] == pytest.approx(max(x for (x, _, _), _ in every), abs=1e-12)
    limit = math.radians(3.0)
    straight = pc.best_trial(steps, subset, n, final_heading_deg=3.0)
    assert abs(math.radians(straight["heading_deg"])) <= limit + 1e-9
    assert straight["x"] == pytest.approx(
        max(x for (x, th, _), _ in every if abs(th) <= limit + 1e-9), abs=1e-12)
    assert straight["x"] <= best["x"] + 1e-12


def test_a_trial_that_tumbles_is_no_ceiling():
    steps, subset = one_state([0.10, 0.05], [0.0, 0.0], penalty=[-100.0, np.nan])
    best = pc.best_trial(steps, subset, 4)
    assert best["actions"] == [1, 1, 1, 1] and best["x"] == pytest.approx(0.20)
    assert best["walked"] == 4
    steps, subset = one_state([0.10], [0.0], penalty=[-100.0])
    assert pc.best_trial(steps, subset, 4) is None


def test_the_reward_asks_for_a_turn_that_a_heavier_lateral_term_forbids():
    # a fast step that turns left and a slightly slower straight one: under (17) as written
    # (lateral weight 1) the optimum takes the turning step; weighing the lateral term as
    # much as progress makes the turn cost more than it gains
    steps, subset = one_state([0.050, 0.049], [8 * H, 0.0])
    options = {"gamma": 0.9, "reward_scale": 100.0}
    turns = pc.optimal_policy_trial(steps, subset, 30, lateral_weight=1.0, **options)
    assert 0 in turns["actions"] and turns["heading_deg"] > 1.0
    straight = pc.optimal_policy_trial(steps, subset, 30, lateral_weight=100.0, **options)
    assert straight["actions"][:5] == [1] * 5 and abs(straight["heading_deg"]) < 1.0
    with pytest.raises(ValueError, match="gamma"):
        pc.optimal_policy_trial(steps, subset, 30, lateral_weight=1.0, gamma=1.0,
                                reward_scale=100.0)


def test_a_turn_term_makes_the_optimum_take_the_straight_step_at_every_heading():
    # the same two steps: a turn term of 30 / rad charges the turning one 30 x 8 x 0.25 deg
    # = 1.05 a step, more than the 0.1 it walks farther, and it does so from the first step
    # on, where the lateral term, still near zero at heading 0, does not
    steps, subset = one_state([0.050, 0.049], [8 * H, 0.0])
    options = {"gamma": 0.9, "reward_scale": 100.0, "lateral_weight": 1.0}
    charged = pc.optimal_policy_trial(steps, subset, 30, turn_weight=30.0, **options)
    assert charged["actions"] == [1] * 30 and charged["heading_deg"] == 0.0
    cheap = pc.optimal_policy_trial(steps, subset, 30, turn_weight=1.0, **options)
    assert cheap["actions"][0] == 0  # 0.035 a step is less than the 0.1


def test_a_heading_term_lets_the_optimum_wobble_but_not_drift():
    # a fast step that turns left, a slower one that turns right as much, a slower straight
    # one: (17) alone lets the optimum drift left (two left steps first); a heading term
    # charges the turn away and pays the turn back, so the optimum alternates the turning
    # steps (heading 0 or 8 cells every other step), where a turn term of the same weight
    # charges every one of them and takes the straight step
    steps, subset = one_state([0.052, 0.050, 0.049], [8 * H, -8 * H, 0.0])
    options = {"gamma": 0.9, "reward_scale": 100.0, "lateral_weight": 1.0}
    assert pc.optimal_policy_trial(steps, subset, 30, **options)["heading_deg"] >= 4.0 - 1e-9
    wobble = pc.optimal_policy_trial(steps, subset, 30, heading_weight=30.0, **options)
    assert 2 not in wobble["actions"] and abs(wobble["heading_deg"]) <= 8 * 0.25 + 1e-9
    assert pc.optimal_policy_trial(steps, subset, 30, turn_weight=30.0,
                                   **options)["actions"] == [2] * 30


def test_the_optimal_policy_never_takes_a_step_that_ends_the_trial_when_another_walks():
    steps, subset = one_state([0.2, 0.01], [0.0, 0.0], penalty=[-100.0, np.nan])
    trial = pc.optimal_policy_trial(steps, subset, 10, gamma=0.9, reward_scale=100.0,
                                    lateral_weight=1.0)
    assert trial["actions"] == [1] * 10 and trial["walked"] == 10


def test_the_farthest_trial_is_followed_where_its_programme_went_off_the_lattice():
    # turns of 0.45 lattice steps: the exact heading drifts from the programme's cells, and
    # following the exact one once led into a cell never filled, hence action 0, a tumble
    steps, subset = one_state([0.0, 0.05, 0.01], [0.0, 0.45 * H, 0.0],
                              penalty=[-100.0, np.nan, np.nan])
    for limit in (0.5, 2.0, 90.0):
        trial = pc.best_trial(steps, subset, 10, final_heading_deg=limit)
        assert trial["walked"] == 10 and 0 not in trial["actions"]
        assert abs(trial["lattice_heading_deg"]) <= limit + 1e-9


def two_states():
    """States 0 and 1; actions 0, 1 lead to state 0, actions 2, 3 to state 1; every step
    differs by where it starts, turns on the lattice."""
    rng = np.random.default_rng(8)
    steps = pc.PhysicsSteps(rng.uniform(0.02, 0.06, (2, 4)), rng.uniform(-0.01, 0.01, (2, 4)),
                            H * rng.integers(-30, 31, (2, 4)).astype(float),
                            np.full((2, 4), np.nan))
    subset = ClosedSubset(np.zeros((4, 12), np.int64), np.arange(4), np.ones(4, np.int64),
                          np.zeros((2, 12), np.int64), np.array([0, 0, 1, 1]))
    return steps, subset


def exact_path(steps, next_state, actions):
    s, x, theta = 0, 0.0, 0.0
    for a in actions:
        x += math.cos(theta) * steps.dx[s, a] - math.sin(theta) * steps.dy[s, a]
        theta += steps.turn[s, a]
        s = next_state[a]
    return x, theta


def test_the_ceiling_of_two_states_is_the_best_of_every_sequence():
    steps, subset = two_states()
    n = 5
    every = [exact_path(steps, subset.next_state, seq)
             for seq in itertools.product(range(4), repeat=n)]
    best = pc.best_trial(steps, subset, n)
    assert best["x"] == pytest.approx(max(x for x, _ in every), abs=1e-12)
    straight = pc.best_trial(steps, subset, n, final_heading_deg=1.0)
    assert straight["x"] == pytest.approx(
        max(x for x, th in every if abs(th) <= math.radians(1.0) + 1e-9), abs=1e-12)
