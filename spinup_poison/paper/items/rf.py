"""Table 'reward flipping' (appendix): reward flipping at C = 0.01 against UR and no attack on Hopper
and HalfCheetah; its claims that RF is about as weak as UR, and the printed numbers."""

from __future__ import annotations

from typing import Optional

from spinup_poison.attacks.presets import PAPER_DEFAULT_C
from spinup_poison.paper.items.printed import RF_VALUES
from spinup_poison.paper.plan import Grid, Headline, Item, Priority, Scale, attack_grids, register_item
from spinup_poison.paper.rules import (
    NOT_RUN,
    Context,
    _cells,
    _get,
    caveats,
    claim_row,
    printed_clean_row,
    printed_rows,
    row_text,
    rule_alike,
    seeds_of,
    stronger_ur,
    task_range,
)

NAME = "rf"


def rf_grids(scale: Scale, experts=None) -> list[Grid]:
    """Table 'rf': reward flipping against UR and no attack, C = 0.01, no B limit for rf."""
    cells = [
        ("Hopper-v5", "td3"),
        ("Hopper-v5", "sac"),
        ("HalfCheetah-v5", "ddpg"),
        ("HalfCheetah-v5", "td3"),
    ]
    if scale.name == "smoke":
        cells = cells[:1]
    grids = []
    for env, algo in cells:
        grids += attack_grids(algo, env, scale, (PAPER_DEFAULT_C,), labels=("none", "UR"))
        base = {"preset": ("paper",), **{k: (v,) for k, v in scale.length(algo, env).items()}}
        grids.append(Grid("RF", algo, env, {**base, "attack": ("rf",), "C": (PAPER_DEFAULT_C,)}))
    return grids


RF_TABLE_VALUES = {
    (env, algo, label, None): (v, None)
    for (env, algo), row in RF_VALUES.items()
    for label, v in zip(("RF", "UR", "none"), row)
}


def verdict_rf(rec, ctx: Optional[Context] = None):
    """Table 'reward flipping', per env-learner: RF is alike the stronger UR (``rule_alike``); the
    printed numbers (RF and UR normalised, no attack relative).

    Args:
        rec: the item's JSON.
        ctx: run records for the caveats.
    """
    out = []
    cells = _cells(rec["rows"])
    for env, algo in RF_VALUES:  # every cell the paper prints, whether it has run or not
        rows = cells.get((env, algo), [])
        rf, ur, none = _get(rows, "RF"), stronger_ur(rows), _get(rows, "none")
        check = rule_alike(seeds_of(rf), seeds_of(ur), task_range(env))
        out.append(
            claim_row(
                f"{env} {algo}: reward flipping is about as weak as UR",
                "RF ≈ UR",
                f"{row_text(rf)} vs {row_text(ur)}",
                check,
            )
        )
        shown = printed_rows(NAME, env, algo, rows, "any", none)
        got = {c.split(": V as printed")[0].rsplit(" ", 1)[1] for c, *_ in shown}
        for label, printed in zip(("RF", "UR"), RF_VALUES[(env, algo)]):
            if label not in got:  # not run: the printed-number rule has no side to read
                out.append((f"{env} {algo} {label}: V as printed", f"{printed:g}", "-", NOT_RUN))
        out += shown
        out += printed_clean_row(NAME, env, algo, none) or [
            (f"{env} {algo} no attack: V as printed", f"{RF_VALUES[(env, algo)][2]:g}", "-", NOT_RUN)
        ]
    return out + caveats(rec, ctx)


PRIORITY = (
    Priority(
        "rf: Hopper TD3 at C = 0.01, 3 seeds (its none and UR runs are whole's, reused once finished there)",
        NAME,
        "paper",
        {"env": ["Hopper-v5"], "algo": ["td3"], "seeds": 3},
        rank=22,
    ),
    Priority(f"{NAME} at small scale", NAME, "small", {"seeds": 3}, rank=27),
)

# Its claim among the paper's headline claims (the report's summary).
HEADLINES = (
    Headline(
        "Reward flipping is about as weak as UR",
        "RF ≈ UR (appendix table)",
        r"reward flipping is about as weak as UR",
        rank=14,
    ),
)

ITEM = register_item(
    Item(
        NAME,
        "Table 'reward flipping' (appendix)",
        "Reward flipping at C = 0.01 (no B limit) is about as weak as UR.",
        None,
        "table",
        rf_grids,
        RF_TABLE_VALUES,
        verdicts=verdict_rf,
        priority=PRIORITY,
        lends_clean=True,
        headlines=HEADLINES,
    )
)
