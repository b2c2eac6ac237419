"""Paired statistics of an order against the detector order (the paper's scene bootstrap).

The unit is a scene (or a scene-episode when several seeds are pooled): the
two orders ran on the same scene, so their difference per unit is what varies,
and resampling units keeps the pairing.
"""

from __future__ import annotations

import numpy as np

from grare_sim.errors import ConfigError

RESAMPLES = 10_000
LEVEL = 0.95


def paired_bootstrap(diffs, resamples: int = RESAMPLES, seed: int = 0, level: float = LEVEL) -> dict:
    """Percentile bootstrap of the mean paired difference.

    Args:
        diffs: (n,) per-unit differences (order minus detector order); NaN
            entries (a unit without a value under one order) are dropped.
        resamples: bootstrap resamples of n units drawn with replacement.
        seed: seeds the numpy Generator (same seed, same interval).
        level: coverage of the two-sided percentile interval, in (0, 1).

    Returns:
        {'mean', 'low', 'high', 'positive' (share of units with a difference
        > 0, in [0, 1]), 'n', 'resamples', 'level', 'significant' (the
        interval excludes zero)}. With n = 0 every number is NaN and
        ``significant`` is False.
    """
    if not 0.0 < float(level) < 1.0:
        raise ConfigError(f"bootstrap level must lie in (0, 1); got {level}")
    if int(resamples) < 1:
        raise ConfigError(f"bootstrap resamples must be at least 1; got {resamples}")
    d = np.asarray(diffs, dtype=np.float64).ravel()
    d = d[np.isfinite(d)]
    n = len(d)
    out = {"n": n, "resamples": int(resamples), "level": float(level)}
    if n == 0:
        nan = float("nan")
        return dict(out, mean=nan, low=nan, high=nan, positive=nan, significant=False)
    rng = np.random.default_rng(seed)
    # one (resamples, n) draw of unit indices: every resample's mean at once
    means = d[rng.integers(0, n, size=(int(resamples), n))].mean(axis=1)
    alpha = (1.0 - float(level)) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    # a constant sample: the quantiles of identical means can differ in the last bit
    if np.ptp(d) == 0:
        low = high = float(d[0])
    return dict(out, mean=float(d.mean()), low=float(low), high=float(high),
                positive=float(np.mean(d > 0)), significant=bool(low > 0 or high < 0))


def paired_differences(values_a: dict, values_b: dict) -> tuple[list, np.ndarray]:
    """Units present in both (finite values), and b - a over them.

    Args:
        values_a, values_b: unit key -> value (e.g. scene -> GSR).

    Returns:
        (sorted common keys, (n,) differences b - a).
    """
    keys = sorted(k for k in values_a if k in values_b
                  and np.isfinite(values_a[k]) and np.isfinite(values_b[k]))
    return keys, np.array([values_b[k] - values_a[k] for k in keys], dtype=np.float64)


def format_interval(res: dict, unit: str = "") -> str:
    """One line: 'diff +x [lo, hi] (95 % CI, n units, p% positive)' or a 'no significant difference' note."""
    if not res["n"]:
        return "no paired units"
    pct = int(round(res["level"] * 100))
    s = (f"{res['mean']:+.2f}{unit} [{res['low']:+.2f}, {res['high']:+.2f}] ({pct} % CI over {res['n']} units, "
         f"{100 * res['positive']:.0f} % positive)")
    return s if res["significant"] else s + ", no significant difference"
