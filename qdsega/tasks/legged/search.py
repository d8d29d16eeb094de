"""A measured optimum for any body: periodic gaits searched for, then run in MuJoCo.

The minimal model's optimal family (``gait.balanced_gaits``) puts each side's working legs
in three phase groups round robin and lets the longer side's extra legs hold. In physics
many of those gaits fall (legs 1, 3 broken: all of them): while the body moves, only the
legs down before and after the step are on the ground (``StepSequencer.plan``), so a side
whose working legs split 2, 1, 1 over the groups stands on one foot in some step.

The search widens the family. Every working leg gets a *role*:

    0, 1, 2   the phase group of the cycle 1 -> 2 -> 4 -> 1 (drive, lift, return)
    UP        lifted at the first step and kept up (3): out of the way
    HOLD0/1   lifts and lowers in place (1 <-> 3), in either phase

with the same number of cycling legs ``m`` on both sides and the same number of drivers on
both sides in every step (paper (11), (13): no moment, straight ahead), so that every gait
of the search attains the minimal model's bound ``2 m u c_u / 3`` (only 1 <-> 2 legs drive
or resist, (7)-(8)). Groups may be empty: a step in which no leg drives moves the body
nowhere and is run support first (``StepSequencer.plan``), so a body whose sides cannot
stand on their drivers in every step can drive in two steps of three and reposition in the
third. Because all of them are equal in the minimal model, the candidates are ranked by a
geometric screen of what physics checks (the support margin of the centre of mass in the
feet that are down while the body moves, ``support_margins``), and the best ``n_physics``
of them are run in MuJoCo: first on cached steps, then the standing ones as one continuous
simulation.

That family is still too narrow (issue 12): a gait that learning found with legs 1, 3 broken
walked 1.43 times its best. It drove in every step, with two left drivers against one right
in one step of three, a leg held down in place and a leg that landed without driving; in
MuJoCo a step moves the body about one stroke whatever its number of drivers. So the
reference also comes from a hill climb over periodic gaits in physics
(``climb_reference``): every working leg follows any sequence of period 3 or 2
(``leg_sequences``), a move changes one leg's sequence or swaps two legs', and the climb
takes the move that walks farthest on cached steps until none is farther. The reference is
the one that walks farthest continuously without a tumble, of everything found; a climb
finds a local optimum, so it is a lower bound on the body's optimum.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from qdsega.geometry import hull_margin
from qdsega.tasks.legged.config import N_LEGS
from qdsega.tasks.legged.gait import CYCLE, HOLD
from qdsega.tasks.legged.task import LeggedTask, foot_positions

UP, HOLD0, HOLD1 = 3, 4, 5  # roles 0-2 are the cycle's phase groups
BROKEN = -1
PERIOD = 6  # the cycle's 3 and the holders' 2
#: the climb's score of a gait that falls: where it stopped [m] less this for each step of
#: the trial it did not walk, so that one that walks longer is always better (a trial
#: walks < 2 m)
FALL_COST_M = 10.0


def side_roles(n_legs: int, n_cycling: int) -> np.ndarray:
    """Every role assignment ``(k, n_legs)`` of a side's legs with ``n_cycling`` of them in
    the cycle (roles 0-2) and the others UP or holding."""
    out = [roles for roles in itertools.product(range(6), repeat=n_legs)
           if sum(r < UP for r in roles) == n_cycling]
    return np.array(out, dtype=np.int64).reshape(-1, n_legs)


def candidate_roles(task: LeggedTask, n_cycling: int | None = None) -> np.ndarray:
    """Role rows ``(k, 12)`` (``BROKEN`` for broken legs): both sides with ``n_cycling``
    legs in the cycle (default the shorter side's working legs) and equal drivers in every
    phase group."""
    working = [[leg for leg in range(N_LEGS) if task.side[leg] == s and not task.broken[leg]]
               for s in (0, 1)]
    m = min(len(w) for w in working) if n_cycling is None else n_cycling
    if min(len(w) for w in working) == 0:
        raise ValueError("a side has no working leg: the robot cannot stand")
    if not 1 <= m <= min(len(w) for w in working):
        raise ValueError(f"n_cycling must be 1 to {min(len(w) for w in working)}, got {m}")
    sides = [side_roles(len(w), m) for w in working]
    counts = [np.stack([(r == g).sum(axis=1) for g in range(3)], axis=1) for r in sides]
    rows = []
    for key in sorted({tuple(c) for c in counts[0]} & {tuple(c) for c in counts[1]}):
        left = sides[0][np.all(counts[0] == key, axis=1)]
        right = sides[1][np.all(counts[1] == key, axis=1)]
        block = np.full((len(left) * len(right), N_LEGS), BROKEN, dtype=np.int64)
        block[:, working[0]] = np.repeat(left, len(right), axis=0)
        block[:, working[1]] = np.tile(right, (len(left), 1))
        rows.append(block)
    return np.concatenate(rows)


def drive_steps(roles: np.ndarray) -> np.ndarray:
    """How many of the cycle's three steps drive, for role rows ``(k, 12)``."""
    roles = np.asarray(roles)
    return sum(np.any(roles == g, axis=-1).astype(np.int64) for g in range(3))


def gait_targets(roles: np.ndarray, initial: int, n_steps: int) -> np.ndarray:
    """Desired leg states ``(..., n_steps, 12)`` (1-4) of role rows ``(..., 12)``."""
    roles = np.asarray(roles)
    t = np.arange(n_steps)[:, None]
    r = roles[..., None, :]
    cycle = np.array(CYCLE)[(t + np.clip(r, 0, 2)) % 3]
    hold = np.array(HOLD)[(t + (r == HOLD1)) % 2]
    out = np.where(r < UP, cycle, np.where(r == UP, 3, hold))
    return np.where(r == BROKEN, initial, out).astype(np.int64)


@njit(cache=True)
def gait_margins(states, initial, hip_x, foot_y, swing, com_x, com_y):
    """The smallest support margin [m] of each gait ``states`` ``(n, n_steps, 12)`` (leg
    states 1-4, 0 broken) from the stance ``initial`` ``(12,)``: ``support_margins``' screen
    on the body's geometry (hips' x, feet's y, the swing, the centre of mass)."""
    n, n_steps, n_legs = states.shape
    out = np.full(n, np.inf)
    xs = np.empty(n_legs)
    ys = np.empty(n_legs)
    for i in range(n):
        for t in range(n_steps):
            before = initial if t == 0 else states[i, t - 1]
            after = states[i, t]
            drives = False
            for leg in range(n_legs):
                down = before[leg] <= 2 and after[leg] <= 2
                if down and (before[leg] % 2) != (after[leg] % 2):
                    drives = True
            for end in range(2):
                m = 0
                for leg in range(n_legs):
                    st = after[leg] if end == 1 else before[leg]
                    if drives:
                        on = before[leg] <= 2 and after[leg] <= 2
                    else:
                        on = st <= 2
                    if on and st > 0:
                        xs[m] = hip_x[leg] + (swing if st % 2 == 1 else -swing)
                        ys[m] = foot_y[leg]
                        m += 1
                out[i] = min(out[i], hull_margin(xs[:m], ys[:m], com_x, com_y))
    return out


def support_margins(task: LeggedTask, targets: np.ndarray, *,
                    com: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The smallest support margin [m] of each gait ``(n, n_steps, 12)`` over its steps:
    the distance of the centre of mass ``com`` (body frame) inside the polygon of the feet
    that are down while its body moves (the legs down before and after a step in which a
    planted leg swings, at both ends of the swing; the stances before and after any other
    step), negative outside. Broken legs (``task.broken``) carry nothing."""
    hip_x, foot_y, _ = foot_positions(task.config)
    states = np.where(task.broken, 0, np.asarray(targets)).astype(np.int64)
    initial = np.where(task.broken, 0, task.initial_state + 1).astype(np.int64)
    return gait_margins(states, initial, hip_x, foot_y, task.config.swing, float(com[0]),
                    float(com[1]))


def search_reference(physics: Any, *, n_physics: int = 128, n_continuous: int = 16
                     ) -> dict[str, Any]:
    """The farthest periodic gait of the search that walks in physics (module docstring).

    ``physics`` is a ``LeggedPhysics``. The first ``n_physics`` candidates in the screen's
    order (a positive support margin and the most steps that drive first, then the widest
    margin) are chained on cached steps (their steps simulated as one batch); of those that
    stand, the ``n_continuous`` that go farthest are run continuously. Returns
    the best continuous one (``distance_per_step`` etc.), or ``None`` under ``targets``
    when none stands, with the search's counts.
    """
    from qdsega.tasks.legged.reference import farthest_walking, reached

    n = physics.evaluation_steps
    task = LeggedTask.minimal(physics.legged, physics.broken_legs, evaluation_steps=n)
    initial = int(task.initial_state[0]) + 1
    roles = candidate_roles(task)
    period = gait_targets(roles, initial, PERIOD + 1)
    com = physics.com_offset()
    margins = support_margins(task, period, com=com)
    drives = drive_steps(roles)
    # a foot stroke a driving step at most, whatever the number of drivers (the minimal
    # model's (12) is linear in them, physics is not): first the gaits that pass the
    # screen and drive in the most steps, then the widest margin
    order = np.lexsort((np.arange(len(roles)), -margins, -np.where(margins > 0, drives, -1)))
    order = order[:n_physics]
    chosen = [reached(physics, gait_targets(roles[i], initial, n)) for i in order]
    simulate_periods(physics, chosen)
    best, standing = farthest_walking(physics, chosen, n_continuous)
    out: dict[str, Any] = {
        "candidates": int(len(roles)), "run_in_physics": int(len(chosen)),
        "stand_cached": standing, "run_continuously": min(standing, n_continuous),
        "min_screen_margin": float(margins[order[-1]]) if len(order) else float("nan")}
    if best is None:
        return {**out, "targets": None}
    k, run = best
    end = run["poses"][-1]
    return {**out, "targets": chosen[k], "roles": roles[order[k]].tolist(),
            "screen_margin": float(margins[order[k]]), "poses": run["poses"],
            "distance_per_step": float(end[0]) / n, "lateral_per_step": float(end[1]) / n,
            "heading_deg": float(np.degrees(end[2]))}


def simulate_periods(physics: Any, gaits: list[np.ndarray]) -> None:
    """Simulate, as one batch, every step not yet cached of the gaits' (reached desired
    states ``(>= PERIOD + 1, 12)``, repeating with ``PERIOD``) first period from the initial
    stance: every distinct step a chain of them meets."""
    from qdsega.tasks.legged.reference import initial_stance

    start = initial_stance(physics)
    pairs = []
    for legs in gaits:
        pairs.extend(zip(np.vstack([start, legs[:PERIOD]]), legs[:PERIOD + 1], strict=True))
    physics.steps(pairs)


def unwalked_steps(stopped_at: int | None, n: int) -> int:
    """The steps of a trial of ``n`` a gait that stopped at ``stopped_at`` did not walk,
    the stopping one included (0 for one that walked them all): what a fall costs a score
    (``FALL_COST_M`` a step), so that one that walks longer is always better."""
    return 0 if stopped_at is None else n + 1 - stopped_at


def leg_sequences() -> np.ndarray:
    """A leg's periodic sequences of desired states in the climb, ``(76, PERIOD)`` (1-4):
    every sequence of period 3 (the cycle's: drive, lift, return, and also the return
    through state 3, a lander 4 -> 3 -> 2, a leg held down ...) and of period 2 (the
    holders'), over one ``PERIOD``; a constant one once."""
    three = {tuple(s) * 2 for s in itertools.product(range(1, 5), repeat=3)}
    two = {tuple(s) * 3 for s in itertools.product(range(1, 5), repeat=2)}
    return np.array(sorted(three | two), dtype=np.int64)


def periodic(period: np.ndarray, n_steps: int) -> np.ndarray:
    """The gait ``(n_steps, 12)`` that repeats ``period`` ``(PERIOD, 12)``."""
    return np.tile(period, (n_steps // len(period) + 1, 1))[:n_steps]


def _neighbours(period: np.ndarray, working: list[int], sequences: np.ndarray) -> np.ndarray:
    """Every gait ``(k, PERIOD, 12)`` one move from ``period``: a working leg's sequence
    replaced by another, or two working legs' sequences swapped."""
    out = []
    for leg in working:
        for seq in sequences:
            if not np.array_equal(seq, period[:, leg]):
                moved = period.copy()
                moved[:, leg] = seq
                out.append(moved)
    for a, b in itertools.combinations(working, 2):
        if not np.array_equal(period[:, a], period[:, b]):
            moved = period.copy()
            moved[:, [a, b]] = period[:, [b, a]]
            out.append(moved)
    return np.array(out, dtype=np.int64).reshape(-1, PERIOD, N_LEGS)


#: a climb's objective: (the poses ``(k + 1, 3)`` after each step, the step it stopped at or
#: None, the trial's length ``n``) -> a number to maximise
Score = Callable[[np.ndarray, "int | None", int], float]


def distance_score(poses: np.ndarray, stopped_at: int | None, n: int) -> float:
    """The reference's objective: x [m] after the last pose, less ``FALL_COST_M`` for each
    step a gait that stopped did not walk (``unwalked_steps``)."""
    return float(poses[-1, 0]) - FALL_COST_M * unwalked_steps(stopped_at, n)


def climb_reference(physics: Any, starts: list[np.ndarray], *, max_iterations: int,
                    n_continuous: int, score: Score = distance_score) -> dict[str, Any]:
    """Hill climbing over periodic gaits in physics: the best gait found that walks, by
    ``score`` (default ``distance_score``: the farthest).

    ``physics`` is a ``LeggedPhysics``; ``starts`` are gaits ``(n, 12)`` (reached desired
    states 1-4) that repeat with ``PERIOD``. From each start, every gait one move away
    (``_neighbours``: any leg's sequence of ``leg_sequences``, or two legs swapped) that
    passes the support screen (``support_margins`` > 0, or above the current gait's if that
    is below 0) is chained on cached steps (its distinct steps simulated as one batch) over
    the trial's ``n`` steps from the initial stance and scored; the best of them becomes
    the current gait while it scores higher, at most ``max_iterations`` times. Of every gait
    met, the ``n_continuous`` best that stand on cached steps are run continuously, and the
    best of those that walk there is the result. Deterministic: the moves are tried in a
    fixed order, ties go to the first.

    Returns the best that walks continuously (``targets``, ``poses``, ``score``,
    ``distance_per_step``, ..., ``from_start``: the start whose climb met it; ``targets``
    None when none does) with the climb's counts (``climbs``: each start's moves and where
    it ended on cached steps, in the score over ``n``).

    Raises:
        ValueError: a start does not repeat with ``PERIOD``.
    """
    from qdsega.tasks.legged.reference import best_continuous, initial_stance, reached

    n = physics.evaluation_steps
    task = LeggedTask.minimal(physics.legged, physics.broken_legs, evaluation_steps=n)
    working = [leg for leg in range(N_LEGS) if not task.broken[leg]]
    sequences = leg_sequences()
    com = physics.com_offset()
    start = initial_stance(physics)
    # every gait chained: its score, period, whether it stands, the start it was met from
    met: dict[bytes, tuple[float, np.ndarray, bool, int]] = {}

    def chained(periods: np.ndarray, origin: int) -> np.ndarray:
        simulate_periods(physics, [reached(physics, periodic(p, PERIOD + 1)) for p in periods])
        out = np.empty(len(periods))
        for i, p in enumerate(periods):
            key = p.tobytes()
            if key not in met:
                run = physics.chain(reached(physics, periodic(p, n)), start)
                stop = run["stopped_at"]
                met[key] = (score(run["poses"], stop, n), p, stop is None, origin)
            out[i] = met[key][0]
        return out

    climbs = []  # per start: its moves and where it ended on cached steps
    for origin, first in enumerate(starts):
        period = np.asarray(first[:PERIOD], dtype=np.int64)
        if len(first) < PERIOD or not np.array_equal(periodic(period, len(first)), first):
            raise ValueError(f"a start of the climb must repeat every {PERIOD} steps")
        current = chained(period[None], origin)[0]
        moved = 0
        for _ in range(max_iterations):
            moves = _neighbours(period, working, sequences)
            margins = support_margins(task, np.array([periodic(m, PERIOD + 1) for m in moves]),
                                      com=com)
            # the screen: a gait that keeps the centre inside the feet that carry it, or
            # one closer to that than a start that does not (it may fall anyway)
            margin = support_margins(task, periodic(period, PERIOD + 1)[None], com=com)[0]
            moves = moves[margins > min(0.0, margin)]
            if not len(moves):
                break
            x = chained(moves, origin)
            k = int(np.argmax(x))
            if not x[k] > current:
                break
            period, current = moves[k], x[k]
            moved += 1
        climbs.append({"moves": moved, "cached_score_per_step": float(current) / n})
    standing = sorted((v for v in met.values() if v[2]), key=lambda v: -v[0])
    ranked = standing[:n_continuous]
    gaits = [reached(physics, periodic(p, n)) for _, p, _, _ in ranked]
    best = best_continuous(physics, gaits, lambda poses: score(poses, None, n))
    out: dict[str, Any] = {"starts": len(starts), "moves": sum(c["moves"] for c in climbs),
                           "climbs": climbs, "chained": len(met),
                           "stand_cached": len(standing), "run_continuously": len(ranked)}
    if best is None:
        return {**out, "targets": None}
    k, run, value = best
    end = run["poses"][-1]
    return {**out, "targets": gaits[k], "poses": run["poses"], "from_start": ranked[k][3],
            "score": value,
            # each leg's desired states over one period, legs 1-12 (config.json's record)
            "period": gaits[k][:PERIOD].T.tolist(),
            "distance_per_step": float(end[0]) / n, "lateral_per_step": float(end[1]) / n,
            "heading_deg": float(np.degrees(end[2]))}
