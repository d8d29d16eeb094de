"""The 12-legged robot's task of paper 3.2 (one interface, two backends).

What the task is does not depend on how a step is carried out: an action is the desired
state of every leg (genes 0-3 = leg states 1-4); broken legs do not move and cannot hold
the body, so whatever their genes say they keep their state (``reach``); the exterior
state is the light's bearing in four bins; every step pays reward (17), a tumble -100.
How a step moves the body and whether it tumbles is the *backend*'s, a component of the
task: ``SvininModel`` (the minimal model (7)-(16), ``qdsega.tasks.legged.minimal``) or
``LeggedPhysics`` (MuJoCo, ``qdsega.tasks.legged.physics``).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Protocol

import numpy as np
from numba import njit

from qdsega.layered import Outcome
from qdsega.qlearning import Episode, LearningStats, greedy_episode
from qdsega.subset import ClosedSubset
from qdsega.tasks.base import BackendTask, episode_summary
from qdsega.tasks.legged.config import N_LEGS, LeggedConfig, leg_pair, leg_side


class LeggedParams(NamedTuple):
    """The task's numbers the compiled kernels read (from ``LeggedConfig``)."""

    light_distance: float
    tumble_penalty: float
    reward_scale: float
    lateral_weight: float
    turn_weight: float
    heading_weight: float
    heading_bins: np.ndarray  # (n,) bearing boundaries [rad]: a state between two, the
    # last beyond both ends; or, heading_open, (n - 1,) splits of n open-ended states
    heading_open: bool


def legged_params(config: LeggedConfig) -> LeggedParams:
    bins = np.radians(config.heading_bins_deg)
    if config.heading_states == "centred":  # the angles are the states' centres
        bins = 0.5 * (bins[:-1] + bins[1:])
    return LeggedParams(config.light_distance, config.tumble_penalty, config.reward_scale,
                        config.lateral_weight, config.turn_weight, config.heading_weight, bins,
                        config.heading_states == "centred")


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


@njit(cache=True)
def observe_bearing(data, env):
    """Exterior state: the bin of the light's bearing from the body pose ``env`` (x, y, th)."""
    prm = data.params
    bins = prm.heading_bins
    bearing = math.atan2(-env[1], prm.light_distance - env[0]) - env[2]
    bearing = (bearing + np.pi) % (2.0 * np.pi) - np.pi  # wrap to [-pi, pi)
    n = bins.shape[0]
    if prm.heading_open:  # LeggedConfig.heading_states == "centred": n + 1 states
        state = 0
        while state < n and bearing >= bins[state]:
            state += 1
        return state
    if bearing < bins[0] or bearing >= bins[n - 1]:
        return n - 1  # beyond both ends
    state = 0
    while bearing >= bins[state + 1]:
        state += 1
    return state


@njit(cache=True)
def reset_pose(data, env, rng):
    """Every trial starts at the origin facing the light."""
    env[0] = 0.0
    env[1] = 0.0
    env[2] = 0.0
    return observe_bearing(data, env)


@njit(cache=True)
def wrapped(angle: float) -> float:
    """``angle`` [rad] wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def off_straight(k_max: int, step: float) -> np.ndarray:
    """``(2 k_max + 1,)``: |theta| [rad] of the headings ``k step``, ``k = -k_max..k_max``,
    wrapped: what the heading term of ``step_reward`` reads, once for a heading lattice
    (the optimal policies' value iterations)."""
    out = np.empty(2 * k_max + 1)
    for i in range(2 * k_max + 1):
        out[i] = abs(wrapped((i - k_max) * step))
    return out


@njit(cache=True)
def step_reward(prm, x0, y0, x, y, heading0, turn):
    """(17): r = 100 (d(t-1) - d(t)) - |y(t) - y(t-1)|, d the distance to the light (the
    lateral term's weight, 1 in the paper, is ``LeggedConfig.lateral_weight``), less
    ``turn_weight |turn|`` for the step's turn [rad] and ``heading_weight (|theta(t)| -
    |theta(t-1)|)`` for the heading before it ``heading0`` [rad] and after (both 0 in the
    paper: variants)."""
    d0 = math.hypot(prm.light_distance - x0, y0)
    d1 = math.hypot(prm.light_distance - x, y)
    r = (prm.reward_scale * (d0 - d1) - prm.lateral_weight * abs(y - y0)
         - prm.turn_weight * abs(turn))
    if prm.heading_weight != 0.0:
        r -= prm.heading_weight * (abs(wrapped(heading0 + turn)) - abs(wrapped(heading0)))
    return r


def discounted_return(track: np.ndarray, params: LeggedParams, gamma: float) -> float:
    """The return sum_t gamma^t r(t) of reward (17) along a pose track ``(n + 1, >= 2)``
    (x, y and, where the reward has a turn or heading term, the heading [rad] after each
    step, the first the start), as the learner weighs a trial from its start; a tumble's penalty is
    not in it (the track is where the body went).

    Raises:
        ValueError: a turn or heading term and a track without headings.
    """
    track = np.asarray(track, dtype=float)
    if (params.turn_weight != 0.0 or params.heading_weight != 0.0) and track.shape[1] < 3:
        raise ValueError("a reward with a turn or heading term needs the track's headings "
                         "(column 2)")
    turns, headings = np.zeros(len(track) - 1), np.zeros(len(track))
    if track.shape[1] >= 3:  # headings may be wrapped to [-pi, pi): a step's turn is not
        turns = (np.diff(track[:, 2]) + np.pi) % (2.0 * np.pi) - np.pi
        headings = track[:, 2]
    rewards = [step_reward(params, a[0], a[1], b[0], b[1], h, t)
               for a, b, h, t in zip(track[:-1], track[1:], headings[:-1], turns, strict=True)]
    return float(sum(gamma ** t * r for t, r in enumerate(rewards)))


class LeggedBackend(Protocol):
    """How the legged robot's steps are carried out (see the module docstring)."""

    name: str

    def step_kernel(self) -> Any: ...

    def data(self, subset: ClosedSubset, params: LeggedParams) -> NamedTuple: ...

    def provide(self, data: NamedTuple, s: int, a: int) -> NamedTuple: ...
    # optional (``BackendTask`` looks for them): ``provide(..., ahead=[(s, a), ...])``
    # computes the transitions ahead in the same batch, and ``guess(data, s, a)`` gives the
    # data with a missing transition guessed (``qlearning.run_trials``); physics has both

    def optimal_distance_per_step(self) -> float: ...

    def metrics(self, task: LeggedTask, subset: ClosedSubset, episode: Episode,
                stats: LearningStats, common: dict[str, Any]) -> dict[str, Any]: ...

    def describe(self) -> dict[str, Any]: ...


class LeggedTask(BackendTask):
    """The 12-legged robot of paper 3.2 behind the compiled trial loop, on a backend."""

    name = "legged"
    env_size = 3  # x, y, theta of the body

    def __init__(self, config: LeggedConfig, broken_legs: tuple[int, ...],
                 backend: LeggedBackend, *,
                 evaluation_steps: int) -> None:
        self.config = config
        self.broken_legs = tuple(sorted(set(broken_legs)))
        self.broken = broken_mask(self.broken_legs)
        self.backend = backend
        self.alphabet_sizes = np.full(N_LEGS, 4, dtype=np.int64)
        self.initial_state = np.full(N_LEGS, config.initial_leg_state - 1, dtype=np.int64)
        self.n_exterior = config.n_exterior
        self.evaluation_steps = evaluation_steps
        _, _, self.side = foot_positions(config)
        self.params = legged_params(config)

    @classmethod
    def minimal(cls, config: LeggedConfig, broken_legs: tuple[int, ...] = (), *,
                evaluation_steps: int) -> LeggedTask:
        """The robot on Svinin's minimal model."""
        from qdsega.tasks.legged.minimal import SvininModel

        return cls(config, broken_legs, SvininModel(config, broken_legs),
                   evaluation_steps=evaluation_steps)

    @classmethod
    def physics(cls, config: LeggedConfig, broken_legs: tuple[int, ...] = (),
                physics_config: Any = None, *, evaluation_steps: int) -> LeggedTask:
        """The robot in MuJoCo (``qdsega.tasks.legged.physics``)."""
        from qdsega.tasks.legged.physics import LeggedPhysics

        return cls(config, broken_legs,
                   LeggedPhysics(config, broken_legs, physics_config,
                                 evaluation_steps=evaluation_steps),
                   evaluation_steps=evaluation_steps)

    @property
    def working_per_side(self) -> tuple[int, int]:
        """(working legs on the left, on the right)."""
        working = ~self.broken
        return int(working[self.side == 0].sum()), int(working[self.side == 1].sum())

    def optimal_distance_per_step(self) -> float:
        """The backend's reference speed of this body (minimal: the model's bound)."""
        return self.backend.optimal_distance_per_step()

    # -- the Task interface -------------------------------------------------------------
    def is_lethal(self, genes: np.ndarray) -> np.ndarray:
        return np.zeros(np.atleast_2d(genes).shape[0], dtype=bool)  # no lethal leg states

    def reach(self, actions: np.ndarray) -> np.ndarray:
        return keep_broken(actions, self.broken, self.initial_state)

    def exterior_kernels(self) -> tuple:
        return reset_pose, observe_bearing

    # -- evaluation and records ---------------------------------------------------------
    def greedy(self, subset: ClosedSubset, q: np.ndarray) -> Episode:
        """The argmax-Q trial of ``evaluation_steps`` steps from the initial pose."""
        return greedy_episode(self.kernels(), self.data(subset), q, subset.next_state,
                              initial=0, max_steps=self.evaluation_steps, env0=np.zeros(3),
                              rng=np.random.default_rng(0), provide=self.provide)

    def metrics(self, subset: ClosedSubset, q: np.ndarray, stats: LearningStats,
                rng: np.random.Generator) -> dict[str, Any]:
        episode = self.greedy(subset, q)
        common = self.episode_metrics(episode, stats)
        return {**common, **self.backend.metrics(self, subset, episode, stats, common)}

    def episode_metrics(self, episode: Episode, stats: LearningStats) -> dict[str, Any]:
        """The columns of ``metrics.csv`` both backends have, of a greedy ``episode`` as
        the trial loop ran it (the physics backend puts its continuous run in their place
        and keeps these as ``cached_*``, ``LeggedPhysics.metrics``)."""
        x, y, heading = episode.env[-1, 0], episode.env[-1, 1], episode.env[-1, 2]
        return {
            "distance_per_step": float(x) / self.evaluation_steps,
            "lateral_per_step": float(y) / self.evaluation_steps,
            "heading_deg": wrapped_deg(float(heading)),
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


def wrapped_deg(angle: float) -> float:
    """An angle [rad] in degrees, in [-180, 180)."""
    return (math.degrees(angle) + 180.0) % 360.0 - 180.0


def keep_broken(states: np.ndarray, broken: np.ndarray, initial: np.ndarray | int) -> np.ndarray:
    """Desired leg states ``(n, 12)`` as the body realises them: broken legs do not move,
    they keep the initial state (``initial``, in the same numbering as ``states``)."""
    out = np.array(states, dtype=np.int64, copy=True)
    out[:, broken] = np.asarray(initial)[broken] if np.ndim(initial) else initial
    return out


def broken_mask(broken_legs: tuple[int, ...]) -> np.ndarray:
    """``(12,)`` True for the broken legs (1-based numbers); ValueError for a leg not 1-12."""
    bad = [leg for leg in broken_legs if not 1 <= leg <= N_LEGS]
    if bad:
        raise ValueError(f"no such leg {bad[0]}: legs are numbered 1-{N_LEGS}")
    out = np.zeros(N_LEGS, dtype=bool)
    out[[leg - 1 for leg in broken_legs]] = True
    return out


def leg_transition_counts(leg_states: np.ndarray, i: int, j: int) -> np.ndarray:
    """Per leg, how often it went from state i to state j along ``(steps + 1, 12)`` states.

    ``(1, 2)`` counts drives; ``(2, 1)`` counts returns along the ground (a backward drive
    that (9) lets standing legs swallow).
    """
    states = np.asarray(leg_states)
    return ((states[:-1] == i) & (states[1:] == j)).sum(axis=0)


def legs_2_and_8_drives(leg_states: np.ndarray, broken_legs: tuple[int, ...] | list[int]
                        ) -> tuple[int, int, float]:
    """Drives (1 -> 2) of legs 2 and 8 along ``(steps + 1, 12)`` states, and the mean of
    the other working legs' (NaN if none): do legs 2 and 8 leave the cycle (Fig. 15)?"""
    drives = leg_transition_counts(leg_states, 1, 2)
    others = [int(drives[leg - 1]) for leg in range(1, N_LEGS + 1)
              if leg not in broken_legs and leg not in (2, 8)]
    return int(drives[1]), int(drives[7]), float(np.mean(others)) if others else float("nan")


def drive_balance(leg_states: np.ndarray) -> tuple[float, float, float]:
    """``(left, right, driving)`` along ``(steps + 1, 12)`` states: the mean number of legs
    of each side that drive (1 -> 2) in a step, and the share of steps in which any leg
    drives. Unequal sides give a moment ((11), (13)): the gait turns; more steps driving
    move the body in more steps (a foot's stroke a step in physics)."""
    states = np.asarray(leg_states)
    drives = (states[:-1] == 1) & (states[1:] == 2)  # (steps, 12)
    left = np.array([leg_side(leg) == "left" for leg in range(1, N_LEGS + 1)])
    per_step_left, per_step_right = drives[:, left].sum(axis=1), drives[:, ~left].sum(axis=1)
    return (float(per_step_left.mean()), float(per_step_right.mean()),
            float(np.mean(per_step_left + per_step_right > 0)))
