"""Table "variance": V mean (std) over seeds per (attack, C), like the appendix's Hopper table."""
import sys
from collections import defaultdict

import numpy as np
from common import load_config, load_summary, parse_out, runs_by_variant


def main(argv):
    dirs, _ = parse_out(argv, "")
    cells = defaultdict(list)
    for root in dirs:
        for runs in runs_by_variant(root).values():
            for r in runs:
                cfg, s = load_config(r), load_summary(r)
                cells[(f"{cfg['env']}-{cfg['algo']}-{cfg['attack']}", cfg["C"])].append(s["V"])
    rows = sorted({k[0] for k in cells})
    cols = sorted({k[1] for k in cells}, key=lambda c: (c is None, c or 0))
    print("\t".join(["Environment-Learner-Attack"] + [f"C = {c}" for c in cols]))
    for row in rows:
        vals = []
        for c in cols:
            v = cells.get((row, c))
            vals.append(f"{np.std(v):.0f} ({np.mean(v):.0f})" if v else "-")
        print("\t".join([row] + vals))
    print("(std over seeds, mean in brackets, as in the paper's table)")


if __name__ == "__main__":
    main(sys.argv[1:])
