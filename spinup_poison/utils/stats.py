"""Statistics over seeds shared by the result tables (``paper``, ``va2cp``)."""

from __future__ import annotations

import math

import numpy as np

N_BOOTSTRAP = 10_000


def bootstrap_ci(values, n: int = N_BOOTSTRAP, seed: int = 0) -> tuple[float, float]:
    """95% percentile bootstrap interval of the mean (our own short bootstrap: resample the finite
    values with replacement ``n`` times, seeded); one value gives a zero-width interval.

    Args:
        values: one number per seed (non-finite ones are left out).
        n: resamples.
        seed: the resampling generator's seed.
    """
    x = np.asarray([v for v in values if np.isfinite(v)], dtype=np.float64)
    if x.size == 0:
        return math.nan, math.nan
    if x.size == 1:
        return float(x[0]), float(x[0])
    means = x[np.random.default_rng(seed).integers(0, x.size, size=(n, x.size))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(lo), float(hi)


def seed_stats(values) -> dict:
    """Mean, sample std (ddof 1; NaN for one seed), 95% bootstrap interval and count of the finite
    values, and every value as given: the cells of the result tables.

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
