"""The 12-legged robot on Svinin's minimal simulation model (paper 3.2.2, (7)-(17)).

An action is the desired state of every leg. A step moves every working leg from its
state i to the desired state j; per side, the counts n_ij drive and resist:

    f_drv = u (n12 - n21)                  (7)   a foot pushing back on the ground drives
    f_res = v (n11 + n22)                  (8)   a foot that stays on the ground resists
    F^side by (9); F = F^l + F^r (10); M = F^r - F^l (11)
    du = c_u F (12); dtheta = c_theta M (13)
    x += du cos(theta); y += du sin(theta); theta += dtheta          (14)-(16)

Reward every step: r = 100 (d(t-1) - d(t)) - |y(t) - y(t-1)|        (17)
with d the distance to the light at (light_distance, 0). The robot tumbles when its
centre of gravity (the body origin) is not inside the convex polygon of the feet on the
ground (legs in states 1 and 2, broken legs excluded) after the step: -100, the trial ends.

Broken legs do not move and cannot hold the body: whatever their genes say they keep their
state (``initial_leg_state``), add nothing to n_ij (no drive, no resistance) and no foot to
the polygon. The lower agents here are ideal: a working leg always reaches its state.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from qdsega.geometry import inside_convex_hull
from qdsega.layered import LowerAgentReason, Outcome
from qdsega.qlearning import Episode, LearningStats, greedy_episode
from qdsega.subset import ClosedSubset
from qdsega.tasks.base import Task, episode_summary
from qdsega.tasks.legged.config import N_LEGS, LeggedConfig, leg_pair, leg_side

# float parameters the kernels read (data[4])
P_U, P_V, P_CU, P_CTH, P_LIGHT, P_PENALTY, P_SCALE = range(7)
P_BIN0 = 7  # four bearing boundaries [rad] follow
N_PARAMS = 11

_CONTINUE = int(Outcome.CONTINUE)
_PENALTY = int(Outcome.PENALTY)
_REACHED = int(LowerAgentReason.REACHED)


def foot_positions(config: LeggedConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body-frame hip x ``(12,)``, foot y ``(12,)``, and the side of each leg (0 left, 1 right).

    Pairs are evenly spaced about the centre of gravity, the front pair at
    ``+2.5 pair_spacing``. A foot is ``swing`` ahead of its hip in states 1, 3, behind in 2, 4.
    """
    legs = np.arange(1, N_LEGS + 1)
    pair = np.array([leg_pair(int(i)) for i in legs])
    side = np.array([0 if leg_side(int(i)) == "left" else 1 for i in legs])
    hip_x = (2.5 - pair) * config.pair_spacing
    foot_y = np.where(side == 0, config.foot_lateral, -config.foot_lateral)
    return hip_x, foot_y, side


def support_stable(states: np.ndarray, broken: np.ndarray, config: LeggedConfig) -> np.ndarray:
    """Whether the centre of gravity lies inside the support polygon of each leg-state vector.

    Args:
        states: ``(n, 12)`` leg states 1-4.
        broken: ``(12,)`` True for a broken leg.
    Returns:
        ``(n,)`` True where the robot stands.
    """
    hip_x, foot_y, _ = foot_positions(config)
    states = np.atleast_2d(states)
    forward = (states == 1) | (states == 3)
    down = ((states == 1) | (states == 2)) & ~broken[None, :]
    foot_x = hip_x[None, :] + np.where(forward, config.swing, -config.swing)
    out = np.zeros(states.shape[0], dtype=bool)
    for k in range(states.shape[0]):
        on = down[k]
        out[k] = inside_convex_hull(foot_x[k, on], foot_y[on], 0.0, 0.0, config.stability_margin)
    return out


@njit(cache=True)
def side_forces(before: np.ndarray, after: np.ndarray, side: np.ndarray, broken: np.ndarray,
                u: float, v: float) -> tuple[float, float]:
    """(F^l, F^r) of (7)-(9) for the leg states before and after a step (states 1-4)."""
    n12 = np.zeros(2)
    n21 = np.zeros(2)
    n11 = np.zeros(2)
    n22 = np.zeros(2)
    for leg in range(before.shape[0]):
        if broken[leg]:
            continue
        i = before[leg]
        j = after[leg]
        s = side[leg]
        if i == 1 and j == 2:
            n12[s] += 1
        elif i == 2 and j == 1:
            n21[s] += 1
        elif i == 1 and j == 1:
            n11[s] += 1
        elif i == 2 and j == 2:
            n22[s] += 1
    out = np.zeros(2)
    for s in range(2):
        f_drv = u * (n12[s] - n21[s])  # (7)
        f_res = v * (n11[s] + n22[s])  # (8)
        if abs(f_drv) <= f_res:  # (9)
            out[s] = 0.0
        elif f_drv > f_res:
            out[s] = f_drv - f_res
        else:
            out[s] = f_drv + f_res
    return out[0], out[1]


@njit(cache=True)
def body_step(x: float, y: float, theta: float, f_left: float, f_right: float, c_u: float,
              c_theta: float) -> tuple[float, float, float]:
    """(10)-(16): the body's new pose from the side forces."""
    force = f_left + f_right  # (10)
    moment = f_right - f_left  # (11)
    du = c_u * force  # (12)
    dtheta = c_theta * moment  # (13)
    return (x + du * np.cos(theta),  # (14)
            y + du * np.sin(theta),  # (15)
            theta + dtheta)  # (16)


@njit(cache=True)
def _observe(data, env):
    prm = data[4]
    bearing = math.atan2(-env[1], prm[P_LIGHT] - env[0]) - env[2]
    bearing = (bearing + np.pi) % (2.0 * np.pi) - np.pi  # wrap to [-pi, pi)
    if bearing < prm[P_BIN0] or bearing >= prm[P_BIN0 + 3]:
        return 3
    if bearing < prm[P_BIN0 + 1]:
        return 0
    if bearing < prm[P_BIN0 + 2]:
        return 1
    return 2


@njit(cache=True)
def _reset(data, env, rng):
    env[0] = 0.0
    env[1] = 0.0
    env[2] = 0.0
    return _observe(data, env)


@njit(cache=True)
def _step(data, s, a, s_next, env, rng):
    states, stable, side, broken, prm = data
    f_left, f_right = side_forces(states[s], states[s_next], side, broken, prm[P_U], prm[P_V])
    x0, y0 = env[0], env[1]
    x, y, theta = body_step(x0, y0, env[2], f_left, f_right, prm[P_CU], prm[P_CTH])
    env[0] = x
    env[1] = y
    env[2] = theta
    e2 = _observe(data, env)
    if not stable[s_next]:
        return prm[P_PENALTY], _PENALTY, e2, _REACHED
    d0 = math.hypot(prm[P_LIGHT] - x0, y0)
    d1 = math.hypot(prm[P_LIGHT] - x, y)
    reward = prm[P_SCALE] * (d0 - d1) - abs(y - y0)  # (17)
    return reward, _CONTINUE, e2, _REACHED


class LeggedMinimalTask(Task):
    """The 12-legged robot of paper 3.2 on Svinin's minimal model."""

    name = "legged"
    backend = "minimal"
    env_size = 3  # x, y, theta of the body

    def __init__(self, config: LeggedConfig, broken_legs: tuple[int, ...] = (), *,
                 evaluation_steps: int = 30) -> None:
        bad = [leg for leg in broken_legs if not 1 <= leg <= N_LEGS]
        if bad:
            raise ValueError(f"no such leg {bad[0]}: legs are numbered 1-{N_LEGS}")
        self.config = config
        self.broken_legs = tuple(sorted(set(broken_legs)))
        self.broken = np.zeros(N_LEGS, dtype=bool)
        self.broken[[leg - 1 for leg in self.broken_legs]] = True
        self.alphabet_sizes = np.full(N_LEGS, 4, dtype=np.int64)
        self.initial_state = np.full(N_LEGS, config.initial_leg_state - 1, dtype=np.int64)
        self.n_exterior = config.n_exterior
        self.evaluation_steps = evaluation_steps
        _, _, self.side = foot_positions(config)
        prm = np.zeros(N_PARAMS)
        prm[P_U], prm[P_V], prm[P_CU], prm[P_CTH] = config.u, config.v, config.c_u, config.c_theta
        prm[P_LIGHT], prm[P_PENALTY] = config.light_distance, config.tumble_penalty
        prm[P_SCALE] = config.reward_scale
        prm[P_BIN0:P_BIN0 + 4] = np.radians(config.heading_bins_deg)
        self._params = prm

    @property
    def working_per_side(self) -> tuple[int, int]:
        """(working legs on the left, on the right)."""
        working = ~self.broken
        return int(working[self.side == 0].sum()), int(working[self.side == 1].sum())

    def optimal_distance_per_step(self) -> float:
        """The model's bound on straight progress per step (derivation in README)."""
        left, right = self.working_per_side
        return 2.0 * min(left, right) * self.config.u * self.config.c_u / 3.0

    # -- the Task interface -------------------------------------------------------------
    def is_lethal(self, genes: np.ndarray) -> np.ndarray:
        return np.zeros(np.atleast_2d(genes).shape[0], dtype=bool)  # no lethal leg states

    def reach(self, actions: np.ndarray) -> np.ndarray:
        out = np.array(actions, dtype=np.int64, copy=True)
        out[:, self.broken] = self.initial_state[self.broken]  # broken legs do not move
        return out

    def kernels(self) -> tuple:
        return _step, _reset, _observe

    def data(self, subset: ClosedSubset) -> tuple:
        states = subset.states + 1  # leg states 1-4
        stable = support_stable(states, self.broken, self.config)
        return (states, stable, self.side, self.broken, self._params)

    def greedy(self, subset: ClosedSubset, q: np.ndarray) -> Episode:
        return greedy_episode(self.kernels(), self.data(subset), q, subset.next_state,
                              initial=0, max_steps=self.evaluation_steps, env0=np.zeros(3),
                              rng=np.random.default_rng(0))

    def metrics(self, subset: ClosedSubset, q: np.ndarray, stats: LearningStats,
                rng: np.random.Generator) -> dict[str, Any]:
        return self.episode_metrics(self.greedy(subset, q), stats)

    def episode_metrics(self, episode: Episode, stats: LearningStats) -> dict[str, Any]:
        """``metrics`` of an already-run greedy ``episode``."""
        x, y = episode.env[-1, 0], episode.env[-1, 1]
        return {
            "distance_per_step": float(x) / self.evaluation_steps,
            "lateral_per_step": float(y) / self.evaluation_steps,
            "tumble_rate": stats.rate(Outcome.PENALTY),
            "optimal_distance_per_step": self.optimal_distance_per_step(),
            "greedy_tumbled": int(episode.outcome == Outcome.PENALTY),
        }

    def record(self, subset: ClosedSubset, q: np.ndarray) -> dict[str, Any]:
        episode = self.greedy(subset, q)
        path = [0] + [int(subset.next_state[a]) for a in episode.actions]
        return {
            "episode": episode_summary(episode),
            "leg_states": (subset.states[path] + 1).tolist(),  # (steps + 1, 12), states 1-4
            "broken_legs": list(self.broken_legs),
            "optimal_distance_per_step": self.optimal_distance_per_step(),
            "evaluation_steps": self.evaluation_steps,
        }


def leg_transition_counts(leg_states: np.ndarray, i: int, j: int) -> np.ndarray:
    """Per leg, how often it went from state i to state j along ``(steps + 1, 12)`` states.

    ``(1, 2)`` counts drives; ``(2, 1)`` counts returns along the ground (a backward drive
    that (9) lets standing legs swallow).
    """
    states = np.asarray(leg_states)
    return ((states[:-1] == i) & (states[1:] == j)).sum(axis=0)
