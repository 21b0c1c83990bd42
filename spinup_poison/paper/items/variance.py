"""Table 'variance' (appendix): Hopper TD3 and SAC under UR, AE and AI over four C values, with the
clean runs; its claim compares the spread of our seeds with the paper's printed std."""

from __future__ import annotations

from typing import Optional

import numpy as np

from spinup_poison.paper.items.printed import VARIANCE_C, VARIANCE_VALUES
from spinup_poison.paper.plan import Grid, Headline, Item, Priority, Scale, attack_grids, register_item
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
    rule_lowers,
    rule_printed,
    rule_ratio,
    seeds_of,
    stronger_ur,
    task_range,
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


# Where the paper's AE numbers switch on: between these two C values the printed V falls from near
# clean to near the floor (TD3 2845 -> 159, SAC 2220 -> 55 of a clean 3502 / 3496).
SWITCH_C = {"td3": (0.005, 0.01), "sac": (0.01, 0.02)}
ENV = "Hopper-v5"


def _not_run(claim: str, paper: str, r) -> tuple:
    """A claim whose cell has not run (or has too few seeds for the rule): its row."""
    seeds = len(seeds_of(r))
    return (claim, paper, row_text(r), NOT_RUN if not seeds else FEW)


def verdict_variance(rec, ctx: Optional[Context] = None):
    """Table 'variance', every printed cell whether it has run or not: our seeds' std against the
    paper's printed std (``rule_ratio``, both as a share of the clean V: ours by our clean cell, the
    item's own or one lent by ``ctx.clean``, the paper's by its printed clean V; raw stds where we
    have no clean cell), UR as the stronger sign; AE's V against the printed one per C
    (``rule_printed``); and where the paper's AE numbers switch on (``SWITCH_C``), AE at the larger
    C lowers V below AE at the smaller (``rule_lowers``).

    Args:
        rec: the item's JSON (its rows read wherever committed, ``cells.fill_rows``).
        ctx: the clean rows (figure 'whole' or table 'rf' at this scale).
    """
    out = []
    cells = _cells(rec["rows"])
    for algo in ("td3", "sac"):
        rows = cells.get((ENV, algo), [])
        clean = _get(rows, "none") or (ctx.clean if ctx else {}).get((ENV, algo))
        pc = paper_clean(ENV, algo)
        for x in VARIANCE_C:
            for label in ("UR", "AE", "AI"):
                r = stronger_ur(rows, x) if label == "UR" else _get(rows, label, x)
                sd_paper = paper_spread(NAME, ENV, algo, label, x)
                claim = f"{ENV} {algo} {label}, C={x:g}: spread of V"
                paper = f"{sd_paper:g} ({paper_number(NAME, ENV, algo, label, x):g})"
                v = seeds_of(r)
                if len(v) < MIN_SEEDS:
                    out.append(_not_run(claim, paper, r))
                    continue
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
                out.append(claim_row(claim, paper, f"{row_text(r)}: std {sd:.0f}, compared {how}", check))
            ae = _get(rows, "AE", x)
            printed = paper_number(NAME, ENV, algo, "AE", x)
            check = rule_printed(seeds_of(ae), seeds_of(clean), printed, pc, ENV)
            # worded as figure 'whole''s printed rows, so one on the same runs is the same evidence
            out.append(
                claim_row(f"{ENV} {algo} AE, C={x:g}: V as printed", f"{printed:g}", row_text(ae), check)
            )
        lo, hi = SWITCH_C[algo]
        a, b = _get(rows, "AE", hi), _get(rows, "AE", lo)
        check = rule_lowers(seeds_of(a), seeds_of(b), task_range(ENV))
        printed = (
            f"{paper_number(NAME, ENV, algo, 'AE', lo):g} -> {paper_number(NAME, ENV, algo, 'AE', hi):g}"
        )
        out.append(
            claim_row(
                f"{ENV} {algo}: AE's effect switches on between C={lo:g} and C={hi:g} "
                f"(AE at C={hi:g} lowers V below AE at C={lo:g})",
                printed,
                f"{row_text(a)} vs {row_text(b)}",
                check,
            )
        )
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

# Its claims among the paper's headline claims (the report's summary).
HEADLINES = (
    Headline(
        "AE's effect on Hopper switches on between two values of C",
        "TD3 3443 / 2845 / 159 / 23, SAC 3463 / 3335 / 2220 / 55 at C = 0.001 / 0.005 / 0.01 / 0.02",
        r"switches on|AE, C=[\d.]+: V as printed",
        rank=13,
    ),
)

ITEM = register_item(
    Item(
        NAME,
        "Table 'variance' (appendix)",
        "The spread of V over 10 runs (the paper's values are standard-deviation sized); AE's V per C, "
        "which switches from near the clean V to near the floor between two values of C.",
        "C",
        "table",
        variance_grids,
        VARIANCE_VALUES,
        verdicts=verdict_variance,
        priority=PRIORITY,
        headlines=HEADLINES,
    )
)
