"""Paired bootstrap on hand-made paired data with known answers."""

import itertools

import numpy as np
import pytest
from grare_sim.errors import ConfigError
from grare_sim.metrics.stats import format_interval, paired_bootstrap, paired_differences


def test_constant_differences_give_a_zero_width_interval():
    res = paired_bootstrap(np.full(10, 2.5))
    assert res["mean"] == res["low"] == res["high"] == 2.5
    assert res["positive"] == 1.0 and res["n"] == 10 and res["significant"]


def test_symmetric_sample_contains_zero():
    res = paired_bootstrap([1.0, -1.0] * 10)
    assert res["mean"] == 0.0 and res["low"] < 0 < res["high"]
    assert res["positive"] == 0.5 and not res["significant"]
    assert "no significant difference" in format_interval(res)


def test_matches_a_direct_loop():
    d = np.array([3.0, -1.0, 4.0, 1.0, -5.0, 9.0, 2.0])
    res = paired_bootstrap(d, resamples=500, seed=3, level=0.9)
    rng = np.random.default_rng(3)
    draws = rng.integers(0, len(d), size=(500, len(d)))
    means = []
    for row in draws:  # one resample at a time
        total = 0.0
        for i in row:
            total += d[i]
        means.append(total / len(d))
    lo, hi = np.quantile(means, [0.05, 0.95])
    assert res["low"] == pytest.approx(lo) and res["high"] == pytest.approx(hi)
    assert res["positive"] == pytest.approx(5 / 7)


def test_quantiles_approach_the_exact_bootstrap_distribution():
    # n = 3 units: the exact bootstrap law of the mean enumerates 27 equally likely resamples
    d = np.array([0.0, 1.0, 5.0])
    values, counts = np.unique([np.mean(c) for c in itertools.product(d, repeat=3)], return_counts=True)
    cdf = np.cumsum(counts) / counts.sum()

    def inverse_cdf(p):  # smallest value whose exact CDF reaches p (no CDF step lies near 0.25 or 0.75)
        return values[np.searchsorted(cdf, p)]

    res = paired_bootstrap(d, resamples=200_000, seed=1, level=0.5)
    assert res["low"] == pytest.approx(inverse_cdf(0.25)) and res["high"] == pytest.approx(inverse_cdf(0.75))
    assert res["significant"]


def test_clear_effect_is_significant_and_seeded():
    rng = np.random.default_rng(0)
    d = 1.0 + rng.normal(0, 0.5, 40)
    a, b = paired_bootstrap(d, seed=7), paired_bootstrap(d, seed=7)
    assert a == b and a["significant"] and a["low"] > 0
    assert paired_bootstrap(d, seed=8)["low"] != a["low"]


def test_nan_units_dropped_and_empty_input():
    assert paired_bootstrap([1.0, np.nan, 3.0])["n"] == 2
    res = paired_bootstrap([])
    assert res["n"] == 0 and np.isnan(res["mean"]) and not res["significant"]


def test_bad_settings_fail_with_one_line():
    with pytest.raises(ConfigError, match="level"):
        paired_bootstrap([1.0], level=95)
    with pytest.raises(ConfigError, match="resamples"):
        paired_bootstrap([1.0], resamples=0)


def test_paired_differences_keep_common_finite_units():
    keys, d = paired_differences({1: 50.0, 2: 60.0, 3: 70.0}, {2: 80.0, 3: float("nan"), 4: 10.0})
    assert keys == [2] and d.tolist() == [20.0]
