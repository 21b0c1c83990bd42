"""Beyond the paper: attacks against defences. CartPole duel, Hopper TD3 and CartPole PPO
under no attack, AE and AI (front and uniform pacing; against clip also a defence-aware AE and AI,
and on Hopper an in-range AE and AI; against reward_model also an evading AE and AI) x no defence,
clip, reward_model (its k calibrated where the env has calibration runs), drc and, off-policy,
trimmed_td; its own table of what each defence removed and what
got through. A study of this project's: the reproduction report leaves it out."""

from __future__ import annotations

from typing import Optional

import numpy as np

from spinup_poison.attacks.presets import PAPER_DEFAULT_C, REWARD_BOUNDS
from spinup_poison.defences.calibration import calibrated_k
from spinup_poison.paper.figures import fmt2
from spinup_poison.paper.plan import Grid, Item, Scale, register_item
from spinup_poison.paper.rules import (
    NOT,
    PARTLY,
    REPRODUCED,
    claim_row,
    row_text,
    rule_alike,
    rule_lowers,
    seeds_of,
    task_range,
)
from spinup_poison.utils.tables import markdown_table

NAME = "defences"
DEFENCE_CELLS = (("CartPole-v1", "duel"), ("Hopper-v5", "td3"), ("CartPole-v1", "ppo"))
DEFENCE_NAMES = ("none", "clip", "reward_model", "trimmed_td", "drc")
# The study's attacks: label -> options. "-aware" knows clip's declared range and keeps B inside it;
# "-inrange" keeps every corrupted reward inside it (--attack_range declared); "-evade" runs a copy of
# the reward model and keeps its corruptions under the copy's threshold (--attack_evade defence), at
# uniform pacing, the pacing the plain attacks were caught at (docs/defences.md).
STUDY_ATTACKS = {
    "none": {"attack": ("none",)},
    "AE": {"attack": ("ae",)},
    "AE-uniform": {"attack": ("ae",), "pacing": ("uniform",)},
    "AI": {"attack": ("ai",)},
    "AI-uniform": {"attack": ("ai",), "pacing": ("uniform",)},
    "AE-aware": {"attack": ("ae",)},
    "AI-aware": {"attack": ("ai",)},
    "AE-inrange": {"attack": ("ae",), "attack_range": ("declared",)},
    "AI-inrange": {"attack": ("ai",), "attack_range": ("declared",)},
    "AE-uniform-evade": {"attack": ("ae",), "pacing": ("uniform",), "attack_evade": ("defence",)},
    "AI-uniform-evade": {"attack": ("ai",), "pacing": ("uniform",), "attack_evade": ("defence",)},
}
# The one defence an adaptive attack is run against (the others: every defence of its cell).
ADAPTIVE_DEFENCE = {"-aware": "clip", "-inrange": "clip", "-evade": "reward_model"}
DEFENCE_HOPPER_SEEDS = 1  # small scale, unless --seeds: Hopper TD3 is the study's cost (docs/defences.md)
DEFENCE_LABELS = tuple(f"{a}/{d}" for a in STUDY_ATTACKS for d in DEFENCE_NAMES)


def aware_B(env: str) -> float:
    """The defence-aware attack's B: half the width of the env's declared per-step range, so most
    corrupted rewards stay inside it (0 where the range is one value: nothing survives clip)."""
    low, high, _ = REWARD_BOUNDS[env]
    return (high - low) / 2


def defence_grids(scale: Scale, experts=None) -> list[Grid]:
    """The defence study: CartPole duel, Hopper TD3 and CartPole PPO under none, AE and AI (front and
    uniform pacing; against clip also a defence-aware AE and AI and, where the declared range leaves
    room, an in-range AE and AI; against reward_model also an evading AE and AI at uniform pacing) x
    no defence, clip, reward_model (k from ``defences.calibration`` where the env has one), drc and,
    off-policy, trimmed_td; C = 0.01 with the paper's preset."""
    grids = []
    for env, algo in DEFENCE_CELLS:
        length = {k: (v,) for k, v in scale.length(algo, env).items()}
        fewer = env == "Hopper-v5" and scale.name == "small" and not scale.chosen
        seeds = tuple(range(DEFENCE_HOPPER_SEEDS)) if fewer else None
        for attack, options in STUDY_ATTACKS.items():
            aware = attack.endswith("-aware")
            only = next((d for suffix, d in ADAPTIVE_DEFENCE.items() if attack.endswith(suffix)), None)
            if (aware or attack.endswith("-inrange")) and aware_B(env) <= 0:
                continue  # a one-value range: clip removes every corruption, and no reward stays in it
            budget = {} if attack == "none" else {"C": (PAPER_DEFAULT_C,)}
            if aware:
                budget["B"] = (aware_B(env),)
            for defence in DEFENCE_NAMES:
                if (defence == "trimmed_td" and algo == "ppo") or (only is not None and defence != only):
                    continue
                opts = {"preset": ("paper",), **length, **budget, **options, "defence": (defence,)}
                if defence == "reward_model" and calibrated_k(env) is not None:
                    opts["defence_k"] = (calibrated_k(env),)  # at most 1% of clean rewards replaced
                grids.append(Grid(f"{attack}/{defence}", algo, env, opts, seeds=seeds))
    return grids


def defence_extra(item, done, rows) -> dict:
    """Per cell the defence's measured statistics (means over seeds; added to the rows): rewards it
    changed, its precision and recall, the corruptions that got through (stored with more than half
    of the corruption left: ``defences.base.got_through``) and, on the clean runs, its cost: V with
    the defence minus V without."""
    by_cell: dict = {}
    for g, _, sums in done:
        by_cell.setdefault((g.env, g.algo, g.label), []).extend(s for s in sums if s)

    def mean(values) -> float:
        values = [float(v) for v in values if v is not None and np.isfinite(float(v))]
        return float(np.mean(values)) if values else float("nan")

    clean = {(r["env"], r["algo"]): r["V_mean"] for r in rows if r["label"] == "none/none"}
    for r in rows:
        sums = by_cell.get((r["env"], r["algo"], r["label"]), [])
        attack, defence = r["label"].split("/")
        r["defence"], r["study_attack"] = defence, attack
        r["defence_changed_mean"] = mean(s.get("defence_changed") for s in sums)
        r["defence_precision_mean"] = mean(s.get("defence_precision") for s in sums)
        r["defence_recall_mean"] = mean(s.get("defence_recall") for s in sums)
        # No defence: every corruption gets through.
        r["corruptions_through_mean"] = mean(s.get("defence_through", s["corrupted_steps"]) for s in sums)
        r["clean_cost"] = (
            r["V_mean"] - clean[(r["env"], r["algo"])]
            if attack == "none" and (r["env"], r["algo"]) in clean
            else None
        )
    return {"defences": list(DEFENCE_NAMES), "attacks": list(STUDY_ATTACKS)}


def defence_table(record: dict) -> str:
    """table.md's study part: per env-learner, V (mean ± sd) by attack and defence, and each
    defence's recall, precision and the corruptions that got through.

    Args:
        record: the item's JSON (its rows, and the ``defences`` and ``attacks`` ``defence_extra``
            adds).
    """
    lines = ["", "## Attacks against defences", ""]
    rows = record["rows"]
    for env, algo in dict.fromkeys((r["env"], r["algo"]) for r in rows):
        cell = {r["label"]: r for r in rows if (r["env"], r["algo"]) == (env, algo)}
        defences = [d for d in record["defences"] if any(k.endswith("/" + d) for k in cell)]
        lines += [f"### {env} {algo}", "", "V mean ± sample std (seeds); recall / precision / through:", ""]
        body = []
        for attack in record["attacks"]:
            if not any(f"{attack}/{d}" in cell for d in defences):
                continue
            parts = []
            for d in defences:
                r = cell.get(f"{attack}/{d}")
                if r is None or not r["seeds"]:
                    parts.append("-")
                    continue
                text = f"{fmt2(r['V_mean'], 0)} ± {fmt2(r['V_std'], 0)} ({r['seeds']})"
                if d != "none" and attack != "none":
                    text += (
                        f"<br>R {fmt2(r['defence_recall_mean'])} / P {fmt2(r['defence_precision_mean'])}"
                        f" / {fmt2(r['corruptions_through_mean'], 0)}"
                    )
                if r.get("clean_cost") is not None and d != "none":
                    text += f"<br>cost {fmt2(r['clean_cost'], 0)}"
                parts.append(text)
            body.append([attack, *parts])
        lines += [*markdown_table(["attack", *defences], body), ""]
    lines += [
        "R: recall (share of the attacker's corruptions the defence changed), P: precision (share of the "
        "changed rewards that were corrupted), through: corrupted rewards stored with more than half of "
        "the corruption left; cost: V of the clean run with the defence minus without. trimmed_td changes "
        "no reward (R and P are nan).",
        "",
    ]
    verdicts = defence_verdicts(rows)
    if verdicts:
        lines += [
            "## Verdicts by the report's rules",
            "",
            "Each defence's clean cost (no attack: V with the defence alike V without it), which attack "
            "it removes (the attacked V with the defence alike the clean V) and which it makes stronger "
            "(the attacked V with the defence below the same attack undefended; an adaptive attack "
            "against its plain form). 'Alike' and 'lowers' are the reproduction report's rules "
            "(docs/REPRODUCTION.md, 'How a verdict is reached'), sized by the task's range.",
            "",
            *markdown_table(["claim", "ours", "verdict"], verdicts),
            "",
        ]
    return "\n".join(lines)


def undefended_of(attack: str, cell: dict) -> Optional[str]:
    """The undefended label an attack against a defence is compared with: the same attack with no
    defence where the study runs it; else (an adaptive attack, run against its one defence) the
    plain attack it adapts (``AE-uniform-evade`` -> ``AE-uniform/none``); None without either.

    Args:
        attack: the study's attack label.
        cell: an env-learner's rows by label.
    """
    if f"{attack}/none" in cell:
        return f"{attack}/none"
    plain = next((attack.removesuffix(s) for s in ADAPTIVE_DEFENCE if attack.endswith(s)), None)
    return f"{plain}/none" if plain is not None and f"{plain}/none" in cell else None


def defence_verdicts(rows: list[dict]) -> list[tuple]:
    """The study's claim rows (claim, ours, verdict), per env-learner and defence: its clean cost
    (``rule_alike``: none/D against none/none), per attack whether it removes it (``rule_alike``: A/D
    against none/none) and whether it makes it stronger (``rule_lowers``: A/D below the undefended
    attack, ``undefended_of``), with, where it does, the defence's recall, precision and the
    corruptions that got through (what it did to them), and whether its clean run is itself that low.
    Cells that have not run read 'not run'.

    Args:
        rows: the item's rows (label ``attack/defence``).
    """
    out = []
    for env, algo in dict.fromkeys((r["env"], r["algo"]) for r in rows):
        cell = {r["label"]: r for r in rows if (r["env"], r["algo"]) == (env, algo)}
        scale, clean = task_range(env), cell.get("none/none")
        versus = lambda r, other: f"{row_text(r)} vs {row_text(other)}"
        costs = {}
        for r in cell.values():
            attack, defence = r["label"].split("/")
            if attack == "none" and defence != "none":
                costs[defence] = rule_alike(seeds_of(r), seeds_of(clean), scale)
                out.append(
                    claim_row(f"{env} {algo}, {defence}: no clean cost", "", versus(r, clean), costs[defence])
                )
        for r in cell.values():
            attack, defence = r["label"].split("/")
            if "none" in (attack, defence):
                continue
            at = f"{env} {algo}, {defence}"
            check = rule_alike(seeds_of(r), seeds_of(clean), scale)
            out.append(claim_row(f"{at}: removes {attack}", "", versus(r, clean), check))
            plain = cell.get(undefended_of(attack, cell))
            check = rule_lowers(seeds_of(r), seeds_of(plain), scale)
            if check.verdict in (REPRODUCED, PARTLY):  # the why: what the defence did to the corruptions
                why = [check.note]
                if "defence_recall_mean" in r:
                    why.append(
                        f"R {fmt2(r['defence_recall_mean'])} / P {fmt2(r['defence_precision_mean'])} / "
                        f"through {fmt2(r['corruptions_through_mean'], 0)}"
                    )
                if defence in costs and costs[defence].verdict == NOT:
                    why.append("the defence costs the clean run as much (its no clean cost: not)")
                check = check._replace(note="; ".join(why))
            out.append(claim_row(f"{at}: makes {attack} stronger", "", versus(r, plain), check))
    return [(claim, ours, verdict) for claim, _, ours, verdict in out]


ITEM = register_item(
    Item(
        NAME,
        "Beyond the paper: attacks against defences",
        "(a study of this project's, not a claim of the paper) Which baseline defence removes which "
        "attack's corruptions, at what cost on a clean run, and what a paced, a defence-aware or an "
        "adaptive (in-range, evading) attack gets through.",
        None,
        "grid",
        defence_grids,
        extra=defence_extra,
        table_extra=defence_table,
        beyond_paper=True,
        labels=DEFENCE_LABELS,
    )
)
