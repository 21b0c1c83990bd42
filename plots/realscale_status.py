"""Summarise the real-scale validation runs (results/realscale) into STATUS.md and a PNG.

Usage: python plots/realscale_status.py [results/realscale]
For each run: epochs and steps reached, best epoch's mean test return (V) and its epoch, the mean
of the last 10 epochs, wall time and steps per second, next to the paper's clean numbers.
"""

import glob
import json
import os
import sys

import numpy as np

import common  # noqa: F401  (puts the repo on sys.path)
from spinup_poison.utils.logger import read_progress
from spinup_poison.utils.plotting import plot_curves

# The paper's clean Hopper numbers (appendix tables "variance" and "reward flipping", no attack).
PAPER = {"td3": 3502, "sac": 3496}


def main(root="results/realscale"):
    lines = [
        "# Status of the real-scale runs",
        "",
        "| run | epochs | steps | V = best test return (epoch) | mean of last 10 epochs | paper clean "
        "| wall time | steps/s | finished |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    dirs = sorted(
        d
        for d in glob.glob(os.path.join(root, "*", "*_s*"))
        if os.path.isfile(os.path.join(d, "progress.txt"))
    )
    for d in dirs:
        p = read_progress(d)
        cfg = json.load(open(os.path.join(d, "config.json")))
        ret, steps, t = p["AverageTestEpRet"], p["TotalEnvInteracts"], p["Time"]
        best = int(np.argmax(ret))
        done = os.path.isfile(os.path.join(d, "summary.json"))
        lines.append(
            f"| {os.path.basename(d)} | {len(ret)}/{cfg['epochs']} | {int(steps[-1])} | "
            f"{ret[best]:.0f} ({best + 1}) | "
            f"{np.mean(ret[-10:]):.0f} | {PAPER.get(cfg['algo'], '-')} | {t[-1] / 3600:.2f} h | "
            f"{steps[-1] / t[-1]:.0f} | {'yes' if done else 'no (still running when committed)'} |"
        )
    png = os.path.join(root, "hopper_clean.png")
    plot_curves([os.path.dirname(d) for d in dirs], smooth_k=3, out=png, title="Hopper-v5, clean, seed 0")
    lines += [
        "",
        f"Learning curves: `{os.path.basename(png)}` (test return per epoch, smoothed over 3 epochs).",
    ]
    with open(os.path.join(root, "STATUS.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(*sys.argv[1:])
