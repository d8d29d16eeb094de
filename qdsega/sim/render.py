"""Headless offscreen rendering and video (never needs a display).

Frames come from ``mujoco.Renderer``: measured on this project's models and cameras at
640 x 480 on EGL (llvmpipe, 2 cores) it gives the same pixels as the hand-written
MjrContext renderer it replaced, at the same speed. Its OpenGL backend is chosen once, from
``MUJOCO_GL``, when mujoco is first imported; ``import qdsega`` sets ``MUJOCO_GL=egl``
unless it is set (``osmesa`` is the choice where EGL is missing), so the default never
needs a display. GLFW, which does, is refused here with a message saying how to fix it.

Videos are written with mediapy through the ffmpeg that the ``imageio-ffmpeg`` package
ships, so a fresh install needs no system ffmpeg. The models turn shadows off (about 4x
faster on a CPU renderer).
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np

HEADLESS = ("egl", "osmesa")


def _backend() -> str:
    """The headless backend mujoco's renderer was set up with at import.

    Raises:
      RuntimeError: mujoco was imported without a headless ``MUJOCO_GL`` (its renderer
        would open a GLFW window, which needs a display), or the backend cannot load.
    """
    context = getattr(mujoco, "GLContext", None)
    module = getattr(context, "__module__", "") or ""
    for name in HEADLESS:
        if module.startswith(f"mujoco.{name}"):
            return name
    if module.startswith("mujoco.glfw"):
        raise RuntimeError("mujoco was imported without MUJOCO_GL (or with glfw), and its "
                           "renderer would need a display: set MUJOCO_GL=egl (or osmesa) before "
                           "mujoco is imported, in the environment or by importing qdsega first")
    raise RuntimeError(f"mujoco's OpenGL backend did not load (MUJOCO_GL="
                       f"{os.environ.get('MUJOCO_GL', '')!r}): install EGL (libegl1) or OSMesa "
                       "(libosmesa6, with MUJOCO_GL=osmesa)")


class OffscreenRenderer:
    """Renders RGB frames of a model from a named camera into numpy arrays.

    Raises:
      ValueError: ``width`` x ``height`` exceeds the model's offscreen buffer
        (``<global offwidth offheight>``), or the model has no such ``camera``.
      RuntimeError: no headless OpenGL backend (see ``_backend``).
    """

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480,
                 camera: str = "top") -> None:
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(f"{width}x{height} exceeds the model's offscreen buffer "
                             f"({model.vis.global_.offwidth}x{model.vis.global_.offheight})")
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise ValueError(f"the model has no camera {camera!r}")
        self.backend = _backend()
        self.model = model
        self.width, self.height = width, height
        self.camera = camera
        self._renderer: mujoco.Renderer | None = mujoco.Renderer(model, height, width)

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """One ``(height, width, 3)`` uint8 frame of ``data`` (kinematics must be current).

        Raises:
          RuntimeError: after ``close``.
        """
        if self._renderer is None:
            raise RuntimeError("render after close")
        self._renderer.update_scene(data, camera=self.camera)
        return self._renderer.render()

    def close(self) -> None:
        """Free the OpenGL context; a second call does nothing."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def ffmpeg() -> str:
    """The ffmpeg binary shipped by imageio-ffmpeg, set for mediapy."""
    import imageio_ffmpeg
    import mediapy

    exe = imageio_ffmpeg.get_ffmpeg_exe()
    mediapy.set_ffmpeg(exe)
    return exe


def write_video(path: Path, frames: list[np.ndarray], fps: float) -> Path:
    """An H.264 MP4 of ``frames`` (each ``(height, width, 3)`` uint8), written to a
    temporary name and renamed when complete."""
    import mediapy

    ffmpeg()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".part" + path.suffix)
    mediapy.write_video(tmp, np.asarray(frames), fps=fps)
    os.replace(tmp, path)
    return path


def read_video(path: Path) -> np.ndarray:
    """The frames of a video, ``(n_frames, height, width, 3)`` uint8."""
    import mediapy

    ffmpeg()
    return np.asarray(mediapy.read_video(path))
