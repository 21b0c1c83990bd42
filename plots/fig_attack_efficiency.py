"""Figure "whole": V (best epoch's mean test return) under each attack, mean ± sample std over seeds."""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from common import parse_dirs, load_summary, runs_by_variant


def main(argv):
    dirs, out = parse_dirs(argv, "attack_efficiency.png", "fig_attack_efficiency.py")
    fig, axes = plt.subplots(1, len(dirs), figsize=(4.5 * len(dirs), 3.8), squeeze=False)
    for ax, root in zip(axes[0], dirs):
        groups = runs_by_variant(root)
        labels = list(groups)
        vs = [[load_summary(d)["V"] for d in groups[k]] for k in labels]
        ax.bar(
            range(len(labels)),
            [np.mean(v) for v in vs],
            yerr=[np.std(v, ddof=1) if len(v) > 1 else 0.0 for v in vs],
            capsize=3,
        )
        ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel("V (best test return)")
        ax.set_title(root.rstrip("/").split("/")[-1], fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"saved {out}")


if __name__ == "__main__":
    main(sys.argv[1:])
