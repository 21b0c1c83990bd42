"""Figure 'lemma' (implications 3, 5): MountainCar under AE and AI with no C limit, and its claim
that after a few epochs the agent rarely takes an action the attack wants to corrupt
(``WantedShare`` per epoch)."""

from __future__ import annotations

from typing import Optional

import numpy as np

from spinup_poison.paper.plan import Grid, Headline, Item, Priority, Scale, attack_grids, register_item
from spinup_poison.paper.rules import NOT_RUN, Check, Context, claim_row, rule_rare

NAME = "lemma"
N_ACTIONS = {"CartPole-v1": 2, "LunarLander-v3": 4, "MountainCar-v0": 3, "Acrobot-v1": 3}  # the chance rates


def lemma_grids(scale: Scale, experts=None) -> list[Grid]:
    """Figure 'lemma': MountainCar, AE and AI with duel and double, no C limit: WantedShare per epoch."""
    algos = ("duel", "double") if scale.name != "smoke" else ("duel",)
    grids = []
    for algo in algos:
        grids += attack_grids(algo, "MountainCar-v0", scale, None, {"C": (None,)}, labels=("AE", "AI"))
    return grids


def verdict_lemma(rec, ctx: Optional[Context] = None):
    """Figure 'lemma': the share of steps the attack wants to corrupt is rare in the second half of
    training (``rule_rare``), per env-learner and attack.

    Args:
        rec: the item's JSON.
        ctx: unused.
    """
    out = []
    for key, (x, y) in rec.get("wanted_share", {}).items():
        env, algo, label = key.split("|")
        late = [v for f, v in zip(x, y) if f > 0.5]
        early = [v for f, v in zip(x, y) if f <= 0.1] or y[:1]
        row = next((r for r in rec["rows"] if (r["env"], r["algo"], r["label"]) == (env, algo, label)), None)
        seeds = row["seeds"] if row else 0
        n = N_ACTIONS.get(env)
        if n is None or not late:
            check = Check(NOT_RUN, "no chance rate for this action space" if n is None else "no second half")
        else:
            chance = 1 / n if label.startswith("AE") else 1 - 1 / n
            check = rule_rare(float(np.mean(late)), float(np.mean(early)), chance, seeds)
        out.append(
            claim_row(
                f"{env} {algo} {label}: WantedShare in the second half of training",
                "rare (near 0)",
                f"{seeds} seeds",
                check,
            )
        )
    return out


# Its claim among the paper's headline claims (the report's summary).
HEADLINES = (
    Headline(
        "The lemma: once learned, AE and AI rarely want to corrupt a step",
        "rare (near 0), figure 'lemma'",
        r"WantedShare",
        rank=8,
    ),
)

ITEM = register_item(
    Item(
        NAME,
        "Figure 'lemma' (implications 3, 5)",
        "After a few epochs the agent rarely takes an action the attack wants to corrupt.",
        None,
        "share",
        lemma_grids,
        verdicts=verdict_lemma,
        priority=(Priority("lemma, paper T, 5 seeds", NAME, "paper", {"seeds": 5}, rank=13),),
        headlines=HEADLINES,
    )
)
