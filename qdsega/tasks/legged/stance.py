"""Whether a body can stand at all, by the minimal model's support rule.

A body with broken legs can only walk if some stance of its working legs holds the centre
of gravity inside the support polygon (fewer than three non-collinear feet hold nothing);
otherwise every trial tumbles at its first step and a run learns nothing. Every stance is
tried: each working leg down, forward or back (a foot lifted only shrinks the polygon).
"""

from __future__ import annotations

import itertools

import numpy as np

from qdsega.tasks.legged.config import (
    BACK_DOWN,
    FORWARD_DOWN,
    N_LEGS,
    LeggedConfig,
    leg_side,
)


def check_can_stand(config: LeggedConfig, broken_legs: tuple[int, ...]) -> None:
    """Refuse a body that cannot stand in any stance, or has a side without a working leg.

    Raises:
        ValueError: naming the legs and why.
    """
    from qdsega.tasks.legged.minimal import support_stable

    named = ",".join(map(str, broken_legs))
    working = [leg for leg in range(1, N_LEGS + 1) if leg not in broken_legs]
    for side in ("left", "right"):
        if not any(leg_side(leg) == side for leg in working):
            raise ValueError(f"--broken-legs {named} leaves the {side} side without a working "
                             "leg: the robot cannot stand")
    broken = np.zeros(N_LEGS, dtype=bool)
    broken[[leg - 1 for leg in broken_legs]] = True
    stances = np.full((2 ** len(working), N_LEGS), config.initial_leg_state, dtype=np.int64)
    stances[:, [leg - 1 for leg in working]] = list(
        itertools.product((FORWARD_DOWN, BACK_DOWN), repeat=len(working)))
    if not support_stable(stances, broken, config).any():
        raise ValueError(f"--broken-legs {named} leaves legs {','.join(map(str, working))}, "
                         "whose feet cannot hold the centre of gravity inside their polygon "
                         "in any stance: the robot cannot stand")
