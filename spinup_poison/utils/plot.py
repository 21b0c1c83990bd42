"""``python -m spinup_poison.run plot DIR [DIR ...] [--value AverageTestEpRet] [--smooth 1] [--out FILE.png]``

Learning curves from progress.txt files: every run directory found under the given directories is
grouped by variant (its name without the ``_s<seed>`` suffix); each variant is one line, the mean
over its seeds, with a band of one standard deviation. ``--smooth k`` averages each curve over a
window of k epochs. ``--xaxis`` picks the x column (TotalEnvInteracts or Epoch).
"""
from __future__ import annotations

import os
import re
from collections import defaultdict

import numpy as np

from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.logger import read_progress


def find_runs(paths: list[str]) -> dict[str, list[str]]:
    """Variant label -> run directories (those holding a non-empty progress.txt)."""
    groups = defaultdict(list)
    for root in paths:
        if not os.path.exists(root):
            raise ConfigError(f"no such directory: {root}")
        for dirpath, _, files in os.walk(root):
            if "progress.txt" in files and os.path.getsize(os.path.join(dirpath, "progress.txt")) > 0:
                label = re.sub(r"_s\d+$", "", os.path.basename(dirpath.rstrip("/")))
                groups[label].append(dirpath)
    if not groups:
        raise ConfigError(f"no progress.txt found under {', '.join(paths)}")
    return dict(sorted(groups.items()))


def smooth(y: np.ndarray, k: int) -> np.ndarray:
    if k <= 1:
        return y
    kernel = np.ones(k)
    num = np.convolve(np.nan_to_num(y), kernel, mode="full")[: len(y)]
    den = np.convolve(np.isfinite(y).astype(float), kernel, mode="full")[: len(y)]
    return num / np.maximum(den, 1)


def plot_curves(paths, value="AverageTestEpRet", xaxis="TotalEnvInteracts", smooth_k=1, out=None, title=None):
    """Draw the curves and save a PNG; returns the output path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def main(argv: list[str]) -> int:
    from spinup_poison.run import split_flags

    dirs = []
    while argv and not argv[0].startswith("--"):
        dirs.append(argv.pop(0))
    if not dirs:
        raise ConfigError("usage: python -m spinup_poison.run plot DIR [DIR ...] [--value COL] [--xaxis COL] "
                          "[--smooth K] [--out FILE.png] [--title TEXT]")
    flags = split_flags(argv)
    unknown = set(flags) - {"value", "xaxis", "smooth", "out", "title"}
    if unknown:
        raise ConfigError(f"unknown option(s) {sorted(unknown)}; valid: --value, --xaxis, --smooth, --out, --title")
    out = plot_curves(dirs, value=flags.get("value", ["AverageTestEpRet"])[0],
                      xaxis=flags.get("xaxis", ["TotalEnvInteracts"])[0],
                      smooth_k=int(flags.get("smooth", ["1"])[0]), out=flags.get("out", [None])[0],
                      title=" ".join(flags["title"]) if "title" in flags else None)
    print(f"saved {out}")
    return 0
