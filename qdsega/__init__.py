"""QDSEGA: Q-learning with Dynamic Structuring of Exploration Space based on GA.

The robot-agnostic core (``config``, ``ga``, ``subset``, ``qlearning``, ``fitness``,
``layered``, ``upper_agent``, ``runner``) and the robots as tasks (``qdsega.tasks``).
"""

import os
import sys

from qdsega import numba_cache

__version__ = "0.1.0"

# mujoco chooses its renderer's OpenGL backend from MUJOCO_GL when it is first imported, and
# without it the renderer opens a GLFW window, which needs a display. Rendering here is always
# offscreen (qdsega.sim.render), so default to EGL before any module of this package imports
# mujoco. Linux only: elsewhere mujoco refuses "egl".
if sys.platform.startswith("linux"):
    os.environ.setdefault("MUJOCO_GL", "egl")

# numba's cache keyed on every source of the package, so that an edited callee in another
# file is never run from a stale cache (``qdsega.numba_cache``); before any module of this
# package compiles a function
numba_cache.isolate()
