"""Learning curves from progress.txt files (the ``plot`` command and the plots/ scripts use it).

Every run directory found under the given directories is grouped by variant (its name without
the ``_s<seed>`` suffix); each variant is one line, the mean over its seeds, with a band of
mean ± 1 sample standard deviation (ddof=1, as every table of the project) over those seeds, at
each epoch all of them reached (a variant of one seed has no band). The figure says so: each
legend entry names its seed count and the legend's title what the line and band are. A damaged
progress.txt (a row with more or fewer fields than its header, a field that is not a number, a
header with no row, a last line cut off) and an output that cannot be written (a format other than
PNG, PDF or SVG, a parent that is a file or not writable) are refused in one line, before anything
is drawn.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")  # files only: no display is needed or assumed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from spinup_poison.utils.config import ConfigError  # noqa: E402
from spinup_poison.utils.files import DiskWriteError, atomic_write  # noqa: E402
from spinup_poison.utils.logger import read_progress  # noqa: E402
from spinup_poison.utils.results import check_progress, find_runs  # noqa: E402

FIGURE_FORMATS = ("png", "pdf", "svg")  # what ``plot --out`` may end in


def check_figure_path(path: str, flag: str = "--out") -> None:
    """Refuse, in one line and before anything is drawn, a figure path that cannot be written: a
    format other than ``FIGURE_FORMATS`` (by its extension), a directory, or a parent directory that
    is a file or not writable.

    Args:
        path: the figure's path.
        flag: how messages name it (``--out``).
    """
    ext = os.path.splitext(path)[1].lower()
    if ext.lstrip(".") not in FIGURE_FORMATS:
        allowed = ", ".join(f".{e}" for e in FIGURE_FORMATS[:-1]) + f" or .{FIGURE_FORMATS[-1]}"
        got = f"not {ext}" if ext else "it has no extension"
        raise ConfigError(f"{flag} {path}: a figure's name must end in {allowed} ({got})")
    if os.path.isdir(path):
        raise ConfigError(f"cannot write {flag} {path}: it is a directory")
    parent = os.path.dirname(os.path.abspath(path))
    while not os.path.exists(parent):  # the directories still to be made: the nearest existing one
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise ConfigError(f"cannot write {flag} {path}: {parent} is a file, not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"cannot write {flag} {path}: {parent} is not writable")


def read_curves(run_dir: str) -> dict[str, np.ndarray]:
    """The run's progress.txt as columns of floats (``logger.read_progress``), after checking that
    the file is whole (``results.check_progress``): a damaged file (a killed writer's half line, a
    stray field, a header with no row after it, a last line cut off) is a ConfigError naming the
    file and the line.

    Args:
        run_dir: the run directory.
    """
    check_progress(run_dir)
    return read_progress(run_dir)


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


def plot_curves(
    paths,
    value="AverageTestEpRet",
    xaxis="TotalEnvInteracts",
    smooth_k=1,
    out=None,
    title=None,
    per_seed=False,
):
    """Draw one curve per variant found under ``paths`` and save the figure; returns its path.

    Args:
        paths: directories holding run directories.
        value: the progress.txt column on the y axis.
        xaxis: the column on the x axis (TotalEnvInteracts or Epoch).
        smooth_k: average each curve over a window of this many epochs.
        out: the figure's path, ending in .png, .pdf or .svg (default ``<first path>/<value>.png``).
        title: the figure's title (default: the directories' names).
        per_seed: draw every seed's curve (thin, in its variant's colour) beside the mean instead of
            the band of ± 1 sample std: a cell whose seeds split between two outcomes shows both
            rather than a band between them.
    """
    name = "--out" if out is not None else "the figure"
    if out is not None:
        check_figure_path(out)
    groups = find_runs(paths)
    if out is None:
        out = os.path.join(paths[0], f"{value}.png")
        check_figure_path(out, name)
    curves_of = {}
    for label, dirs in groups.items():
        curves = [c for c in (read_curves(d) for d in dirs) if value in c and xaxis in c]
        if not curves:
            raise ConfigError(f"column {value!r} or {xaxis!r} missing in {dirs[0]}/progress.txt")
        curves_of[label] = curves
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, curves in curves_of.items():
        n = min(len(c[value]) for c in curves)
        ys = np.stack([smooth(c[value][:n], smooth_k) for c in curves])
        x = curves[0][xaxis][:n]
        mean = ys.mean(axis=0)
        std = ys.std(axis=0, ddof=1) if len(curves) > 1 else np.zeros_like(mean)  # sample std
        (line,) = ax.plot(x, mean, label=f"{label}: {_what_is_drawn(len(curves), per_seed)}")
        if per_seed:
            for y in ys:
                ax.plot(x, y, color=line.get_color(), lw=0.6, alpha=0.45)
        elif len(curves) > 1:
            ax.fill_between(x, mean - std, mean + std, alpha=0.2)
    ax.set_xlabel(xaxis)
    ax.set_ylabel(value + (f" (trailing mean over {smooth_k} epochs)" if smooth_k > 1 else ""))
    ax.set_title(title or ", ".join(os.path.basename(p.rstrip("/")) for p in paths))
    seeds = [len(c) for c in curves_of.values()]
    ax.legend(fontsize=8, title=legend_title(max(seeds), per_seed), title_fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    try:
        save_figure(fig, out, dpi=120)
    except (DiskWriteError, OSError) as e:  # what the checks above cannot foresee (a full disk)
        reason = getattr(e, "reason", None) or getattr(e, "strerror", None) or str(e)
        raise ConfigError(f"cannot write {name} {out}: {reason}") from None
    finally:
        plt.close(fig)
    return out


def _what_is_drawn(seeds: int, per_seed: bool) -> str:
    if seeds == 1:
        return "1 seed"
    return f"mean over {seeds} seeds" if per_seed else f"mean ± 1 std over {seeds} seeds"


def legend_title(most_seeds: int, per_seed: bool):
    """What the lines and bands of ``plot_curves`` are (the legend's title), None where no variant
    has more than one seed (each entry then says "1 seed").

    Args:
        most_seeds: the largest seed count of a variant.
        per_seed: thin lines of each seed instead of bands.
    """
    if most_seeds < 2:
        return None
    if per_seed:
        return "line: mean over seeds; thin lines: each seed"
    return "line: mean over seeds; band: ± 1 sample std (ddof=1)"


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
