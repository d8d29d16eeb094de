"""The 10-link arm in MuJoCo: position actuators as the lower agents, physics backend.

Lower agents. Each joint has a MuJoCo position servo (``models/arm10``). For an action the
servos' setpoints ramp toward the desired angles at the stepping motors' common angular
velocity (each stops at its target); a lower agent reports *reached* when its joint is
within ``tolerance_deg`` of the target and turns slower than ``velocity_tolerance``, after
its ramp has ended. If not every joint has within ``settle_timeout_s`` after the longest
ramp, the step fails with the lower agents' penalty and a reason: ``SATURATED`` if a servo
sits at its force limit, ``DIVERGED`` on a non-finite state, else ``TIMEOUT``.

Why transitions can be cached (see ``DESIGN.md``): the upper agent waits until every lower
agent has arrived, so the joint trajectory of a move from interior state s to action a
depends on (s, a) only; the obstacle moves along its orbit meanwhile but cannot change the
trajectory before it first touches the arm, and that touch ends the trial. So each
distinct (s, a) is simulated once, from rest at s, when a trial first needs it (in
``mujoco.rollout``), and its trajectory is stored (joint angles every ``record_every``
physics steps). The trial loop then tests, for the obstacle's phase of that trial, whether
the obstacle sphere touches a link capsule along the stored trajectory. The test is the
sphere-capsule overlap MuJoCo's collision uses for these geoms (same geometry, checked
against ``mj_collision`` in the tests), run continuously (conservative advancement) over
the trajectory interpolated linearly between samples.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout
from numba import njit

from qdsega.config import choice
from qdsega.geometry import point_segment_distance
from qdsega.layered import LowerAgentReason, Outcome
from qdsega.subset import ClosedSubset
from qdsega.tasks.arm.config import ArmConfig
from qdsega.tasks.arm.kinematic import (
    P_CX,
    P_CY,
    P_GOAL_MOTION,
    P_GX,
    P_GY,
    P_LINK,
    P_LOWER_PENALTY,
    P_OMEGA_OBS,
    P_PENALTY,
    P_R,
    P_REWARD,
    P_RGOAL,
    P_RLINK,
    P_ROBS,
    P_TOL,
    ArmKinematicTask,
    _observe,
    _reset,
    joint_positions,
)

MODEL_DIR = Path(__file__).resolve().parents[3] / "models" / "arm10"
ARM_Z = 0.05  # height of the arm's plane in the model [m]

_CONTINUE = int(Outcome.CONTINUE)
_GOAL = int(Outcome.GOAL)
_PENALTY = int(Outcome.PENALTY)
_LOWER = int(Outcome.LOWER_AGENT_PENALTY)
_MISSING = int(Outcome.MISSING)
_REACHED = int(LowerAgentReason.REACHED)


@dataclass(frozen=True)
class ArmPhysicsConfig:
    """The lower agents' rule and the transition cache."""

    tolerance_deg: float = choice(0.5, "a joint has arrived within 0.5 deg of its target "
                                  "(the servos overshoot a ramp by <= 0.3 deg, README)")
    velocity_tolerance: float = choice(0.05, "... and turns slower than 0.05 rad/s (at rest)")
    settle_timeout_s: float = choice(
        0.5, "time after the longest ramp for every joint to arrive (measured settling "
        "<= 0.15 s), else the lower agents return the penalty")
    first_settle_s: float = choice(
        0.25, "the first stage of a batch runs this long past its longest ramp: the measured "
        "settling (<= 0.17 s) fits, so the second stage (to the timeout) is rarely needed")
    saturation_fraction: float = choice(0.99, "a servo at >= 99 % of its force range counts "
                                        "as saturated when it fails")
    record_every: int = choice(5, "physics steps (2 ms) between stored trajectory samples: "
                               "10 ms; the contact test interpolates between them")
    nthread: int = choice(2, "threads of mujoco.rollout: the machine's 2 cores")
    prefetch: int = choice(
        1, "moves simulated when a trial meets a missing one: it and the state's next missing "
        "moves of the commonest actions (measured: 8 simulated 6x more moves, mostly unused)")

    def __post_init__(self) -> None:
        if self.tolerance_deg <= 0 or self.velocity_tolerance <= 0 or self.settle_timeout_s <= 0:
            raise ValueError("tolerances and the timeout must be > 0")
        if self.record_every < 1 or self.nthread < 1:
            raise ValueError("record_every and nthread must be >= 1")


def scene(arm: ArmConfig):
    """The scene as a PyMJCF model with the task's goal, orbit and radii applied."""
    from dm_control import mjcf

    root = mjcf.from_path(str(MODEL_DIR / "scene.xml"))
    goal = root.find("site", "goal")
    goal.pos = [arm.goal_center[0], arm.goal_center[1], ARM_Z]
    goal.size = [arm.goal_radius, 0.002]
    root.find("numeric", "orbit").data = [arm.orbit_center[0], arm.orbit_center[1],
                                          arm.orbit_radius]
    root.find("geom", "obstacle").size = [arm.obstacle_radius]
    root.find("default", "arm_link").geom.size = [arm.link_radius]
    return root


def compile_scene(root) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())


def read_environment(model: mujoco.MjModel) -> dict[str, Any]:
    """Goal, orbit and radii as the compiled model holds them (the source of truth)."""
    goal = model.site("goal")
    orbit = model.numeric("orbit").data
    return {"goal_center": (float(goal.pos[0]), float(goal.pos[1])),
            "goal_radius": float(goal.size[0]),
            "orbit_center": (float(orbit[0]), float(orbit[1])), "orbit_radius": float(orbit[2]),
            "obstacle_radius": float(model.geom("obstacle").size[0]),
            "link_radius": float(model.geom("link1").size[0])}


def ramp(q0: np.ndarray, q1: np.ndarray, omega: float, times: np.ndarray) -> np.ndarray:
    """``(len(times), n)`` setpoints: each joint ramps toward its target at ``omega``."""
    travel = omega * np.asarray(times)[:, None]
    delta = q1 - q0
    return np.where(np.abs(delta) <= travel, q1, q0 + np.sign(delta) * travel)


@dataclass
class Transition:
    """One simulated move: samples of the joint angles, and the lower agents' answer."""

    times: np.ndarray  # (k,) from 0 to the end of the move
    angles: np.ndarray  # (k, n_joints)
    reason: LowerAgentReason
    duration: float  # when every lower agent had arrived (or the timeout)


class TransitionSimulator:
    """Moves of the arm in MuJoCo, many at a time in ``mujoco.rollout``."""

    def __init__(self, model: mujoco.MjModel, arm: ArmConfig, config: ArmPhysicsConfig) -> None:
        # the moves are simulated with the arm alone: the obstacle's geom does not collide
        # here (its first touch ends a trial and is found by the trial loop, see above)
        model = copy.copy(model)
        obstacle = model.geom("obstacle").id
        model.geom_contype[obstacle] = 0
        model.geom_conaffinity[obstacle] = 0
        self.model = model
        self.arm = arm
        self.config = config
        self.datas = [mujoco.MjData(model) for _ in range(config.nthread)]
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(model, self.spec)
        self.dt = model.opt.timestep
        self.joint_qpos = np.array([model.jnt_qposadr[model.joint(f"joint{k}").id]
                                    for k in range(1, arm.n_links + 1)])
        self.force_limit = model.actuator_forcerange[:, 1].copy()
        self.force_sensor = np.array([model.sensor_adr[model.sensor(f"force{k}").id]
                                      for k in range(1, arm.n_links + 1)])
        self.mj_steps = 0  # physics steps simulated (for the benchmark)

    def initial_state(self, q0: np.ndarray) -> np.ndarray:
        data = self.datas[0]
        mujoco.mj_resetData(self.model, data)
        data.qpos[self.joint_qpos] = q0
        mujoco.mj_forward(self.model, data)
        state = np.empty(self.nstate)
        mujoco.mj_getState(self.model, data, state, self.spec)
        return state

    def _rollout(self, initial: np.ndarray, control: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        state, sensordata = rollout.rollout(self.model, self.datas, initial, control,
                                            nstep=control.shape[1], persistent_pool=True)
        self.mj_steps += control.shape[0] * control.shape[1]
        return state, sensordata

    def simulate(self, q0s: np.ndarray, q1s: np.ndarray) -> list[Transition]:
        """Simulate the moves ``q0s[i] -> q1s[i]`` (rows of joint angles) from rest.

        In two stages, to spend no physics on moves that are over: every move runs until
        ``first_settle_s`` after its batch's longest ramp; the few that have not arrived by
        then continue, from where they are, until the timeout.
        """
        cfg = self.config
        omega = self.arm.joint_speed
        ramps = np.abs(q1s - q0s).max(axis=1) / omega
        # each move's own horizons, so that its result does not depend on its batch
        own_n1 = np.ceil((ramps + min(cfg.first_settle_s, cfg.settle_timeout_s)) / self.dt)
        own_n1 = own_n1.astype(int) + 1
        own_total = (np.ceil((ramps + cfg.settle_timeout_s) / self.dt)).astype(int) + 1
        n1, n_total = int(own_n1.max()), int(own_total.max())
        times = np.arange(n_total) * self.dt  # control of step k acts from time k dt
        control = np.stack([ramp(q0, q1, omega, times) for q0, q1 in zip(q0s, q1s, strict=True)])
        initial = np.stack([self.initial_state(q0) for q0 in q0s])
        state, sensordata = self._rollout(initial, control[:, :n1])
        tol = math.radians(cfg.tolerance_deg)
        nq, nv = self.model.nq, self.model.nv

        def arrived_mask(st, i):
            t = st[:, 0]
            qpos = st[:, 1:][:, self.joint_qpos]
            qvel = st[:, 1 + nq:1 + nq + nv]
            finite = np.all(np.isfinite(st), axis=1)
            ok = (t >= ramps[i] - 1e-12) & np.all(np.abs(qpos - q1s[i]) < tol, axis=1) & \
                np.all(np.abs(qvel) < cfg.velocity_tolerance, axis=1) & finite
            return ok, finite

        first = [(state[i, :own_n1[i]], sensordata[i, :own_n1[i]]) for i in range(len(q0s))]
        late = [i for i in range(len(q0s)) if not arrived_mask(first[i][0], i)[0].any()
                and own_total[i] > own_n1[i]]
        tails = {}
        if late:
            steps = int(max(own_total[i] - own_n1[i] for i in late))
            ctrl2 = np.stack([control[i, own_n1[i]:own_n1[i] + steps] if own_n1[i] + steps
                              <= n_total else np.pad(control[i, own_n1[i]:],
                                                     ((0, own_n1[i] + steps - n_total), (0, 0)),
                                                     mode="edge") for i in late])
            st2, sd2 = self._rollout(np.stack([first[i][0][-1] for i in late]), ctrl2)
            tails = {i: (st2[k, :own_total[i] - own_n1[i]], sd2[k, :own_total[i] - own_n1[i]])
                     for k, i in enumerate(late)}
        out = []
        for i, q0 in enumerate(q0s):
            st, sd = first[i]
            if i in tails:
                st = np.concatenate([st, tails[i][0]])
                sd = np.concatenate([sd, tails[i][1]])
            arrived, finite = arrived_mask(st, i)
            if arrived.any():
                end, reason = int(np.argmax(arrived)), LowerAgentReason.REACHED
            elif not finite.all():
                end, reason = max(int(np.argmin(finite)) - 1, 0), LowerAgentReason.DIVERGED
            else:
                end = st.shape[0] - 1
                saturated = np.abs(sd[-1, self.force_sensor]) >= \
                    cfg.saturation_fraction * self.force_limit
                reason = LowerAgentReason.SATURATED if saturated.any() else \
                    LowerAgentReason.TIMEOUT
            keep = np.arange(cfg.record_every - 1, end, cfg.record_every)
            keep = np.append(keep, end)
            qpos = st[:, 1:][:, self.joint_qpos]
            out.append(Transition(times=np.concatenate([[0.0], st[keep, 0]]),
                                  angles=np.concatenate([q0[None], qpos[keep]]),
                                  reason=reason, duration=float(st[end, 0])))
        return out


class TransitionCache:
    """Simulated moves keyed by (from-genes, to-genes), stored in flat arrays for numba.

    Arrays grow by doubling; ``arrays()`` hands out views, so adding a move costs no copy
    of what is stored. Angles are kept in float32 (1e-7 rad: far below the tolerance).
    """

    def __init__(self, n_joints: int) -> None:
        self.index: dict[bytes, int] = {}
        self.n_pairs = 0
        self.size = 0
        self._start = np.zeros(1024, dtype=np.int64)
        self._length = np.zeros(1024, dtype=np.int64)
        self._reason = np.zeros(1024, dtype=np.int64)
        self._duration = np.zeros(1024)
        self._times = np.zeros(1 << 16)
        self._angles = np.zeros((1 << 16, n_joints), dtype=np.float32)

    @staticmethod
    def key(from_genes: np.ndarray, to_genes: np.ndarray) -> bytes:
        return np.ascontiguousarray(from_genes, np.int64).tobytes() + \
            np.ascontiguousarray(to_genes, np.int64).tobytes()

    @staticmethod
    def _grow(array: np.ndarray, needed: int) -> np.ndarray:
        if needed <= array.shape[0]:
            return array
        size = array.shape[0]
        while size < needed:
            size *= 2
        out = np.zeros((size, *array.shape[1:]), dtype=array.dtype)
        out[: array.shape[0]] = array
        return out

    def add(self, key: bytes, tr: Transition) -> None:
        n = tr.times.size
        self._times = self._grow(self._times, self.size + n)
        self._angles = self._grow(self._angles, self.size + n)
        for name in ("_start", "_length", "_reason", "_duration"):
            setattr(self, name, self._grow(getattr(self, name), self.n_pairs + 1))
        self._times[self.size:self.size + n] = tr.times
        self._angles[self.size:self.size + n] = tr.angles
        p = self.n_pairs
        self._start[p], self._length[p] = self.size, n
        self._reason[p], self._duration[p] = int(tr.reason), tr.duration
        self.index[key] = p
        self.n_pairs += 1
        self.size += n

    def arrays(self) -> tuple[np.ndarray, ...]:
        p, n = self.n_pairs, self.size
        return (self._start[:p], self._length[:p], self._reason[:p], self._duration[:p],
                self._times[:n], self._angles[:n])

    def transition(self, pair: int) -> Transition:
        a, n = int(self._start[pair]), int(self._length[pair])
        return Transition(self._times[a:a + n].copy(), self._angles[a:a + n].astype(float),
                          LowerAgentReason(int(self._reason[pair])), float(self._duration[pair]))

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays())


@njit(cache=True)
def _sweep(a0, a1, t0, t1, phase0, prm, check_goal):
    """First contact (1) or goal (2) on the linear move a0 -> a1 over [t0, t1], else 0.

    Conservative advancement as in the minimal model, with each joint turning at its own
    rate |a1 - a0| / (t1 - t0). Returns (code, time).
    """
    n = a0.shape[0]
    span = t1 - t0
    link = prm[P_LINK]
    v_obs = abs(prm[P_OMEGA_OBS]) * prm[P_R]
    reach = prm[P_RLINK] + prm[P_ROBS]
    rates = np.abs(a1 - a0) / span if span > 0 else np.zeros(n)
    angles = np.empty(n)
    t = t0
    for _ in range(100_000):
        f = (t - t0) / span if span > 0 else 1.0
        for j in range(n):
            angles[j] = a0[j] + f * (a1[j] - a0[j])
        phase = phase0 + prm[P_OMEGA_OBS] * t
        ox = prm[P_CX] + prm[P_R] * np.cos(phase)
        oy = prm[P_CY] + prm[P_R] * np.sin(phase)
        heading = 0.0
        x = 0.0
        y = 0.0
        speed = 0.0  # bound on the speed of the current link's points from joint rates
        rate_sum = 0.0
        dt = np.inf
        clearance = np.inf
        for k in range(n):
            rate_sum += rates[k]
            speed += rate_sum * link  # sum_{j<=k} rate_j (k - j + 1) l, built up link by link
            heading += angles[k]
            nx = x + link * np.cos(heading)
            ny = y + link * np.sin(heading)
            c = point_segment_distance(ox, oy, x, y, nx, ny) - reach
            clearance = min(clearance, c)
            dt = min(dt, c / (speed + v_obs))
            x = nx
            y = ny
        if clearance <= prm[P_TOL]:
            return 1, t
        g = math.hypot(x - prm[P_GX], y - prm[P_GY]) - prm[P_RGOAL]
        if check_goal and g < 0.0:
            return 2, t
        if t >= t1:
            return 0, t
        if check_goal and speed > 0.0:
            dt = min(dt, max(g, prm[P_TOL]) / speed)
        t = min(t + dt, t1)
    return 1, t


@njit(cache=True)
def follow(pair, start, length, pool_t, pool_q, phase0, prm):
    """Walk a stored move with the obstacle from phase0: (code, end time); see _sweep."""
    along = prm[P_GOAL_MOTION] > 0.5
    a = start[pair]
    n = length[pair]
    for k in range(n - 1):
        code, t = _sweep(pool_q[a + k], pool_q[a + k + 1], pool_t[a + k], pool_t[a + k + 1],
                         phase0, prm, along)
        if code != 0:
            return code, t
    if n == 1:
        code, t = _sweep(pool_q[a], pool_q[a], 0.0, 0.0, phase0, prm, along)
        if code != 0:
            return code, t
    return 0, pool_t[a + n - 1]


@njit(cache=True)
def _end_in_goal(pair, start, length, pool_q, prm):
    last = pool_q[start[pair] + length[pair] - 1]
    pts = joint_positions(last, prm[P_LINK])
    return math.hypot(pts[-1, 0] - prm[P_GX], pts[-1, 1] - prm[P_GY]) < prm[P_RGOAL]


@njit(cache=True)
def _phys_step(data, s, a, s_next, env, rng):
    prm = data[1]
    pair_index, start, length, reason, duration, pool_t, pool_q = data[2:]
    pair = pair_index[s, a]
    if pair < 0:
        return 0.0, _MISSING, 0, _REACHED
    code, t = follow(pair, start, length, pool_t, pool_q, env[0], prm)
    env[0] = env[0] + prm[P_OMEGA_OBS] * t
    e2 = _observe(data, env)
    if code == 1:
        return prm[P_PENALTY], _PENALTY, e2, _REACHED
    if code == 2:
        return prm[P_REWARD], _GOAL, e2, _REACHED
    if reason[pair] != _REACHED:
        return prm[P_LOWER_PENALTY], _LOWER, e2, reason[pair]
    if prm[P_GOAL_MOTION] < 0.5 and _end_in_goal(pair, start, length, pool_q, prm):
        return prm[P_REWARD], _GOAL, e2, _REACHED
    return 0.0, _CONTINUE, e2, _REACHED


class ArmPhysicsTask(ArmKinematicTask):
    """The arm of paper 3.1 in MuJoCo, behind the same interface as the minimal model."""

    backend = "physics"

    def __init__(self, config: ArmConfig, physics: ArmPhysicsConfig | None = None, *,
                 cache: TransitionCache | None = None, greedy_steps: int = 20) -> None:
        super().__init__(config, greedy_steps=greedy_steps)
        self.physics = physics or ArmPhysicsConfig()
        self.mjcf = scene(config)
        self.model = compile_scene(self.mjcf)
        env = read_environment(self.model)  # what the compiled model says, not the config
        for name in ("goal_center", "orbit_center"):
            if not np.allclose(env[name], getattr(config, name)):
                raise RuntimeError(f"model and configuration disagree on {name}")
        link = float(np.linalg.norm(self.model.body("link2").pos))
        if not math.isclose(link, config.link_length):
            raise ValueError(f"the MJCF links are {link} m long, the configuration says "
                             f"{config.link_length}")
        self.simulator = TransitionSimulator(self.model, config, self.physics)
        self.cache = cache if cache is not None else TransitionCache(config.n_links)
        self._subset: ClosedSubset | None = None
        self._pairs: np.ndarray | None = None

    def kernels(self) -> tuple:
        return _phys_step, _reset, _observe

    def _evaluate(self, pairs: list[tuple[int, int]]) -> None:
        subset = self._subset
        keys = [TransitionCache.key(subset.states[s], subset.states[subset.next_state[a]])
                for s, a in pairs]
        todo = {}
        for key, (s, a) in zip(keys, pairs, strict=True):
            if key not in self.cache.index and key not in todo:
                todo[key] = (s, a)
        if todo:
            q0 = np.array([self.angles(subset.states[s]) for s, _ in todo.values()])
            q1 = np.array([self.angles(subset.states[subset.next_state[a]])
                           for _, a in todo.values()])
            for key, tr in zip(todo, self.simulator.simulate(q0, q1), strict=True):
                self.cache.add(key, tr)
        for key, (s, a) in zip(keys, pairs, strict=True):
            self._pairs[s, a] = self.cache.index[key]

    def data(self, subset: ClosedSubset) -> tuple:
        if self._subset is not subset:
            self._subset = subset
            self._pairs = np.full((subset.n_states, subset.n_actions), -1, dtype=np.int64)
            index = self.cache.index
            for s in range(subset.n_states):
                for a in range(subset.n_actions):
                    pair = index.get(TransitionCache.key(subset.states[s],
                                                         subset.states[subset.next_state[a]]))
                    if pair is not None:
                        self._pairs[s, a] = pair
            # every trial starts at the initial state: its moves are simulated as one batch
            self._evaluate([(0, a) for a in range(subset.n_actions) if self._pairs[0, a] < 0])
        return (self.angles(subset.states), self._params, self._pairs, *self.cache.arrays())

    def provide(self, data: tuple, s: int, a: int) -> tuple:
        # with (s, a), the state's other missing moves of the most common phenotypes: one
        # batch keeps both threads busy; what is cached never changes a result
        missing = np.flatnonzero(self._pairs[s] < 0)
        missing = missing[missing != a]
        extra = missing[np.argsort(-self._subset.copies[missing], kind="stable")]
        self._evaluate([(s, a)] + [(s, int(b)) for b in extra[: self.physics.prefetch - 1]])
        return (data[0], data[1], self._pairs, *self.cache.arrays())

    def step_poses(self, subset: ClosedSubset, s: int, a: int, t_end: float) -> np.ndarray:
        """The joint angles at ``t_end`` into the move (s, a), from its stored trajectory."""
        pair = self._pairs[s, a]
        tr = self.cache.transition(int(pair))
        return np.array([np.interp(t_end, tr.times, tr.angles[:, j])
                         for j in range(tr.angles.shape[1])])

    def end_pose(self, subset: ClosedSubset, s: int, a: int, phase0: float) -> np.ndarray:
        pair = int(self._pairs[s, a])
        start, length, _, _, pool_t, pool_q = self.cache.arrays()
        _, t = follow(pair, start, length, pool_t, pool_q, phase0, self._params)
        return self.step_poses(subset, s, a, t)


def episode_frames(task: ArmPhysicsTask, subset: ClosedSubset, episode, renderer, *,
                   fps: float = 30.0) -> list[np.ndarray]:
    """Frames of a greedy episode replayed from the stored moves, the obstacle on its orbit."""
    data = mujoco.MjData(task.model)
    cfg = task.config
    joint_qpos = task.simulator.joint_qpos
    mocap = task.model.body("obstacle").mocapid[0]
    frames = []
    s = 0
    for k, a in enumerate(episode.actions):
        a = int(a)
        phase0 = float(episode.env[k, 0])
        pair = int(task._pairs[s, a])
        start, length, _, _, pool_t, pool_q = task.cache.arrays()
        _, t_end = follow(pair, start, length, pool_t, pool_q, phase0, task._params)
        tr = task.cache.transition(pair)
        for t in np.arange(0.0, t_end + 1e-9, 1.0 / fps):
            data.qpos[joint_qpos] = [np.interp(t, tr.times, tr.angles[:, j])
                                     for j in range(cfg.n_links)]
            phase = phase0 + cfg.obstacle_speed * t
            data.mocap_pos[mocap] = [cfg.orbit_center[0] + cfg.orbit_radius * np.cos(phase),
                                     cfg.orbit_center[1] + cfg.orbit_radius * np.sin(phase),
                                     ARM_Z]
            mujoco.mj_forward(task.model, data)
            frames.append(renderer.render(data))
        s = int(subset.next_state[a])
    return frames
