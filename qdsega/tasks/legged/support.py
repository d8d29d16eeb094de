"""Tumbling from the real physics: the support polygon rule, compiled (run every 4 ms).

The support polygon is the convex hull of the feet on the floor that the lower agents hold
down, and the centre of mass is the whole robot's (subtree COM of the torso) projected on
the floor. A foot is *held down* while its lift setpoint is below half the lift (the
simulator's ``held_up`` rows say which are not), and *on the floor* while its floor
contacts carry at least ``load_threshold_n`` of normal force (MuJoCo touch sensors, which
sum ``mj_contactForce`` over a foot's contacts; a sphere foot on the flat floor touches it
right below its centre) or its centre is no higher than ``touch_z`` (resting on it). The
robot tumbles when the COM is outside that polygon (``support_margin``) for
``tumble_persist_s`` net of the time it is back inside since (a leaky count: each physics
step outside adds one, each inside takes one back, never below zero), when a foot held up
carries load (the body fell onto a lifted foot), when the torso tilts past
``max_tilt_deg``, or when the torso touches the floor. A cached step is judged with the
stricter ``cached_tumble_persist_s`` and ``cached_max_tilt_deg`` (the simulator's ``rule``),
and ``cached_touch_clearance_m`` for the band (the same by default; a variant narrows it):
the hysteresis that keeps a verdict from hanging on the step's start state.

Why a persistence time: a foot's contact force flickers between 0 and 10 N from one 4 ms
step to the next while the body does not move (stick and slip of a driving foot), and a
real fall lasts. Why leaky: with a count that any inside step restarts, learned gaits stood
a third of a step's time on two feet with the COM outside, reset by a third foot tapping
the floor (31-37 steps outside of ~100; the minimal model's optimal gaits at most 15).
Why the feet held up and the height (issue 12): with load alone, a foot that the body
follows down as it lifts (the body rolling onto the lifted side) still counted as support,
and a flickering driver took a good stance out of the polygon for 7-9 of 12 rows: whether
a learned step fell then depended on where the previous step had left the robot (cached
11 rows, continuous 12), and learning lived on that edge. A lifted foot that carries the
body is a fall whatever the count.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from qdsega.geometry import inside_convex_hull

#: which rule saw the tumble (``support_check``'s second answer)
NO_TUMBLE, TORSO_CONTACT, TILT, COM_OUTSIDE, LIFTED_FOOT = 0, 1, 2, 3, 4
TUMBLE_KINDS = ("none", "torso_contact", "tilt", "com_outside", "lifted_foot")


@njit(cache=True)
def support_check(sensordata, held_up, force_adr, pos_adr, com_adr, torso_adr, up_adr, f_min,
                  touch_z, margin, persist, cos_tilt):
    """First physics step (row of ``sensordata``) at which the robot tumbles and the rule
    that saw it: ``(row, kind)``, or ``(-1, NO_TUMBLE)``.

    ``held_up`` ``(rows, n_feet)``: whether each foot is held up at each row. ``persist``
    is in physics steps: the robot tumbles when its rows outside the polygon, less its rows
    inside since, reach it.
    """
    row, kind, _ = support_scan(sensordata, held_up, 0, 0, force_adr, pos_adr, com_adr,
                                torso_adr, up_adr, f_min, touch_z, margin, persist, cos_tilt)
    return row, kind


@njit(cache=True)
def support_scan(sensordata, held_up, start, outside, force_adr, pos_adr, com_adr, torso_adr,
                 up_adr, f_min, touch_z, margin, persist, cos_tilt):
    """``support_check`` on the rows from ``start`` on, with ``outside`` the leaky count the
    rows before left: ``(row, kind, outside)``, the count at the end when no tumble. Scanning
    a trajectory piece by piece, each piece with the count the last one returned, gives the
    answer of one scan of the whole."""
    n_feet = force_adr.shape[0]
    xs = np.empty(n_feet)
    ys = np.empty(n_feet)
    for k in range(start, sensordata.shape[0]):
        row = sensordata[k]
        if row[torso_adr] > 0.0:
            return k, TORSO_CONTACT, outside
        if row[up_adr + 2] < cos_tilt:
            return k, TILT, outside
        m = 0
        for f in range(n_feet):
            loaded = row[force_adr[f]] >= f_min
            if held_up[k, f]:
                if loaded:
                    return k, LIFTED_FOOT, outside
            elif loaded or row[pos_adr[f] + 2] <= touch_z:
                xs[m] = row[pos_adr[f]]
                ys[m] = row[pos_adr[f] + 1]
                m += 1
        if inside_convex_hull(xs[:m], ys[:m], row[com_adr], row[com_adr + 1], margin):
            # leaky: a row inside takes back one row outside; a single inside row (a foot
            # flickering onto the floor) does not restart the count
            outside = max(outside - 1, 0)
        else:
            outside += 1
            if outside >= persist:
                return k, COM_OUTSIDE, outside
    return -1, NO_TUMBLE, outside
