"""What an action set lets the robot walk in MuJoCo: the physics twin of ``ceiling``.

Why does a learned gait turn (issue 12)? Either the action set offers no straight gait as
fast (structure: the GA), or it does and the reward does not ask for it, or the reward asks
and the learner, which sees the heading through four 30-degree states, misses it. Three
numbers of one generation's closed subset tell these apart, each on the cached MuJoCo steps
of every (state, action) pair and then run once more as one continuous simulation:

* ``optimal_policy``: the discounted return of (17) over (leg state, heading) maximised by
  value iteration, were the heading known exactly (Q-learning's fixed point (1) with the
  exterior state replaced by the heading): what the reward asks for;
* ``best_trial``: the largest x after the trial's steps from the initial stance, any
  heading (the structure ceiling), and the same with the final heading within a bound
  (what walking straight costs with these actions).

The heading is kept on a lattice of ``HEADING_STEP_DEG`` (a step's turn rounded to it, so a
30-step trial's heading is off by at most 15 lattice steps, typically a few) and clipped at
``HEADING_LIMIT_DEG`` either way (no trial of interest turns that far); each policy is
followed on the lattice it was made on, its x, y and heading composed exactly from the
cached steps. The light is taken at infinity on +x, so a step from heading theta pays
``scale dX - lateral_weight |dY|`` (less ``turn_weight |turn|`` and ``heading_weight
(|theta'| - |theta|)`` under those variants), its
world displacement (``task.step_reward`` with the
light ``light_distance`` away differs by about ``scale y dY / light_distance``).
A step that tumbles or that the lower agents cannot finish pays its penalty and ends the
trial, as in the trial loop.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from qdsega.layered import REACHED
from qdsega.subset import ClosedSubset
from qdsega.tasks.legged.task import off_straight

HEADING_STEP_DEG = 0.25  # the lattice: a 30-step trial's heading within a few x 0.25 deg
HEADING_LIMIT_DEG = 90.0  # headings clipped here: no trial of interest turns that far


class PhysicsSteps(NamedTuple):
    """Every (state, action) step of a closed subset on the cached MuJoCo steps."""

    dx: np.ndarray  # (n_states, n_actions) body-frame forward [m]
    dy: np.ndarray  # (n_states, n_actions) body-frame left [m]
    turn: np.ndarray  # (n_states, n_actions) [rad]
    penalty: np.ndarray  # (n_states, n_actions) NaN, or the penalty of a step that ends it


def step_table(physics: Any, subset: ClosedSubset) -> PhysicsSteps:
    """``PhysicsSteps`` of ``subset`` from ``physics`` (a ``LeggedPhysics``), simulating
    the steps it has not cached."""
    legs = subset.states + 1
    n_s, n_a = subset.n_states, subset.n_actions
    pairs = [(legs[s], legs[subset.next_state[a]]) for s in range(n_s) for a in range(n_a)]
    rows = np.array(physics.steps(pairs), dtype=np.int64).reshape(n_s, n_a)
    table = physics.table()
    delta = table.delta[rows]
    penalty = np.full((n_s, n_a), np.nan)
    penalty[table.reason[rows] != REACHED] = physics.config.lower_agent_penalty
    penalty[table.tumbled[rows] != 0] = physics.legged.tumble_penalty
    return PhysicsSteps(delta[..., 0], delta[..., 1], delta[..., 2], penalty)


@njit(cache=True)
def _world(dx, dy, theta):
    c, s = math.cos(theta), math.sin(theta)
    return c * dx - s * dy, s * dx + c * dy


@njit(cache=True)
def _optimal_policy(dx, dy, turn, shift, penalty, next_state, h, k_max, gamma, scale, lateral,
                    turn_weight, heading_weight, tol):
    n_s, n_a = dx.shape
    width = 2 * k_max + 1
    off = off_straight(k_max, h)
    value = np.zeros((n_s, width))
    policy = np.zeros((n_s, width), dtype=np.int64)
    while True:
        change = 0.0
        new = np.empty((n_s, width))
        for s in range(n_s):
            for ki in range(width):
                theta = (ki - k_max) * h
                best = -np.inf
                for a in range(n_a):
                    if not np.isnan(penalty[s, a]):
                        g = penalty[s, a]
                    else:
                        wx, wy = _world(dx[s, a], dy[s, a], theta)
                        k2 = min(max(ki + shift[s, a], 0), width - 1)
                        g = (scale * wx - lateral * abs(wy) - turn_weight * abs(turn[s, a])
                             - heading_weight * (off[k2] - off[ki])
                             + gamma * value[next_state[a], k2])
                    if g > best:
                        best = g
                        policy[s, ki] = a
                new[s, ki] = best
                change = max(change, abs(best - value[s, ki]))
        value = new
        if change < tol:
            return policy


@njit(cache=True)
def _best_trial(dx, dy, shift, penalty, next_state, h, k_max, n_steps, final_limit):
    """Finite-horizon programme: ``policy[t, s, k]`` with ``t`` steps to go, for the largest
    x of a trial that walks every step (none tumbles or fails) with the final heading within
    ``final_limit`` [rad]; and that x from the initial stance (-inf: there is none)."""
    n_s, n_a = dx.shape
    width = 2 * k_max + 1
    value = np.full((n_s, width), -np.inf)
    for ki in range(width):
        if abs((ki - k_max) * h) <= final_limit + 1e-12:
            value[:, ki] = 0.0
    policy = np.zeros((n_steps + 1, n_s, width), dtype=np.int64)
    for t in range(1, n_steps + 1):
        new = np.full((n_s, width), -np.inf)
        for s in range(n_s):
            for ki in range(width):
                theta = (ki - k_max) * h
                for a in range(n_a):
                    if not np.isnan(penalty[s, a]):
                        continue
                    wx, _ = _world(dx[s, a], dy[s, a], theta)
                    k2 = min(max(ki + shift[s, a], 0), width - 1)
                    g = wx + value[next_state[a], k2]
                    if g > new[s, ki]:
                        new[s, ki] = g
                        policy[t, s, ki] = a
        value = new
    return policy, value[0, k_max]


def _lattice(steps: PhysicsSteps) -> tuple[float, int, np.ndarray]:
    """The lattice's step [rad], its cells either side of straight ahead, and each step's
    turn in whole cells ``(n_states, n_actions)``: how the programmes and ``follow`` move."""
    h = math.radians(HEADING_STEP_DEG)
    return (h, int(math.ceil(HEADING_LIMIT_DEG / HEADING_STEP_DEG)),
            np.rint(steps.turn / h).astype(np.int64))


def follow(steps: PhysicsSteps, next_state: np.ndarray, choose: Any, n_steps: int
           ) -> dict[str, Any]:
    """The trial from the initial stance (state 0, heading 0) that takes ``choose(t, s, k)``
    (``t`` steps to go, ``k`` the lattice index of the heading as the programmes move it:
    each step by its turn rounded to the lattice, so that a choice is always one they
    made) on the cached steps: its actions, and x, y and the heading at the end composed
    exactly, and how many steps it walked before one ended it (``n_steps`` if none)."""
    _, k_max, shift = _lattice(steps)
    s, k, x, y, theta, actions = 0, k_max, 0.0, 0.0, 0.0, []
    walked = n_steps
    for t in range(n_steps, 0, -1):
        a = int(choose(t, s, k))
        actions.append(a)
        wx, wy = _world(steps.dx[s, a], steps.dy[s, a], theta)
        x, y = x + wx, y + wy
        if not np.isnan(steps.penalty[s, a]):
            walked = n_steps - t
            break
        theta += steps.turn[s, a]
        k = min(max(k + int(shift[s, a]), 0), 2 * k_max)
        s = int(next_state[a])
    return {"actions": actions, "x": x, "y": y, "heading_deg": math.degrees(theta),
            "lattice_heading_deg": (k - k_max) * HEADING_STEP_DEG, "walked": walked}


def optimal_policy_trial(steps: PhysicsSteps, subset: ClosedSubset, n_steps: int, *,
                         gamma: float, reward_scale: float, lateral_weight: float,
                         turn_weight: float = 0.0, heading_weight: float = 0.0
                         ) -> dict[str, Any]:
    """``follow`` of the optimal policy of the discounted return of (17) (module docstring),
    less ``turn_weight |turn|`` a step where the reward has a turn term and ``heading_weight
    (|theta'| - |theta|)`` where it has a heading term (variants; the lattice's headings)."""
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma}")
    h, k_max, shift = _lattice(steps)
    policy = _optimal_policy(steps.dx, steps.dy, steps.turn, shift, steps.penalty,
                             subset.next_state, h, k_max, gamma, reward_scale, lateral_weight,
                             turn_weight, heading_weight, 1e-9)
    return follow(steps, subset.next_state, lambda t, s, k: policy[s, k], n_steps)


def best_trial(steps: PhysicsSteps, subset: ClosedSubset, n_steps: int, *,
               final_heading_deg: float = HEADING_LIMIT_DEG) -> dict[str, Any]:
    """``follow`` of the trial that walks farthest in x without a tumble or a failure, its
    final heading within ``final_heading_deg`` on the lattice (the default: any); None
    where no such trial exists."""
    h, k_max, shift = _lattice(steps)
    policy, best = _best_trial(steps.dx, steps.dy, shift, steps.penalty,
                               subset.next_state, h, k_max, n_steps,
                               math.radians(final_heading_deg))
    if not np.isfinite(best):
        return None
    return follow(steps, subset.next_state, lambda t, s, k: policy[t, s, k], n_steps)
