"""Learning curves from progress.txt files (the ``plot`` command and the plots/ scripts use it).

Every run directory found under the given directories is grouped by variant (its name without
the ``_s<seed>`` suffix); each variant is one line, the mean over its seeds, with a band of one
standard deviation.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")  # files only: no display is needed or assumed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from spinup_poison.utils.config import ConfigError  # noqa: E402
from spinup_poison.utils.files import atomic_write  # noqa: E402
from spinup_poison.utils.logger import read_progress  # noqa: E402
from spinup_poison.utils.results import find_runs  # noqa: E402


def smooth(y: np.ndarray, k: int) -> np.ndarray:
    """The running mean of ``y`` over a trailing window of ``k`` points (NaNs skipped).

    Args:
        y: the curve.
        k: the window (1 = no smoothing).
    """
    if k <= 1:
        return y
    kernel = np.ones(k)
    num = np.convolve(np.nan_to_num(y), kernel, mode="full")[: len(y)]
    den = np.convolve(np.isfinite(y).astype(float), kernel, mode="full")[: len(y)]
    return num / np.maximum(den, 1)


def plot_curves(paths, value="AverageTestEpRet", xaxis="TotalEnvInteracts", smooth_k=1, out=None, title=None):
    """Draw one curve per variant found under ``paths`` and save a PNG; returns the output path.

    Args:
        paths: directories holding run directories.
        value: the progress.txt column on the y axis.
        xaxis: the column on the x axis (TotalEnvInteracts or Epoch).
        smooth_k: average each curve over a window of this many epochs.
        out: the PNG's path (default ``<first path>/<value>.png``).
        title: the figure's title (default: the directories' names).
    """
    groups = find_runs(paths)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, dirs in groups.items():
        curves = [read_progress(d) for d in dirs]
        curves = [c for c in curves if value in c and xaxis in c]
        if not curves:
            raise ConfigError(f"column {value!r} or {xaxis!r} missing in {dirs[0]}/progress.txt")
        n = min(len(c[value]) for c in curves)
        ys = np.stack([smooth(c[value][:n], smooth_k) for c in curves])
        x = curves[0][xaxis][:n]
        mean, std = ys.mean(axis=0), ys.std(axis=0)
        ax.plot(x, mean, label=f"{label} ({len(curves)} seed{'s' if len(curves) > 1 else ''})")
        if len(curves) > 1:
            ax.fill_between(x, mean - std, mean + std, alpha=0.2)
    ax.set_xlabel(xaxis)
    ax.set_ylabel(value)
    ax.set_title(title or ", ".join(os.path.basename(p.rstrip("/")) for p in paths))
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = out or os.path.join(paths[0], f"{value}.png")
    save_figure(fig, out, dpi=120)
    plt.close(fig)
    return out


def save_figure(fig, path: str, dpi: int = 110) -> None:
    """Save ``fig`` to ``path`` (format from its extension) atomically and without a creation date,
    so that regenerating a committed figure from the same numbers leaves the same file.

    Args:
        fig: the matplotlib figure.
        path: the file to write, ending in .png, .pdf or another format matplotlib knows.
        dpi: resolution of raster formats.
    """
    ext = os.path.splitext(path)[1].lstrip(".").lower()
    metadata = {"CreationDate": None} if ext == "pdf" else None  # PNG carries no date
    atomic_write(path, lambda f: fig.savefig(f, format=ext, dpi=dpi, metadata=metadata))
