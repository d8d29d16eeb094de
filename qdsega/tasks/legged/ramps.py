"""The legged lower agents' setpoint ramps, kept: every step's servos follow cosine ramps
(``qdsega.tasks.legged.sequencing``), a run asks for a handful of distinct (start, duration)
ramps thousands of times, and computing them was a fifth of a step's time (issue 15). So
each distinct ramp is computed once, as a column of one matrix, and a step's setpoints are
filled from its columns by one compiled loop, bit for bit what ``cosine_ramp`` gives.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def cosine_ramp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray, start: np.ndarray,
                duration: float | np.ndarray) -> np.ndarray:
    """Setpoints ``(len(t), n)`` moving from q0 to q1 over [start, start + duration]."""
    tau = np.clip((np.asarray(t)[:, None] - start[None, :]) / duration, 0.0, 1.0)
    return q0 + (q1 - q0) * 0.5 * (1.0 - np.cos(np.pi * tau))


@njit(cache=True)
def fill_setpoints(ramps, swing_cols, lift_cols, s0, s1, l0, l1, ctrl_swing, ctrl_lift, out):
    """``out[k, ctrl_swing[j]] = s0 + (s1 - s0) * 0.5 * ramps[k, swing_cols[j]]`` for every
    row ``k`` of ``out`` and working leg ``j``, and likewise the lift: ``cosine_ramp``'s
    arithmetic in its order, so the setpoints are numpy's bit for bit (tested), without
    numpy's temporaries (a step's setpoints cost 55-90 us in numpy, most of the Python
    around a step's simulation; issue 15)."""
    for k in range(out.shape[0]):
        row = ramps[k]
        for j in range(s0.shape[0]):
            out[k, ctrl_swing[j]] = s0[j] + (s1[j] - s0[j]) * 0.5 * row[swing_cols[j]]
            out[k, ctrl_lift[j]] = l0[j] + (l1[j] - l0[j]) * 0.5 * row[lift_cols[j]]


class KeptRamps:
    """``1 - cos(pi tau)`` of ``cosine_ramp`` for each (start, duration) asked for so far,
    a column each of ``matrix`` ``(rows, n_kept)``, rows every ``dt`` from 0."""

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.index: dict[tuple[float, float], int] = {}  # the column of each (start, duration)
        self.matrix = np.zeros((0, 0))

    def columns(self, start: np.ndarray, duration: np.ndarray, n_steps: int) -> np.ndarray:
        """The columns of ``matrix`` (then at least ``n_steps`` rows) that hold the ramps of
        each (start, duration), adding the missing ones."""
        index = self.index
        keys = list(zip(start.tolist(), duration.tolist(), strict=True))
        if any(k not in index for k in keys) or n_steps > self.matrix.shape[0]:
            for k in keys:
                index.setdefault(k, len(index))
            kept = self.matrix.shape[0]
            rows = kept if n_steps <= kept else max(n_steps, 2 * kept)  # doubles if too short
            times = np.arange(rows) * self.dt
            starts, durations = (np.array(v) for v in zip(*index, strict=True))
            self.matrix = cosine_ramp(np.zeros(len(index)), np.full(len(index), 2.0),
                                      times, starts, durations[None, :])
        return np.array([index[k] for k in keys], dtype=np.int64)
