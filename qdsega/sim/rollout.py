"""Batched MuJoCo rollouts in two stages, their health check and the lower agents' verdict.

Both robots simulate a transition the same way: setpoint ramps (the robot's lower-agent
schedule) drive MuJoCo position servos from a start state; the transition has *arrived*
when the robot's own arrival rule first holds after the ramps, and otherwise, at the
timeout, the lower agents return the penalty with a reason. This module is that machinery,
written once:

* ``BatchRollout.staged`` runs many transitions in ``mujoco.rollout`` (native threads):
  every one until its own first horizon (its ramps plus a short settling time), then only
  those that have not arrived by then, from where they are, to their own timeout. Each
  transition's horizons are its own, so its result never depends on the batch it is in.
* ``healthy_rows``: the physics of a row is healthy while the state is finite and time
  goes forward. MuJoCo resets the state on a bad acceleration (with a warning), which is
  seen as time going back; ``mujoco.rollout`` resets the warning counters, so the states
  are the only witness.
* ``BatchRollout.verdict``: REACHED at the first arrived row; else DIVERGED if the physics
  failed; else SATURATED if a servo sits at its force limit at the timeout, else TIMEOUT.
"""

from __future__ import annotations

from collections.abc import Callable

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

    def __init__(self, model: mujoco.MjModel, *, nthread: int) -> None:
        if nthread < 1:
            raise ValueError(f"nthread must be >= 1, got {nthread}")
        self.model = model
        self.datas = [mujoco.MjData(model) for _ in range(nthread)]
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
               total_steps: np.ndarray, arrived: Callable[[int, np.ndarray], bool]
               ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Each transition's states and sensor rows, in two stages (module docstring).

        Args:
            initial: ``(n, nstate)`` start states.
            control: ``(n, max(total_steps), nu)`` setpoints of every transition.
            first_steps: ``(n,)`` physics steps of the first stage of each transition.
            total_steps: ``(n,)`` physics steps to its timeout.
            arrived: ``arrived(i, states)``: whether transition ``i`` has arrived within
                its first-stage ``states``; those that have not get the second stage.
        Returns:
            Per transition, ``(states (k_i, nstate), sensordata (k_i, nsensordata))`` with
            ``k_i`` its first-stage steps, plus its second stage's if it had one.
        """
        n_total = control.shape[1]
        state, sensordata = self.run(np.asarray(initial), control[:, :int(first_steps.max())])
        out = [(state[i, :first_steps[i]], sensordata[i, :first_steps[i]])
               for i in range(len(initial))]
        late = [i for i in range(len(initial))
                if total_steps[i] > first_steps[i] and not arrived(i, out[i][0])]
        if not late:
            return out
        steps = int(max(total_steps[i] - first_steps[i] for i in late))
        tail_control = np.stack([
            np.pad(control[i, first_steps[i]:first_steps[i] + steps],
                   ((0, max(first_steps[i] + steps - n_total, 0)), (0, 0)), mode="edge")
            for i in late])
        st2, sd2 = self.run(np.stack([out[i][0][-1] for i in late]), tail_control)
        for k, i in enumerate(late):
            n = total_steps[i] - first_steps[i]
            out[i] = (np.concatenate([out[i][0], st2[k, :n]]),
                      np.concatenate([out[i][1], sd2[k, :n]]))
        return out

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
