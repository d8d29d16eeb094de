"""Equations (2)-(6) on a Q-table worked out by hand (values derived in the comments)."""

import numpy as np
import pytest

from qdsega.fitness import fit_q, fit_u, fitness, prefix_weights, regulate

# Four (interior, exterior) states x three actions, p = 0.5.
Q = np.array([
    [10.0, 0.0, -5.0],  # Vmax 10, Vmin -5
    [4.0, 8.0, -2.0],  # Vmax 8, Vmin -2
    [0.0, -4.0, -2.0],  # Vmax 0 (the 0/0 case of (2)), Vmin -4
    [0.0, 0.0, 0.0],  # never visited: everything at its initial value
])
# (2): Q >= 0 -> 0.5 Q / Vmax + 0.5;  (3): Q < 0 -> -0.5 Q / Vmin + 0.5;  Q = 0 -> p.
Q_REG = np.array([
    [1.0, 0.5, 0.0],  # 10 -> 1; 0 -> 0.5; -5 -> 0
    [0.75, 1.0, 0.0],  # 4 -> 0.5*4/8+0.5; 8 -> 1; -2 -> 0
    [0.5, 0.0, 0.25],  # 0 -> p; -4 -> 0; -2 -> -0.5*(-2)/(-4)+0.5 = 0.25
    [0.5, 0.5, 0.5],
])


def test_regulate_by_hand():
    np.testing.assert_allclose(regulate(Q, 0.5), Q_REG)


def test_regulated_values_lie_in_their_halves():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 7)) * 30
    r = regulate(q, 0.2)
    assert np.all((r[q > 0] > 0.2) & (r[q > 0] <= 1.0))
    assert np.all((r[q < 0] >= 0.0) & (r[q < 0] < 0.2))
    best = (q == q.max(axis=1, keepdims=True)) & (q > 0)
    assert np.allclose(r[best], 1.0)  # the best positive action of a state maps to 1


def test_fit_q_uniform_weights_by_hand():
    # columns sorted high to low: a0 [1, .75, .5, .5], a1 [1, .5, .5, 0], a2 [.5, .25, 0, 0]
    # prefix means a0 1, .875, .75, .6875; a1 1, .75, 2/3, .5; a2 .5, .375, .25, .1875
    expected = np.array([3.3125 / 4, (2.25 + 2 / 3) / 4, 1.3125 / 4])
    np.testing.assert_allclose(fit_q(Q_REG, prefix_weights(4, "uniform")), expected)


def test_fit_q_end_weights_by_hand():
    # w_1 = w_4 = 1/2: half the best value plus half the mean of all
    expected = np.array([0.5 * 1 + 0.5 * 0.6875, 0.5 * 1 + 0.5 * 0.5, 0.5 * 0.5 + 0.5 * 0.1875])
    np.testing.assert_allclose(fit_q(Q_REG, prefix_weights(4, "ends")), expected)


def test_fit_u_and_total_fitness_by_hand():
    uses = np.array([6, 3, 1])
    np.testing.assert_allclose(fit_u(uses), [0.6, 0.3, 0.1])
    fit, fq, fu = fitness(Q, uses, p=0.5, k_f=2.0)
    np.testing.assert_allclose(fit, fq + 2.0 * fu)
    np.testing.assert_allclose(fit, [3.3125 / 4 + 1.2, (2.25 + 2 / 3) / 4 + 0.6, 1.3125 / 4 + 0.2])


def test_unvisited_states_can_be_left_out():
    # states 0-2 only: a0 [1, .75, .5] -> 2.625/3; a1 [1, .5, 0] -> 2.25/3;
    # a2 [.25, 0, 0] -> (.25 + .125 + .25/3)/3
    mask = np.array([True, True, True, False])
    _, fq, _ = fitness(Q, np.ones(3), p=0.5, k_f=0.0, state_mask=mask)
    np.testing.assert_allclose(fq, [2.625 / 3, 2.25 / 3, (0.25 + 0.125 + 0.25 / 3) / 3])


def test_all_zero_table_is_neutral_and_no_uses_give_zero_share():
    fit, fq, fu = fitness(np.zeros((5, 3)), np.zeros(3), p=0.3, k_f=10.0)
    np.testing.assert_allclose(fq, 0.3)
    np.testing.assert_allclose(fu, 0.0)
    assert np.all(np.isfinite(fit))


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError):
        fitness(Q, np.ones(3), p=0.5, k_f=-1.0)
    with pytest.raises(ValueError):
        fitness(Q, np.ones(3), p=0.5, k_f=1.0, state_mask=np.zeros(4, bool))
    with pytest.raises(ValueError):
        prefix_weights(3, "nonsense")


def test_the_compiled_fitness_is_the_numpy_definition_bit_for_bit():
    # regulate and fit_q run compiled, fit_q sorting only the entries other than p when at
    # most a tenth differ from it (a young table: Q = 0 in every state not visited); both
    # must give numpy's values exactly, on either side of that tenth, with ties, whole
    # rows at zero or below it, and single rows and columns
    from qdsega.fitness import fit_q_reference, regulate_reference

    rng = np.random.default_rng(11)
    for n, m, zero in ((400, 30, 0.99), (400, 30, 0.95), (300, 20, 0.5), (60, 7, 1.0),
                       (1, 5, 0.0), (7, 1, 0.3), (1, 1, 1.0)):
        q = np.round(rng.normal(size=(n, m)) * 20, 1)  # ties
        q[rng.random((n, m)) < zero] = 0.0
        q[: n // 5] = 0.0
        q[n // 5: n // 4] = -np.abs(q[n // 5: n // 4])
        for p in (1.0 / 3.0, 0.5):
            r = regulate(q, p)
            np.testing.assert_array_equal(r, regulate_reference(q, p))
            for kind in ("uniform", "ends"):
                w = prefix_weights(n, kind)
                expected = fit_q_reference(r, w)
                np.testing.assert_array_equal(fit_q(r, w, common=p), expected)
                np.testing.assert_array_equal(fit_q(r, w), expected)
            full = fitness(q, np.arange(m), p=p, k_f=5.0)
            np.testing.assert_array_equal(
                full[1], fit_q_reference(regulate_reference(q, p), prefix_weights(n, "uniform")))
