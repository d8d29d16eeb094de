"""Offscreen rendering never needs a display, and says how to fix it when it cannot start."""

from __future__ import annotations

import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from qdsega.sim.models import compile_mjcf, load_mjcf
from qdsega.sim.render import OffscreenRenderer

FRAME = """
import {first}
from qdsega.sim.models import compile_mjcf, load_mjcf
from qdsega.sim.render import OffscreenRenderer
m = compile_mjcf(load_mjcf("legged12"))
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = OffscreenRenderer(m, 160, 120, camera="track")
print(r.backend, float(r.render(d).std()))
"""


def _without_display() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY",
                                                             "PYOPENGL_PLATFORM")}


def test_a_fresh_process_renders_headless_by_default(tmp_path):
    # nothing set: importing qdsega before mujoco chooses EGL
    done = subprocess.run([sys.executable, "-c", FRAME.format(first="qdsega, mujoco")],
                          env=_without_display(), cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    backend, std = done.stdout.split()
    assert backend == "egl" and float(std) > 5  # the robot on the floor, not a blank frame


def test_mujoco_imported_for_a_display_is_refused_with_the_fix(tmp_path):
    done = subprocess.run([sys.executable, "-c", FRAME.format(first="mujoco")],
                          env=_without_display(), cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode != 0 and "MUJOCO_GL=egl" in done.stderr.splitlines()[-1]


def test_bad_sizes_cameras_and_use_after_close():
    m = compile_mjcf(load_mjcf("arm10"))
    with pytest.raises(ValueError, match="offscreen buffer"):
        OffscreenRenderer(m, 4000, 480)
    with pytest.raises(ValueError, match="track"):
        OffscreenRenderer(m, camera="track")
    r = OffscreenRenderer(m, 64, 48)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    frame = r.render(d)
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    r.close()
    r.close()  # twice is harmless
    with pytest.raises(RuntimeError, match="close"):
        r.render(d)
