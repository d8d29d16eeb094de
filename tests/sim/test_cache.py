"""The transition cache: keys, fields, pooled samples, growth."""

import numpy as np

from qdsega.sim.cache import TransitionCache, transition_key


def test_keys_name_both_states_in_order():
    a, b = np.array([1, 2, 3]), np.array([3, 2, 1])
    assert transition_key(a, b) != transition_key(b, a)
    assert transition_key(a, b) == transition_key(a) + transition_key(b)
    assert transition_key(a.astype(np.int32)) == transition_key(a)  # dtype does not matter


def test_fields_and_samples_survive_growth():
    cache = TransitionCache(fields={"reason": (np.int64, ()), "delta": (np.float64, (3,))},
                            samples={"angles": (np.float32, (2,))})
    rng = np.random.default_rng(0)
    stored = []
    for i in range(3000):  # past the first capacity of rows (1024) and of samples (65536)
        k = int(rng.integers(1, 40))
        angles = rng.random((k, 2)).astype(np.float32)
        row = cache.add(transition_key(np.array([i])), {"reason": i % 5, "delta": (i, -i, 0.5)},
                        {"angles": angles})
        stored.append((row, angles))
    columns = cache.columns()
    assert len(cache) == 3000 and columns["reason"].shape == (3000,)
    assert columns["angles"].shape == (sum(a.shape[0] for _, a in stored), 2)
    for row, angles in stored[::97]:
        np.testing.assert_array_equal(cache.samples(row)["angles"], angles)
        assert columns["reason"][row] == row % 5 and columns["delta"][row, 1] == -row
        start, length = columns["start"][row], columns["length"][row]
        np.testing.assert_array_equal(columns["angles"][start:start + length], angles)
    assert cache.index[transition_key(np.array([7]))] == 7


def test_a_cache_without_samples_has_no_pool():
    cache = TransitionCache(fields={"tumbled": (np.int64, ())})
    cache.add(b"k", {"tumbled": 1})
    assert set(cache.columns()) == {"tumbled"}
