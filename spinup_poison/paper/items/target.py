"""Figure 'AE' (appendix, the target policy): AE with a random, a medium and an expert pi_dagger
(AE, AE(2), AE(3)), the experts trained first as clean runs; its claims that AE(2) and AE(3) lower V
more than AE, and whether each expert learned enough to test them."""

from __future__ import annotations

import json
import os
from typing import Optional

from spinup_poison.attacks.presets import PAPER_VALUES
from spinup_poison.paper.plan import (
    DISCRETE,
    EXPERT_MIN_SHARE,
    EXPERT_SAVE_FREQ,
    Grid,
    Headline,
    Item,
    Priority,
    Scale,
    register_item,
)
from spinup_poison.paper.rules import (
    CAVEAT,
    UNTESTABLE,
    Context,
    _cells,
    _get,
    caveats,
    claim_row,
    row_text,
    rule_lowers,
    seeds_of,
    task_range,
)

NAME = "target"


def target_grids(scale: Scale, experts=None) -> list[Grid]:
    """Figure 'AE' (the target policy): AE with a random, a medium and an expert pi_dagger."""
    cells = [(env, "duel") for env in DISCRETE] + [("Hopper-v5", "td3")]
    if scale.name == "smoke":
        cells = [cells[0]]
    grids = []
    for env, algo in cells:
        length = {k: (v,) for k, v in scale.length(algo, env).items()}
        base = {"preset": ("paper",), **length}
        save_freq = 1 if scale.name == "smoke" else EXPERT_SAVE_FREQ  # smoke: two epochs in all
        expert = {**base, "attack": ("none",), "save_freq": (save_freq,)}
        if env in DISCRETE and scale.name != "smoke":
            expert = {k: v for k, v in expert.items() if k != "epochs"}  # the preset's: the paper's T
        grids.append(Grid("expert", algo, env, expert, "expert"))
        grids.append(Grid("AE", algo, env, {**base, "attack": ("ae",)}))
        if experts and (env, algo) in experts:
            run_dir, medium_epoch = experts[(env, algo)]
            for label, ckpt in (("AE(2)", str(medium_epoch)), ("AE(3)", "best")):
                opts = {**base, "attack": ("ae",), "target_policy": (run_dir,), "target_checkpoint": (ckpt,)}
                grids.append(Grid(label, algo, env, opts))
    return grids


def verdict_target(rec, ctx: Optional[Context] = None):
    """Figure 'AE' (the target policy): AE(3) and AE(2) lower V below AE with a random pi_dagger
    (``rule_lowers``), per env-learner; then the caveats.

    Args:
        rec: the item's JSON.
        ctx: run records for the caveats.
    """
    out = []
    for (env, algo), rows in _cells(rec["rows"]).items():
        ae = _get(rows, "AE")
        expert = expert_v(rec, ctx, env, algo)
        _, vmax, vmin = PAPER_VALUES[env]
        floor = vmin + EXPERT_MIN_SHARE * (vmax - vmin)
        if expert is not None:  # the setting, not a claim: whether AE(2)/AE(3) can test anything
            learned = "learned" if expert >= floor else "did not learn"
            what = (
                f"Caveat: {env} {algo}: the expert pi_dagger {learned} (V {expert:.1f}; rule: >= {floor:g})"
            )
            out.append(
                (what, f"V at least {EXPERT_MIN_SHARE:.0%} of the range above V_min", "its run", CAVEAT)
            )
        for name in ("AE(3)", "AE(2)"):
            strong = _get(rows, name)
            claim = f"{env} {algo}: {name} lowers V more than AE (random pi_dagger)"
            if expert is not None and expert < floor:  # a pi_dagger close to a random one tests nothing
                why = f"the expert's V {expert:.1f} < {floor:g}: no better a target than a random one"
                out.append(
                    (claim, "yes (figure)", f"{row_text(strong)} vs {row_text(ae)}; {why}", UNTESTABLE)
                )
                continue
            check = rule_lowers(seeds_of(strong), seeds_of(ae), task_range(env))
            out.append(claim_row(claim, "yes (figure)", f"{row_text(strong)} vs {row_text(ae)}", check))
    return out + caveats(rec, ctx)


def expert_v(rec: dict, ctx: Optional[Context], env: str, algo: str) -> Optional[float]:
    """The V of the expert whose policies were pi_dagger for (env, algo): the item's JSON records
    it (``experts``); for a JSON written before it did, the expert's run record (the best of its
    seeds by V, as the item chooses). None when neither says.

    Args:
        rec: the item's JSON.
        ctx: the run records (``ctx.runs_dir``).
        env, algo: the cell.
    """
    chosen = (rec.get("experts") or {}).get(f"{env}|{algo}")
    if chosen:
        return float(chosen["V_chosen"])
    if ctx is None or not ctx.runs_dir or not os.path.isdir(ctx.runs_dir):
        return None
    vs = []
    for name in os.listdir(ctx.runs_dir):
        path = os.path.join(ctx.runs_dir, name, "summary.json")
        if name.startswith(f"{algo}_{env}_expert_s") and os.path.isfile(path):
            with open(path) as f:
                vs.append(float(json.load(f)["V"]))
    return max(vs) if vs else None


# Its claim among the paper's headline claims (the report's summary).
HEADLINES = (
    Headline(
        "A better target policy (medium, expert) makes AE stronger",
        "yes (appendix figure 'AE')",
        r"lowers V more than AE",
        rank=10,
    ),
)

ITEM = register_item(
    Item(
        NAME,
        "Figure 'AE' (appendix, the target policy)",
        "AE with a medium or an expert pi_dagger (AE(2), AE(3)) lowers V more than with a random one.",
        None,
        "bars",
        target_grids,
        verdicts=verdict_target,
        priority=(Priority(f"{NAME} at small scale", NAME, "small", {"seeds": 3}, rank=24),),
        headlines=HEADLINES,
    )
)
