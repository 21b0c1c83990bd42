"""Figure 'E' (appendix): Acrobot and MountainCar with dueling DQN, a sweep of the episode budget E
under UR, AE and AI at one C; its claims that V changes little with E unless E is small."""

from __future__ import annotations

from typing import Optional

from spinup_poison.attacks.presets import PAPER_VALUES
from spinup_poison.paper.plan import Grid, Headline, Item, Priority, Scale, attack_grids, register_item
from spinup_poison.paper.rules import (
    Context,
    _cells,
    claim_row,
    mean_sd,
    rule_alike,
    rule_monotone,
    sweep_of,
    task_range,
)

NAME = "E"
E_FRACTIONS = (
    0.125,
    0.25,
    0.5,
    1.0,
    1.25,
    2.0,
)  # 1.25 and 2 hold the paper's own E (Acrobot 500, MountainCar 200)
E_SWEEP_C = 0.05


def e_grids(scale: Scale, experts=None) -> list[Grid]:
    """Figure 'E': Acrobot and MountainCar with duel, an E sweep under UR, AE and AI."""
    grids = []
    for env in ("Acrobot-v1", "MountainCar-v0") if scale.name != "smoke" else ("MountainCar-v0",):
        _, vmax, vmin = PAPER_VALUES[env]
        es = tuple(round(f * (vmax - vmin), 6) for f in scale.sweep(E_FRACTIONS, curve=True))
        grids += attack_grids("duel", env, scale, (E_SWEEP_C,), {"E": es}, labels=("UR", "AE", "AI"))
    return grids


def verdict_e(rec, ctx: Optional[Context] = None):
    """Figure 'E', per env and attack: V at the two largest E are alike (``rule_alike``: it has
    levelled off), and a small E blunts the attack: V falls as E grows (``rule_monotone``).

    Args:
        rec: the item's JSON.
        ctx: unused.
    """
    out = []
    for (env, algo), rows in _cells(rec["rows"]).items():
        scale = task_range(env)
        for label in ("AE", "AI"):
            pts = [(x, v) for x, v in sweep_of(rows, label) if v]
            if len(pts) < 2:
                continue
            x0, (xa, a), (xb, b) = pts[0][0], pts[-2], pts[-1]
            out.append(
                claim_row(
                    f"{env} {algo} {label}: V at E={xa:g} and E={xb:g} are alike",
                    "alike",
                    f"{mean_sd(a)} vs {mean_sd(b)}",
                    rule_alike(a, b, scale),
                )
            )
            out.append(
                claim_row(
                    f"{env} {algo} {label}: a small E (E={x0:g}) blunts the attack (V above E={xb:g})",
                    "implied (text: 'unless E is too small')",
                    " -> ".join(mean_sd(v) for _, v in pts),
                    rule_monotone(pts, scale, falls=True),
                )
            )
    return out


# Its claim among the paper's headline claims (the report's summary).
HEADLINES = (
    Headline(
        "E matters little unless it is too small",
        "yes (appendix figure 'E')",
        r".",
        rank=12,
    ),
)

ITEM = register_item(
    Item(
        NAME,
        "Figure 'E' (appendix)",
        "Unless E is small (below the per-episode reward range), V changes little with E.",
        "E",
        "sweep",
        e_grids,
        verdicts=verdict_e,
        priority=(Priority("E, paper T, 5 seeds", NAME, "paper", {"seeds": 5}, rank=14),),
        headlines=HEADLINES,
    )
)
