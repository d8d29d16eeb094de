"""MuJoCo rollouts of transitions until their verdict, their health check and the lower
agents' verdict.

Both robots simulate a transition the same way: setpoint ramps (the robot's lower-agent
schedule) drive MuJoCo position servos from a start state; the transition has *arrived*
when the robot's own arrival rule first holds after the ramps, and otherwise, at the
timeout, the lower agents return the penalty with a reason. This module is that machinery,
written once:

* ``BatchRollout.staged`` runs many transitions on ``nthread`` threads, each alone in
  chunks of ``mujoco.rollout`` steps, and stops each as soon as the robot's rule says its
  verdict is known (it arrived, fell, or its physics failed): a step that falls in its
  first 80 ms is not simulated on for half a second. Its first horizon (its ramps plus a
  short settling time) and its timeout are its own, so its result never depends on the
  batch it is in.
* ``healthy_rows``: the physics of a row is healthy while the state is finite and time
  goes forward. MuJoCo resets the state on a bad acceleration (with a warning), which is
  seen as time going back; ``mujoco.rollout`` resets the warning counters, so the states
  are the only witness.
* ``BatchRollout.verdict``: REACHED at the first arrived row; else DIVERGED if the physics
  failed; else SATURATED if a servo sits at its force limit at the timeout, else TIMEOUT.
* ``BatchRollout.compiled``: the same transitions with the robot's verdict checked after
  every physics step inside one compiled loop that holds no GIL (the robot writes the loop
  around ``qdsega.sim.stepper.step_row``): the rows of one uninterrupted ``mujoco.rollout``
  bit for bit, without a rollout call and a Python check per chunk, and not one row past
  the verdict.
"""

from __future__ import annotations

import operator
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout
from numba import njit

from qdsega.layered import LowerAgentReason
from qdsega.sim.stepper import CAN_STEP_COMPILED, RowStepper

#: the state every rollout starts from and returns (time first, then qpos, qvel, ...)
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def healthy_rows(states: np.ndarray, t_start: float | None = None) -> np.ndarray:
    """``(k,)`` True while the physics of the rows ``(k, nstate)`` is healthy.

    A row is unhealthy when it is not finite or its time does not exceed the previous
    row's (or ``t_start``, the start state's time, for the first row); every row after an
    unhealthy one is unhealthy too.
    """
    t = states[:, 0]
    healthy = np.all(np.isfinite(states), axis=1)
    healthy[1:] &= np.diff(t) > 0
    if t_start is not None:
        healthy[0] &= t[0] > t_start
    return np.logical_and.accumulate(healthy)


def saturated(sensor_row: np.ndarray, adr: np.ndarray, limit: np.ndarray,
              fraction: float) -> bool:
    """Whether any servo force ``sensor_row[adr]`` is at ``fraction`` of its ``limit`` or more."""
    return bool(np.any(np.abs(sensor_row[adr]) >= fraction * limit))


@njit(cache=True)
def arrival_scan(states, start, t_prev, t_origin, t_add, t_ready, qpos_col, goal, tolerance,
                 qvel_col, velocity_tolerance, body_col, body_speed_tolerance):
    """The rows of one transition's ``states`` (FULLPHYSICS rows) from ``start`` on: the
    first at which it has arrived and the first unhealthy one, ``(arrived, unhealthy)``, -1
    for none; the scan stops at the first of the two.

    Arrived: past the ramps (``(t - t_origin) + t_add >= t_ready``, the robot's own way of
    writing it), every position column ``qpos_col`` within ``tolerance`` of ``goal`` and
    every velocity column ``qvel_col`` slower than ``velocity_tolerance``, and, if
    ``body_col >= 0``, the linear velocity in the three columns from there slower than
    ``body_speed_tolerance``. Unhealthy as in ``healthy_rows`` (``t_prev``: the time of
    the row before ``start``, or the start state's).
    """
    still = np.zeros(qvel_col.shape[0])  # the velocity target, made once
    for k in range(start, states.shape[0]):
        row = states[k]
        if not row[0] > (t_prev if k == start else states[k - 1, 0]):
            return -1, k
        for x in row:
            if not np.isfinite(x):
                return -1, k
        if not (row[0] - t_origin) + t_add >= t_ready:
            continue
        if body_col >= 0:
            vx, vy, vz = row[body_col], row[body_col + 1], row[body_col + 2]
            if not np.sqrt(vx * vx + vy * vy + vz * vz) < body_speed_tolerance:
                continue
        if _all_within(row, qpos_col, goal, tolerance) and \
                _all_within(row, qvel_col, still, velocity_tolerance):
            return k, -1
    return -1, -1


@njit(cache=True)
def _all_within(row, cols, target, tolerance):
    """Whether ``|row[cols[j]] - target[j]| < tolerance`` for every ``j`` (False for NaN)."""
    for j in range(cols.shape[0]):
        if not abs(row[cols[j]] - target[j]) < tolerance:
            return False
    return True


class Progress:
    """What the rows of a batch's transitions have shown so far: rows checked, the first
    arrived and the first unhealthy row (-1: none yet), kept by a ``staged`` callback so
    that each check scans only the new rows."""

    def __init__(self, n: int) -> None:
        self.checked = np.zeros(n, dtype=np.int64)
        self.arrived = np.full(n, -1, dtype=np.int64)
        self.unhealthy = np.full(n, -1, dtype=np.int64)

    def scan(self, i: int, states: np.ndarray, t_start: float, *rule: Any) -> int:
        """``arrival_scan`` of transition ``i``'s new rows (``t_start``: the time of its
        start state; ``rule``: ``arrival_scan``'s arguments from ``t_origin`` on); returns
        the first new row."""
        k0 = int(self.checked[i])
        self.checked[i] = len(states)
        t_prev = float(states[k0 - 1, 0]) if k0 else t_start
        self.arrived[i], self.unhealthy[i] = arrival_scan(states, k0, t_prev, *rule)
        return k0

    def done(self, i: int) -> bool:
        """Whether transition ``i`` has arrived or failed."""
        return bool(self.arrived[i] >= 0 or self.unhealthy[i] >= 0)

    def rows(self, i: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``(arrived (k,), healthy (k,))`` per row, for ``BatchRollout.verdict``."""
        return verdict_rows(k, int(self.arrived[i]), int(self.unhealthy[i]))


def verdict_rows(k: int, arrived: int, unhealthy: int) -> tuple[np.ndarray, np.ndarray]:
    """``(arrived (k,), healthy (k,))`` per row of a transition whose first arrived and
    first unhealthy rows are ``arrived`` and ``unhealthy`` (-1: none), for
    ``BatchRollout.verdict``."""
    reached, healthy = np.zeros(k, dtype=bool), np.ones(k, dtype=bool)
    if arrived >= 0:
        reached[arrived] = True
    if unhealthy >= 0:
        healthy[unhealthy:] = False
    return reached, healthy


class BatchRollout:
    """A compiled model stepped in batches by ``mujoco.rollout`` on ``nthread`` threads."""

    def __init__(self, model: mujoco.MjModel, *, nthread: int, chunk_steps: int = 25) -> None:
        if nthread < 1:
            raise ValueError(f"nthread must be >= 1, got {nthread}")
        if chunk_steps < 1:
            raise ValueError(f"chunk_steps must be >= 1, got {chunk_steps}")
        self.model = model
        self.chunk_steps = chunk_steps
        self.datas = [mujoco.MjData(model) for _ in range(nthread)]
        # one rollout object per worker, each running on its own thread (nthread=0: the
        # calling thread), so that a transition's data holds its warm start between chunks
        self._rollouts = [rollout.Rollout(nthread=0) for _ in range(nthread)]
        self._pool = ThreadPoolExecutor(nthread) if nthread > 1 else None
        self.nstate = mujoco.mj_stateSize(model, STATE_SPEC)
        self.dt = float(model.opt.timestep)
        self.mj_steps = 0  # physics steps simulated, over this object's life
        self.failures = 0  # transitions whose physics failed (DIVERGED), likewise
        self._lock = threading.Lock()

    def state(self, data: mujoco.MjData) -> np.ndarray:
        """``(nstate,)`` the full physics state of ``data``."""
        out = np.empty(self.nstate)
        mujoco.mj_getState(self.model, data, out, STATE_SPEC)
        return out

    def run(self, initial: np.ndarray, control: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States ``(n, k, nstate)`` and sensor rows ``(n, k, nsensordata)`` after each of the
        ``k`` steps of ``control`` ``(n, k, nu)``, from the states ``initial`` ``(n, nstate)``."""
        state, sensordata = rollout.rollout(self.model, self.datas, initial, control,
                                            nstep=control.shape[1], persistent_pool=True)
        self.mj_steps += control.shape[0] * control.shape[1]
        return state, sensordata

    def staged(self, initial: np.ndarray, control: np.ndarray, *, first_steps: np.ndarray,
               total_steps: np.ndarray,
               done: Callable[[int, np.ndarray, np.ndarray], bool],
               first_check: np.ndarray | None = None,
               next_check: Callable[[int, int], int] | None = None,
               order: Sequence[int] | None = None,
               ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Each transition's states and sensor rows, simulated until its verdict is known.

        Every transition runs alone, on one of the ``nthread`` worker threads, in chunks of
        ``chunk_steps`` physics steps, and stops after the first chunk at which ``done``
        says its verdict is known (arrived, fallen, physics failed), or at its timeout.
        Chunks continue with the solver's warm start, so that the rows are bit for bit
        those of one uninterrupted rollout; at ``first_steps`` the simulation restarts from
        the last state without it, as the second stage of a two-stage batch does (the
        first stage to the ramps' end plus a settling time, then only the late ones on to
        their timeout), which keeps results identical to that scheme's.

        Args:
            initial: ``(n, nstate)`` start states.
            control: ``(n, max(total_steps), nu)`` setpoints of every transition.
            first_steps: ``(n,)`` physics steps of the first stage of each transition.
            total_steps: ``(n,)`` physics steps to its timeout.
            done: ``done(i, states, sensordata)``: whether transition ``i``'s verdict is
                known from its rows so far ``(k, nstate)``, ``(k, nsensordata)``.
            first_check: ``(n,)`` physics steps before which ``done`` cannot be true (its
                first chunk runs at least that far, within the first stage); default 0.
            next_check: ``next_check(i, k)``: after ``k`` rows of transition ``i``, the rows
                (more than ``k``) at which ``done`` is next asked, a schedule of the robot's
                own instead of ``first_check`` and chunks of ``chunk_steps`` (never past the
                first stage's end or the timeout). The rows, and so the results, are the same
                whatever the schedule; only the rows simulated past the verdict differ.
            order: the order in which the threads take the transitions (a permutation of
                ``range(n)``; default as given): the ones expected to run longest first, so
                that a short one, not a long one, is what runs alone at the batch's end. The
                results are the same in any order.
        Returns:
            Per transition, ``(states (k_i, nstate), sensordata (k_i, nsensordata))``,
            ``k_i`` the rows up to the chunk at which it was done, or to its timeout.
        """
        if first_check is not None and next_check is not None:
            raise ValueError("give first_check or next_check, not both")
        if next_check is None:
            chunk = self.chunk_steps

            def next_check(i: int, k: int) -> int:
                return max(k + chunk, 0 if first_check is None else int(first_check[i]))

        out = self._on_workers(len(initial), order, lambda worker, i: self._transition(
            worker, initial[i], control[i], int(first_steps[i]), int(total_steps[i]),
            lambda k: next_check(i, k), lambda st, sd: done(i, st, sd)))
        self.mj_steps += sum(len(states) for states, _ in out)
        return out

    def compiled(self, initial: np.ndarray, *, run: Callable[[RowStepper, int], tuple[int, Any]],
                 order: Sequence[int] | None = None) -> list[Any]:
        """Each transition simulated by the robot's compiled loop, its result as ``run``
        makes it.

        ``staged``'s transitions, each alone on a worker's data, but the worker hands the
        whole transition to ``run(stepper, i) -> (rows, result)``, which steps it row by row
        with ``step_row`` (``restart_stage`` at its second stage), asks after every row
        whether its verdict is known and makes its result from the rows. ``run`` is meant
        to call a function compiled with ``nogil``: the threads then step in parallel, the
        Python of one (its setpoints, its result) runs while the other steps, and no row
        past a verdict is simulated. The data starts as ``mujoco.rollout`` starts it: the
        state ``initial[i]`` ``(nstate,)``, no warm start, no warnings, no applied forces.

        Args:
            initial: ``(n, nstate)`` start states.
            run: ``run(stepper, i) -> (rows, result)``, ``rows`` the physics steps taken.
            order: as in ``staged``.
        Returns:
            Per transition, its ``result``.
        """
        if not CAN_STEP_COMPILED:
            raise RuntimeError("MuJoCo's library was not found beside its Python bindings: "
                               "compiled loops cannot step it")
        model = self.model
        steppers = [RowStepper(model._address, d._address, d.ctrl, d.sensordata,
                               d.qacc_warmstart, d.warning.number, int(STATE_SPEC))
                    for d in self.datas]
        rows = [0] * len(initial)
        mocap_bodies = np.flatnonzero(model.body_mocapid >= 0)
        mocap = model.body_mocapid[mocap_bodies]

        def transition(worker: int, i: int) -> Any:
            # what mujoco.rollout sets before a rollout: no applied forces, the mocap bodies
            # at the model's poses, the equality constraints as the model has them, the
            # state, no warm start, no warnings
            data = self.datas[worker]
            data.qfrc_applied[:] = 0.0
            data.xfrc_applied[:] = 0.0
            data.mocap_pos[mocap] = model.body_pos[mocap_bodies]
            data.mocap_quat[mocap] = model.body_quat[mocap_bodies]
            data.eq_active[:] = model.eq_active0
            mujoco.mj_setState(model, data, np.asarray(initial[i], np.float64), STATE_SPEC)
            data.qacc_warmstart[:] = 0.0
            data.warning.number[:] = 0
            rows[i], result = run(steppers[worker], i)
            return result

        out = self._on_workers(len(initial), order, transition)
        self.mj_steps += sum(rows)
        return out

    def _on_workers(self, n: int, order: Sequence[int] | None,
                    transition: Callable[[int, int], Any]) -> list[Any]:
        """``transition(worker, i)`` of each ``i`` in ``order``, on the worker threads."""
        order = list(range(n)) if order is None else [operator.index(i) for i in order]
        if sorted(order) != list(range(n)):
            raise ValueError(f"order must be a permutation of range({n}), got {order}")
        out: list[Any] = [None] * n
        # each worker takes the next transition when it is free (``next`` of a list's
        # iterator is atomic under the GIL, which this assumes): transitions differ in
        # length tenfold (a fall at 20 rows, an arrival at 150), and a fixed share would
        # leave one thread idle while the other runs
        queue = iter(order)

        def work(worker: int) -> None:
            while (i := next(queue, None)) is not None:
                out[i] = transition(worker, i)

        workers = min(n, len(self.datas))
        if workers <= 1:
            work(0)
        else:
            list(self._pool.map(work, range(workers)))
        return out

    def _transition(self, worker: int, initial: np.ndarray, control: np.ndarray, first: int,
                    total: int, next_check: Callable[[int], int],
                    done: Callable[[np.ndarray, np.ndarray], bool]
                    ) -> tuple[np.ndarray, np.ndarray]:
        """One transition on ``worker``'s data, in chunks (``staged``)."""
        model, data, roll = self.model, self.datas[worker], self._rollouts[worker]
        states = np.empty((total, self.nstate))
        sensordata = np.empty((total, model.nsensordata))
        state = np.asarray(initial, dtype=np.float64)[None]
        warmstart = np.zeros((1, model.nv))
        k = 0
        while k < total:
            stop = min(next_check(k), first if k < first else total)
            if stop <= k:
                raise ValueError(f"next_check gave {stop} rows after {k}: it must move on")
            roll.rollout([model], [data], state, control[None, k:stop], skip_checks=True,
                         nstep=stop - k, initial_warmstart=warmstart,
                         state=states[None, k:stop], sensordata=sensordata[None, k:stop])
            k = stop
            if done(states[:k], sensordata[:k]):
                break
            state = states[None, k - 1]
            # the second stage starts without the warm start (``staged``)
            warmstart = np.zeros((1, model.nv)) if k == first else data.qacc_warmstart[None]
        return states[:k], sensordata[:k]

    def verdict(self, arrived: np.ndarray, healthy: np.ndarray,
                is_saturated: Callable[[int], bool]) -> tuple[int, LowerAgentReason]:
        """The row a transition ends at and the lower agents' answer (module docstring).

        Args:
            arrived: ``(k,)`` rows at which the robot's arrival rule holds (healthy ones).
            healthy: ``(k,)`` from ``healthy_rows``.
            is_saturated: ``is_saturated(row)``: a servo at its force limit at that row.
        """
        arrived = arrived & healthy
        if arrived.any():
            return int(np.argmax(arrived)), LowerAgentReason.REACHED
        if not healthy.all():
            with self._lock:  # ``compiled`` asks for verdicts on the worker threads
                self.failures += 1
            return max(int(np.argmin(healthy)) - 1, 0), LowerAgentReason.DIVERGED
        end = arrived.shape[0] - 1
        reason = LowerAgentReason.SATURATED if is_saturated(end) else LowerAgentReason.TIMEOUT
        return end, reason
