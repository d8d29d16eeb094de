"""The best the minimal model lets an action set walk: the *structure ceiling* of a generation.

QDSEGA can only walk as far as the actions in its population allow. Whether it falls
short of the model's bound (``gait.py``) because the GA never assembles the right actions
(structure) or because Q-learning does not find the best way through the ones it has
(learning) is told apart by this number: the largest ``x`` after ``n_steps`` steps that any
sequence of the action set's actions reaches from the initial stance, on the minimal model
(7)-(16), a tumble ending the sequence (it still moves on the step that tumbles, as in the
trial loop).

It is exact. The body's heading after any sequence is ``k c_theta`` for an integer ``k``:
with ``v`` a whole multiple of ``u`` (the paper's reading: ``u = v = 1``) every side force
(9) is a whole number of units ``u``, so every moment (11) is.
Progress along x of a step depends on the leg states before and after and the heading
before it (14), not on where the body is, so a dynamic programme over (leg state, k) and
the steps to go gives the maximum.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from qdsega.subset import ClosedSubset
from qdsega.tasks.legged.minimal import side_forces, support_stable
from qdsega.tasks.legged.task import LeggedTask, off_straight


@njit(cache=True)
def _pair_tables(states, next_state, side, broken, u, v, c_u):
    """Per (state, action): forward move ``c_u F`` (12) and moment ``M / u`` (11)."""
    n_s, n_a = states.shape[0], next_state.shape[0]
    du = np.empty((n_s, n_a))
    moment = np.empty((n_s, n_a))
    for s in range(n_s):
        for a in range(n_a):
            f_l, f_r = side_forces(states[s], states[next_state[a]], side, broken, u, v)
            du[s, a] = c_u * (f_l + f_r)
            moment[s, a] = (f_r - f_l) / u
    return du, moment


@njit(cache=True)
def _best_x(du, turn, falls, next_state, cos_k, k_max, n_steps):
    """Backward dynamic programme over (leg state, heading k) with the steps to go; returns
    the best x from state 0 at heading 0."""
    n_s, n_a = du.shape
    width = 2 * k_max + 1
    value = np.zeros((n_s, width))  # steps to go = 0
    for _ in range(n_steps):
        new = np.full((n_s, width), -np.inf)
        for s in range(n_s):
            for ki in range(width):
                c = cos_k[ki]
                best = -np.inf
                for a in range(n_a):
                    gain = du[s, a] * c
                    if not falls[a]:
                        k2 = ki + turn[s, a]
                        if k2 < 0 or k2 >= width:
                            continue  # unreachable within n_steps from k = 0
                        gain += value[next_state[a], k2]
                    if gain > best:
                        best = gain
                new[s, ki] = best
        value = new
    return value[0, k_max]


def step_tables(task: LeggedTask, subset: ClosedSubset
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every step of ``subset`` on the minimal model: forward move ``c_u F`` (12) and turn in
    whole units of ``c_theta u`` (11), ``(n_states, n_actions)`` each, and whether the
    action's stance tumbles, ``(n_actions,)``.

    Raises:
        ValueError: a moment is not a whole multiple of ``u`` (e.g. the calibrated model,
            ``v / u`` not whole): the heading is then no whole number of units.
    """
    cfg = task.config
    states = subset.states + 1
    du, moment = _pair_tables(states, subset.next_state, task.side, task.broken, cfg.u, cfg.v,
                              cfg.c_u)
    turn = np.rint(moment).astype(np.int64)
    if not np.allclose(turn, moment, rtol=0.0, atol=1e-9):
        raise ValueError("the structure ceiling needs moments that are whole multiples of u "
                         "(v / u whole in (7), (8))")
    falls = ~support_stable(states[subset.next_state], task.broken, cfg)
    return du, turn, falls


def best_distance_per_step(task: LeggedTask, subset: ClosedSubset, n_steps: int) -> float:
    """The largest x / ``n_steps`` any sequence of ``subset``'s actions reaches on the
    minimal model from the initial stance (module docstring).

    Raises:
        ValueError: a moment of the task's model is not a whole multiple of ``u`` (e.g. the
            calibrated model, ``v / u`` not whole).
    """
    cfg = task.config
    du, turn, falls = step_tables(task, subset)
    k_max = int(np.abs(turn).max()) * n_steps
    cos_k = np.cos(np.arange(-k_max, k_max + 1) * cfg.c_theta * cfg.u)
    return float(_best_x(du, turn, falls, subset.next_state, cos_k, k_max, n_steps)) / n_steps


@njit(cache=True)
def _optimal_policy(du, turn, falls, next_state, step, k_max, gamma, reward_scale,
                    lateral_weight, turn_weight, heading_weight, tumble_penalty, tol):
    """Value iteration of the discounted return of (17) over (leg state, heading k),
    ``|k| <= k_max`` (clipped beyond); returns the optimal value and the greedy action of
    every (state, k); ``step`` is the turn [rad] of one unit of ``turn``."""
    n_s, n_a = du.shape
    width = 2 * k_max + 1
    cos_k = np.cos((np.arange(width) - k_max) * step)
    sin_k = np.abs(np.sin((np.arange(width) - k_max) * step))
    off = off_straight(k_max, step)
    value = np.zeros((n_s, width))
    policy = np.zeros((n_s, width), dtype=np.int64)
    while True:
        change = 0.0
        new = np.empty((n_s, width))
        for s in range(n_s):
            for ki in range(width):
                best = -np.inf
                for a in range(n_a):
                    if falls[a]:
                        g = tumble_penalty  # the trial ends (1) with the penalty alone
                    else:
                        k2 = min(max(ki + turn[s, a], 0), width - 1)
                        g = (reward_scale * du[s, a] * cos_k[ki]
                             - lateral_weight * abs(du[s, a]) * sin_k[ki]
                             - turn_weight * abs(turn[s, a]) * step
                             - heading_weight * (off[k2] - off[ki])
                             + gamma * value[next_state[a], k2])
                    if g > best:
                        best = g
                        policy[s, ki] = a
                new[s, ki] = best
                change = max(change, abs(best - value[s, ki]))
        value = new
        if change < tol:
            return value, policy


def optimal_policy(task: LeggedTask, subset: ClosedSubset, *, gamma: float
                   ) -> tuple[np.ndarray, np.ndarray, int]:
    """The optimal policy of the discounted return of (17) for ``subset``'s actions, were the
    heading known exactly: ``(value, policy, k_max)``, both ``(n_states, 2 k_max + 1)``
    indexed by (leg state, ``k + k_max``) for the heading ``k c_theta u``.

    The light is at infinity on +x, so a step from heading theta pays ``scale du cos(theta)
    - lateral_weight |du sin(theta)| - turn_weight |turn| - heading_weight (|theta'| -
    |theta|)``; a tumbling step pays the penalty alone and ends the trial; the step limit
    does not (as in the trial loop), so this is Q-learning's fixed point (1) over exact
    headings. Found by value iteration;
    headings are clipped at a full turn either way (``k_max``), which no trial of interest
    reaches.

    Raises:
        ValueError: moments not whole multiples of ``u`` (``step_tables``), or ``gamma``
            outside [0, 1).
    """
    value, policy, k_max, _ = _solve(task, subset, gamma)
    return value, policy, k_max


def _solve(task, subset, gamma):
    """``optimal_policy``'s value, policy and ``k_max``, and the step tables it used."""
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma}")
    cfg = task.config
    tables = step_tables(task, subset)
    step = cfg.c_theta * cfg.u
    k_max = int(np.ceil(2.0 * np.pi / step)) if step > 0 else 0  # a full turn either way
    value, policy = _optimal_policy(*tables, subset.next_state, step, k_max, gamma,
                                    cfg.reward_scale, cfg.lateral_weight, cfg.turn_weight,
                                    cfg.heading_weight,
                                    cfg.tumble_penalty,
                                    1e-9)
    return value, policy, k_max, tables


def optimal_policy_trial(task: LeggedTask, subset: ClosedSubset, n_steps: int, *,
                         gamma: float) -> tuple[float, float]:
    """What a learner that knew the heading exactly would walk with ``subset``'s actions:
    ``(x / n_steps, |y| / x)`` of the ``n_steps`` trial from the initial stance that follows
    ``optimal_policy`` (NaN drift if it does not move forward). If this trial drifts, the
    reward asks for the drift; if the learned one drifts and this does not, the learning
    misses it.

    Raises:
        ValueError: as ``optimal_policy``.
    """
    _, policy, k_max, (du, turn, falls) = _solve(task, subset, gamma)
    step = task.config.c_theta * task.config.u
    s, k, x, y = 0, 0, 0.0, 0.0
    for _ in range(n_steps):
        a = policy[s, k + k_max]
        x += du[s, a] * np.cos(k * step)
        y += du[s, a] * np.sin(k * step)
        if falls[a]:  # it moves on the step that tumbles, as simulate() and the ceiling
            break
        k = min(max(k + turn[s, a], -k_max), k_max)
        s = subset.next_state[a]
    return x / n_steps, abs(y) / x if x > 0 else float("nan")
