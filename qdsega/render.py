"""Moved to ``qdsega.sim.render``; this name stays until its importers have moved."""

from qdsega.sim.render import OffscreenRenderer, ffmpeg, read_video, write_video

__all__ = ["OffscreenRenderer", "ffmpeg", "read_video", "write_video"]
