"""The arm's geometry and its continuous contact test, shared by both backends (3.1.2).

The obstacle moves on its orbit *during* a move. Touching is tested continuously over the
motion by conservative advancement: at time t with clearance c_k(t) of link k (distance
from the obstacle's centre to the link, minus both radii), link k cannot touch before
``t + c_k(t) / v_k``, where ``v_k`` bounds how fast that clearance can shrink:

    v_k = l * sum_{j <= k, j moving} rate_j (k - j + 1)  +  |Omega| * R

(a point p on link k moves at most ``sum_j rate_j |p - joint_j|`` over the joints j <= k
still turning, and ``|p - joint_j| <= (k - j + 1) l``; the obstacle's centre moves at
``|Omega| R``; a joint that has arrived stays put). The next test time is
``t + min_k c_k(t) / v_k``: advancing by that bound can never step over a contact (no
tunnelling), whatever the speeds; the test stops at a clearance of ``touch_tolerance``.

One motion, both backends (``sweep``): each joint turns from ``q0`` toward ``q1`` at its
own constant rate and stops there. The minimal model's stepping motors are one such
motion (every rate the motors' common speed); the physics backend's stored servo
trajectory is a chain of them, one per pair of samples (rates ``|q1 - q0| / span``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from qdsega.geometry import point_segment_distance, segment_segment_distance

#: conservative-advancement iterations after which a motion counts as touching
MAX_ADVANCE = 200_000
MET_NOTHING, MET_OBSTACLE, MET_GOAL = 0, 1, 2  # what a sweep met first


class ArmParams(NamedTuple):
    """The arm task's numbers the compiled kernels read (from ``ArmConfig``)."""

    link_length: float
    link_radius: float
    obstacle_radius: float
    orbit_x: float
    orbit_y: float
    orbit_radius: float
    obstacle_speed: float  # signed angular speed on the orbit [rad/s]
    joint_speed: float  # the stepping motors' common speed [rad/s]
    settle_time: float  # [s] at rest at the target before a step ends
    goal_x: float
    goal_y: float
    goal_radius: float
    goal_along_motion: bool  # goal_test == "motion"
    n_exterior: int
    goal_reward: float
    collision_penalty: float
    lower_agent_penalty: float
    joint_limit: float  # [rad]
    touch_tolerance: float


@njit(cache=True)
def joint_positions(angles: np.ndarray, link_length: float) -> np.ndarray:
    """``(n + 1, 2)`` positions of the base, the joints and the tip; angles are relative."""
    n = angles.shape[0]
    out = np.zeros((n + 1, 2))
    heading = 0.0
    for k in range(n):
        heading += angles[k]
        out[k + 1, 0] = out[k, 0] + link_length * np.cos(heading)
        out[k + 1, 1] = out[k, 1] + link_length * np.sin(heading)
    return out


@njit(cache=True)
def self_clearance(angles: np.ndarray, link_length: float) -> float:
    """Smallest distance between two non-adjacent links (0 if the arm crosses itself)."""
    pts = joint_positions(angles, link_length)
    n = angles.shape[0]
    best = np.inf
    for i in range(n):
        for j in range(i + 2, n):
            d = segment_segment_distance(pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1],
                                         pts[j, 0], pts[j, 1], pts[j + 1, 0], pts[j + 1, 1])
            best = min(best, d)
    return best


@njit(cache=True)
def obstacle_clearance(angles: np.ndarray, link_length: float, link_radius: float,
                       obs_radius: float, ox: float, oy: float) -> float:
    """Distance from the obstacle's surface to the nearest link surface (< 0: overlap)."""
    heading = 0.0
    x = 0.0
    y = 0.0
    best = np.inf
    for k in range(angles.shape[0]):
        heading += angles[k]
        nx = x + link_length * np.cos(heading)
        ny = y + link_length * np.sin(heading)
        best = min(best, point_segment_distance(ox, oy, x, y, nx, ny))
        x = nx
        y = ny
    return best - link_radius - obs_radius


@njit(cache=True)
def pose_at(q0: np.ndarray, q1: np.ndarray, rates: np.ndarray, t: float,
            out: np.ndarray) -> None:
    """Joint angles ``t`` into the motion q0 -> q1: each turns at its rate, stops at q1."""
    for k in range(q0.shape[0]):
        travel = rates[k] * t
        d = q1[k] - q0[k]
        if abs(d) <= travel:
            out[k] = q1[k]
        else:
            out[k] = q0[k] + travel if d > 0 else q0[k] - travel


@njit(cache=True)
def _clearance_and_bound(q1, angles, rates, rate_max, prm, ox, oy):
    """Clearance to the obstacle and the largest safe advance from this pose (module doc).

    The joints' rates enter as ``rate_max * w_j`` with ``w_j = rate_j / rate_max``: for
    stepping motors every w_j is 1 and the bound is ``rate_max * l * A_k`` with the
    integer ``A_k = sum_{j <= k moving} (k - j + 1)``. Returns (clearance, dt, tip x,
    tip y, bound on the tip's speed).
    """
    link = prm.link_length
    v_obs = abs(prm.obstacle_speed) * prm.orbit_radius
    contact_distance = prm.link_radius + prm.obstacle_radius
    heading = 0.0
    x = 0.0
    y = 0.0
    moving = 0.0  # sum of w_j over the moving joints j <= k
    a_k = 0.0
    clearance = np.inf
    dt = np.inf
    for k in range(angles.shape[0]):
        if angles[k] != q1[k]:
            moving += rates[k] / rate_max
        a_k += moving
        heading += angles[k]
        nx = x + link * np.cos(heading)
        ny = y + link * np.sin(heading)
        c = point_segment_distance(ox, oy, x, y, nx, ny) - contact_distance
        clearance = min(clearance, c)
        dt = min(dt, c / (rate_max * link * a_k + v_obs))
        x = nx
        y = ny
    return clearance, dt, x, y, rate_max * link * a_k


@njit(cache=True)
def sweep(q0, q1, rates, t0, t1, phase0, prm, goal_along, goal_at_end):
    """What the motion q0 -> q1 over [t0, t1] meets first, the obstacle starting at
    ``phase0`` at time 0: (MET_NOTHING, t1), (MET_OBSTACLE, t) or (MET_GOAL, t).

    The goal counts at any moment with ``goal_along``, where the motion ends with
    ``goal_at_end``.
    """
    n = q0.shape[0]
    rate_max = 0.0
    for k in range(n):
        rate_max = max(rate_max, rates[k])
    if rate_max == 0.0:
        rate_max = 1.0  # nothing moves: every w_j is 0
    angles = np.empty(n)
    t = t0
    for _ in range(MAX_ADVANCE):
        pose_at(q0, q1, rates, t - t0, angles)
        phase = phase0 + prm.obstacle_speed * t
        ox = prm.orbit_x + prm.orbit_radius * np.cos(phase)
        oy = prm.orbit_y + prm.orbit_radius * np.sin(phase)
        c, dt, tx, ty, tip_speed = _clearance_and_bound(q1, angles, rates, rate_max, prm,
                                                        ox, oy)
        if c <= prm.touch_tolerance:
            return MET_OBSTACLE, t
        g = math.hypot(tx - prm.goal_x, ty - prm.goal_y) - prm.goal_radius
        if g < 0.0 and (goal_along or (goal_at_end and t >= t1)):
            return MET_GOAL, t
        if t >= t1:
            return MET_NOTHING, t
        if goal_along and tip_speed > 0.0:
            dt = min(dt, max(g, prm.touch_tolerance) / tip_speed)
        t = min(t + dt, t1)
    return MET_OBSTACLE, t
