"""Compiled loops that step MuJoCo themselves: ``step_row`` calls ``mj_step`` and
``mj_getState`` in MuJoCo's own library from numba, one row of a transition as
``mujoco.rollout`` makes it, so that a robot's loop can judge every row without the GIL
(``qdsega.sim.rollout.BatchRollout.compiled``)."""

from __future__ import annotations

import glob
import os
from typing import NamedTuple

import llvmlite.binding
import mujoco
import numpy as np
from numba import njit, types


def _mujoco_library() -> str | None:
    """MuJoCo's own library, the one beside (and called by) the Python bindings: the
    bindings' version first, then any."""
    folder = os.path.dirname(mujoco.__file__)
    version = mujoco.__version__
    for pattern in (f"libmujoco.so.{version}", f"libmujoco.{version}.dylib", "libmujoco.so*",
                    "libmujoco*.dylib", "mujoco.dll"):
        found = sorted(glob.glob(os.path.join(folder, pattern)))
        if found:
            return found[0]
    return None


def _load_mujoco_library() -> bool:
    """Make MuJoCo's library known to numba by symbol name (so that compiled loops that call
    it can be cached); False where it cannot be found or loaded."""
    library = _mujoco_library()
    if library is None:
        return False
    try:
        llvmlite.binding.load_library_permanently(library)
    except RuntimeError:
        return False
    return True


#: whether compiled loops can step MuJoCo (``step_row``; else a robot checks in Python).
#: ``mjModel*`` and ``mjData*`` are passed as addresses (``MjModel._address``), which the
#: x86-64 and AArch64 calling conventions pass like any 64-bit integer. A MuJoCo error
#: inside such a loop reaches MuJoCo's own handler (which ends the process), not
#: ``mujoco.FatalError`` as in ``mujoco.rollout``
CAN_STEP_COMPILED = _load_mujoco_library()
_mj_step = types.ExternalFunction("mj_step", types.void(types.uintp, types.uintp))
_mj_getState = types.ExternalFunction(
    "mj_getState", types.void(types.uintp, types.uintp, types.uintp, types.intc))


class RowStepper(NamedTuple):
    """One worker's ``MjData`` as a compiled loop steps it (``step_row``): the model's and
    the data's addresses and views of the data's arrays that the loop reads or writes."""

    model: int  # mjModel*
    data: int  # mjData*
    ctrl: np.ndarray  # (nu,) data.ctrl
    sensordata: np.ndarray  # (nsensordata,)
    warmstart: np.ndarray  # (nv,) data.qacc_warmstart
    warnings: np.ndarray  # (mjNWARNING,) data.warning.number
    spec: int  # the bits of STATE_SPEC, read at run time (not frozen into numba's cache)


@njit(nogil=True, cache=True)
def step_row(stepper, control_row, state_row, sensor_row):
    """One row of a transition as ``mujoco.rollout`` makes it: the setpoints
    ``control_row`` ``(nu,)``, ``mj_step``, the new FULLPHYSICS state into ``state_row`` and
    the sensors into ``sensor_row``. As in ``mujoco.rollout``, once MuJoCo has warned (a bad
    acceleration resets the state) the row is the current state again, unstepped, which
    ``arrival_scan`` sees as unhealthy (time does not go forward); returns False then.
    ``mujoco.rollout`` clears the warnings at each call, a loop of this at the start of a
    transition and at its second stage (``restart_stage``) only: a warning that does not
    reset the state (a full contact buffer) ends the transition here wherever it comes.

    ``state_row`` must be a C-contiguous float64 row of ``mj_stateSize(model, STATE_SPEC)``
    (MuJoCo writes it through its address), ``sensor_row`` ``(nsensordata,)``."""
    for w in stepper.warnings:
        if w != 0:
            _mj_getState(stepper.model, stepper.data, state_row.ctypes.data, stepper.spec)
            sensor_row[:] = stepper.sensordata
            return False
    stepper.ctrl[:] = control_row
    _mj_step(stepper.model, stepper.data)
    _mj_getState(stepper.model, stepper.data, state_row.ctypes.data, stepper.spec)
    sensor_row[:] = stepper.sensordata
    return True


@njit(nogil=True, cache=True)
def restart_stage(stepper):
    """The second stage of a transition (``BatchRollout.staged``): on from the last state
    without the solver's warm start, the warnings cleared, as a new rollout call starts."""
    stepper.warmstart[:] = 0.0
    stepper.warnings[:] = 0
