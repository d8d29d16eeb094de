"""The 10-link arm on the paper's minimal model: kinematics and ideal stepping motors.

Lower agents: one ideal stepping motor per joint (3.1.2). All joints move toward their
desired angles at one common constant angular velocity; each stops when it arrives; the
step ends when the last one arrives, after ``max_k |dq_k| / omega``. A motor can only fail
(a lower-agent penalty) on a desired angle outside its range, which the gene range never
asks for; the path exists so the physics backend can use it.

The obstacle moves on its orbit *during* the step. Touching is tested continuously over
the motion by conservative advancement: at time t with clearance c_k(t) of link k
(distance from the obstacle's centre to the link, minus both radii), link k cannot touch
before ``t + c_k(t) / v_k``, where ``v_k`` bounds how fast that clearance can shrink:

    v_k = omega * l * A_k  +  |Omega| * R,   A_k = sum_{j <= k, j moving} (k - j + 1)

for link k (a point p on link k moves at most ``omega * sum_j |p - joint_j|`` over the
joints j <= k still turning, and ``|p - joint_j| <= (k - j + 1) l``; the obstacle's centre
moves at ``|Omega| R``; a joint that has arrived stays put). The next test time is
``t + min_k c_k(t) / v_k``. Advancing by that bound can never step over a contact (no
tunnelling), whatever the speeds; the test stops at a clearance of ``touch_tolerance``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from qdsega.geometry import point_segment_distance, segment_segment_distance
from qdsega.layered import LowerAgentReason, Outcome
from qdsega.qlearning import Episode, LearningStats, greedy_episode
from qdsega.subset import ClosedSubset
from qdsega.tasks.arm.config import ArmConfig
from qdsega.tasks.base import Task, episode_summary

# Indices into the float parameter vector the kernels read (data[1]).
P_LINK, P_RLINK, P_ROBS, P_CX, P_CY, P_R, P_OMEGA_OBS, P_OMEGA_JOINT = range(8)
P_GX, P_GY, P_RGOAL, P_GOAL_MOTION, P_NEXT, P_REWARD, P_PENALTY, P_LOWER_PENALTY = range(8, 16)
P_LIMIT, P_TOL = 16, 17
N_PARAMS = 18

_CONTINUE = int(Outcome.CONTINUE)
_GOAL = int(Outcome.GOAL)
_PENALTY = int(Outcome.PENALTY)
_LOWER = int(Outcome.LOWER_AGENT_PENALTY)
_REACHED = int(LowerAgentReason.REACHED)
_OUT_OF_RANGE = int(LowerAgentReason.OUT_OF_RANGE)
_MAX_ADVANCE = 200_000  # conservative-advancement iterations before a step counts as touching


def gene_angles(genes: np.ndarray, config: ArmConfig) -> np.ndarray:
    """Joint angles [rad] of genes: symbol k -> gene_min + k * gene_step."""
    return np.radians(config.gene_min_deg + config.gene_step_deg * np.asarray(genes, float))


@njit(cache=True)
def joint_positions(angles: np.ndarray, link_length: float) -> np.ndarray:
    """``(n + 1, 2)`` positions of the base, the joints and the tip; angles are relative."""
    n = angles.shape[0]
    out = np.zeros((n + 1, 2))
    heading = 0.0
    for k in range(n):
        heading += angles[k]
        out[k + 1, 0] = out[k, 0] + link_length * np.cos(heading)
        out[k + 1, 1] = out[k, 1] + link_length * np.sin(heading)
    return out


@njit(cache=True)
def self_clearance(angles: np.ndarray, link_length: float) -> float:
    """Smallest distance between two non-adjacent links (0 if the arm crosses itself)."""
    pts = joint_positions(angles, link_length)
    n = angles.shape[0]
    best = np.inf
    for i in range(n):
        for j in range(i + 2, n):
            d = segment_segment_distance(pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1],
                                         pts[j, 0], pts[j, 1], pts[j + 1, 0], pts[j + 1, 1])
            best = min(best, d)
    return best


@njit(cache=True)
def _lethal_batch(angles: np.ndarray, link_length: float, link_radius: float) -> np.ndarray:
    out = np.zeros(angles.shape[0], dtype=np.bool_)
    for i in range(angles.shape[0]):
        # crossing (distance 0) or two link surfaces touching
        out[i] = self_clearance(angles[i], link_length) <= 2.0 * link_radius
    return out


@njit(cache=True)
def obstacle_clearance(angles: np.ndarray, link_length: float, link_radius: float,
                       obs_radius: float, ox: float, oy: float) -> float:
    """Distance from the obstacle's surface to the nearest link surface (< 0: overlap)."""
    heading = 0.0
    x = 0.0
    y = 0.0
    best = np.inf
    for k in range(angles.shape[0]):
        heading += angles[k]
        nx = x + link_length * np.cos(heading)
        ny = y + link_length * np.sin(heading)
        best = min(best, point_segment_distance(ox, oy, x, y, nx, ny))
        x = nx
        y = ny
    return best - link_radius - obs_radius


@njit(cache=True)
def pose_at(q0: np.ndarray, q1: np.ndarray, omega: float, t: float, out: np.ndarray) -> None:
    """Joint angles at time t of a stepping-motor move q0 -> q1 (each stops at its target)."""
    travel = omega * t
    for k in range(q0.shape[0]):
        d = q1[k] - q0[k]
        if abs(d) <= travel:
            out[k] = q1[k]
        else:
            out[k] = q0[k] + travel if d > 0 else q0[k] - travel


@njit(cache=True)
def _tip(angles: np.ndarray, link_length: float) -> tuple[float, float]:
    heading = 0.0
    x = 0.0
    y = 0.0
    for k in range(angles.shape[0]):
        heading += angles[k]
        x += link_length * np.cos(heading)
        y += link_length * np.sin(heading)
    return x, y


@njit(cache=True)
def stepping_motors(q0: np.ndarray, q1: np.ndarray, omega: float,
                    limit: float) -> tuple[float, int, int]:
    """The lower agents' answer: (duration of the move, reason code, failing joint or -1)."""
    duration = 0.0
    for k in range(q0.shape[0]):
        if abs(q1[k]) > limit + 1e-12:
            return 0.0, _OUT_OF_RANGE, k
        duration = max(duration, abs(q1[k] - q0[k]) / omega)
    return duration, _REACHED, -1


@njit(cache=True)
def _observe(data, env):
    prm = data[1]
    n_ext = int(prm[P_NEXT])
    phase = env[0] % (2.0 * np.pi)
    sector = int(phase / (2.0 * np.pi) * n_ext)
    return min(sector, n_ext - 1)


@njit(cache=True)
def _reset(data, env, rng):
    env[0] = rng.random() * 2.0 * np.pi
    return _observe(data, env)


@njit(cache=True)
def _clearance_and_bound(q0, q1, angles, prm, ox, oy):
    """Clearance to the obstacle, and the largest safe time advance from this pose.

    For link k the clearance can shrink at most at ``omega * l * A_k + |Omega| R`` where
    ``A_k = sum over the joints j <= k still moving of (k - j + 1)`` (a joint that has
    arrived stays put for the rest of the step). Returns (clearance, dt, tip x, tip y,
    tip speed bound).
    """
    link = prm[P_LINK]
    omega = prm[P_OMEGA_JOINT]
    v_obs = abs(prm[P_OMEGA_OBS]) * prm[P_R]
    reach = prm[P_RLINK] + prm[P_ROBS]
    heading = 0.0
    x = 0.0
    y = 0.0
    moving = 0
    a_k = 0.0
    clearance = np.inf
    dt = np.inf
    for k in range(angles.shape[0]):
        if angles[k] != q1[k]:
            moving += 1
        a_k += moving
        heading += angles[k]
        nx = x + link * np.cos(heading)
        ny = y + link * np.sin(heading)
        c = point_segment_distance(ox, oy, x, y, nx, ny) - reach
        clearance = min(clearance, c)
        dt = min(dt, c / (omega * link * a_k + v_obs))
        x = nx
        y = ny
    return clearance, dt, x, y, omega * link * a_k


@njit(cache=True)
def move(q0, q1, phase0, prm):
    """Carry out one step; returns (outcome, time the step ended, phase then, motor reason).

    Tests touching continuously over the motion (see the module docstring), and the goal
    at the end (``goal_test = end``) or along the motion (``motion``).
    """
    omega = prm[P_OMEGA_JOINT]
    w_obs = prm[P_OMEGA_OBS]
    duration, reason, _ = stepping_motors(q0, q1, omega, prm[P_LIMIT])
    if reason != _REACHED:
        return _LOWER, 0.0, phase0, reason
    along = prm[P_GOAL_MOTION] > 0.5
    angles = np.empty(q0.shape[0])
    t = 0.0
    for _ in range(_MAX_ADVANCE):
        pose_at(q0, q1, omega, t, angles)
        phase = phase0 + w_obs * t
        ox = prm[P_CX] + prm[P_R] * np.cos(phase)
        oy = prm[P_CY] + prm[P_R] * np.sin(phase)
        c, dt, tx, ty, tip_speed = _clearance_and_bound(q0, q1, angles, prm, ox, oy)
        if c <= prm[P_TOL]:
            return _PENALTY, t, phase, reason
        g = math.hypot(tx - prm[P_GX], ty - prm[P_GY]) - prm[P_RGOAL]
        if g < 0.0 and (along or t >= duration):
            return _GOAL, t, phase, reason
        if t >= duration:
            return _CONTINUE, t, phase, reason
        if along and tip_speed > 0.0:
            dt = min(dt, max(g, prm[P_TOL]) / tip_speed)
        t = min(t + dt, duration)
    return _PENALTY, t, phase0 + w_obs * t, reason


@njit(cache=True)
def _step(data, s, a, s_next, env, rng):
    states = data[0]
    prm = data[1]
    code, _, phase, reason = move(states[s], states[s_next], env[0], prm)
    env[0] = phase
    e2 = _observe(data, env)
    if code == _GOAL:
        return prm[P_REWARD], code, e2, reason
    if code == _PENALTY:
        return prm[P_PENALTY], code, e2, reason
    if code == _LOWER:
        return prm[P_LOWER_PENALTY], code, e2, reason
    return 0.0, code, e2, reason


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


class ArmKinematicTask(Task):
    """The arm of paper 3.1 on its minimal (kinematic, stepping-motor) model."""

    name = "arm"
    backend = "minimal"
    env_size = 1  # the obstacle's phase on its orbit [rad]

    def __init__(self, config: ArmConfig, *, greedy_steps: int = 20) -> None:
        check_feasible(config)
        self.config = config
        self.alphabet_sizes = np.full(config.n_links, config.gene_symbols, dtype=np.int64)
        zero_symbol = round(-config.gene_min_deg / config.gene_step_deg)
        self.initial_state = np.full(config.n_links, zero_symbol, dtype=np.int64)
        self.n_exterior = config.n_exterior
        self.greedy_steps = greedy_steps
        self._params = self._param_vector()

    def _param_vector(self) -> np.ndarray:
        c = self.config
        prm = np.zeros(N_PARAMS)
        prm[P_LINK], prm[P_RLINK], prm[P_ROBS] = c.link_length, c.link_radius, c.obstacle_radius
        prm[P_CX], prm[P_CY], prm[P_R] = c.orbit_center[0], c.orbit_center[1], c.orbit_radius
        prm[P_OMEGA_OBS], prm[P_OMEGA_JOINT] = c.obstacle_speed, c.joint_speed
        prm[P_GX], prm[P_GY], prm[P_RGOAL] = c.goal_center[0], c.goal_center[1], c.goal_radius
        prm[P_GOAL_MOTION] = 1.0 if c.goal_test == "motion" else 0.0
        prm[P_NEXT] = c.n_exterior
        prm[P_REWARD], prm[P_PENALTY] = c.goal_reward, c.collision_penalty
        prm[P_LOWER_PENALTY] = c.lower_agent_penalty
        prm[P_LIMIT] = math.radians(c.joint_limit_deg)
        prm[P_TOL] = c.touch_tolerance
        return prm

    # -- the Task interface -------------------------------------------------------------
    def angles(self, genes: np.ndarray) -> np.ndarray:
        return gene_angles(genes, self.config)

    def is_lethal(self, genes: np.ndarray) -> np.ndarray:
        angles = np.atleast_2d(self.angles(genes))
        return _lethal_batch(angles, self.config.link_length, self.config.link_radius)

    def reach(self, actions: np.ndarray) -> np.ndarray:
        return np.asarray(actions, dtype=np.int64)  # ideal motors realise the phenotype

    def kernels(self) -> tuple:
        return _step, _reset, _observe

    def data(self, subset: ClosedSubset) -> tuple:
        return (self.angles(subset.states), self._params)

    def tip(self, genes: np.ndarray) -> np.ndarray:
        """``(n, 2)`` tip positions of genomes at rest."""
        angles = np.atleast_2d(self.angles(genes))
        return np.array([joint_positions(a, self.config.link_length)[-1] for a in angles])

    def evaluation_phases(self) -> np.ndarray:
        """The obstacle phases greedy evaluation starts from: one per exterior sector centre."""
        n = self.config.n_exterior
        return (np.arange(n) + 0.5) * 2.0 * np.pi / n

    def greedy_episodes(self, subset: ClosedSubset, q: np.ndarray) -> list[Episode]:
        rng = np.random.default_rng(0)  # the arm's step draws nothing; the API wants one
        # data is fetched per episode: a backend that computes transitions on first use
        # returns new arrays after each
        return [greedy_episode(self.kernels(), self.data(subset), q, subset.next_state, initial=0,
                               max_steps=self.greedy_steps, env0=np.array([phase]), rng=rng,
                               provide=self.provide)
                for phase in self.evaluation_phases()]

    def end_pose(self, subset: ClosedSubset, s: int, a: int, phase0: float) -> np.ndarray:
        """Joint angles where the move (s, a) from obstacle phase ``phase0`` ended."""
        q0 = self.angles(subset.states[s])
        q1 = self.angles(subset.states[subset.next_state[a]])
        _, t_end, _, _ = move(q0, q1, phase0, self._params)
        out = np.empty_like(q0)
        pose_at(q0, q1, self.config.joint_speed, t_end, out)
        return out

    def metrics(self, subset: ClosedSubset, q: np.ndarray, stats: LearningStats,
                rng: np.random.Generator) -> dict[str, Any]:
        episodes = self.greedy_episodes(subset, q)
        tips = self.tip(subset.actions)
        in_goal = np.hypot(tips[:, 0] - self.config.goal_center[0],
                           tips[:, 1] - self.config.goal_center[1]) < self.config.goal_radius
        return {
            "success_rate": stats.rate(Outcome.GOAL),
            "steps_to_goal": stats.mean_steps(Outcome.GOAL),
            "collision_rate": stats.rate(Outcome.PENALTY),
            "lower_agent_penalty_rate": stats.rate(Outcome.LOWER_AGENT_PENALTY),
            "greedy_success_rate": float(np.mean([e.outcome == Outcome.GOAL for e in episodes])),
            "n_actions_in_goal": int(in_goal.sum()),
        }

    def record(self, subset: ClosedSubset, q: np.ndarray) -> dict[str, Any]:
        episodes = self.greedy_episodes(subset, q)
        # the figure shows the first successful start, else the first one
        chosen = next((e for e in episodes if e.outcome == Outcome.GOAL), episodes[0])
        path = [0] + [int(subset.next_state[a]) for a in chosen.actions]
        poses = [self.angles(subset.states[i]) for i in path]
        if chosen.outcome != Outcome.STEP_LIMIT and len(path) > 1:
            # the last step ended early (goal reached on the way, or a touch): draw the arm
            # where it was at that moment, not at the target it never reached
            poses[-1] = self.end_pose(subset, path[-2], int(chosen.actions[-1]),
                                      float(chosen.env[-2, 0]))
        return {
            "episode": episode_summary(chosen),
            "poses_genes": subset.states[path].tolist(),
            "poses_xy": [joint_positions(q, self.config.link_length).tolist() for q in poses],
            "greedy_success_rate": float(np.mean([e.outcome == Outcome.GOAL for e in episodes])),
            "arm": {"orbit_center": list(self.config.orbit_center),
                    "orbit_radius": self.config.orbit_radius,
                    "obstacle_radius": self.config.obstacle_radius,
                    "goal_center": list(self.config.goal_center),
                    "goal_radius": self.config.goal_radius,
                    "link_radius": self.config.link_radius},
        }
