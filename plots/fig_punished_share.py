"""Figure "lemma": per epoch, the share of training steps whose action lies in the punished set."""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from common import parse_dirs, load_config, runs_by_variant

from spinup_poison.utils.logger import read_progress  # noqa: E402


def main(argv):
    dirs, out = parse_dirs(argv, "punished_share.png", "fig_punished_share.py")
    fig, ax = plt.subplots(figsize=(6, 4))
    for root in dirs:
        for label, runs in runs_by_variant(root).items():
            if load_config(runs[0])["attack"] not in ("ae", "ai", "ap"):
                continue
            curves = [read_progress(r)["WantedShare"] for r in runs]
            n = min(map(len, curves))
            y = np.mean([c[:n] for c in curves], axis=0)
            ax.plot(np.arange(1, n + 1), y, label=f"{root.rstrip('/').split('/')[-1]} {label}")
    ax.set_xlabel("epoch")
    ax.set_ylabel("share of steps in the punished set")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"saved {out}")


if __name__ == "__main__":
    main(sys.argv[1:])
