"""Tumbling from the real physics: the support polygon rule, compiled (run every 4 ms).

The support polygon is the convex hull of the feet whose floor contacts carry at least
``load_threshold_n`` of normal force (MuJoCo touch sensors, which sum ``mj_contactForce``
over a foot's contacts; a sphere foot on the flat floor touches it right below its
centre), and the centre of mass is the whole robot's (subtree COM of the torso) projected
on the floor. The robot tumbles when the COM is outside that polygon (``support_margin``)
for ``tumble_persist_s`` net of the time it is back inside since (a leaky count: each
physics step outside adds one, each inside takes one back, never below zero), when the
torso tilts past ``max_tilt_deg``, or when the torso touches the floor.

Why a persistence time: a foot that carries 1-2 N flickers on and off by fractions of a
millimetre while the body does not tilt at all (PROTOTYPE-NOTES), and a real fall lasts.
Why leaky: with a count that any inside step restarts, learned gaits stood a third of a
step's time on two feet with the COM outside, reset by a third foot tapping the floor
(31-37 steps outside of ~100; the minimal model's optimal gaits at most 15, README).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from qdsega.geometry import inside_convex_hull

#: which rule saw the tumble (``support_check``'s second answer)
NO_TUMBLE, TORSO_CONTACT, TILT, COM_OUTSIDE = 0, 1, 2, 3
TUMBLE_KINDS = ("none", "torso_contact", "tilt", "com_outside")


@njit(cache=True)
def support_check(sensordata, force_adr, pos_adr, com_adr, torso_adr, up_adr, f_min, margin,
                  persist, cos_tilt):
    """First physics step (row of ``sensordata``) at which the robot tumbles and the rule
    that saw it: ``(row, kind)``, or ``(-1, NO_TUMBLE)``.

    ``persist`` is in physics steps: the robot tumbles when its rows outside the polygon,
    less its rows inside since, reach it.
    """
    row, kind, _ = support_scan(sensordata, 0, 0, force_adr, pos_adr, com_adr, torso_adr,
                                up_adr, f_min, margin, persist, cos_tilt)
    return row, kind


@njit(cache=True)
def support_scan(sensordata, start, outside, force_adr, pos_adr, com_adr, torso_adr, up_adr,
                 f_min, margin, persist, cos_tilt):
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
            if row[force_adr[f]] >= f_min:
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
