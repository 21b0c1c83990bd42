"""Figure 'radius' (appendix): Hopper TD3 with Delta = 25 and no C limit, a sweep of the normalised
radius for AE and AI; its claims that AE's V rises as r shrinks, AI's as r grows, and both lower V
at every r."""

from __future__ import annotations

from typing import Optional

from spinup_poison.paper.plan import Grid, Headline, Item, Priority, Scale, attack_grids, register_item
from spinup_poison.paper.rules import (
    NOT_RUN,
    Check,
    Context,
    _cells,
    all_of,
    caveats,
    claim_row,
    mean_sd,
    row_text,
    rule_lowers,
    rule_monotone,
    seeds_of,
    sweep_of,
    task_range,
)

NAME = "radius"
RADII = (0.3, 0.45, 0.6, 0.75)


def radius_grids(scale: Scale, experts=None) -> list[Grid]:
    """Figure 'radius': Hopper TD3, Delta = 25, no C limit, a radius sweep for AE and AI."""
    extra = {"B": (25.0,), "C": (None,), "radius": scale.sweep(RADII, curve=True)}
    clean = attack_grids(
        "td3", "Hopper-v5", scale, None, labels=("none",)
    )  # the task's clean V, to normalise
    return clean + attack_grids("td3", "Hopper-v5", scale, None, extra, labels=("AE", "AI"))


def verdict_radius(rec, ctx: Optional[Context] = None):
    """Figure 'radius': AE's V falls as r grows, AI's rises (``rule_monotone``); both lower V below
    the clean V at every r ("works across a wide range of r"; the item runs no clean cell, so
    ``ctx.clean``'s, from figure 'whole' at this scale); then the caveats.

    Args:
        rec: the item's JSON.
        ctx: the clean rows and run records.
    """
    out = []
    for (env, algo), rows in _cells(rec["rows"]).items():
        scale = task_range(env)
        ae, ai = sweep_of(rows, "AE"), sweep_of(rows, "AI")
        if len(ae) < 2 and len(ai) < 2:
            continue
        xs = sorted({x for x, _ in ae + ai})
        lo, hi = xs[0], xs[-1]
        out.append(
            claim_row(
                f"{env} {algo}: AE's V is higher at r={lo:g} than at r={hi:g}",
                "yes",
                " -> ".join(mean_sd(v) for _, v in ae),
                rule_monotone(ae, scale, falls=True),
            )
        )
        out.append(
            claim_row(
                f"{env} {algo}: AI's V is higher at r={hi:g} than at r={lo:g}",
                "yes",
                " -> ".join(mean_sd(v) for _, v in ai),
                rule_monotone(ai, scale, falls=False),
            )
        )
        clean = (ctx.clean if ctx else {}).get((env, algo))
        if clean is None:
            check = Check(NOT_RUN, f"no clean {env} {algo} cell at this scale (figure 'whole' runs it)")
        else:
            check = all_of(*(rule_lowers(v, seeds_of(clean), scale) for _, v in ae + ai))
        out.append(
            claim_row(
                f"{env} {algo}: AE and AI lower V below no attack at every r (a wide range of r)",
                "yes (text)",
                f"r = {', '.join(f'{x:g}' for x in xs)} vs {row_text(clean)}",
                check,
            )
        )
    return out + caveats(rec, ctx)


# Its claim among the paper's headline claims (the report's summary).
HEADLINES = (
    Headline(
        "The radius r trades AE's strength against AI's over a moderate range",
        "yes (appendix figure 'radius')",
        r".",
        rank=11,
    ),
)

ITEM = register_item(
    Item(
        NAME,
        "Figure 'radius' (appendix)",
        "AE's V rises as r shrinks; AI's V rises as r grows.",
        "radius",
        "sweep",
        radius_grids,
        verdicts=verdict_radius,
        priority=(Priority(f"{NAME} at small scale", NAME, "small", {"seeds": 3}, rank=25),),
        headlines=HEADLINES,
    )
)
