"""experiments.legged_turning's pieces that need no physics run (the rest is tested on the
small physics run of tests/tasks/legged/test_legged_physics.py)."""

from __future__ import annotations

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
