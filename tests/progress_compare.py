"""Comparing a run's progress.txt with a recorded one, as the golden and old-run tests do.

CPUs of the machine kinds this project is tested on (an AMD EPYC with AVX2, Intel Xeons with
AVX-512) reassociate float sums differently in their BLAS and vector kernels, so the same seed
gives values that differ in the last digits, and those differences grow as a run goes on.
"""

import glob
import os

import numpy as np

from spinup_poison.utils.logger import TIME_COLUMNS

RTOL = 1e-5
# Columns whose values cancel: LossPi is a mean of normalised advantages (rounding noise about 0 in
# PPO), DeltaLoss* a difference of two losses. Each is compared to RTOL of the loss it comes from
# (at least 1), never to its own size.
CANCELLING = {"LossPi": "LossPi", "DeltaLossPi": "LossPi", "DeltaLossV": "LossV"}


def progress_mismatches(got: dict, want: dict, rtol: float = RTOL, rows=None, columns=None) -> list[str]:
    """One line per column of ``want`` (but the clocks) that ``got`` lacks or that differs from it.

    Args:
        got, want: ``read_progress`` dicts.
        rtol: the relative tolerance of every float.
        rows: the epochs' indices to compare (None: all; ``want`` and ``got`` must have as many).
        columns: the columns to compare (None: all of ``want``'s but the clocks).
    """
    out = []
    for c in columns or [c for c in want if c not in TIME_COLUMNS]:
        if c not in got:
            out.append(f"{c}: missing")
            continue
        a, b = np.asarray(got[c], dtype=float), np.asarray(want[c], dtype=float)
        if rows is not None:
            a, b = a[rows], b[rows]
        if a.shape != b.shape:
            out.append(f"{c}: {len(a)} epochs, want {len(b)}")
            continue
        atol = 1e-12
        if c in CANCELLING and CANCELLING[c] in want:
            atol = rtol * max(1.0, float(np.max(np.abs(np.asarray(want[CANCELLING[c]], dtype=float)))))
        bad = ~np.isclose(a, b, rtol=rtol, atol=atol, equal_nan=True)
        if bad.any():
            i = int(np.argmax(bad))
            out.append(f"{c}: epoch index {i}: {a[i]!r}, want {b[i]!r} (rtol {rtol:g}, atol {atol:g})")
    return out


def golden_files(golden_dir: str, key: str) -> list[str]:
    """Every recorded golden file of ``key``: ``<key>.progress.txt`` and one per further CPU kind,
    ``<key>.<kind>.progress.txt`` (the module docstring of tests/test_golden.py says which)."""
    first = os.path.join(golden_dir, f"{key}.progress.txt")
    return [first] + sorted(glob.glob(os.path.join(golden_dir, f"{key}.*.progress.txt")))
