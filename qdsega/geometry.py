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


@njit(cache=True)
def convex_hull(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Indices of the convex hull's vertices, counter-clockwise (Andrew's monotone chain).

    Collinear points on an edge are left out; fewer than 3 indices means a degenerate hull.
    """
    n = xs.shape[0]
    order = np.arange(n)
    # lexicographic order on (x, y) by insertion sort: n is small (feet of one robot)
    for i in range(1, n):
        j = i
        while j > 0:
            a = order[j - 1]
            b = order[j]
            if xs[a] > xs[b] or (xs[a] == xs[b] and ys[a] > ys[b]):
                order[j - 1] = b
                order[j] = a
                j -= 1
            else:
                break
    hull = np.empty(2 * n + 1, dtype=np.int64)
    k = 0
    for idx in range(n):  # lower hull
        i = order[idx]
        while k >= 2 and _orient(xs[hull[k - 2]], ys[hull[k - 2]], xs[hull[k - 1]],
                                 ys[hull[k - 1]], xs[i], ys[i]) <= 0.0:
            k -= 1
        hull[k] = i
        k += 1
    lower = k + 1
    for idx in range(n - 2, -1, -1):  # upper hull
        i = order[idx]
        while k >= lower and _orient(xs[hull[k - 2]], ys[hull[k - 2]], xs[hull[k - 1]],
                                     ys[hull[k - 1]], xs[i], ys[i]) <= 0.0:
            k -= 1
        hull[k] = i
        k += 1
    if n == 1:
        return hull[:1]
    return hull[: k - 1]


@njit(cache=True)
def inside_convex_hull(xs: np.ndarray, ys: np.ndarray, px: float, py: float,
                       margin: float) -> bool:
    """Whether p lies inside the convex hull of the points, at least ``margin`` from its edges.

    A hull of fewer than 3 vertices (no point, one, two, or all collinear) holds nothing.
    """
    if xs.shape[0] < 3:
        return False
    hull = convex_hull(xs, ys)
    m = hull.shape[0]
    if m < 3:
        return False
    for e in range(m):
        a = hull[e]
        b = hull[(e + 1) % m]
        ex = xs[b] - xs[a]
        ey = ys[b] - ys[a]
        length = np.sqrt(ex * ex + ey * ey)
        # signed distance of p to the edge's line, positive inside (counter-clockwise hull)
        if (ex * (py - ys[a]) - ey * (px - xs[a])) / length <= margin:
            return False
    return True


@njit(cache=True)
def hull_margin(xs: np.ndarray, ys: np.ndarray, px: float, py: float) -> float:
    """Signed distance of p to the boundary of the points' convex hull: > 0 inside (the
    largest ``margin`` at which ``inside_convex_hull`` still holds), <= 0 outside or on a
    degenerate hull (fewer than 3 vertices: minus the distance to its points and segment)."""
    n = xs.shape[0]
    if n == 0:
        return -np.inf
    hull = convex_hull(xs, ys)
    m = hull.shape[0]
    if m < 3:
        best = np.inf
        for i in range(m):
            a = hull[i]
            b = hull[(i + 1) % m]
            best = min(best, point_segment_distance(px, py, xs[a], ys[a], xs[b], ys[b]))
        return -best
    inside = np.inf
    outside = np.inf
    is_inside = True
    for e in range(m):
        a = hull[e]
        b = hull[(e + 1) % m]
        ex = xs[b] - xs[a]
        ey = ys[b] - ys[a]
        signed = (ex * (py - ys[a]) - ey * (px - xs[a])) / np.sqrt(ex * ex + ey * ey)
        if signed <= 0.0:
            is_inside = False
        inside = min(inside, signed)
        outside = min(outside, point_segment_distance(px, py, xs[a], ys[a], xs[b], ys[b]))
    return inside if is_inside else -outside
