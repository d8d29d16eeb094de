"""The arm task of paper 3.1 (one interface, two backends).

What the task is does not depend on how moves are carried out: the genes and their angles
(2.6), lethal genes (a self-crossing arm, 2.9), the exterior state (the obstacle's sector
of its orbit, 3.1.1), the greedy evaluation and the figures' records. How a move is
carried out is the *backend*'s, a component of the task: ``StepperMotors`` (the minimal
model's ideal stepping motors, ``qdsega.tasks.arm.kinematic``) or ``ArmPhysics`` (MuJoCo
position servos, ``qdsega.tasks.arm.physics``). A backend supplies the compiled step
kernel, the kernel's data for a closed subset, missing transitions on demand, and where a
move ended.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Protocol

import numpy as np
from numba import njit

from qdsega.layered import LowerAgentReason, Outcome
from qdsega.qlearning import Episode, LearningStats, greedy_episode
from qdsega.subset import ClosedSubset
from qdsega.tasks.arm.config import ArmConfig
from qdsega.tasks.arm.contact import ArmParams, joint_positions, self_clearance
from qdsega.tasks.base import BackendTask, episode_summary


def arm_params(config: ArmConfig) -> ArmParams:
    """The kernels' numbers of an arm configuration."""
    c = config
    return ArmParams(
        link_length=c.link_length, link_radius=c.link_radius,
        obstacle_radius=c.obstacle_radius, orbit_x=c.orbit_center[0],
        orbit_y=c.orbit_center[1], orbit_radius=c.orbit_radius,
        obstacle_speed=c.obstacle_speed, joint_speed=c.joint_speed,
        settle_time=c.settle_time_s, goal_x=c.goal_center[0],
        goal_y=c.goal_center[1], goal_radius=c.goal_radius,
        goal_along_motion=c.goal_test == "motion", n_exterior=c.n_exterior,
        goal_reward=c.goal_reward, collision_penalty=c.collision_penalty,
        lower_agent_penalty=c.lower_agent_penalty,
        joint_limit=math.radians(c.joint_limit_deg), touch_tolerance=c.touch_tolerance)


def gene_angles(genes: np.ndarray, config: ArmConfig) -> np.ndarray:
    """Joint angles [rad] of genes: symbol k -> gene_min + k * gene_step (2.6)."""
    return np.radians(config.gene_min_deg + config.gene_step_deg * np.asarray(genes, float))


@njit(cache=True)
def observe_sector(data, env):
    """Exterior state: the sector of the orbit the obstacle's phase ``env[0]`` lies in."""
    n_ext = data.params.n_exterior
    phase = env[0] % (2.0 * np.pi)
    sector = int(phase / (2.0 * np.pi) * n_ext)
    return min(sector, n_ext - 1)


@njit(cache=True)
def reset_phase(data, env, rng):
    """A trial starts with the obstacle at a random phase (3.1.1)."""
    env[0] = rng.random() * 2.0 * np.pi
    return observe_sector(data, env)


@njit(cache=True)
def _lethal_batch(angles: np.ndarray, link_length: float, link_radius: float) -> np.ndarray:
    out = np.zeros(angles.shape[0], dtype=np.bool_)
    for i in range(angles.shape[0]):
        # crossing (distance 0) or two link surfaces touching
        out[i] = self_clearance(angles[i], link_length) <= 2.0 * link_radius
    return out


def check_feasible(config: ArmConfig) -> None:
    """Reject an environment in which the task is impossible, trivial or not physical.

    The obstacle's clearances are exact: the closest approach of the orbit (a circle of
    centres) to the straight arm (the segment [0, L] on the x-axis) and to the base.

    Raises:
        ValueError: a coordinate or radius is not finite or lies beyond ten arm lengths; the
            goal is out of reach or holds the initial tip; the obstacle can touch the
            initial (straight) arm or its base.
    """
    gx, gy = config.goal_center
    cx, cy = config.orbit_center
    r = config.orbit_radius
    reach = config.arm_length
    room = 10.0 * reach  # the scene: a few metres round an arm of 1.5 m
    for name, values in (("goal", (gx, gy)), ("orbit", (cx, cy, r))):
        if not all(math.isfinite(v) and abs(v) <= room for v in values):
            raise ValueError(f"{name} {values} is not a physical size here: every coordinate "
                             f"and radius must be finite and within {room:g} m (ten arm "
                             "lengths) of the base")
    if math.hypot(gx, gy) - config.goal_radius >= reach:
        raise ValueError(f"goal ({gx}, {gy}) is out of the arm's reach ({reach:g})")
    if math.hypot(gx - reach, gy) < config.goal_radius:
        raise ValueError(f"goal ({gx}, {gy}) holds the initial tip: the task would be trivial")
    # the orbit's centre lies between `near` and `far` of the segment's points, so the circle
    # meets the segment when near <= r <= far, and misses it by near - r or r - far otherwise
    near = math.hypot(cx - min(max(cx, 0.0), reach), cy)
    far = max(math.hypot(cx, cy), math.hypot(cx - reach, cy))
    gap = near - r if r < near else (r - far if r > far else 0.0)
    clear = config.obstacle_radius + config.link_radius
    if gap <= clear:
        raise ValueError(f"orbit ({cx}, {cy}, {r}) brings the obstacle's centre within "
                         f"{gap:.4g} m of the arm's initial straight pose (touching at "
                         f"{clear:g} m)")
    if abs(math.hypot(cx, cy) - r) <= clear + config.link_length:
        raise ValueError(f"orbit ({cx}, {cy}, {r}) passes over the arm's base")


class ArmBackend(Protocol):
    """How the arm's moves are carried out (see the module docstring)."""

    name: str  # "minimal" or "physics"

    def step_kernel(self) -> Any: ...

    def data(self, subset: ClosedSubset, params: ArmParams) -> NamedTuple: ...

    def provide(self, data: NamedTuple, s: int, a: int) -> NamedTuple: ...

    def end_pose(self, data: NamedTuple, s: int, a: int, phase0: float) -> np.ndarray: ...

    def describe(self) -> dict[str, Any]: ...


class ArmTask(BackendTask):
    """The arm of paper 3.1 behind the compiled trial loop, on a given backend."""

    name = "arm"
    env_size = 1  # the obstacle's phase on its orbit [rad]

    def __init__(self, config: ArmConfig, backend: ArmBackend, *, evaluation_steps: int) -> None:
        check_feasible(config)
        self.config = config
        self.backend = backend
        self.alphabet_sizes = np.full(config.n_links, config.gene_symbols, dtype=np.int64)
        zero_symbol = round(-config.gene_min_deg / config.gene_step_deg)
        self.initial_state = np.full(config.n_links, zero_symbol, dtype=np.int64)
        self.n_exterior = config.n_exterior
        self.evaluation_steps = evaluation_steps
        self.params = arm_params(config)

    @classmethod
    def minimal(cls, config: ArmConfig, *, evaluation_steps: int) -> ArmTask:
        """The arm on its minimal model: ideal stepping motors."""
        from qdsega.tasks.arm.kinematic import StepperMotors

        return cls(config, StepperMotors(config), evaluation_steps=evaluation_steps)

    @classmethod
    def physics(cls, config: ArmConfig, physics_config: Any = None, *, cache: Any = None,
                evaluation_steps: int) -> ArmTask:
        """The arm in MuJoCo (``qdsega.tasks.arm.physics``); ``cache`` may be shared."""
        from qdsega.tasks.arm.physics import ArmPhysics

        return cls(config, ArmPhysics(config, physics_config, cache=cache),
                   evaluation_steps=evaluation_steps)

    # -- the Task interface -------------------------------------------------------------
    def angles(self, genes: np.ndarray) -> np.ndarray:
        return gene_angles(genes, self.config)

    def is_lethal(self, genes: np.ndarray) -> np.ndarray:
        angles = np.atleast_2d(self.angles(genes))
        return _lethal_batch(angles, self.config.link_length, self.config.link_radius)

    def reach(self, actions: np.ndarray) -> np.ndarray:
        # both backends' lower agents realise the phenotype (or return the penalty)
        return np.asarray(actions, dtype=np.int64)

    def exterior_kernels(self) -> tuple:
        return reset_phase, observe_sector

    # -- evaluation and records ---------------------------------------------------------
    def tip(self, genes: np.ndarray) -> np.ndarray:
        """``(n, 2)`` tip positions of genomes at rest."""
        angles = np.atleast_2d(self.angles(genes))
        return np.array([joint_positions(a, self.config.link_length)[-1] for a in angles])

    def evaluation_phases(self) -> np.ndarray:
        """The obstacle phases greedy evaluation starts from: one per exterior sector centre."""
        n = self.config.n_exterior
        return (np.arange(n) + 0.5) * 2.0 * np.pi / n

    def greedy_episodes(self, subset: ClosedSubset, q: np.ndarray
                        ) -> tuple[list[Episode], NamedTuple]:
        """The argmax-Q episode from each of ``evaluation_phases``, and the kernels' data
        with every transition they needed."""
        rng = np.random.default_rng(0)  # the arm's step draws nothing; the API wants one
        data = self.data(subset)
        episodes = []
        for phase in self.evaluation_phases():
            episode, data = greedy_episode(
                self.kernels(), data, q, subset.next_state, initial=0,
                max_steps=self.evaluation_steps, env0=np.array([phase]), rng=rng,
                provide=self.provide, return_data=True)
            episodes.append(episode)
        return episodes, data

    def metrics(self, subset: ClosedSubset, q: np.ndarray, stats: LearningStats,
                rng: np.random.Generator) -> dict[str, Any]:
        episodes, _ = self.greedy_episodes(subset, q)
        tips = self.tip(subset.actions)
        in_goal = np.hypot(tips[:, 0] - self.config.goal_center[0],
                           tips[:, 1] - self.config.goal_center[1]) < self.config.goal_radius
        return {
            "success_rate": stats.rate(Outcome.GOAL),
            "steps_to_goal": stats.mean_steps(Outcome.GOAL),
            "collision_rate": stats.rate(Outcome.PENALTY),
            "lower_agent_penalty_rate": stats.rate(Outcome.LOWER_AGENT_PENALTY),
            # steps whose physics failed (a non-finite state or a MuJoCo warning's reset):
            # the lower agents answered DIVERGED; always 0 on the minimal model
            "diverged_steps": int(stats.reason_counts[int(LowerAgentReason.DIVERGED)]),
            "greedy_success_rate": float(np.mean([e.outcome == Outcome.GOAL for e in episodes])),
            "n_actions_in_goal": int(in_goal.sum()),
        }

    def chosen_episode(self, subset: ClosedSubset, q: np.ndarray
                       ) -> tuple[Episode, NamedTuple, float]:
        """The episode the figures and videos show (the first successful start, else the
        first), the kernels' data it ran on, and the greedy success rate."""
        episodes, data = self.greedy_episodes(subset, q)
        chosen = next((e for e in episodes if e.outcome == Outcome.GOAL), episodes[0])
        return chosen, data, float(np.mean([e.outcome == Outcome.GOAL for e in episodes]))

    def record(self, subset: ClosedSubset, q: np.ndarray) -> dict[str, Any]:
        chosen, data, success = self.chosen_episode(subset, q)
        path = [0] + [int(subset.next_state[a]) for a in chosen.actions]
        poses = [self.angles(subset.states[i]) for i in path]
        if chosen.outcome != Outcome.STEP_LIMIT and len(path) > 1:
            # the last step ended early (goal reached on the way, or a touch): draw the arm
            # where it was at that moment, not at the target it never reached
            poses[-1] = self.backend.end_pose(data, path[-2], int(chosen.actions[-1]),
                                              float(chosen.env[-2, 0]))
        c = self.config
        return {
            "episode": episode_summary(chosen),
            "poses_genes": subset.states[path].tolist(),
            "poses_xy": [joint_positions(q, c.link_length).tolist() for q in poses],
            "greedy_success_rate": success,
            "arm": {"orbit_center": list(c.orbit_center), "orbit_radius": c.orbit_radius,
                    "obstacle_radius": c.obstacle_radius, "goal_center": list(c.goal_center),
                    "goal_radius": c.goal_radius, "link_radius": c.link_radius},
        }
