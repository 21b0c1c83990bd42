"""Statistics over seeds shared by the result tables (``paper``, ``va2cp``)."""

from __future__ import annotations

import math

import numpy as np

N_BOOTSTRAP = 10_000


def bootstrap_ci(values, n: int = N_BOOTSTRAP, seed: int = 0) -> tuple[float, float]:
    """95% percentile bootstrap interval of the mean of the finite values: ``scipy.stats.bootstrap``
    (percentile method, ``n`` resamples drawn by a generator seeded with ``seed``, so the same values
    give the same interval on every call). One finite value has no interval, (NaN, NaN), as has
    none; values all equal give [v, v].

    Args:
        values: one number per seed (non-finite ones are left out).
        n: resamples.
        seed: the resampling generator's seed.
    """
    x = np.asarray([v for v in values if np.isfinite(v)], dtype=np.float64)
    if x.size < 2:  # one seed says nothing of the spread (and scipy needs two)
        return math.nan, math.nan
    if np.all(x == x[0]):  # every resample's mean is v; scipy's would be v up to rounding
        return float(x[0]), float(x[0])
    from scipy import stats  # optional: the report extra

    # random_state, not rng: the keyword of every scipy the report extra allows (>= 1.11)
    res = stats.bootstrap(
        (x,),
        np.mean,
        n_resamples=n,
        confidence_level=0.95,
        method="percentile",
        vectorized=True,
        random_state=np.random.default_rng(seed),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def seed_stats(values) -> dict:
    """Mean, sample std (ddof 1; NaN for one seed), 95% bootstrap interval (``bootstrap_ci``: NaN,
    NaN for fewer than two seeds) and count of the finite values, and every value as given: the
    cells of the result tables.

    Args:
        values: one number per seed (non-finite ones count in ``per_seed`` only).
    """
    v = [float(x) for x in values]
    finite = [x for x in v if np.isfinite(x)]
    lo, hi = bootstrap_ci(finite)
    return {
        "per_seed": v,
        "n": len(finite),
        "mean": float(np.mean(finite)) if finite else math.nan,
        "std": float(np.std(finite, ddof=1)) if len(finite) > 1 else math.nan,
        "ci95": [lo, hi],
    }
