"""experiments.legged_turning's pieces that need no physics run (the rest is tested on the
small physics run of tests/tasks/legged/test_legged_physics.py)."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import pytest

from experiments import legged_turning as exp
from qdsega.tasks.legged.config import LeggedConfig


def test_finer_heading_states_take_the_rows_of_the_states_their_centres_lie_in():
    # the paper's four angles read centred: states split at -30, 0, 30; six finer ones on
    # -45, -15, -5, 5, 15, 45 lie in states 0, 1, 1, 2, 2, 3 of those
    old = LeggedConfig(heading_states="centred")
    new = LeggedConfig(heading_states="centred", heading_bins_deg=(-45, -15, -5, 5, 15, 45))
    q = np.random.default_rng(0).normal(size=(3, 4, 5))
    carried = exp.carry_heading_states(q, old, new)
    assert carried.shape == (3, 6, 5)
    for new_state, old_state in enumerate([0, 1, 1, 2, 2, 3]):
        assert np.array_equal(carried[:, new_state], q[:, old_state])
    # the same states give the same table back
    assert np.array_equal(exp.carry_heading_states(q, old, old), q)


def test_outside_states_are_represented_inside_themselves():
    centres = exp.state_centres(LeggedConfig())  # [-45, -15), [-15, 15), [15, 45), beyond
    assert np.degrees(centres) == pytest.approx([-30.0, 0.0, 30.0, 180.0])
    q = np.arange(4, dtype=float)[None, :, None] * np.ones((1, 4, 1))
    assert np.array_equal(exp.carry_heading_states(q, LeggedConfig(), LeggedConfig()), q)


@pytest.mark.parametrize("text", ["5,5", "10", "x,1", "15,-15"])
def test_heading_angles_that_are_not_increasing_are_refused_in_one_line(text, capsys):
    with pytest.raises(SystemExit) as err:
        exp.main(["--runs", "nowhere", "--relearn", "1", f"--heading-angles={text}"])
    assert err.value.code == 2
    message = capsys.readouterr().err.strip().splitlines()
    assert len(message) == 1 and "increasing angles" in message[0]


def test_a_centre_on_an_old_boundary_goes_to_the_state_above_it_as_the_kernel_reads_it():
    # outside states [-45, -15), [-15, 15), [15, 45), beyond: the paper's angles read as
    # centres lie on those boundaries, and belong to the state each begins
    q = np.arange(4, dtype=float)[None, :, None] * np.ones((1, 4, 1))
    centred = LeggedConfig(heading_states="centred")
    assert exp.carry_heading_states(q, LeggedConfig(), centred)[0, :, 0].tolist() == [
        0.0, 1.0, 2.0, 3.0]
    from qdsega.tasks.legged.task import legged_params, observe_bearing

    class Data(NamedTuple):
        params: Any

    for config in (LeggedConfig(), centred):
        bearings = np.radians([-60.0, -45.0, -30.0, -15.0, -1.0, 0.0, 15.0, 30.0, 45.0, 90.0])
        kernel = [observe_bearing(Data(legged_params(config)), np.array([0.0, 0.0, -b]))
                  for b in bearings]
        off_boundary = [b for b in bearings if not np.any(np.isclose(
            b, legged_params(config).heading_bins))]
        ours = exp.heading_state_of(config, np.array(off_boundary))
        theirs = [k for b, k in zip(bearings, kernel, strict=True) if b in off_boundary]
        assert ours.tolist() == theirs


@pytest.mark.parametrize("argv, message", [
    (["--fresh"], "--fresh sets the relearning"),
    (["--seed", "3"], "--seed sets the relearning"),
    (["--turn-weight", "-1"], "--turn-weight must be"),
    (["--lateral-weight", "nan"], "--lateral-weight must be"),
    (["--relearn", "1", "--temperature", "0"], "--temperature must be"),
])
def test_bad_or_idle_options_are_refused_in_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as err:
        exp.main(["--runs", "nowhere", *argv])
    assert err.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
