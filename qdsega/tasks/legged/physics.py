"""The 12-legged robot's physics backend: cached MuJoCo steps behind the task's interface.

Why steps can be cached (``DESIGN.md``): the upper agent waits until every lower agent has
arrived and the robot stands still, so on flat, uniform ground the body-frame
displacement, rotation and tumble flag of a step depend on (i, j) only. Each distinct step
is simulated once (``qdsega.tasks.legged.simulator``) from the robot at rest in stance
``i`` (the stance settled from a drop of 1 mm, ``rest_settle_s``), when a trial first needs
it. The compiled trial loop composes the stored displacements into the torso's pose. The
error this accepts is measured against one continuous simulation in the tests, and every
generation's greedy gait is also run continuously (``metrics``). Where the step before
decides whether a step falls (friction holds the planted legs' joints off their settled
angles), ``cached_starts = settled_and_arrived`` also judges each step that stands from its
settled stance from where one step from the initial stance into that stance left the robot:
a tumble or the lower agents' failure there is the cached verdict.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import mujoco
import numpy as np
from numba import njit

from qdsega.layered import (
    CONTINUE,
    LOWER_AGENT_PENALTY,
    MISSING,
    PENALTY,
    REACHED,
    LowerAgentReason,
    Outcome,
)
from qdsega.rundir import RECORD_EPISODE
from qdsega.sim.cache import TransitionCache, state_keys, transition_key
from qdsega.sim.models import compile_mjcf, mjcf_digest
from qdsega.sim.rollout import STATE_SPEC
from qdsega.subset import ClosedSubset
from qdsega.tasks.legged.config import SPEED_ONLY_PHYSICS, LeggedConfig, LeggedPhysicsConfig
from qdsega.tasks.legged.search import gait_margins
from qdsega.tasks.legged.simulator import TransitionSimulator, body_delta, scene, torso_pose
from qdsega.tasks.legged.starts import not_in, worse_from_arrivals
from qdsega.tasks.legged.task import (
    LeggedParams,
    broken_mask,
    foot_positions,
    observe_bearing,
    step_reward,
)


class LeggedSteps(NamedTuple):
    """The cached steps as the kernel reads them."""

    delta: np.ndarray  # (n_steps, 3) body-frame forward, left [m] and turn [rad]
    tumbled: np.ndarray  # (n_steps,)
    reason: np.ndarray  # (n_steps,) the lower agents' answer


#: the reference gaits measured in this process, by everything one depends on (the model,
#: the lower agents' and tumble rules, the body, the trial's length): a deterministic
#: measurement (a step's result does not depend on its batch, tested), so a second run of
#: the same body in one process (a sweep's worker, a test) does not measure it again
_REFERENCES: dict[str, dict[str, Any]] = {}


class LeggedPhysicsData(NamedTuple):
    """What the physics step kernel reads, for one generation's closed subset."""

    states: np.ndarray  # (n_states, 12) leg states 1-4
    next_state: np.ndarray  # (n_actions,)
    pair_index: np.ndarray  # (n_states, n_actions) row of the step in ``steps``, -1: missing
    steps: LeggedSteps
    params: LeggedParams
    lower_agent_penalty: float


def transition_cache() -> TransitionCache:
    """An empty cache of steps (one per body: the keys do not name the broken legs)."""
    return TransitionCache(fields={"delta": (np.float64, (3,)), "tumbled": (np.int64, ()),
                                   "reason": (np.int64, ())})


#: ``pair_index`` entries of a missing step that ``LeggedPhysics.guess`` filled in, only in
#: the copies that look for the trials' next stop: it stands still, or it tumbles
GUESS_STANDS = -2
GUESS_TUMBLES = -3


@njit(cache=True)
def _step(data, s, a, s_next, env, rng):
    pair = data.pair_index[s, a]
    if pair < 0:
        if pair == GUESS_STANDS:
            return 0.0, CONTINUE, observe_bearing(data, env), REACHED
        if pair == GUESS_TUMBLES:
            return data.params.tumble_penalty, PENALTY, observe_bearing(data, env), REACHED
        return 0.0, MISSING, 0, REACHED
    delta = data.steps.delta
    x0, y0, th0 = env[0], env[1], env[2]
    c, sn = math.cos(th0), math.sin(th0)
    x = x0 + c * delta[pair, 0] - sn * delta[pair, 1]
    y = y0 + sn * delta[pair, 0] + c * delta[pair, 1]
    env[0] = x
    env[1] = y
    env[2] = th0 + delta[pair, 2]
    e2 = observe_bearing(data, env)
    reason = data.steps.reason[pair]
    if data.steps.tumbled[pair] != 0:
        return data.params.tumble_penalty, PENALTY, e2, reason
    if reason != REACHED:
        return data.lower_agent_penalty, LOWER_AGENT_PENALTY, e2, reason
    return step_reward(data.params, x0, y0, x, y, th0, delta[pair, 2]), CONTINUE, e2, REACHED


class LeggedPhysics:
    """The legged robot in MuJoCo: model, simulator, the cache of steps and of stances.

    ``cache`` holds the steps; ``stances`` the settled rest state of each stance a step
    started from, and whether it fell on its own. Both are in plain view and only grow.
    """

    name = "physics"

    def __init__(self, legged: LeggedConfig, broken_legs: tuple[int, ...] = (),
                 config: LeggedPhysicsConfig | None = None, *, evaluation_steps: int) -> None:
        self.legged = legged
        self.broken_legs = tuple(sorted(set(broken_legs)))
        self.config = config or LeggedPhysicsConfig()
        self.evaluation_steps = evaluation_steps
        self.mjcf = scene(self.broken_legs, self.config)
        self.model = compile_mjcf(self.mjcf)
        self.simulator = TransitionSimulator(self.model, legged, self.config,
                                             broken_mask(self.broken_legs))
        self.cache = transition_cache()
        self.stances: dict[bytes, tuple[np.ndarray, bool]] = {}
        # cached_starts = settled_and_arrived: where a step from the initial stance into each
        # stance left the robot (None: that step tumbled or its lower agents failed;
        # ``starts.arrive``)
        self.arrivals: dict[bytes, np.ndarray | None] = {}
        self._reference: dict[str, Any] | None = None
        self._screen: tuple | None = None  # guess's support screen: hips, feet, swing, com
        # the steps ``guess`` said tumble or stand since the last ``steps``: the order in
        # which that batch's threads take them (``TransitionSimulator.simulate``)
        self._guessed: dict[bytes, bool] = {}

    def step_kernel(self) -> Any:
        return _step

    # -- the cache ----------------------------------------------------------------------
    def rest(self, leg_states: list[np.ndarray]) -> None:
        """Settle every stance of ``leg_states`` (rows 1-4) that is not settled yet."""
        todo = not_in(self.stances, leg_states)
        if todo:
            states, fell = self.simulator.rest_states(np.array(list(todo.values())))
            for k, state, f in zip(todo, states, fell, strict=True):
                self.stances[k] = (state, bool(f))

    def rest_state(self, leg_states: np.ndarray) -> np.ndarray:
        """The settled state of a stance (1-4), settling it first if needed."""
        self.rest([leg_states])
        return self.stances[transition_key(leg_states)][0]

    def com_offset(self) -> tuple[float, float]:
        """The whole robot's centre of mass in the torso's frame (forward, left) [m], the
        robot at rest in its initial stance (broken legs folded shift it)."""
        from qdsega.tasks.legged.reference import initial_stance

        state = self.rest_state(initial_stance(self))
        data = mujoco.MjData(self.model)
        mujoco.mj_setState(self.model, data, state, STATE_SPEC)
        mujoco.mj_forward(self.model, data)
        torso = self.model.body("torso").id
        offset = data.subtree_com[torso] - data.xpos[torso]
        local = data.xmat[torso].reshape(3, 3).T @ offset
        return float(local[0]), float(local[1])

    def steps(self, pairs: list[tuple[np.ndarray, np.ndarray]]) -> list[int]:
        """Cache rows of the steps (before, after) in leg states 1-4, simulating new ones."""
        keys = [transition_key(b, a) for b, a in pairs]
        # the guesses' hints are for this batch only (``_simulate``), even if it simulates none
        guessed, self._guessed = self._guessed, {}
        todo = {}
        for key, (b, a) in zip(keys, pairs, strict=True):
            if key not in self.cache.index and key not in todo:
                todo[key] = (b, a)
        if todo:
            self.rest([b for b, _ in todo.values()])
            run = {}  # in the order asked: the cache's rows must not follow the hash seed
            for key, (b, a) in todo.items():
                if self.stances[transition_key(b)][1]:
                    # a stance that falls on its own: every step from it tumbles
                    self.cache.add(key, {"delta": (0.0, 0.0, 0.0), "tumbled": 1,
                                         "reason": int(LowerAgentReason.REACHED)})
                else:
                    run[key] = (b, a)
            if run:
                self._simulate(run, guessed)
        return [self.cache.index[k] for k in keys]

    def _simulate(self, run: dict[bytes, tuple[np.ndarray, np.ndarray]],
                  guessed: dict[bytes, bool]) -> None:
        sim = self.simulator
        before = np.array([b for b, _ in run.values()])
        after = np.array([a for _, a in run.values()])
        initial = np.stack([self.stances[transition_key(b)][0] for b in before])
        results = sim.simulate(initial, before, after,
                               expect_fall=np.array([guessed.get(k, False) for k in run]))
        worse = worse_from_arrivals(self, before, after, results) \
            if self.config.cached_starts == "settled_and_arrived" else {}
        for i, (key, init, res) in enumerate(zip(run, initial, results, strict=True)):
            # the displacement is the settled start's, whatever the second start says
            delta = (0.0, 0.0, 0.0) if res.reason == LowerAgentReason.DIVERGED else \
                body_delta(torso_pose(init, sim.root_qpos),
                           torso_pose(res.end_state, sim.root_qpos))
            tumbled, reason = worse.get(i, (res.tumbled, res.reason))
            self.cache.add(key, {"delta": delta, "tumbled": int(tumbled),
                                 "reason": int(reason)})

    def table(self) -> LeggedSteps:
        return LeggedSteps(**{k: v for k, v in self.cache.columns().items()})

    # -- the backend interface ----------------------------------------------------------
    def data(self, subset: ClosedSubset, params: LeggedParams) -> LeggedPhysicsData:
        """The kernel's data for ``subset``; the steps from the initial stance that are not
        cached yet are simulated now, as one batch (every trial starts there)."""
        legs = subset.states + 1
        keys = state_keys(legs)
        pair_index = np.full((subset.n_states, subset.n_actions), -1, dtype=np.int64)
        for s in range(subset.n_states):
            for a in range(subset.n_actions):
                pair_index[s, a] = self.cache.index.get(keys[s] + keys[subset.next_state[a]], -1)
        data = LeggedPhysicsData(legs, subset.next_state, pair_index, self.table(), params,
                                 self.config.lower_agent_penalty)
        return self._provide(data, [(0, int(a)) for a in np.flatnonzero(pair_index[0] < 0)])

    def _provide(self, data: LeggedPhysicsData, pairs: list[tuple[int, int]]
                 ) -> LeggedPhysicsData:
        legs, nxt = data.states, data.next_state
        rows = self.steps([(legs[s], legs[nxt[a]]) for s, a in pairs])
        for (s, a), row in zip(pairs, rows, strict=True):
            data.pair_index[s, a] = row
        return data._replace(steps=self.table())

    def provide(self, data: LeggedPhysicsData, s: int, a: int, *,
                ahead: Sequence[tuple[int, int]] = ()) -> LeggedPhysicsData:
        return self._provide(data, [(s, a), *ahead])

    @property
    def look_ahead(self) -> int:
        """How many stops ahead the trials guess (``LeggedPhysicsConfig.look_ahead``)."""
        return self.config.look_ahead

    def guess(self, data: LeggedPhysicsData, s: int, a: int) -> LeggedPhysicsData | None:
        """The data with the missing step (s, a) guessed (``qlearning.run_trials``): it
        tumbles where its support margin is below ``ahead_tumble_margin_m`` or its stance
        falls on its own, else it stands still; None with ``simulate_ahead`` off."""
        if not self.config.simulate_ahead:
            return None
        if self._screen is None:  # on the first stop: com_offset settles a stance in MuJoCo
            hip_x, foot_y, _ = foot_positions(self.legged)
            self._screen = (hip_x, foot_y, self.legged.swing, *self.com_offset())
        before, after = data.states[s], data.states[data.next_state[a]]
        broken = broken_mask(self.broken_legs)
        margin = gait_margins(np.where(broken, 0, after)[None, None, :],
                          np.where(broken, 0, before), *self._screen)[0]
        stance = self.stances.get(transition_key(before))
        falls = margin < self.config.ahead_tumble_margin_m or (stance is not None and stance[1])
        self._guessed[transition_key(before, after)] = bool(falls)
        pair_index = data.pair_index.copy()
        pair_index[s, a] = GUESS_TUMBLES if falls else GUESS_STANDS
        return data._replace(pair_index=pair_index)

    def chain(self, legs: np.ndarray, start: np.ndarray) -> dict[str, Any]:
        """Follow reached leg states ``(n, 12)`` (1-4) from the stance ``start`` on cached
        steps: the torso's poses after each step and the step at which it tumbled or the
        lower agents failed (None if neither), as the trial loop composes them."""
        before = np.vstack([start, legs[:-1]])
        pose = np.zeros(3)
        poses = [pose.copy()]
        chunk = 5  # steps simulated at a time: most gaits that fall do so in the first few
        for k0 in range(0, len(legs), chunk):
            rows = self.steps(list(zip(before[k0:k0 + chunk], legs[k0:k0 + chunk], strict=True)))
            steps = self.table()
            for k, i in enumerate(rows, start=k0):
                c, s = math.cos(pose[2]), math.sin(pose[2])
                d = steps.delta[i]
                pose = pose + [c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]]
                poses.append(pose.copy())
                if steps.tumbled[i] or steps.reason[i] != REACHED:
                    return {"poses": np.array(poses), "stopped_at": k + 1}
        return {"poses": np.array(poses), "stopped_at": None}

    def reference(self) -> dict[str, Any]:
        """The physics reference gait of this body (``qdsega.tasks.legged.reference``),
        measured once on first use: once a process for the same model, settings and body
        (``_REFERENCES``), and once a machine for the same sources too (``reference_store``:
        a later process reads what an earlier one measured)."""
        if self._reference is None:
            from qdsega.tasks.legged.reference import reference_gait, reference_store

            key = self.reference_key()
            if key not in _REFERENCES:
                store = reference_store()
                found = store.load(key)
                if found is None:
                    found = reference_gait(self)
                    store.save(key, found)
                _REFERENCES[key] = found
            self._reference = copy.deepcopy(_REFERENCES[key])
        return self._reference

    def reference_key(self) -> str:
        """Everything the reference depends on, as text: the model, the settings that change
        results, the body, the trial's length, and the versions of MuJoCo, numpy and numba
        and the machine's architecture (the store's folder names the sources)."""
        import platform

        import numba

        physics = {k: v for k, v in dataclasses.asdict(self.config).items()
                   if k not in SPEED_ONLY_PHYSICS}
        return json.dumps({"mjcf_sha256": mjcf_digest(self.mjcf), "physics": physics,
                           "legged": dataclasses.asdict(self.legged),
                           "broken_legs": self.broken_legs,
                           "evaluation_steps": self.evaluation_steps,
                           "mujoco": mujoco.__version__, "numpy": np.__version__,
                           "numba": numba.__version__, "machine": platform.machine()},
                          sort_keys=True)

    def optimal_distance_per_step(self) -> float:
        return self.reference()["distance_per_step"]

    def metrics(self, task: Any, subset: ClosedSubset, episode: Any, stats: Any,
                common: dict[str, Any]) -> dict[str, Any]:
        """Physics columns of ``metrics.csv``. The headline columns (``distance_per_step``,
        ``lateral_per_step``, ``heading_deg``, ``greedy_tumbled``) are the greedy gait once
        more as one continuous simulation, each step from where the last ended (the cache
        assumes every step starts from its stance at rest, which a gait near the support
        rule's edge can depend on); the trial loop's, in ``common``
        (``LeggedTask.episode_metrics``), stay as ``cached_*``. Then
        the lower agents' failures and this process's simulation work and peak memory (a
        resumed run counts from its resume)."""
        from qdsega.runner import peak_rss_mb
        from qdsega.tasks.legged.reference import continuous_run
        from qdsega.tasks.legged.task import wrapped_deg

        path = [int(subset.next_state[a]) for a in episode.actions]
        run = continuous_run(self, subset.states[path] + 1)
        end = run["poses"][-1]
        distance, stopped = float(end[0]) / self.evaluation_steps, run["stopped_at"] is not None
        cached_distance = common["distance_per_step"]
        # the cache's word on this gait holds in continuous simulation: no stop the cache
        # did not see, and the distance within 5 % of the cached one
        agrees = (not (stopped and not common["greedy_tumbled"])
                  and abs(distance - cached_distance) <= 0.05 * abs(cached_distance))
        return {
            "distance_per_step": distance,
            "lateral_per_step": float(end[1]) / self.evaluation_steps,
            "heading_deg": wrapped_deg(float(end[2])),
            "greedy_tumbled": int(stopped),
            "continuous_stopped_at": int(run["stopped_at"] or 0),
            "cache_agrees": int(agrees),
            RECORD_EPISODE: not agrees,  # keep the gait that disagrees, to look at later
            **{f"cached_{k}": common[k] for k in ("distance_per_step", "lateral_per_step",
                                                 "heading_deg", "greedy_tumbled")},
            "cached_steps": self.cache.n, "mj_steps": self.simulator.batch.mj_steps,
            "physics_warnings": self.simulator.batch.failures,
            "peak_rss_mb": peak_rss_mb(),
            "lower_agent_failure_rate": stats.rate(Outcome.LOWER_AGENT_PENALTY),
            "diverged_steps": int(stats.reason_counts[int(LowerAgentReason.DIVERGED)]),
            "reference_kind": self.reference()["kind"],
        }

    def describe(self) -> dict[str, Any]:
        return {"mjcf_sha256": mjcf_digest(self.mjcf),
                "reference_gait": {k: v for k, v in self.reference().items()
                                   if k not in ("targets", "poses")}}
