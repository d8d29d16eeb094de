"""Compiled planar geometry shared by the tasks (distances, intersections)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def point_segment_distance(px: float, py: float, ax: float, ay: float, bx: float,
                           by: float) -> float:
    """Euclidean distance from point p to the segment [a, b]."""
    dx = bx - ax
    dy = by - ay
    length2 = dx * dx + dy * dy
    t = 0.0
    if length2 > 0.0:
        t = ((px - ax) * dx + (py - ay) * dy) / length2
        t = min(1.0, max(0.0, t))
    cx = ax + t * dx - px
    cy = ay + t * dy - py
    return np.sqrt(cx * cx + cy * cy)


@njit(cache=True)
def _orient(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True)
def segments_intersect(ax: float, ay: float, bx: float, by: float, cx: float, cy: float,
                       dx: float, dy: float) -> bool:
    """Whether the closed segments [a, b] and [c, d] share a point."""
    d1 = _orient(cx, cy, dx, dy, ax, ay)
    d2 = _orient(cx, cy, dx, dy, bx, by)
    d3 = _orient(ax, ay, bx, by, cx, cy)
    d4 = _orient(ax, ay, bx, by, dx, dy)
    if ((d1 > 0 and d2 < 0) or (d1 < 0 and d2 > 0)) and ((d3 > 0 and d4 < 0) or
                                                        (d3 < 0 and d4 > 0)):
        return True
    # collinear or touching cases: an end point lies on the other segment
    eps = 1e-12
    return (point_segment_distance(ax, ay, cx, cy, dx, dy) <= eps
            or point_segment_distance(bx, by, cx, cy, dx, dy) <= eps
            or point_segment_distance(cx, cy, ax, ay, bx, by) <= eps
            or point_segment_distance(dx, dy, ax, ay, bx, by) <= eps)


@njit(cache=True)
def segment_segment_distance(ax: float, ay: float, bx: float, by: float, cx: float,
                             cy: float, dx: float, dy: float) -> float:
    """Euclidean distance between the segments [a, b] and [c, d] (0 if they meet)."""
    if segments_intersect(ax, ay, bx, by, cx, cy, dx, dy):
        return 0.0
    return min(point_segment_distance(ax, ay, cx, cy, dx, dy),
               point_segment_distance(bx, by, cx, cy, dx, dy),
               point_segment_distance(cx, cy, ax, ay, bx, by),
               point_segment_distance(dx, dy, ax, ay, bx, by))
