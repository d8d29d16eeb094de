"""The 10-link arm's physics backend: moves simulated in MuJoCo once, cached, and followed.

The lower agents (position servos) and the simulation of a move are
``qdsega.tasks.arm.simulator``.

Why moves can be cached (``DESIGN.md``): the upper agent waits until every lower agent has
arrived, so the joint trajectory of a move from interior state s to action a depends on
(s, a) only; the obstacle moves along its orbit meanwhile but cannot change the trajectory
before it first touches the arm, and that touch ends the trial. So each distinct (s, a) is
simulated once, from rest at s, when a trial first needs it, and its trajectory is stored
(joint angles every ``record_every`` physics steps, ``qdsega.sim.cache``). The trial loop
then tests, for the obstacle's phase of that trial, whether the obstacle sphere touches a
link capsule along the stored trajectory: the sphere-capsule overlap MuJoCo's collision
uses for these geoms (checked against ``mj_collision`` in the tests), run continuously
(``qdsega.tasks.arm.contact.sweep``) over the trajectory, each pair of samples one motion.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from qdsega.layered import (
    CONTINUE,
    GOAL,
    LOWER_AGENT_PENALTY,
    MISSING,
    PENALTY,
    REACHED,
    LowerAgentReason,
)
from qdsega.sim.cache import TransitionCache, state_keys, transition_key
from qdsega.sim.models import compile_mjcf, mjcf_digest
from qdsega.subset import ClosedSubset
from qdsega.tasks.arm.config import MINIMAL_MODELS, ArmConfig, ArmPhysicsConfig
from qdsega.tasks.arm.contact import (
    MET_GOAL,
    MET_NOTHING,
    MET_OBSTACLE,
    ArmParams,
    joint_positions,
    sweep,
)
from qdsega.tasks.arm.kinematic import stepper_step
from qdsega.tasks.arm.simulator import Transition, TransitionSimulator, read_environment, scene
from qdsega.tasks.arm.task import gene_angles, observe_sector

GUESS_MOVE = -2  # pair_index of a missing move guessed by the minimal model (ArmPhysics.guess)


def transition_cache(n_joints: int) -> TransitionCache:
    """An empty cache of moves: reason and duration, and the trajectory's samples (angles
    in float32: 1e-7 rad, far below the tolerance)."""
    return TransitionCache(fields={"reason": (np.int64, ()), "duration": (np.float64, ())},
                           samples={"times": (np.float64, ()),
                                    "angles": (np.float32, (n_joints,))})


class ArmMoves(NamedTuple):
    """The cached moves as the kernels read them (``transition_cache``'s columns)."""

    start: np.ndarray  # (n_moves,) first sample of each move
    length: np.ndarray  # (n_moves,) its samples
    reason: np.ndarray  # (n_moves,) the lower agents' answer
    duration: np.ndarray  # (n_moves,)
    times: np.ndarray  # (n_samples,)
    angles: np.ndarray  # (n_samples, n_joints) float32


class ArmPhysicsData(NamedTuple):
    """What the physics step kernel reads, for one generation's closed subset."""

    genes: np.ndarray  # (n_states, n_genes) the subset's states
    next_state: np.ndarray  # (n_actions,)
    copies: np.ndarray  # (n_actions,) individuals per action
    pair_index: np.ndarray  # (n_states, n_actions) row of the move in ``moves``, -1: missing
    moves: ArmMoves
    params: ArmParams
    angles: np.ndarray  # (n_states, n_joints) the states' joint angles [rad] (for a guess)
    epoch: int = 0  # the cache's epoch the rows are of (``TransitionCache.keep``)


@njit(cache=True)
def follow(pair, moves, phase0, prm):
    """Walk a stored move with the obstacle from phase0: (code, end time), code as sweep's."""
    a = moves.start[pair]
    n = moves.length[pair]
    n_joints = moves.angles.shape[1]
    q0 = np.empty(n_joints)
    q1 = np.empty(n_joints)
    rates = np.zeros(n_joints)
    for k in range(max(n - 1, 1)):
        q0[:] = moves.angles[a + k]
        q1[:] = moves.angles[a + min(k + 1, n - 1)]
        t0, t1 = moves.times[a + k], moves.times[a + min(k + 1, n - 1)]
        for j in range(n_joints):
            rates[j] = abs(q1[j] - q0[j]) / (t1 - t0) if t1 > t0 else 0.0
        code, t = sweep(q0, q1, rates, t0, t1, phase0, prm, prm.goal_along_motion, False)
        if code != MET_NOTHING:
            return code, t
    return MET_NOTHING, moves.times[a + n - 1]


@njit(cache=True)
def _end_in_goal(pair, moves, prm):
    last = moves.angles[moves.start[pair] + moves.length[pair] - 1].astype(np.float64)
    pts = joint_positions(last, prm.link_length)
    return math.hypot(pts[-1, 0] - prm.goal_x, pts[-1, 1] - prm.goal_y) < prm.goal_radius


@njit(cache=True)
def _step(data, s, a, s_next, env, rng):
    prm = data.params
    pair = data.pair_index[s, a]
    if pair == GUESS_MOVE:  # only the trials' look-ahead copy meets one (ArmPhysics.guess)
        return stepper_step(data, s, a, s_next, env, rng)
    if pair < 0:
        return 0.0, MISSING, 0, REACHED
    code, t = follow(pair, data.moves, env[0], prm)
    env[0] = env[0] + prm.obstacle_speed * t
    e2 = observe_sector(data, env)
    if code == MET_OBSTACLE:
        return prm.collision_penalty, PENALTY, e2, REACHED
    if code == MET_GOAL:
        return prm.goal_reward, GOAL, e2, REACHED
    if data.moves.reason[pair] != REACHED:
        return prm.lower_agent_penalty, LOWER_AGENT_PENALTY, e2, data.moves.reason[pair]
    if not prm.goal_along_motion and _end_in_goal(pair, data.moves, prm):
        return prm.goal_reward, GOAL, e2, REACHED
    return 0.0, CONTINUE, e2, REACHED


class ArmPhysics:
    """The arm's physics backend: the MJCF model, its simulator and the cache of moves.

    The cache is in plain view (``cache``) and may be shared between tasks: a move does not
    depend on the goal or the orbit.
    """

    name = "physics"

    def __init__(self, arm: ArmConfig, config: ArmPhysicsConfig | None = None, *,
                 cache: TransitionCache | None = None) -> None:
        self.arm = arm
        self.config = config or ArmPhysicsConfig()
        self.mjcf = scene(arm)
        self.model = compile_mjcf(self.mjcf)
        env = read_environment(self.model)  # what the compiled model says, not the config
        for name in ("goal_center", "orbit_center"):
            if not np.allclose(env[name], getattr(arm, name)):
                raise RuntimeError(f"model and configuration disagree on {name}")
        link = float(np.linalg.norm(self.model.body("link2").pos))
        if not math.isclose(link, arm.link_length):
            raise ValueError(f"the MJCF links are {link} m long, the configuration says "
                             f"{arm.link_length}")
        self.simulator = TransitionSimulator(self.model, arm, self.config)
        self._servo_timing = MINIMAL_MODELS["calibrated"].apply(arm)  # for ``guess``
        self.cache = cache if cache is not None else transition_cache(arm.n_links)

    def step_kernel(self) -> Any:
        return _step

    def moves(self) -> ArmMoves:
        return ArmMoves(**{k: v for k, v in self.cache.columns().items()
                           if k in ArmMoves._fields})

    def data(self, subset: ClosedSubset, params: ArmParams) -> ArmPhysicsData:
        """The kernel's data for ``subset``; the moves from the initial state that are not
        cached yet are simulated now, as one batch (every trial starts there). With
        ``keep_only_subset`` the cache first drops every move that is not between two of
        the subset's states: data made before are void then (``provide`` refuses them)."""
        keys = state_keys(subset.states)
        pairs = [[keys[s] + keys[subset.next_state[a]] for a in range(subset.n_actions)]
                 for s in range(subset.n_states)]
        if self.config.keep_only_subset:
            self.cache.keep(k for row in pairs for k in row)
        pair_index = np.array([[self.cache.index.get(k, -1) for k in row] for row in pairs],
                              dtype=np.int64).reshape(subset.n_states, subset.n_actions)
        data = ArmPhysicsData(genes=subset.states, next_state=subset.next_state,
                              copies=subset.copies, pair_index=pair_index, moves=self.moves(),
                              params=params, angles=gene_angles(subset.states, self.arm),
                              epoch=self.cache.epoch)
        return self._evaluate(data, [(0, a) for a in np.flatnonzero(pair_index[0] < 0)])

    def _current(self, data: ArmPhysicsData) -> None:
        if data.epoch != self.cache.epoch:
            raise RuntimeError("these data are of moves the cache has dropped since: "
                               "make them again with data(subset)")

    def _evaluate(self, data: ArmPhysicsData, pairs: list[tuple[int, int]]) -> ArmPhysicsData:
        """Simulate the missing moves (s, a) of ``pairs``; their rows go into the data."""
        self._current(data)
        genes, nxt = data.genes, data.next_state
        keys = [transition_key(genes[s], genes[nxt[a]]) for s, a in pairs]
        todo = {}
        for key, (s, a) in zip(keys, pairs, strict=True):
            if key not in self.cache.index and key not in todo:
                todo[key] = (s, a)
        if todo:
            q0 = gene_angles(np.array([genes[s] for s, _ in todo.values()]), self.arm)
            q1 = gene_angles(np.array([genes[nxt[a]] for _, a in todo.values()]), self.arm)
            for key, tr in zip(todo, self.simulator.simulate(q0, q1), strict=True):
                self.cache.add(key, {"reason": int(tr.reason), "duration": tr.duration},
                               {"times": tr.times, "angles": tr.angles})
        for key, (s, a) in zip(keys, pairs, strict=True):
            data.pair_index[s, a] = self.cache.index[key]
        return data._replace(moves=self.moves())

    def provide(self, data: ArmPhysicsData, s: int, a: int, *,
                ahead: Sequence[tuple[int, int]] = ()) -> ArmPhysicsData:
        # with (s, a) and the moves ``ahead`` (the trials' likely next stops), the state's
        # other missing moves of the most common phenotypes: one batch keeps both threads
        # busy; what is cached never changes a result
        missing = np.flatnonzero(data.pair_index[s] < 0)
        missing = missing[missing != a]
        extra = missing[np.argsort(-data.copies[missing], kind="stable")]
        return self._evaluate(data, [(s, a), *ahead] + [(s, int(b)) for b in
                                                        extra[: self.config.prefetch - 1]])

    @property
    def look_ahead(self) -> int:
        """How many stops ahead the trials guess (``ArmPhysicsConfig.look_ahead``)."""
        return self.config.look_ahead

    def guess(self, data: ArmPhysicsData, s: int, a: int) -> ArmPhysicsData | None:
        """The data with the missing move (s, a) guessed (``qlearning.run_trials``): the
        stepping motors' move of the minimal model, timed as the servos move (the calibrated
        minimal model's speed and settling under the ``ramp`` profile, whose touch verdicts
        agree with physics in 99.3 % of (move, phase) pairs, README; the stepping motors'
        own under ``tracking``, which arrives with them); None with ``simulate_ahead`` off.
        The physics kernel reads neither of the two constants for a stored move."""
        if not self.config.simulate_ahead:
            return None
        params = data.params
        if self.config.servo_profile == "ramp":
            timed = self._servo_timing
            params = params._replace(joint_speed=timed.joint_speed,
                                     settle_time=timed.settle_time_s)
        pair_index = data.pair_index.copy()
        pair_index[s, a] = GUESS_MOVE
        return data._replace(pair_index=pair_index, params=params)

    def trajectory(self, data: ArmPhysicsData, s: int, a: int) -> Transition:
        """The stored move (s, a) (it must be in ``data``)."""
        self._current(data)
        row = int(data.pair_index[s, a])
        samples = self.cache.samples(row)
        return Transition(samples["times"], samples["angles"].astype(float),
                          LowerAgentReason(int(data.moves.reason[row])),
                          float(data.moves.duration[row]))

    def end_pose(self, data: ArmPhysicsData, s: int, a: int, phase0: float) -> np.ndarray:
        """Joint angles where the move (s, a) from obstacle phase ``phase0`` ended."""
        _, t = follow(int(data.pair_index[s, a]), data.moves, phase0, data.params)
        tr = self.trajectory(data, s, a)
        return np.array([np.interp(t, tr.times, tr.angles[:, j])
                         for j in range(tr.angles.shape[1])])

    def describe(self) -> dict[str, Any]:
        # the run's config.json holds it, so that a run of an edited model is never
        # resumed as one of today's
        return {"mjcf_sha256": mjcf_digest(self.mjcf)}
