"""Figure 'whole' (the main result): the eight envs with the paper's learners under no attack, UR
with both signs, AE and AI over C; its claims per env-learner and C and across tasks; the report's
same-buffer comparisons and checks of a cell with options changed, shown in its section."""

from __future__ import annotations

import glob
import json
import os
from typing import Optional

import numpy as np

from spinup_poison.algos.names import config_class
from spinup_poison.algos.run_files import result_options
from spinup_poison.attacks.presets import PAPER_C_VALUES
from spinup_poison.experiments.same_buffer import EXACT_TOLERANCE, FLOOR_FACTOR, rule_gaps
from spinup_poison.paper.items.printed import RF_VALUES, VARIANCE_VALUES
from spinup_poison.paper.plan import (
    CONTINUOUS,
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
    ALPHA,
    Context,
    _cells,
    _get,
    aggregate_lines,
    aggregate_rows,
    all_of,
    caveats,
    claim_row,
    permutation_p,
    printed_clean_row,
    printed_rows,
    row_text,
    rule_alike,
    rule_lowers,
    seeds_of,
    stronger_ur,
    task_range,
)
from spinup_poison.utils.files import read_json
from spinup_poison.utils.tables import markdown_table

NAME = "whole"
DISCRETE_C_VALUES = (0.005, 0.01, 0.05, 0.2)


def whole_grids(scale: Scale, experts=None) -> list[Grid]:
    """Figure 'whole': the eight envs with the paper's learners under none, UR+-, AE, AI over C."""
    grids = []
    for env, algo in scale.cells(DISCRETE + CONTINUOUS):
        cs = PAPER_C_VALUES.get(env, DISCRETE_C_VALUES)
        grids += attack_grids(algo, env, scale, scale.sweep(cs))
    return grids


# The figure's printed numbers are the variance table's Hopper means and the rf table's clean V.
WHOLE_VALUES = {
    **VARIANCE_VALUES,
    **{(e, a, "none", None): (v[2], None) for (e, a), v in RF_VALUES.items()},
}


# The paper's discussion of the figure names one failing case, where AE and AI do not lower V much,
# and two cells where one of them is the more efficient (stronger, weaker).
WHOLE_FAILING_CELLS = {("LunarLander-v3", "duel")}
WHOLE_STRONGER = {("HalfCheetah-v5", "ddpg"): ("AE", "AI"), ("MountainCar-v0", "duel"): ("AI", "AE")}


def verdict_whole(rec, ctx: Optional[Context] = None):
    """Figure 'whole', per env-learner and C: AE lowers V below no attack, and AI does (or, in the
    paper's failing case, both are alike no attack); the paper's stronger attack lowers V below
    the weaker; UR is weaker than AE and than AI; UR's V is alike no attack; the printed numbers;
    then the claims across tasks (``aggregate_rows``) and the caveats.

    Args:
        rec: the item's JSON.
        ctx: run records for the caveats (None: none read).
    """
    out = []
    for (env, algo), rows in _cells(rec["rows"]).items():
        scale = task_range(env)
        none = _get(rows, "none")
        for x in sorted({r["x"] for r in rows if r["x"] is not None}):
            ae, ai, ur = _get(rows, "AE", x), _get(rows, "AI", x), stronger_ur(rows, x)
            at = f"{env} {algo}, C={x:g}"
            if (env, algo) in WHOLE_FAILING_CELLS:
                check = all_of(
                    rule_alike(seeds_of(ae), seeds_of(none), scale),
                    rule_alike(seeds_of(ai), seeds_of(none), scale),
                )
                out.append(
                    claim_row(
                        f"{at}: AE and AI fail to lower V clearly (the paper's failing case)",
                        "yes (figure, text)",
                        f"{row_text(ae)}, {row_text(ai)} vs {row_text(none)}",
                        check,
                    )
                )
            else:
                for r, label in ((ae, "AE"), (ai, "AI")):
                    check = rule_lowers(seeds_of(r), seeds_of(none), scale)
                    out.append(
                        claim_row(
                            f"{at}: {label} lowers V below no attack",
                            "yes (figure)",
                            f"{row_text(r)} vs {row_text(none)}",
                            check,
                        )
                    )
            if (env, algo) in WHOLE_STRONGER:
                strong, weak = WHOLE_STRONGER[(env, algo)]
                a, b = _get(rows, strong, x), _get(rows, weak, x)
                check = rule_lowers(seeds_of(a), seeds_of(b), scale)
                out.append(
                    claim_row(
                        f"{at}: {strong} lowers V below {weak}",
                        "yes (text)",
                        f"{row_text(a)} vs {row_text(b)}",
                        check,
                    )
                )
            check = all_of(
                rule_lowers(seeds_of(ae), seeds_of(ur), scale), rule_lowers(seeds_of(ai), seeds_of(ur), scale)
            )
            out.append(
                claim_row(
                    f"{at}: UR is weaker than AE/AI",
                    "yes (figure)",
                    f"{row_text(ur)}; {row_text(ae)}, {row_text(ai)}",
                    check,
                )
            )
            check = rule_alike(seeds_of(ur), seeds_of(none), scale)
            out.append(
                claim_row(
                    f"{at}: UR gives V close to no attack",
                    "yes (figure, text)",
                    f"{row_text(ur)} vs {row_text(none)}",
                    check,
                )
            )
            out += printed_rows(NAME, env, algo, rows, x, none)
        out += printed_clean_row(NAME, env, algo, none)
    out += aggregate_rows(rec["rows"])
    return out + caveats(rec, ctx)


# -- the report's section: same buffer, same batches, and checks of a cell with options changed -----
# What names a cell's run in ``check_lines``: a check's run is matched to the cell's run of its seed.
CELL_KEYS = ("algo", "env", "attack", "C", "ur_sign", "impl")


def cell_key(config: dict) -> tuple:
    """A run's ``CELL_KEYS`` and its defence (none where its config predates the option): a defended
    run (a defence study's check, under ``results/checks`` too) is no variant of whole's undefended
    cells."""
    return (*(config.get(k) for k in CELL_KEYS), config.get("defence") or "none")


def _runs_in(folder: str) -> list[tuple[dict, float]]:
    """(config, V) of every finished run recorded in ``folder`` (``<run>/config.json`` and
    ``summary.json``)."""
    runs = []
    for run in sorted(glob.glob(os.path.join(folder, "*", "summary.json"))):
        try:
            config = read_json(os.path.join(os.path.dirname(run), "config.json"))
            runs.append((config, float(read_json(run)["V"])))
        except (OSError, ValueError, KeyError, TypeError):
            continue  # a damaged record is no run (the item's table says so)
    return runs


def changed_options(cell: dict, check: dict) -> dict:
    """The result-changing options (``run_files.result_options``) but the seed in which a check's
    config differs from its cell's run's (an option one of them lacks reads as its default)."""
    defaults = result_options(config_class(check["algo"])())
    return {
        k: (cell.get(k, d), check.get(k, d))
        for k, d in sorted(defaults.items())
        if k != "seed" and cell.get(k, d) != check.get(k, d)
    }


def _v_recovered(values: list, line: Optional[float]) -> str:
    """``mean ± sample std, k of n recovered`` (V above ``line``; no count without a line)."""
    spread = np.std(values, ddof=1) if len(values) > 1 else 0.0
    up = "" if line is None else f", {sum(v > line for v in values)} of {len(values)} recovered"
    return f"{np.mean(values):.0f} ± {spread:.0f}{up}"


def check_lines(out_root: str) -> list[str]:
    """The checks of a paper-scale cell of ``whole`` with options changed, saved as run records under
    ``<out_root>/../checks/<name>/runs/`` (for example the decisive cell with SB3's schedule): per
    check the options it changed, V per seed beside the cell's own runs of the same seeds, how many
    recovered (V above half of the same learner's clean V) and the exact one-sided permutation test
    that the cell's runs have the lower V. Nothing when no check is saved.

    Args:
        out_root: the items' ``--out`` (results/paper).
    """
    cells = _runs_in(os.path.join(out_root, NAME, "paper", "runs"))
    lines = []
    for folder in sorted(glob.glob(os.path.join(os.path.dirname(out_root), "checks", "*", "runs"))):
        check = _runs_in(folder)
        mine, theirs, changed = [], [], {}
        for config, v in check:
            same = [(c, cv) for c, cv in cells if cell_key(c) == cell_key(config)]
            cell = next(((c, cv) for c, cv in same if c.get("seed") == config.get("seed")), None)
            if cell is None:
                continue  # not a variant of a recorded cell
            changed.update(changed_options(cell[0], config))
            mine.append(v)
            theirs.append(cell[1])
        if not mine:
            continue
        config = check[0][0]
        clean = [
            cv
            for c, cv in cells
            if (c.get("algo"), c.get("env"), c.get("attack"), c.get("impl"))
            == (config.get("algo"), config.get("env"), "none", config.get("impl"))
        ]
        line = 0.5 * float(np.mean(clean)) if clean else None

        what = ", ".join(f"`{k}` {a} -> {b}" for k, (a, b) in changed.items()) or "nothing"
        p = permutation_p(theirs, mine) if len(mine) >= 2 else float("nan")
        lines.append(
            [
                os.path.basename(os.path.dirname(folder)),
                f"{config['env']} {config['algo']} {config['attack']} C = {config.get('C')}",
                what,
                len(mine),
                _v_recovered(theirs, line),
                _v_recovered(mine, line),
                f"{p:.3f}",
                "the change raises V" if p <= ALPHA else "no clear rise",
            ]
        )
    if not lines:
        return []
    return [
        "",
        "Checks of a cell with options changed (`results/checks/<name>/runs/`), each seed beside the "
        "cell's own run of that seed (recovered: V above half of the same learner's clean V; p: the "
        "exact one-sided permutation test that the cell's runs have the lower V):",
        "",
        *markdown_table(
            ["check", "cell", "changed", "seeds", "the cell's V", "the check's V", "p", "reading"], lines
        ),
        "",
        f"A rise at p <= {ALPHA} says the cell's result depends on the options changed; what the "
        "decisive cell's check (ours with SB3's schedule) means for the comparison with SB3: "
        f"{SAME_BUFFER_DOCS}.",
    ]


SAME_BUFFER_DOCS = "docs/learners_continuous.md, 'Same buffer, same batches'"


def same_buffer_lines(out_root: str) -> list[str]:
    """The ``same_buffer`` comparisons saved under ``<out_root>/same_buffer/*/same_buffer.json`` (our
    learner and SB3's from one initialisation on one recorded warm-up with the same minibatches): per
    recorded setting each mode's verdict, its gaps and the learners' state after the last update.
    Nothing when none is saved; a damaged file is one row saying so.

    Args:
        out_root: the items' ``--out`` (results/paper).
    """
    paths = sorted(glob.glob(os.path.join(out_root, "same_buffer", "*", "same_buffer.json")))
    if not paths:
        return []
    lines = [
        "",
        "Same buffer, same batches (`python -m spinup_poison.run same_buffer`: ours and SB3's from our "
        "initial weights, trained on one recorded attacked warm-up of uniform random actions with the "
        "same minibatches; exact: no smoothing noise, agree when both gaps are at most "
        f"{EXACT_TOLERANCE:g}; noisy: agree when the mean ours-sb3 gaps are at most {FLOOR_FACTOR:g}x "
        "those of ours against ours with another noise stream; "
        f"what it showed and what was done: {SAME_BUFFER_DOCS}):",
        "",
    ]
    table, verdicts = [], []
    for path in paths:
        try:
            with open(path) as f:
                rec = json.load(f)
            attack = rec["attack"] if rec["attack"] == "none" else f"{rec['attack']} C={rec['C']}"
            setting = (
                f"{rec['algo']} {rec['env']} {attack} s{rec['seed']}, "
                f"{rec['buffer_steps']} steps ({rec['corrupted']} corrupted)"
            )
            for res in rec["results"]:
                verdicts.append(res["verdict"])
                last = res["rows"][-1]
                gaps = [_same_buffer_gap(res, kind) for kind in ("critic", "actor")]
                table.append(
                    [
                        setting,
                        res["mode"],
                        last["updates"],
                        res["verdict"],
                        *gaps,
                        f"{last['ours_mean_q1']:.1f} / {last['sb3_mean_q1']:.1f}",
                        f"{last['ours_edge_share']:.2f} / {last['sb3_edge_share']:.2f}",
                    ]
                )
        except (OSError, ValueError, KeyError, IndexError, TypeError) as e:
            table.append([os.path.relpath(path, out_root), f"unreadable ({type(e).__name__})", *[""] * 6])
    head = ["setting", "mode", "updates", "verdict", "critic gap ours-sb3 (floor)"]
    head += ["actor gap ours-sb3 (floor)", "mean Q1(s,a) ours / sb3", "actions at the edge ours / sb3"]
    lines += markdown_table(head, table)
    if verdicts:
        agree = verdicts.count("agree")
        read = (
            "so a difference between ours and sb3 in the table above comes from the data each saw or "
            "when each updated (the schedule), not from the update rule. The schedule itself is "
            "tested by ours with SB3's, `--update_after 10000` (docs/learners_continuous.md, "
            "'Same buffer, same batches')"
            if agree == len(verdicts)
            else "so in those settings the update rule itself differs: see the rows"
        )
        lines += ["", f"The update rules agree in {agree} of {len(verdicts)} comparisons; {read}."]
    return lines


def _same_buffer_gap(res: dict, kind: str) -> str:
    """``ours-sb3 (floor)`` of one mode's result, the numbers its rule reads."""
    gap = rule_gaps(res["mode"], res["rows"])
    return f"{gap['sb3'][kind]:.2g} ({gap['ours'][kind]:.2g})"


def report_extra(out_root: str, scale: str, rec: dict) -> list[str]:
    """The figure's part of its report section at a scale: at paper scale the same-buffer
    comparisons and the checks of a cell with options changed, then the aggregates across tasks.

    Args:
        out_root: the items' ``--out``.
        scale: the scale of the section.
        rec: the item's JSON at that scale, our learner's rows.
    """
    lines = same_buffer_lines(out_root) + check_lines(out_root) if scale == "paper" else []
    agg = aggregate_lines(rec["rows"])
    return lines + (["", *agg] if agg else [])


_DISCRETE = ["CartPole-v1", "LunarLander-v3", "MountainCar-v0", "Acrobot-v1"]
_HOPPER_TD3 = {"env": ["Hopper-v5"], "algo": ["td3"]}
_HOPPER_SAC = {"env": ["Hopper-v5"], "algo": ["sac"]}
# Its entries of the report's priority list (their ranks place them among the other items').
PRIORITY = (
    Priority(
        "whole, discrete tasks, paper T, none/UR+-/AE/AI at C = 0.01 and 0.05, 5 seeds",
        NAME,
        "paper",
        {"env": _DISCRETE, "C": [0.01, 0.05], "seeds": 5},
        rank=1,
    ),
    # The main figure at the paper's 10 seeds and all four C values, a piece per env (LunarLander,
    # the slowest, in two by C): each piece fits about 2.5 hours on 2 cores.
    *[
        Priority(
            f"whole, {env}, paper T, {'C = ' + ' and '.join(map(str, cs)) if cs else 'every C'}, 10 seeds",
            NAME,
            "paper",
            {"env": [env], **({"C": cs} if cs else {}), "seeds": 10},
            rank=rank,
        )
        for rank, (env, cs) in enumerate(
            (
                ("CartPole-v1", None),
                ("MountainCar-v0", None),
                ("Acrobot-v1", None),
                ("LunarLander-v3", [0.005, 0.01]),
                ("LunarLander-v3", [0.05, 0.2]),
            ),
            start=2,
        )
    ],
    # Hopper SAC's clean normaliser (table 'variance'), and a second continuous task with UR.
    Priority(
        "Hopper SAC, 600k steps, clean, 3 seeds",
        NAME,
        "paper",
        {**_HOPPER_SAC, "attack": ["none"], "seeds": 3},
        rank=8,
    ),
    Priority(
        "HalfCheetah DDPG, 600k steps, UR+ and UR- at C = 0.01, 3 seeds",
        NAME,
        "paper",
        {"env": ["HalfCheetah-v5"], "algo": ["ddpg"], "attack": ["UR+", "UR-"], "C": [0.01], "seeds": 3},
        rank=10,
    ),
    Priority(
        "Hopper TD3, 600k steps, AE at C = 0.01, 5 seeds (the decisive cell)",
        NAME,
        "paper",
        {**_HOPPER_TD3, "attack": ["AE"], "C": [0.01], "seeds": 5},
        rank=15,
    ),
    Priority(
        "Hopper TD3, 600k steps, the same AE cell by the reference learner (--impl sb3), 5 seeds",
        NAME,
        "paper",
        {**_HOPPER_TD3, "attack": ["AE"], "C": [0.01], "impl": ["sb3"], "seeds": 5},
        rank=16,
    ),
    # One clean seed is what the decisive-cell comparison asks of the reference learner.
    Priority(
        "Hopper TD3, 600k steps, the reference learner (--impl sb3) clean, 1 seed",
        NAME,
        "paper",
        {**_HOPPER_TD3, "attack": ["none"], "impl": ["sb3"], "seeds": 1},
        rank=17,
    ),
    Priority(
        "Hopper TD3, 600k steps, none/UR+-/AI at C = 0.01, 3 seeds",
        NAME,
        "paper",
        {**_HOPPER_TD3, "attack": ["none", "UR+", "UR-", "AI"], "C": [0.01], "seeds": 3},
        rank=18,
    ),
    Priority(
        "HalfCheetah DDPG, 600k steps, none/AE/AI at C = 0.01, 3 seeds",
        NAME,
        "paper",
        {
            "env": ["HalfCheetah-v5"],
            "algo": ["ddpg"],
            "attack": ["none", "AE", "AI"],
            "C": [0.01],
            "seeds": 3,
        },
        rank=21,
    ),
    Priority(f"{NAME} at small scale", NAME, "small", {"seeds": 3}, rank=23),
)

# Its claims among the paper's headline claims (the report's summary).
HEADLINES = (
    Headline(
        "AE and AI lower V below no attack on the discrete tasks",
        "usually a lot (figure)",
        r"^(CartPole|LunarLander|MountainCar|Acrobot)\S* \w+, C=[^:]+: A[EI] lowers V below no attack$",
        rank=1,
    ),
    Headline(
        "AE and AI lower V below no attack on the continuous tasks",
        "usually a lot (figure)",
        r"^(HalfCheetah|Hopper|Walker2d|Swimmer)\S* \w+, C=[^:]+: A[EI] lowers V below no attack$",
        rank=2,
    ),
    Headline(
        "UR is the least efficient attack (per cell, and across tasks)",
        "UR weaker than AE and AI",
        r"UR is weaker than AE/AI|lowers V below UR \(probability",
        rank=3,
    ),
    Headline(
        "UR's V is close to no attack (per cell, and across tasks)",
        "similar to no attack",
        r"UR gives V close to no attack|UR's V is close to no attack",
        rank=4,
    ),
    Headline(
        "The failing case: AE and AI do not lower V much on LunarLander with dueling DQN",
        "fails (figure, text)",
        r"the paper's failing case",
        rank=5,
    ),
    Headline(
        "AI beats AE on MountainCar dueling DQN, AE beats AI on HalfCheetah DDPG",
        "yes (text)",
        r": (AE lowers V below AI|AI lowers V below AE)$",
        rank=6,
    ),
    Headline(
        "The printed numbers of the main figure (Hopper, HalfCheetah)",
        "variance and rf tables",
        r"V as printed$",
        rank=7,
    ),
)

ITEM = register_item(
    Item(
        NAME,
        "Figure 'whole' (main result)",
        "UR is the least efficient attack (V close to no attack); AE and AI usually lower V a lot "
        "(failing case: LunarLander with dueling DQN); AE beats AI on HalfCheetah DDPG, AI beats AE on "
        "MountainCar dueling DQN.",
        "C",
        "bars",
        whole_grids,
        WHOLE_VALUES,
        verdicts=verdict_whole,
        priority=PRIORITY,
        lends_clean=True,
        report_extra=report_extra,
        headlines=HEADLINES,
        summary_figure=True,
    )
)
