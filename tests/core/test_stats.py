"""The intervals the sweeps and the report give over seeds."""

import math

import numpy as np

from qdsega import stats


def test_wilson_interval_is_the_textbook_one():
    lo, hi = stats.wilson_interval(8, 10)
    assert 0.49 < lo < 0.5 and 0.94 < hi < 0.95  # the textbook 0.490-0.943
    lo, hi = stats.wilson_interval(0, 5)
    assert lo == 0.0 and 0.43 < hi < 0.44  # 0/5: 0-0.434
    assert all(math.isnan(v) for v in stats.wilson_interval(0, 0))


def test_bootstrap_interval_holds_the_mean_and_repeats():
    lo, hi = stats.bootstrap_interval(np.arange(10.0))
    assert lo < 4.5 < hi and hi - lo < 5
    assert stats.bootstrap_interval(np.arange(10.0)) == (lo, hi)
    assert all(math.isnan(v) for v in stats.bootstrap_interval(np.array([1.0])))
