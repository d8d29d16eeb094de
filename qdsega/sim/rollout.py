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
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
from mujoco import rollout

from qdsega.layered import LowerAgentReason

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
               done: Callable[[int, np.ndarray, np.ndarray], bool]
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
        Returns:
            Per transition, ``(states (k_i, nstate), sensordata (k_i, nsensordata))``,
            ``k_i`` the rows up to the chunk at which it was done, or to its timeout.
        """
        n = len(initial)
        out: list[tuple[np.ndarray, np.ndarray]] = [None] * n  # type: ignore[list-item]
        steps = np.zeros(n, dtype=np.int64)

        def work(worker: int) -> None:
            for i in range(worker, n, len(self.datas)):
                out[i] = self._transition(worker, initial[i], control[i], int(first_steps[i]),
                                          int(total_steps[i]), lambda st, sd, i=i: done(i, st, sd))
                steps[i] = len(out[i][0])

        workers = min(n, len(self.datas))
        if workers <= 1:
            work(0)
        else:
            list(self._pool.map(work, range(workers)))
        self.mj_steps += int(steps.sum())
        return out

    def _transition(self, worker: int, initial: np.ndarray, control: np.ndarray, first: int,
                    total: int, done: Callable[[np.ndarray, np.ndarray], bool]
                    ) -> tuple[np.ndarray, np.ndarray]:
        """One transition on ``worker``'s data, in chunks (``staged``)."""
        model, data, roll = self.model, self.datas[worker], self._rollouts[worker]
        states = np.empty((total, self.nstate))
        sensordata = np.empty((total, model.nsensordata))
        state = np.asarray(initial, dtype=np.float64)[None]
        warmstart = np.zeros((1, model.nv))
        k = 0
        while k < total:
            stop = min(k + self.chunk_steps, first if k < first else total)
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
            self.failures += 1
            return max(int(np.argmin(healthy)) - 1, 0), LowerAgentReason.DIVERGED
        end = arrived.shape[0] - 1
        reason = LowerAgentReason.SATURATED if is_saturated(end) else LowerAgentReason.TIMEOUT
        return end, reason
