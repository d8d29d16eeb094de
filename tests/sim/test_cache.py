"""The transition cache: keys, fields, pooled samples, growth."""

import numpy as np

from qdsega.sim.cache import TransitionCache, state_key, state_keys, transition_key


def test_keys_name_both_states_in_order():
    a, b = np.array([1, 2, 3]), np.array([3, 2, 1])
    assert transition_key(a, b) != transition_key(b, a)
    assert transition_key(a, b) == transition_key(a) + transition_key(b)
    assert transition_key(a.astype(np.int32)) == transition_key(a)  # dtype does not matter


def test_keys_are_a_byte_a_symbol_and_never_collide_with_wide_ones():
    assert state_key(np.array([1, 4, 127])) == b"\x01\x04\x7f"
    states = [np.array(v) for v in ([0, 1], [1, 0], [127, 0], [128, 0], [-1, 0], [0, 300],
                                   [255, 255], [1, 2, 3], [], [1], [1, 0, 0, 0, 0, 0, 0, 0])]
    keys = [state_key(v) for v in states]
    assert len(set(keys)) == len(keys)
    pairs = {transition_key(a, b) for a in states for b in states if len(a) == len(b)}
    assert len(pairs) == sum(len(a) == len(b) for a in states for b in states)
    grid = np.random.default_rng(0).integers(-3, 200, (500, 6))
    assert state_keys(grid) == [state_key(row) for row in grid]
    assert state_keys(grid % 5) == [state_key(row) for row in grid % 5]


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


def test_keep_drops_the_rest_and_compacts_what_it_keeps():
    cache = TransitionCache(fields={"reason": (np.int64, ())},
                            samples={"angles": (np.float32, (2,))})
    rng = np.random.default_rng(1)
    stored = {}
    for i in range(2000):
        angles = rng.random((int(rng.integers(1, 60)), 2)).astype(np.float32)
        key = transition_key(np.array([i]))
        cache.add(key, {"reason": i % 5}, {"angles": angles})
        stored[key] = (i, angles)
    old = cache.columns()
    keys = [transition_key(np.array([i])) for i in range(0, 2000, 7)] + [b"never stored"]
    assert cache.keep(keys) == 2000 - 286 and cache.epoch == 1
    assert len(cache) == 286 and set(cache.index) == set(keys[:-1])
    columns = cache.columns()
    assert columns["angles"].shape[0] == sum(len(stored[k][1]) for k in keys[:-1])
    rows = [cache.index[k] for k in keys[:-1]]
    assert rows == list(range(286))  # renumbered in their old order
    for key in keys[:-1]:
        i, angles = stored[key]
        row = cache.index[key]
        np.testing.assert_array_equal(cache.samples(row)["angles"], angles)
        assert columns["reason"][row] == i % 5
    assert old["reason"].shape == (2000,)  # views handed out before still see the old rows
    assert cache.keep(keys) == 0 and cache.epoch == 1  # nothing to drop: nothing changes
    cache.add(b"new", {"reason": 4}, {"angles": np.ones((3, 2), np.float32)})
    np.testing.assert_array_equal(cache.samples(cache.index[b"new"])["angles"], 1.0)
