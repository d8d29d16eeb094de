"""The search for a measured optimum (``qdsega.tasks.legged.search``): its candidates, its
screen, and what it finds in MuJoCo."""

from __future__ import annotations

import numpy as np
import pytest

from qdsega.tasks.legged.config import N_LEGS, LeggedConfig, LeggedPhysicsConfig
from qdsega.tasks.legged.gait import balanced_gaits, simulate
from qdsega.tasks.legged.physics import LeggedPhysics
from qdsega.tasks.legged.reference import continuous_run, initial_stance, reached
from qdsega.tasks.legged.search import (
    BROKEN,
    HOLD0,
    HOLD1,
    PERIOD,
    UP,
    _neighbours,
    candidate_roles,
    climb_reference,
    drive_steps,
    gait_targets,
    leg_sequences,
    periodic,
    search_reference,
    support_margins,
)
from qdsega.tasks.legged.task import LeggedTask

CONFIG = LeggedConfig()


def minimal(broken: tuple[int, ...] = ()) -> LeggedTask:
    return LeggedTask.minimal(CONFIG, broken, evaluation_steps=30)


def test_roles_become_the_cycle_the_holders_and_the_lifted_legs() -> None:
    roles = np.array([0, 1, 2, UP, HOLD0, HOLD1, BROKEN, 0, 0, 0, 0, 0])
    states = gait_targets(roles, 1, 4)
    assert states[:, 0].tolist() == [2, 4, 1, 2]  # drives first, then lifts, returns
    assert states[:, 1].tolist() == [4, 1, 2, 4]
    assert states[:, 2].tolist() == [1, 2, 4, 1]
    assert states[:, 3].tolist() == [3, 3, 3, 3]
    assert states[:, 4].tolist() == [3, 1, 3, 1] and states[:, 5].tolist() == [1, 3, 1, 3]
    assert states[:, 6].tolist() == [1, 1, 1, 1]
    assert drive_steps(roles[None])[0] == 3
    assert drive_steps(np.array([[0, 0, 1, UP] + [BROKEN] * 8]))[0] == 2


@pytest.mark.parametrize("broken", [(), (1, 3), (7, 8, 12)])
def test_candidates_drive_alike_on_both_sides_and_reach_the_minimal_bound(
        broken: tuple[int, ...]) -> None:
    task = minimal(broken)
    roles = candidate_roles(task)
    assert np.all((roles == BROKEN) == task.broken[None, :])
    left, right = task.side == 0, task.side == 1
    for g in range(3):
        assert np.array_equal((roles[:, left] == g).sum(axis=1),
                              (roles[:, right] == g).sum(axis=1))
    # in the minimal model every one that stands walks the bound, straight, once the
    # first steps are behind it
    bound = task.optimal_distance_per_step()
    rng = np.random.default_rng(0)
    checked = 0
    for i in rng.choice(len(roles), 60, replace=False):
        run = simulate(task, gait_targets(roles[i], 1, 30))
        if run["tumbled_at"] is None:
            d = np.diff(run["poses"][6:], axis=0)
            assert np.hypot(d[:, 0], d[:, 1]).mean() == pytest.approx(bound, rel=1e-9)
            assert np.abs(d[:, 2]).max() < 1e-12
            checked += 1
    assert checked >= 10


def test_the_minimal_familys_gaits_are_candidates() -> None:
    task = minimal()
    roles = candidate_roles(task)
    period = {gait_targets(r, 1, 6).tobytes() for r in roles}
    for _, targets in balanced_gaits(task, 6):
        assert targets.astype(np.int64).tobytes() in period


def test_support_margin_of_known_stances() -> None:
    task = minimal()
    stand = np.ones((1, 3, N_LEGS), dtype=np.int64)
    # every foot down and forward: the centre is 0.15 m from the sides, farther from the
    # front (0.28 m) and back (0.22 m)
    assert support_margins(task, stand)[0] == pytest.approx(0.15)
    # the left side drives with every leg while the others are lifted: during the drive
    # only the left feet are down, collinear, and the robot has no polygon
    lifted = stand.copy()
    lifted[0, 0, 1::2] = 3
    lifted[0, 1, 1::2] = 3
    lifted[0, 1, 0::2] = 2
    assert support_margins(task, lifted)[0] < 0
    # a broken leg carries nothing: with the front pair broken the polygon's front edge
    # is the second pair's feet (0.15 + 0.03 ahead)
    front = minimal((1, 2))
    assert support_margins(front, stand)[0] == pytest.approx(0.15)
    assert support_margins(front, stand, com=(0.12, 0.0))[0] == pytest.approx(0.06)


@pytest.fixture(scope="module")
def intact() -> LeggedPhysics:
    return LeggedPhysics(CONFIG, (), LeggedPhysicsConfig(), evaluation_steps=30)


def test_search_finds_a_known_standing_gait_for_the_intact_body(intact: LeggedPhysics
                                                                ) -> None:
    # the best of the minimal family that stands in physics, run continuously
    task = minimal()
    known = []
    for _, targets in balanced_gaits(task, 30):
        legs = reached(intact, targets)
        if intact.chain(legs, initial_stance(intact))["stopped_at"] is None:
            run = continuous_run(intact, legs)
            if run["stopped_at"] is None:
                known.append(float(run["poses"][-1, 0]))
    assert known
    found = search_reference(intact, n_physics=48, n_continuous=4)
    assert found["targets"] is not None and found["stand_cached"] >= 4
    assert found["distance_per_step"] * 30 >= 0.99 * max(known)
    assert abs(found["heading_deg"]) < 10


def test_the_climb_gives_a_leg_every_sequence_of_period_3_or_2() -> None:
    seqs = leg_sequences()
    assert seqs.shape == (4 ** 3 + 4 ** 2 - 4, PERIOD)  # the 4 constant ones once
    assert len({row.tobytes() for row in seqs}) == len(seqs)
    assert np.all((seqs[:, 3:] == seqs[:, :3]) | (seqs[:, 2:] == seqs[:, :-2]).all(axis=1,
                                                                              keepdims=True))
    rows = {tuple(row) for row in seqs.tolist()}
    for known in ((2, 4, 1) * 2, (2, 3, 1) * 2, (4, 3, 2) * 2, (3, 1) * 3, (1,) * 6, (3,) * 6):
        assert known in rows  # drive, via 4 or 3; the lander; a holder; held down; up


def test_a_climbs_moves_change_one_leg_or_swap_two() -> None:
    period = gait_targets(np.array([0, 1, 2, UP, HOLD0, HOLD1, BROKEN, 0, 1, 2, 0, 1]), 1,
                          PERIOD)
    working = [leg for leg in range(N_LEGS) if leg != 6]
    moves = _neighbours(period, working, leg_sequences())
    differing_pairs = sum(not np.array_equal(period[:, a], period[:, b])
                          for i, a in enumerate(working) for b in working[i + 1:])
    assert len(moves) == len(working) * (len(leg_sequences()) - 1) + differing_pairs
    changed = (moves != period[None]).any(axis=1)  # (k, 12) legs a move changes
    assert np.all(changed.sum(axis=1) <= 2) and not changed[:, 6].any()
    two = changed.sum(axis=1) == 2
    for move, legs in zip(moves[two], changed[two], strict=True):
        a, b = np.flatnonzero(legs)
        np.testing.assert_array_equal(move[:, [a, b]], period[:, [b, a]])
    assert len({m.tobytes() for m in moves}) == len(moves)
    np.testing.assert_array_equal(periodic(period, 14)[PERIOD:2 * PERIOD], period)


def test_the_climb_refuses_a_start_that_does_not_repeat(intact: LeggedPhysics) -> None:
    start = gait_targets(np.array([0, 1, 2] * 4), 1, 30)
    start[7, 0] = 3
    with pytest.raises(ValueError, match="repeat every 6 steps"):
        climb_reference(intact, [start], max_iterations=1, n_continuous=1)
