"""Action set and closed subset (2.4, 2.7), and carrying the Q-table over."""

import numpy as np
import pytest

from qdsega.subset import build_closed_subset, carry_table


def test_duplicates_merge_and_the_subset_is_closed():
    population = np.array([[1, 2], [0, 0], [1, 2], [3, 3], [1, 2]])
    initial = np.array([0, 0])
    subset = build_closed_subset(population, initial, lambda a: a)
    assert subset.n_actions == 3  # [0,0], [1,2], [3,3]
    np.testing.assert_array_equal(subset.copies, [1, 3, 1])
    np.testing.assert_array_equal(subset.actions[subset.action_of_individual], population)
    # the initial state is row 0 and also the target of action [0, 0]: not duplicated
    np.testing.assert_array_equal(subset.states[0], initial)
    assert subset.n_states == 3
    np.testing.assert_array_equal(subset.states[subset.next_state], subset.actions)


def test_reached_state_may_differ_from_the_phenotype():
    population = np.array([[1, 2], [2, 2]])

    def frozen_first(actions):  # the first actuator is broken and stays at 0
        out = actions.copy()
        out[:, 0] = 0
        return out

    subset = build_closed_subset(population, np.array([0, 0]), frozen_first)
    assert subset.n_actions == 2 and subset.n_states == 2
    np.testing.assert_array_equal(subset.states[subset.next_state], [[0, 2], [0, 2]])


def test_carry_table_keeps_only_surviving_pairs():
    old_states = np.array([[0], [1], [2]])
    old_actions = np.array([[1], [2]])
    old = np.arange(3 * 2 * 2, dtype=float).reshape(3, 2, 2)
    new_states = np.array([[0], [2], [5]])
    new_actions = np.array([[2], [7]])
    out = carry_table(old_states, old_actions, old, new_states, new_actions, fill=-1.0)
    np.testing.assert_array_equal(out[0, :, 0], old[0, :, 1])
    np.testing.assert_array_equal(out[1, :, 0], old[2, :, 1])
    assert np.all(out[2] == -1.0) and np.all(out[:, :, 1] == -1.0)


def test_new_actions_can_start_at_their_states_best_kept_value():
    old_states = np.array([[0], [1]])
    old_actions = np.array([[1], [2]])
    old = np.array([[[1.0, 5.0]], [[-3.0, -1.0]]])  # (2 states, 1 exterior, 2 actions)
    new_states = np.array([[0], [1], [9]])
    new_actions = np.array([[2], [8]])  # action [2] kept, [8] new
    out = carry_table(old_states, old_actions, old, new_states, new_actions, fill=0.0,
                      new_actions_from_state_max=True)
    # state 0 keeps only action [2] (5.0): the new action starts there; state 1 at -1.0
    np.testing.assert_array_equal(out[:2, 0, 0], [5.0, -1.0])
    np.testing.assert_array_equal(out[:2, 0, 1], [5.0, -1.0])
    assert np.all(out[2] == 0.0)  # a new state has nothing kept


def test_new_states_can_start_at_the_best_kept_value():
    """new_state_q='table_max': a state new to the table starts every action (kept or new)
    at the best value kept anywhere; kept states are untouched."""
    old_states = np.array([[0], [1]])
    old_actions = np.array([[1], [2]])
    old = np.array([[[1.0, 5.0], [2.0, -4.0]], [[-3.0, 7.5], [0.5, 0.25]]])  # (2, 2 ext, 2)
    new_states = np.array([[0], [9], [1]])
    new_actions = np.array([[2], [8]])
    out = carry_table(old_states, old_actions, old, new_states, new_actions, fill=0.0,
                      new_actions_from_state_max=True, new_states_fill=old.max())
    np.testing.assert_array_equal(out[0], [[5.0, 5.0], [-4.0, -4.0]])
    np.testing.assert_array_equal(out[2], [[7.5, 7.5], [0.25, 0.25]])
    np.testing.assert_array_equal(out[1], np.full((2, 2), 7.5))  # every exterior state
    plain = carry_table(old_states, old_actions, old, new_states, new_actions, fill=0.0,
                        new_actions_from_state_max=True)
    np.testing.assert_array_equal(plain[1], np.zeros((2, 2)))


def test_new_states_can_start_at_the_best_kept_value_of_their_exterior_state():
    """new_state_q='exterior_max': a new state's row of each exterior state starts at the
    best value kept in that exterior state, not the table's best (the heading term makes a
    far-turned exterior state's values higher by its potential; issue 12)."""
    from qdsega.upper_agent import new_state_values

    old_states = np.array([[0], [1]])
    old_actions = np.array([[1], [2]])
    old = np.array([[[1.0, 5.0], [2.0, -4.0]], [[-3.0, 7.5], [0.5, 0.25]]])  # (2, 2 ext, 2)
    fill = new_state_values("exterior_max", old)
    np.testing.assert_array_equal(fill, [7.5, 2.0])
    assert new_state_values("table_max", old) == 7.5
    assert new_state_values("q_init", old) is None
    assert new_state_values("exterior_max", np.zeros((0, 2, 0))) is None
    with pytest.raises(ValueError, match="new_state_q must be"):
        new_state_values("state_max", old)
    out = carry_table(old_states, old_actions, old, np.array([[0], [9], [1]]),
                      np.array([[2], [8]]), fill=0.0, new_actions_from_state_max=True,
                      new_states_fill=fill)
    np.testing.assert_array_equal(out[1], [[7.5, 7.5], [2.0, 2.0]])
    np.testing.assert_array_equal(out[0], [[5.0, 5.0], [-4.0, -4.0]])  # kept: untouched
    with pytest.raises(ValueError, match="3 values for 2 exterior"):
        carry_table(old_states, old_actions, old, np.array([[9]]), old_actions, fill=0.0,
                    new_states_fill=np.zeros(3))
    with pytest.raises(ValueError, match="one per exterior state"):
        carry_table(old_states, old_actions, old, np.array([[9]]), old_actions, fill=0.0,
                    new_states_fill=np.zeros((2, 2)))
