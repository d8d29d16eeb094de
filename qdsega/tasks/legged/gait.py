"""The minimal model's optimum: the bound on straight progress, and a gait that attains it.

The bound (see README, "The legged model's optimum"). A leg drives only on 1 -> 2 (7);
2 -> 1 drives backwards, so after a drive the leg must return to state 1 through the air
(2 -> {3 or 4} -> 1): it drives at most once in three steps, and a side with ``n`` working
legs gives at most ``n u / 3`` per step on average ((9) can only take away). Going
straight needs ``M = F^r - F^l = 0`` ((11), (13)), so both sides give the smaller side's
force, and progress per step is at most

    2 min(L, R) u c_u / 3          (intact: 4 u c_u; legs 1 and 3 broken: 8/3 u c_u).

The gait. Each side puts ``m = min(L, R)`` working legs into the cycle 1 -> 2 -> 4 -> 1 in
three phase groups (round robin, front to back), so that in every step the same number of
legs drive on both sides; the side with more working legs lets its extra legs *hold*: they
toggle 1 <-> 3 (lift and lower in place), which neither drives nor resists (only n12, n21,
n11, n22 count) and still props the body every other step. Among the offsets of the groups
and the choices and phases of the holding legs, the gait keeps the one that never tumbles
and goes farthest over ``n_steps`` from the initial stance.
"""

from __future__ import annotations

import itertools

import numpy as np

from qdsega.tasks.legged.config import N_LEGS
from qdsega.tasks.legged.minimal import body_step, side_forces, support_stable
from qdsega.tasks.legged.task import LeggedTask

CYCLE = (2, 4, 1)  # desired state at cycle positions 0 (drive), 1 (lift), 2 (swing forward, lower)
HOLD = (3, 1)  # a holding leg lifts and lowers in place


def _leg_targets(cycle_groups: dict[int, int], holders: dict[int, int], broken: np.ndarray,
                 initial: int, n_steps: int) -> np.ndarray:
    """``(n_steps, 12)`` desired leg states (1-4) of a gait."""
    out = np.full((n_steps, N_LEGS), initial, dtype=np.int64)
    for t in range(n_steps):
        for leg, group in cycle_groups.items():
            out[t, leg] = CYCLE[(t + group) % 3]
        for leg, phase in holders.items():
            out[t, leg] = HOLD[(t + phase) % 2]
    out[:, broken] = initial
    return out


def simulate(task: LeggedTask, targets: np.ndarray) -> dict:
    """Run desired leg states through the minimal model from the initial pose.

    Returns x, y, theta after each step, whether it tumbled (and where), and the per-step
    moment. The robot stops at a tumble.
    """
    cfg = task.config
    state = task.initial_state + 1
    x = y = theta = 0.0
    poses = [(0.0, 0.0, 0.0)]
    moments = []
    reached = task.reach(targets - 1) + 1
    stable = support_stable(reached, task.broken, cfg)
    for t, after in enumerate(reached):
        f_l, f_r = side_forces(state, after, task.side, task.broken, cfg.u, cfg.v)
        x, y, theta = body_step(x, y, theta, f_l, f_r, cfg.c_u, cfg.c_theta)
        poses.append((x, y, theta))
        moments.append(f_r - f_l)
        if not stable[t]:
            return {"poses": np.array(poses), "tumbled_at": t + 1, "moments": np.array(moments)}
        state = after
    return {"poses": np.array(poses), "tumbled_at": None, "moments": np.array(moments)}


def balanced_gaits(task: LeggedTask, n_steps: int | None = None
                   ) -> list[tuple[float, np.ndarray]]:
    """Every tumble-free balanced gait of the family above: (x after n_steps, targets).

    Targets are ``(n_steps, 12)`` states 1-4 (default: the task's evaluation length), in
    the order the family is searched.

    Raises:
        ValueError: a side has no working leg.
    """
    working = [[leg for leg in range(N_LEGS) if task.side[leg] == s and not task.broken[leg]]
               for s in (0, 1)]  # front to back
    n_steps = task.evaluation_steps if n_steps is None else n_steps
    m = min(len(working[0]), len(working[1]))
    if m == 0:
        raise ValueError("a side has no working leg: the robot cannot stand")
    initial = int(task.initial_state[0]) + 1
    out = []
    holder_sets = [[()] if len(w) == m else list(itertools.combinations(w, len(w) - m))
                   for w in working]
    for hold_l, hold_r in itertools.product(*holder_sets):
        holding = list(hold_l) + list(hold_r)
        for off_l, off_r in itertools.product(range(3), repeat=2):
            groups = {}
            for s, offset, hold in ((0, off_l, hold_l), (1, off_r, hold_r)):
                cyc = [leg for leg in working[s] if leg not in hold]
                groups.update({leg: (k + offset) % 3 for k, leg in enumerate(cyc)})
            for phases in itertools.product(range(2), repeat=len(holding)):
                targets = _leg_targets(groups, dict(zip(holding, phases, strict=True)),
                                       task.broken, initial, n_steps)
                run = simulate(task, targets)
                if run["tumbled_at"] is not None or np.any(np.abs(run["moments"][3:]) > 1e-12):
                    continue
                out.append((float(run["poses"][-1, 0]), targets))
    return out


def scripted_gait(task: LeggedTask, n_steps: int | None = None) -> np.ndarray:
    """The best tumble-free balanced gait of the family above, ``(n_steps, 12)`` states 1-4.

    Raises:
        ValueError: no gait of the family stands (e.g. a side has no working leg).
    """
    best, best_x = None, -np.inf
    for x, targets in balanced_gaits(task, n_steps):
        if x > best_x:
            best, best_x = targets, x
    if best is None:
        raise ValueError(f"no balanced tumble-free gait of the family for broken legs "
                         f"{list(task.broken_legs)}")
    return best
