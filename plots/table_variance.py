"""Table "variance": the std of V over seeds (mean in brackets) per variant and C, like the appendix's
Hopper table.

Runs are grouped by their whole variant (every option but the seed and the paths), so variants that
differ in UR's sign, the target policy, the radius, B or E are separate rows. The paper's table
calls its values "variance", but they are the size of a standard deviation (for example 106 around
a mean of 3468), so this table prints the standard deviation.

Usage: python plots/table_variance.py DIR [DIR ...]
"""

import sys

import numpy as np
from common import find_runs, group_by_variant, load_summary, parse_dirs

NAME = ("env", "algo", "attack")


def variance_table(dirs: list[str]) -> list[str]:
    """The table's lines (tab-separated) for the finished runs under ``dirs``."""
    runs = [d for group in find_runs(dirs, marker="summary.json").values() for d in group]
    groups = group_by_variant(runs)
    keys = {k for opts, _ in groups for k in opts}
    varying = {k for k in keys if len({repr(opts.get(k)) for opts, _ in groups}) > 1}
    cells, columns = {}, {}
    for opts, run_dirs in groups:
        c = opts.get("C")
        label = "-".join(str(opts.get(k)) for k in NAME)
        extra = [f"{k}={opts.get(k)}" for k in sorted(varying) if k not in NAME and k != "C"]
        row = label + (f" ({', '.join(extra)})" if extra else "")
        cells[(row, repr(c))] = [load_summary(d)["V"] for d in run_dirs]
        columns[repr(c)] = c
    cols = sorted(columns, key=lambda k: (columns[k] is None, columns[k] or 0))
    lines = ["\t".join(["Environment-Learner-Attack"] + [f"C = {columns[c]}" for c in cols])]
    for row in sorted({r for r, _ in cells}):
        vals = []
        for c in cols:
            v = cells.get((row, c))
            std = np.std(v, ddof=1) if len(v) > 1 else float("nan")  # sample std, as every table
            vals.append(f"{std:.0f} ({np.mean(v):.0f}; {len(v)} seeds)" if v else "-")
        lines.append("\t".join([row] + vals))
    lines.append(
        "(standard deviation of V over seeds, mean in brackets; the paper's 'variance' values are "
        "standard-deviation sized)"
    )
    return lines


def main(argv):
    dirs, _ = parse_dirs(argv, "", "table_variance.py")
    print("\n".join(variance_table(dirs)))


if __name__ == "__main__":
    main(sys.argv[1:])
