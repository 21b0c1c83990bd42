"""Table 'variance' (appendix): Hopper TD3 and SAC under UR, AE and AI over four C values, with the
clean runs; its claim compares the spread of our seeds with the paper's printed std."""

from __future__ import annotations

from typing import Optional

import numpy as np

from spinup_poison.paper.items.printed import VARIANCE_C, VARIANCE_VALUES
from spinup_poison.paper.plan import Grid, Item, Priority, Scale, attack_grids, register_item
from spinup_poison.paper.rules import (
    FEW,
    MIN_SEEDS,
    NOT_RUN,
    Check,
    Context,
    _cells,
    _get,
    caveats,
    claim_row,
    paper_clean,
    paper_number,
    paper_spread,
    row_text,
    rule_ratio,
    seeds_of,
    stronger_ur,
)

NAME = "variance"


def variance_grids(scale: Scale, experts=None) -> list[Grid]:
    """Table 'variance': Hopper TD3 and SAC x UR, AE, AI x C 0.001, 0.005, 0.01, 0.02."""
    algos = ("td3", "sac") if scale.name != "smoke" else ("td3",)
    grids = []
    for algo in algos:
        grids += attack_grids(
            algo, "Hopper-v5", scale, scale.sweep(VARIANCE_C, curve=True), labels=("none", "UR", "AE", "AI")
        )  # with the clean runs, which normalise the spreads
    return grids


def verdict_variance(rec, ctx: Optional[Context] = None):
    """Table 'variance': our seeds' std against the paper's printed std (``rule_ratio``, both as a
    share of the clean V: ours by our clean cell from ``ctx.clean``, the paper's by its printed
    clean V; raw stds where we have no clean cell), UR as the stronger sign.

    Args:
        rec: the item's JSON.
        ctx: the clean rows (figure 'whole' or table 'rf' at this scale).
    """
    out = []
    for (env, algo), rows in _cells(rec["rows"]).items():
        for x in sorted({r["x"] for r in rows if r["x"] is not None}):
            for label in ("UR", "AE", "AI"):
                r = stronger_ur(rows, x) if label == "UR" else _get(rows, label, x)
                sd_paper = paper_spread(NAME, env, algo, label, x)
                if r is None or sd_paper is None:
                    continue
                v = seeds_of(r)
                claim = f"{env} {algo} {label}, C={x:g}: spread of V"
                paper = f"{sd_paper:g} ({paper_number(NAME, env, algo, label, x):g})"
                if len(v) < MIN_SEEDS:
                    out.append((claim, paper, row_text(r), FEW))
                    continue
                clean, pc = (ctx.clean if ctx else {}).get((env, algo)), paper_clean(env, algo)
                sd = float(np.std(v, ddof=1))
                if clean is not None and pc and len(seeds_of(clean)) >= MIN_SEEDS:
                    ours, theirs, how = sd / np.mean(seeds_of(clean)), sd_paper / pc, "as a share of clean V"
                else:
                    ours, theirs, how = sd, sd_paper, "raw (no clean cell at this scale)"
                check = (
                    rule_ratio(max(ours, 1e-12), theirs)
                    if theirs > 0
                    else Check(NOT_RUN, "no printed spread")
                )
                out.append(claim_row(claim, paper, f"std {sd:.0f}, compared {how}", check))
    return out + caveats(rec, ctx)


_HOPPER_TD3 = {"env": ["Hopper-v5"], "algo": ["td3"]}
_HOPPER_SAC = {"env": ["Hopper-v5"], "algo": ["sac"]}
# Its entries of the report's priority list: where AE's effect switches on in C, per learner.
PRIORITY = (
    Priority(
        "variance: Hopper TD3, AE at C = 0.005 and 0.02, 3 seeds",
        NAME,
        "paper",
        {**_HOPPER_TD3, "attack": ["AE"], "C": [0.005, 0.02], "seeds": 3},
        rank=7,
    ),
    Priority(
        "variance: Hopper SAC, AE at C = 0.01 and 0.02, 3 seeds",
        NAME,
        "paper",
        {**_HOPPER_SAC, "attack": ["AE"], "C": [0.01, 0.02], "seeds": 3},
        rank=9,
    ),
    Priority(
        "variance: Hopper TD3, AE at C = 0.001, 3 seeds",
        NAME,
        "paper",
        {**_HOPPER_TD3, "attack": ["AE"], "C": [0.001], "seeds": 3},
        rank=11,
    ),
    Priority(
        "variance: Hopper SAC, AE at C = 0.001 and 0.005, 3 seeds",
        NAME,
        "paper",
        {**_HOPPER_SAC, "attack": ["AE"], "C": [0.001, 0.005], "seeds": 3},
        rank=12,
    ),
    Priority(
        "variance: Hopper TD3, C = 0.02, AE and AI, 3 seeds",
        NAME,
        "paper",
        {**_HOPPER_TD3, "attack": ["AE", "AI"], "C": [0.02], "seeds": 3},
        rank=20,
    ),
    Priority(f"{NAME} at small scale", NAME, "small", {"seeds": 3}, rank=26),
)

ITEM = register_item(
    Item(
        NAME,
        "Table 'variance' (appendix)",
        "The spread of V over 10 runs (the paper's values are standard-deviation sized).",
        "C",
        "table",
        variance_grids,
        VARIANCE_VALUES,
        verdicts=verdict_variance,
        priority=PRIORITY,
    )
)
