"""The structure ceiling: the best walk an action set allows, against brute force and the
optimal gait."""

import itertools

import numpy as np
import pytest

from qdsega.subset import build_closed_subset
from qdsega.tasks.legged.ceiling import best_distance_per_step
from qdsega.tasks.legged.config import LeggedConfig
from qdsega.tasks.legged.gait import scripted_gait, simulate
from qdsega.tasks.legged.task import LeggedTask


def _subset(task, genes):
    return build_closed_subset(np.asarray(genes), task.initial_state, task.reach)


@pytest.mark.parametrize("broken", [(), (1, 3)])
def test_the_optimal_gaits_actions_reach_exactly_what_the_gait_walks(broken):
    task = LeggedTask.minimal(LeggedConfig(), broken, evaluation_steps=30)
    gait = scripted_gait(task)
    walked = simulate(task, gait)["poses"][-1, 0] / 30
    assert best_distance_per_step(task, _subset(task, np.unique(gait - 1, axis=0)), 30) == \
        pytest.approx(walked, abs=1e-12)
    assert walked > 0.95 * task.optimal_distance_per_step()


def test_the_ceiling_is_the_best_of_every_sequence():
    """Brute force over all 6^5 sequences of a random action set, tumbles ending them."""
    task = LeggedTask.minimal(LeggedConfig(), (), evaluation_steps=5)
    rng = np.random.default_rng(4)
    genes = np.concatenate([rng.integers(0, 4, size=(4, 12)),
                            scripted_gait(task, 5)[2:4] - 1])
    subset = _subset(task, genes)
    best = -np.inf
    for seq in itertools.product(range(subset.n_actions), repeat=5):
        run = simulate(task, subset.actions[list(seq)] + 1)
        best = max(best, run["poses"][-1, 0])
    assert best_distance_per_step(task, subset, 5) == pytest.approx(best / 5, abs=1e-12)


def test_more_actions_never_lower_the_ceiling():
    task = LeggedTask.minimal(LeggedConfig(), (), evaluation_steps=10)
    rng = np.random.default_rng(5)
    genes = rng.integers(0, 4, size=(30, 12))
    small = best_distance_per_step(task, _subset(task, genes[:15]), 10)
    assert best_distance_per_step(task, _subset(task, genes), 10) >= small


def test_a_model_with_fractional_moments_is_refused():
    task = LeggedTask.minimal(LeggedConfig(v=0.62), (), evaluation_steps=5)
    genes = np.random.default_rng(0).integers(0, 4, size=(20, 12))
    with pytest.raises(ValueError, match="whole multiples of u"):
        best_distance_per_step(task, _subset(task, genes), 5)


def test_the_optimal_policy_walks_the_optimal_gait_straight():
    from qdsega.tasks.legged.ceiling import optimal_policy_trial

    task = LeggedTask.minimal(LeggedConfig(), (), evaluation_steps=30)
    gait = scripted_gait(task)
    walked = simulate(task, gait)["poses"][-1, 0] / 30
    per_step, drift = optimal_policy_trial(task, _subset(task, np.unique(gait - 1, axis=0)), 30,
                                           gamma=0.9)
    assert per_step == pytest.approx(walked, abs=1e-12) and drift == pytest.approx(0.0, abs=1e-12)


def test_the_myopic_optimal_policy_takes_the_best_next_step():
    """gamma = 0: each step of the trial is the action of the highest reward (17) (the light
    at infinity), a tumble paying the penalty alone; checked step by step by simulation."""
    from qdsega.tasks.legged.ceiling import optimal_policy_trial

    cfg = LeggedConfig(lateral_weight=20.0)
    task = LeggedTask.minimal(cfg, (1, 3), evaluation_steps=6)
    rng = np.random.default_rng(4)  # a set whose myopic walk turns (drift 0.2)
    subset = _subset(task, rng.integers(0, 4, size=(12, 12)))
    chosen: list[int] = []
    for _ in range(6):
        rewards = []
        for a in range(subset.n_actions):
            run = simulate(task, subset.actions[chosen + [a]] + 1)
            (x0, y0, _), (x1, y1, _) = run["poses"][-2], run["poses"][-1]
            tumbled = run["tumbled_at"] is not None
            rewards.append(cfg.tumble_penalty if tumbled else
                           cfg.reward_scale * (x1 - x0) - cfg.lateral_weight * abs(y1 - y0))
        chosen.append(int(np.argmax(rewards)))
        if max(rewards) == cfg.tumble_penalty:
            break
    run = simulate(task, subset.actions[chosen] + 1)
    x, y = run["poses"][-1, 0], run["poses"][-1, 1]
    per_step, drift = optimal_policy_trial(task, subset, 6, gamma=0.0)
    assert per_step == pytest.approx(x / 6, abs=1e-12)
    assert drift == pytest.approx(abs(y) / x, abs=1e-12) and drift > 0.1


def _best_discounted_return(task, subset, gamma, depth, state=0, theta=0.0):
    """Brute force: the best discounted return of (17) (the light at infinity) over every
    sequence of ``depth`` actions from leg state ``state`` at heading ``theta``, each step
    simulated by the model's own (7)-(16)."""
    from functools import cache

    from qdsega.tasks.legged.minimal import body_step, side_forces, support_stable
    from qdsega.tasks.legged.task import wrapped

    cfg = task.config
    states = subset.states + 1
    stable = support_stable(states[subset.next_state], task.broken, cfg)

    @cache
    def best(s, theta, d):
        if d == 0:
            return 0.0
        out = -np.inf
        for a, s2 in enumerate(subset.next_state):
            f_l, f_r = side_forces(states[s], states[s2], task.side, task.broken, cfg.u, cfg.v)
            dx, dy, theta2 = body_step(0.0, 0.0, theta, f_l, f_r, cfg.c_u, cfg.c_theta)
            if not stable[a]:
                out = max(out, cfg.tumble_penalty)  # the trial ends
            else:
                out = max(out, cfg.reward_scale * dx - cfg.lateral_weight * abs(dy)
                          - cfg.turn_weight * abs(theta2 - theta)
                          - cfg.heading_weight * (abs(wrapped(theta2)) - abs(wrapped(theta)))
                          + gamma * best(int(s2), round(theta2, 9), d - 1))
        return out

    return best(state, round(theta, 9), depth)


@pytest.mark.parametrize("turn_weight, heading_weight", [(0.0, 0.0), (2.0, 0.0), (0.0, 30.0)])
def test_the_optimal_policy_is_the_best_of_every_sequence_and_walks_as_simulated(
        turn_weight, heading_weight):
    """Value iteration against brute force over every 9-step sequence (the discounted tail
    beyond is below 0.3^9 x 100 / 0.7 = 0.003), on a broken body that turns 0.5 rad a unit
    of moment so that headings matter, with and without a turn term; then the trial it
    walks against simulation; and with a heading term."""
    from qdsega.tasks.legged.ceiling import optimal_policy, optimal_policy_trial, step_tables

    cfg = LeggedConfig(c_theta=0.5, lateral_weight=20.0, turn_weight=turn_weight,
                       heading_weight=heading_weight)
    task = LeggedTask.minimal(cfg, (1, 3), evaluation_steps=12)
    rng = np.random.default_rng(11)
    subset = _subset(task, np.concatenate([rng.integers(0, 4, size=(5, 12)),
                                           scripted_gait(task, 6)[2:5] - 1]))
    gamma, depth = 0.3, 9
    value, policy, k_max = optimal_policy(task, subset, gamma=gamma)
    tail = gamma ** depth * abs(cfg.tumble_penalty) / (1 - gamma)
    assert abs(value[0, k_max] - _best_discounted_return(task, subset, gamma, depth)) <= tail
    _, turn, _ = step_tables(task, subset)
    s, k, chosen = 0, 0, []
    for _ in range(12):  # every (state, heading) the trial visits has its optimal value
        brute = _best_discounted_return(task, subset, gamma, depth, s, k * cfg.c_theta)
        assert abs(value[s, k + k_max] - brute) <= tail
        a = policy[s, k + k_max]
        chosen.append(a)
        s, k = subset.next_state[a], k + turn[s, a]
    run = simulate(task, subset.actions[chosen] + 1)
    x, y = run["poses"][-1, 0], run["poses"][-1, 1]
    assert optimal_policy_trial(task, subset, 12, gamma=gamma) == pytest.approx(
        (x / 12, abs(y) / x), abs=1e-12)
    if heading_weight == 0.0:
        assert abs(y) > 1e-3  # this trial turns: the heading bookkeeping is exercised
    else:
        assert abs(y) < 1e-12  # the heading term holds it straight
    for k in (-2, 3, 7):  # and from turned headings (7 x 0.5 rad wraps past pi)
        brute = _best_discounted_return(task, subset, gamma, depth, 0, k * cfg.c_theta)
        assert abs(value[0, k + k_max] - brute) <= tail


def test_an_action_set_that_only_tumbles_is_worth_the_penalty():
    from qdsega.tasks.legged.ceiling import optimal_policy

    task = LeggedTask.minimal(LeggedConfig(), (), evaluation_steps=5)
    every_leg_up = np.full((1, 12), 2)  # state 3: no foot on the ground
    value, _, k_max = optimal_policy(task, _subset(task, every_leg_up), gamma=0.9)
    assert value[0, k_max] == task.config.tumble_penalty
