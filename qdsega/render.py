"""Headless offscreen rendering and video (never needs a display).

The OpenGL context is EGL by default (``MUJOCO_GL`` may name ``egl`` or ``osmesa``), with
OSMesa as the fallback when EGL cannot start; GLFW (which needs a display) is never used.
Videos are written with mediapy through the ffmpeg that the ``imageio-ffmpeg`` package
ships, so a fresh install needs no system ffmpeg. Visual quality is chosen for speed:
the models turn shadows off (about 4x faster on a CPU renderer).
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np


def _context(width: int, height: int):
    wanted = os.environ.get("MUJOCO_GL", "egl").lower()
    errors = []
    for name in dict.fromkeys([wanted, "egl", "osmesa"]):
        try:
            if name == "egl":
                os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
                from mujoco.egl import GLContext
            elif name == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
                from mujoco.osmesa import GLContext
            else:
                continue  # glfw needs a display: never
            ctx = GLContext(width, height)
            ctx.make_current()
            return ctx, name
        except Exception as err:  # noqa: BLE001 - try the next backend, report all
            errors.append(f"{name}: {err}")
    raise RuntimeError("no headless OpenGL context (" + "; ".join(errors) + "): install EGL "
                       "(libegl1) or OSMesa (libosmesa6)")


class OffscreenRenderer:
    """Renders RGB frames of a model from a named camera into numpy arrays."""

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480,
                 camera: str = "top") -> None:
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(f"{width}x{height} exceeds the model's offscreen buffer "
                             f"({model.vis.global_.offwidth}x{model.vis.global_.offheight})")
        self.model = model
        self.width, self.height = width, height
        self.context, self.backend = _context(width, height)
        self.scene = mujoco.MjvScene(model, maxgeom=1000)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.camera.fixedcamid = model.camera(camera).id
        self.option = mujoco.MjvOption()
        self.mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.mjr)
        self.viewport = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.zeros((height, width, 3), dtype=np.uint8)

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """One ``(height, width, 3)`` uint8 frame of ``data`` (kinematics must be current)."""
        self.context.make_current()
        mujoco.mjv_updateScene(self.model, data, self.option, None, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        mujoco.mjr_render(self.viewport, self.scene, self.mjr)
        mujoco.mjr_readPixels(self._pixels, None, self.viewport, self.mjr)
        return np.flipud(self._pixels).copy()

    def close(self) -> None:
        if self.context is not None:
            self.mjr.free()
            self.context.free()
            self.context = None


def ffmpeg() -> str:
    """The ffmpeg binary shipped by imageio-ffmpeg, set for mediapy."""
    import imageio_ffmpeg
    import mediapy

    exe = imageio_ffmpeg.get_ffmpeg_exe()
    mediapy.set_ffmpeg(exe)
    return exe


def write_video(path: Path, frames: list[np.ndarray], fps: float) -> Path:
    """An H.264 MP4 of the frames, written to a temporary name and renamed when complete."""
    import mediapy

    ffmpeg()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".part" + path.suffix)
    mediapy.write_video(tmp, np.asarray(frames), fps=fps)
    os.replace(tmp, path)
    return path


def read_video(path: Path) -> np.ndarray:
    import mediapy

    ffmpeg()
    return np.asarray(mediapy.read_video(path))
