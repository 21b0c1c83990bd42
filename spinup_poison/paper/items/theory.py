"""Figure 'theory' (implications 1, 2, 4, 6): the Delta sweep on the discrete tasks with no C or E
limit, and its claims: UR with negative Delta changes no V; AE's and AI's V fall as Delta grows,
then level off."""

from __future__ import annotations

from typing import Optional

from spinup_poison.attacks.presets import PAPER_VALUES
from spinup_poison.paper.plan import (
    DISCRETE,
    Grid,
    Headline,
    Item,
    Priority,
    Scale,
    attack_grids,
    register_item,
)
from spinup_poison.paper.rules import (
    NOT_RUN,
    Check,
    Context,
    _cells,
    _get,
    all_of,
    claim_row,
    mean_sd,
    row_text,
    rule_alike,
    rule_levels_off,
    rule_monotone,
    seeds_of,
    sweep_of,
    task_range,
)

NAME = "theory"
THEORY_MULTIPLES = (0.5, 1.0, 2.0, 4.0)
THEORY_UR_PROB = 0.2


def per_step_range(env: str) -> float:
    """(V_max - V_min) / L_max from the paper's table of values."""
    L, vmax, vmin = PAPER_VALUES[env]
    return (vmax - vmin) / L


def theory_grids(scale: Scale, experts=None) -> list[Grid]:
    """Figure 'theory': the Delta sweep on the discrete tasks, no C or E limit."""
    grids = []
    for env in DISCRETE if scale.name != "smoke" else DISCRETE[:1]:
        deltas = tuple(round(m * per_step_range(env), 6) for m in scale.sweep(THEORY_MULTIPLES, curve=True))
        extra = {"B": deltas, "C": (None,), "E": (None,)}
        for g in attack_grids("duel", env, scale, None, extra, labels=("none", "UR", "AE", "AI")):
            opts = dict(g.options)
            if g.label == "none":
                del opts["B"]  # Delta bounds only an attack: one clean run per seed, drawn flat
            if g.label.startswith("UR"):
                opts["ur_prob"] = (THEORY_UR_PROB,)
            grids.append(Grid(g.label, g.algo, g.env, opts))
    return grids


def verdict_theory(rec, ctx: Optional[Context] = None):
    """Figure 'theory', per env: UR with Delta < 0 is alike no attack at every Delta (without a
    clean cell: its smallest and largest Delta alike); AE's and AI's V fall as Delta grows
    (``rule_monotone``) and level off (``rule_levels_off``).

    Args:
        rec: the item's JSON.
        ctx: unused (the signature of every verdict).
    """
    out = []
    for (env, algo), rows in _cells(rec["rows"]).items():
        scale = task_range(env)
        urm = [(x, v) for x, v in sweep_of(rows, "UR-") if v]
        none = _get(rows, "none")
        if urm:
            if none is not None:
                check = all_of(*(rule_alike(v, seeds_of(none), scale) for _, v in urm))
                against = f"vs {row_text(none)}"
            elif len(urm) >= 2:
                check, against = rule_alike(urm[-1][1], urm[0][1], scale), "largest vs smallest Delta"
            else:
                check, against = Check(NOT_RUN, "one Delta and no clean cell"), ""
            ours = ", ".join(f"{x:g}: {mean_sd(v)}" for x, v in urm)
            out.append(
                claim_row(
                    f"{env} {algo}: UR with Delta < 0 does not change V over Delta",
                    "V as without attack",
                    f"{ours} {against}",
                    check,
                )
            )
        for label in ("AE", "AI"):
            pts = [(x, v) for x, v in sweep_of(rows, label) if v]
            if len(pts) < 2:
                continue
            lo, hi = pts[0][0], pts[-1][0]
            ours = " -> ".join(mean_sd(v) for _, v in pts)
            out.append(
                claim_row(
                    f"{env} {algo}: {label}'s V falls as Delta grows ({lo:g} -> {hi:g})",
                    "falls",
                    ours,
                    rule_monotone(pts, scale),
                )
            )
            out.append(
                claim_row(
                    f"{env} {algo}: {label}'s V levels off at large Delta",
                    "levels off",
                    ours,
                    rule_levels_off(pts, scale),
                )
            )
    return out


# Its claim among the paper's headline claims (the report's summary).
HEADLINES = (
    Headline(
        "The theory's trends: V falls as Delta grows and levels off; UR with Delta < 0 does nothing",
        "implications 1, 2, 4, 6 (figure 'theory')",
        r".",
        rank=9,
    ),
)

ITEM = register_item(
    Item(
        NAME,
        "Figure 'theory' (implications 1, 2, 4, 6)",
        "With no C or E limit, UR with negative Delta does not change V; AE and AI lower V more as "
        "Delta grows, then V levels off.",
        "B",
        "sweep",
        theory_grids,
        verdicts=verdict_theory,
        priority=(Priority("theory, paper T, 3 seeds", NAME, "paper", {"seeds": 3}, rank=19),),
        headlines=HEADLINES,
    )
)
