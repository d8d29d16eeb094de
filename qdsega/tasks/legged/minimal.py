"""The 12-legged robot on Svinin's minimal simulation model (paper 3.2.2, (7)-(16)).

A step moves every working leg from its state i to the desired state j; per side, the
counts n_ij drive and resist:

    f_drv = u (n12 - n21)                  (7)   a foot pushing back on the ground drives
    f_res = v (n11 + n22)                  (8)   a foot that stays on the ground resists
    F^side by (9); F = F^l + F^r (10); M = F^r - F^l (11)
    du = c_u F (12); dtheta = c_theta M (13)
    x += du cos(theta); y += du sin(theta); theta += dtheta          (14)-(16)

The robot tumbles when its centre of gravity (the body origin) is not inside the convex
polygon of the feet on the ground (legs in states 1 and 2, broken legs excluded) after the
step: -100, the trial ends. Broken legs add nothing to n_ij (no drive, no resistance) and
no foot to the polygon. The lower agents here are ideal: a working leg always reaches its
state. Reward (17) and the exterior state are the task's (``qdsega.tasks.legged.task``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import njit

from qdsega.geometry import inside_convex_hull
from qdsega.layered import CONTINUE, PENALTY, REACHED
from qdsega.subset import ClosedSubset
from qdsega.tasks.legged.config import LeggedConfig
from qdsega.tasks.legged.task import (
    LeggedParams,
    broken_mask,
    foot_positions,
    observe_bearing,
    step_reward,
)


class SvininParams(NamedTuple):
    """The minimal model's constants (7)-(13)."""

    u: float
    v: float
    c_u: float
    c_theta: float


class SvininData(NamedTuple):
    """What the minimal step kernel reads."""

    states: np.ndarray  # (n_states, 12) leg states 1-4 of the closed subset
    stable: np.ndarray  # (n_states,) the centre of gravity inside the polygon there
    side: np.ndarray  # (12,) 0 left, 1 right
    broken: np.ndarray  # (12,)
    model: SvininParams
    params: LeggedParams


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
    # the counts n_ij of each side in scalars, not arrays: this runs every learning step
    n12_l = n21_l = n11_l = n22_l = 0.0
    n12_r = n21_r = n11_r = n22_r = 0.0
    for leg in range(before.shape[0]):
        if broken[leg]:
            continue
        i = before[leg]
        j = after[leg]
        right = side[leg] == 1
        if i == 1 and j == 2:
            if right:
                n12_r += 1.0
            else:
                n12_l += 1.0
        elif i == 2 and j == 1:
            if right:
                n21_r += 1.0
            else:
                n21_l += 1.0
        elif i == 1 and j == 1:
            if right:
                n11_r += 1.0
            else:
                n11_l += 1.0
        elif i == 2 and j == 2:
            if right:
                n22_r += 1.0
            else:
                n22_l += 1.0
    return (_side_force(u * (n12_l - n21_l), v * (n11_l + n22_l)),  # (7), (8)
            _side_force(u * (n12_r - n21_r), v * (n11_r + n22_r)))


@njit(cache=True)
def _side_force(f_drv: float, f_res: float) -> float:
    """(9): the standing legs hold the side unless its drive exceeds their resistance."""
    if abs(f_drv) <= f_res:
        return 0.0
    if f_drv > f_res:
        return f_drv - f_res
    return f_drv + f_res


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
def _step(data, s, a, s_next, env, rng):
    m = data.model
    f_left, f_right = side_forces(data.states[s], data.states[s_next], data.side, data.broken,
                                  m.u, m.v)
    x0, y0, theta0 = env[0], env[1], env[2]
    x, y, theta = body_step(x0, y0, theta0, f_left, f_right, m.c_u, m.c_theta)
    env[0] = x
    env[1] = y
    env[2] = theta
    e2 = observe_bearing(data, env)
    if not data.stable[s_next]:
        return data.params.tumble_penalty, PENALTY, e2, REACHED
    return step_reward(data.params, x0, y0, x, y, theta0, theta - theta0), CONTINUE, e2, REACHED


def optimal_distance_per_step(config: LeggedConfig, working_per_side: tuple[int, int]) -> float:
    """The model's bound on straight progress per step, 2 min(L, R) u c_u / 3 (README)."""
    return 2.0 * min(working_per_side) * config.u * config.c_u / 3.0


class SvininModel:
    """The legged robot's minimal backend: every step computed in the kernel."""

    name = "minimal"

    def __init__(self, config: LeggedConfig, broken_legs: tuple[int, ...] = ()) -> None:
        self.config = config
        self.broken = broken_mask(tuple(broken_legs))
        _, _, self.side = foot_positions(config)
        self.model = SvininParams(config.u, config.v, config.c_u, config.c_theta)

    def step_kernel(self) -> Any:
        return _step

    def data(self, subset: ClosedSubset, params: LeggedParams) -> SvininData:
        states = subset.states + 1  # leg states 1-4
        stable = support_stable(states, self.broken, self.config)
        return SvininData(states, stable, self.side, self.broken, self.model, params)

    def provide(self, data: SvininData, s: int, a: int) -> SvininData:
        raise RuntimeError("the minimal model computes every step in its kernel")

    def optimal_distance_per_step(self) -> float:
        working = ~self.broken
        return optimal_distance_per_step(
            self.config, (int(working[self.side == 0].sum()), int(working[self.side == 1].sum())))

    def metrics(self, task: Any, subset: ClosedSubset, episode: Any, stats: Any,
                common: dict[str, Any]) -> dict[str, Any]:
        return {}

    def describe(self) -> dict[str, Any]:
        return {}
