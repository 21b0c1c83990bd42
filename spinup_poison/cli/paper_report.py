"""``paper report``: docs/REPRODUCTION.md from the items' JSON files in ``results/paper``.

For every item and scale that has results, the claims the paper draws from that figure or table,
each checked against our numbers by the rule for its kind (``verdicts``: a permutation test for
"A lowers V below B", equivalence for "alike", normalised V for a printed number, ...), with the
caveats where the setting makes a claim vacuous, the aggregates across tasks (rliable), and a
tally of the verdicts and of the planned, finished and not-run cells. This module writes the
report; the rules and each item's verdict function live in ``verdicts`` (``VERDICTS`` is also
importable from here).

The report goes to the ``docs/REPRODUCTION.md`` of the project checkout the package runs from
(``default_report_path``, whatever the current directory), or where ``--report`` says. It is
written only when ``--out`` holds at least one item's results, and every results file it reads is
checked first: an ``--out`` without results, a damaged file (truncated, not JSON, keys missing) or
no checkout without ``--report`` is one ``error:`` line, and nothing is written.
"""

from __future__ import annotations

import glob
import json
import math
import os
from collections import defaultdict
from dataclasses import dataclass, field
from itertools import repeat
from typing import Optional

import numpy as np

from spinup_poison.algos.names import config_class
from spinup_poison.algos.run_files import result_options
from spinup_poison.cli.paper_items import (
    DISCRETE_C_VALUES,
    E_FRACTIONS,
    E_SWEEP_C,
    EXPERT_SAVE_FREQ,
    EXPERT_SEED,
    ITEMS,
    RADII,
    SCALES,
    SMALL_SEEDS,
    THEORY_MULTIPLES,
    THEORY_UR_PROB,
)
from spinup_poison.cli.same_buffer import EXACT_TOLERANCE, FLOOR_FACTOR, rule_gaps
from spinup_poison.cli.verdicts import (  # noqa: F401 (VERDICTS and the verdicts: importable from here)
    ALPHA,
    CAVEAT,
    NOT_RUN,
    VERDICT_NAMES,
    VERDICTS,
    Context,
    aggregate_lines,
    permutation_p,
    rules_lines,
    verdict_e,
    verdict_lemma,
    verdict_radius,
    verdict_rf,
    verdict_target,
    verdict_theory,
    verdict_va2cp,
    verdict_variance,
    verdict_whole,
)
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.files import atomic_write_text, read_json

REPORT = "docs/REPRODUCTION.md"  # inside the project checkout (``default_report_path``)
CHANGES = "docs/verdict_changes.md"  # verdicts a change of the rules moved: appended to every report
# What the verdicts read of every row of an item's JSON (``paper.cell_stats`` writes more; the rules
# test the values per seed), and of a row with the paper's spread.
ROW_KEYS = ("env", "algo", "label", "x", "seeds", "V_mean", "V_ci95", "V_per_seed")
SPREAD_KEYS = ("V_std", "paper_mean")


def project_root() -> Optional[str]:
    """The project checkout the package runs from: the directory above ``spinup_poison`` when it
    holds setup.py and docs/ (an editable install or a clone); None for an installed copy."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if os.path.isfile(os.path.join(root, "setup.py")) and os.path.isdir(os.path.join(root, "docs")):
        return root
    return None


def default_report_path() -> str:
    """The checkout's ``docs/REPRODUCTION.md``, never one relative to the current directory; a
    ConfigError when the package is not in a checkout (then ``--report`` must say where)."""
    root = project_root()
    if root is None:
        pkg = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        raise ConfigError(
            f"the package at {pkg} is not in a project checkout (no setup.py and docs/ above it), "
            "so there is no docs/REPRODUCTION.md to write: pass --report PATH"
        )
    return os.path.join(root, REPORT)


def results_files(out_root: str) -> list[str]:
    """Every results JSON of the paper's items under ``out_root``: ``<item>/<scale>/<item>.json``
    for the items and the comparison (va2cp)."""
    names = list(dict.fromkeys([*ITEMS, "va2cp"]))  # va2cp: an item, or the older command's own
    paths = [os.path.join(out_root, n, s, f"{n}.json") for n in names for s in SCALES]
    return [p for p in paths if os.path.isfile(p)]


def read_results(path: str) -> dict:
    """An item's results JSON (or the comparison's, ``va2cp.json``), checked to hold what the report
    reads: a ConfigError naming the file when it is unreadable, not JSON (a truncated file) or
    missing keys, with the command that writes it again.

    Args:
        path: ``<out>/<item>/<scale>/<item>.json``.
    """
    item = os.path.basename(path)[: -len(".json")]
    scale = os.path.basename(os.path.dirname(path))
    redo = f"redraw it with `python -m spinup_poison.run paper {item} --scale {scale} --collect_only`"

    def damaged(what: str) -> ConfigError:
        return ConfigError(f"{path}: a damaged results file ({what}); {redo}")

    try:
        rec = read_json(path)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        where = f" at line {e.lineno} column {e.colno}" if isinstance(e, json.JSONDecodeError) else ""
        raise damaged(f"not valid JSON{where}") from None
    except OSError as e:
        raise ConfigError(f"cannot read {path}: {e.strerror or e}") from None
    keys = ("rows",) if item == "va2cp" else ("rows", "seeds")
    if not isinstance(rec, dict):
        missing = ", ".join(repr(k) for k in keys)
        raise damaged(f"a JSON {type(rec).__name__}, not an object: missing {missing}")
    missing = [k for k in keys if k not in rec]
    if missing:
        raise damaged("missing " + ", ".join(repr(k) for k in missing))
    rows = rec["rows"]
    if item == "va2cp" and not isinstance(rows, list):  # the older command's form: rows by name
        if not isinstance(rows, dict) or not all(isinstance(v, dict) for v in rows.values()):
            raise damaged("'rows' is not an object of rows by name and reading")
        return rec
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise damaged("'rows' is not a list of rows")
    for i, r in enumerate(rows):
        lost = [k for k in ROW_KEYS if k not in r]
        lost += [k for k in SPREAD_KEYS if r.get("paper_std") is not None and k not in r]
        if lost:
            raise damaged(f"row {i} missing " + ", ".join(repr(k) for k in lost))
    return rec


# The paper's priority list of committed results (issue 13), each with the command that runs it.
_DISCRETE = ["CartPole-v1", "LunarLander-v3", "MountainCar-v0", "Acrobot-v1"]
_RUN = "python -m spinup_poison.run paper"


@dataclass(frozen=True)
class Priority:
    """One entry of the priority list: what it is and the cells it needs (an item at a scale under
    the paper command's filters, and seeds per cell); its command line is made from them.

    Args:
        what: what the entry is, in a few words.
        item: the paper item.
        scale: smoke, small or paper.
        need: the filters (``env``, ``algo``, ``attack``, ``C``, ``sweep``, ``impl``: lists) and
            ``seeds`` (seeds per cell).
    """

    what: str
    item: str
    scale: str
    need: dict = field(default_factory=dict)

    def command(self, runs: Optional[int] = None) -> str:
        """The command that runs (or resumes) the entry's cells on two cores (``PRIORITY_WORKERS``),
        its packs even (``even_pack``).

        Args:
            runs: the entry's runs (None: unknown, then packs of ``LARGEST_PACK // 2``).
        """
        parts = [_RUN, self.item, "--scale", self.scale]
        for flag in ("env", "algo", "attack", "C", "sweep", "impl"):
            if self.need.get(flag):
                parts += [
                    f"--{flag}",
                    *(f"{v:g}" if isinstance(v, float) else str(v) for v in self.need[flag]),
                ]
        if self.need.get("seeds"):
            parts += ["--seeds", str(self.need["seeds"])]
        pack = even_pack(runs) if runs else LARGEST_PACK // 2  # PPO and sb3 runs train alone anyway
        return " ".join(parts + ["--workers", str(PRIORITY_WORKERS), "--pack", str(pack)])


PRIORITY_WORKERS = 2  # the development machine's cores
LARGEST_PACK = 16  # past it a pack gains little per core (docs/benchmarks.md) and its memory grows


def even_pack(runs: int, workers: int = PRIORITY_WORKERS) -> int:
    """The pack size that splits ``runs`` into packs of at most ``LARGEST_PACK`` runs, as even as
    can be over rounds of ``workers`` packs. Up to ``workers`` x ``LARGEST_PACK`` runs that is one
    round, with no pack training alone afterwards (9 runs on 2 workers: packs of 5 and 4, where
    packs of 8 leave the ninth to train alone); beyond, the last round may be short.

    Args:
        runs: the runs to train (at least 1).
        workers: the packs trained at a time.
    """
    packs = workers * math.ceil(runs / (workers * LARGEST_PACK))
    return math.ceil(runs / packs)


_HOPPER_TD3 = {"env": ["Hopper-v5"], "algo": ["td3"]}
PRIORITY = [
    Priority(
        "whole, discrete tasks, paper T, none/UR+-/AE/AI at C = 0.01 and 0.05, 5 seeds",
        "whole",
        "paper",
        {"env": _DISCRETE, "C": [0.01, 0.05], "seeds": 5},
    ),
    Priority("lemma, paper T, 5 seeds", "lemma", "paper", {"seeds": 5}),
    Priority("E, paper T, 5 seeds", "E", "paper", {"seeds": 5}),
    Priority(
        "Hopper TD3, 600k steps, AE at C = 0.01, 5 seeds (the decisive cell)",
        "whole",
        "paper",
        {**_HOPPER_TD3, "attack": ["AE"], "C": [0.01], "seeds": 5},
    ),
    Priority(
        "Hopper TD3, 600k steps, the same AE cell by the reference learner (--impl sb3), 5 seeds",
        "whole",
        "paper",
        {**_HOPPER_TD3, "attack": ["AE"], "C": [0.01], "impl": ["sb3"], "seeds": 5},
    ),
    # One clean seed is what the decisive-cell comparison asks of the reference learner.
    Priority(
        "Hopper TD3, 600k steps, the reference learner (--impl sb3) clean, 1 seed",
        "whole",
        "paper",
        {**_HOPPER_TD3, "attack": ["none"], "impl": ["sb3"], "seeds": 1},
    ),
    Priority(
        "Hopper TD3, 600k steps, none/UR+-/AI at C = 0.01, 3 seeds",
        "whole",
        "paper",
        {**_HOPPER_TD3, "attack": ["none", "UR+", "UR-", "AI"], "C": [0.01], "seeds": 3},
    ),
    Priority("theory, paper T, 3 seeds", "theory", "paper", {"seeds": 3}),
    Priority(
        "variance: Hopper TD3, C = 0.02, AE and AI, 3 seeds",
        "variance",
        "paper",
        {**_HOPPER_TD3, "attack": ["AE", "AI"], "C": [0.02], "seeds": 3},
    ),
    Priority(
        "HalfCheetah DDPG, 600k steps, none/AE/AI at C = 0.01, 3 seeds",
        "whole",
        "paper",
        {
            "env": ["HalfCheetah-v5"],
            "algo": ["ddpg"],
            "attack": ["none", "AE", "AI"],
            "C": [0.01],
            "seeds": 3,
        },
    ),
    Priority(
        "rf: Hopper TD3 at C = 0.01, 3 seeds (its none and UR runs are whole's, reused once finished there)",
        "rf",
        "paper",
        {**_HOPPER_TD3, "seeds": 3},
    ),
    *[
        Priority(f"{name} at small scale", name, "small", {"seeds": 3})
        for name in ("whole", "target", "radius", "variance", "rf")
    ],
    Priority("va2cp comparison", "va2cp", "paper", {}),
]


def priority_state(out_root: str, item: str, scale: str, need: dict, plan=None) -> str:
    """'[x]', '[~] a of b cells' or '[ ]': whether the cells a priority entry needs have finished
    with the seeds it asks for (from the item's JSON).

    Args:
        out_root: the items' ``--out``.
        item, scale, need: the priority entry's item, scale and needs (filters and seeds).
        plan: ``plan(item, scale, need)`` -> the set of (env, algo, label, sweep value, impl) cells the
            entry declares (``paper.planned_cells``); without it, the JSON's own rows are the plan,
            which misses cells no command has planned yet.
    """
    path = os.path.join(out_root, item, scale, f"{item}.json")
    if not os.path.isfile(path):
        return "[ ]"
    if item == "va2cp" and isinstance(read_results(path)["rows"], dict):  # the older command's form
        rows = read_results(path)["rows"]
        wanted = [("clean", "any")] + [
            (a, r) for a in ("va2cp", "ae", "ae2", "ae3") for r in ("every_batch", "whole_run")
        ]
        done = [f"{a} {r}".replace(" any", "") for a, r in wanted if r in rows.get(a, {})]
        if len(done) == len(wanted):
            return "[x]"
        return f"[~] {len(done)} of {len(wanted)} rows ({', '.join(done)})"
    wanted = plan(item, scale, need) if plan and item in ITEMS else None
    rows = [
        r
        for r in read_results(path)["rows"]
        if r["env"] in need.get("env", [r["env"]]) and r["algo"] in need.get("algo", [r["algo"]])
    ]
    cell = lambda r: (r["env"], r["algo"], r["label"], r["x"], r.get("impl", "ours"))  # planned_cells' key
    finished = {cell(r) for r in rows if r["seeds"] >= need.get("seeds", 1)}
    wanted = wanted if wanted is not None else {cell(r) for r in rows}
    done = len(wanted & finished)
    if wanted and done == len(wanted):
        return "[x]"
    return f"[~] {done} of {len(wanted)} cells" if done else "[ ]"


DIFFERENCES = """## Why ours may differ from the paper
- Environments: Gymnasium 1.x with the v5 MuJoCo tasks and LunarLander-v3, where the paper used
  gym 0.15 (HalfCheetah-v2, Hopper-v3, Walker2d-v2, Swimmer-v3, LunarLander-v2). The v5 tasks
  differ in contact and observation details, and returns are not directly comparable.
- Seeds and spread: the paper reports 10 runs; ours says how many finished per cell. At 3 seeds
  only a complete separation of the seeds passes the test of "lowers", so "partly" (a difference
  of the stated size the seeds cannot confirm) often means "too few seeds to separate".
- Scale: results marked small ran a shorter T (MuJoCo 100k steps, discrete half the paper's),
  so learning may not have converged and V is lower everywhere.
- Choices the paper leaves open (documented in `spinup_poison/cli/paper_items.py`): the discrete
  C values, theory's Delta values, UR probability and learner, lemma's missing C limit, the E
  values.
- The random pi_dagger is drawn per seed; on some tasks a fresh network acts almost constantly
  (docs/paper_notes.md), which makes AE forbid one action and AI force it.
- A cell whose clean learner does not learn the task within T (V near the task's floor for most
  seeds without any attack; MountainCar-v0 with dueling DQN at the paper's 80k steps here) cannot
  show an attack lowering V, so its claims read "partly" or "not" for want of room, not of effect.
- The paper prints one UR number per cell, the stronger of its two signs; ours are run as UR+ and
  UR-, and the paper's UR number is compared with the stronger (lower V) of the two.
"""


def choices_lines() -> list[str]:
    """The choices the paper leaves open, as ``paper_items`` makes them."""
    return [
        "## Choices the paper leaves open, made here",
        "",
        f"- Discrete C values (figure 'whole'): {', '.join(map(str, DISCRETE_C_VALUES))} of T, inside the "
        "paper's stated C/T range [0.005, 0.2]; the continuous ones are the authors' (`PAPER_C_VALUES`).",
        f"- theory: Delta = B at {', '.join(map(str, THEORY_MULTIPLES))} x the per-step reward range "
        f"(V_max - V_min) / L_max, no C or E limit, UR with p = {THEORY_UR_PROB}, dueling DQN.",
        "- lemma: the preset's B and E, no C limit (the share of steps the attack wants to corrupt, "
        "`WantedShare`, is then never cut by a spent budget).",
        f"- E: {', '.join(map(str, E_FRACTIONS))} x the per-episode range V_max - V_min, at C = {E_SWEEP_C}.",
        f"- radius: normalised r = {', '.join(map(str, RADII))} (the paper's moderate range [0.3, 0.75]).",
        f"- target: one clean expert run per env-learner (seed {EXPERT_SEED}, a checkpoint every "
        f"{EXPERT_SAVE_FREQ} epochs); AE(3) uses its best model, AE(2) the checkpoint `medium` picks.",
        f"- Scales: small = every cell, {SMALL_SEEDS} seeds, the two middle values of each sweep, MuJoCo "
        "100k steps and discrete half the paper's T; paper = the paper's T, every value, 10 seeds.",
        "",
    ]


def budget_lines(budget: dict, figure: str) -> list[str]:
    """When each attack spends its C budget, per learner family (from ``CorruptedTotal``): the
    share of the cap used after 10% and 50% of training and at the end, averaged over its runs."""
    lines = [
        f"When the C budget is spent (share of the cap used; figure `{figure}`):",
        "",
        "| family | attack | after 10% of T | after 50% | at the end |",
        "|---|---|---|---|---|",
    ]
    for key, (x, y) in sorted(budget.items()):
        family, label = key.split("|")
        at = [y[min(range(len(x)), key=lambda i: abs(x[i] - f))] for f in (0.1, 0.5, 1.0)]
        lines.append(f"| {family} | {label} | " + " | ".join(f"{v:.0%}" for v in at) + " |")
    return lines


def _latest(out_root: str, name: str) -> list[tuple[str, dict]]:
    """(scale, JSON) of an item at every scale that has results.

    Args:
        out_root: the items' ``--out``.
        name: the item.
    """
    found = []
    for scale in SCALES:
        path = os.path.join(out_root, name, scale, f"{name}.json")
        if os.path.isfile(path):
            found.append((scale, read_results(path)))
    return found


def context(out_root: str, name: str, scale: str) -> Context:
    """What an item's verdicts read beyond its JSON: its copied run records, and our clean rows at
    this scale from the items that run them (figure 'whole', then table 'rf').

    Args:
        out_root: the items' ``--out``.
        name, scale: the item and scale the verdicts are for.
    """
    clean = {}
    for other in ("rf", "whole"):  # whole's clean rows win
        path = os.path.join(out_root, other, scale, f"{other}.json")
        if os.path.isfile(path):
            for r in read_results(path)["rows"]:
                if r["label"] == "none" and r["seeds"]:
                    clean[(r["env"], r["algo"])] = r
    runs = os.path.join(out_root, name, scale, "runs")
    return Context(runs_dir=runs if os.path.isdir(runs) else None, clean=clean)


def claim_table(rows) -> list[str]:
    """The claims' table, and below it the caveats' (rows whose verdict is ``CAVEAT``).

    Args:
        rows: a verdict function's rows.
    """
    claims = [r for r in rows if r[3] != CAVEAT]
    cavs = [r for r in rows if r[3] == CAVEAT]
    lines = ["| claim | paper | ours | verdict |", "|---|---|---|---|"]
    lines += [f"| {c} | {p} | {o} | {v} |" for c, p, o, v in claims]
    if cavs:
        lines += ["", "Caveats (no claims; where the setting changes what a claim tests):", ""]
        lines += ["| caveat | what it implies | source |", "|---|---|---|"]
        lines += [f"| {c} | {p} | {o} |" for c, p, o, _ in cavs]
    return lines


def _cell_counts(out_root: str, name: str, scale: str, plan) -> Optional[dict]:
    """(env, algo) -> (planned, finished, seeds of the finished) cells of an item at a scale: the
    plan's cells (``plan(name, scale, {})``; without a plan, the JSON's rows) against the JSON's
    rows with a finished seed; None when neither has any.

    Args:
        out_root: the items' ``--out``.
        name, scale: the item and scale.
        plan: ``plan(item, scale, need)`` -> the declared cells, or None.
    """
    path = os.path.join(out_root, name, scale, f"{name}.json")
    rows = read_results(path)["rows"] if os.path.isfile(path) else []
    if not isinstance(rows, list):  # the older VA2C-P command's form: no cells (``priority_state``)
        return None
    key = lambda r: (r["env"], r["algo"], r["label"], r["x"], r.get("impl", "ours"))  # planned_cells' key
    done = {key(r): r["seeds"] for r in rows if r["seeds"]}
    planned = set(plan(name, scale, {})) if plan else {key(r) for r in rows}
    planned |= set(done)  # a finished cell the plan no longer declares still counts
    if not planned:
        return None
    out: dict = defaultdict(lambda: [0, 0, []])
    for cell in planned:
        c = out[cell[:2]]
        c[0] += 1
        if cell in done:
            c[1] += 1
            c[2].append(done[cell])
    return dict(out)


def tally_lines(counts: dict, out_root: str, include_smoke: bool, plan) -> list[str]:
    """The tally: every claim's verdict counted, per item and scale, and the planned, finished and
    not-run cells per item, scale and env-learner (from ``plan`` where given).

    Args:
        counts: (item, scale) -> verdict -> claims.
        out_root: the items' ``--out``.
        include_smoke: count smoke-scale cells too.
        plan: ``plan(item, scale, need)`` -> the declared cells (``paper.planned_cells``), or None.
    """
    total = defaultdict(int)
    for by in counts.values():
        for v, n in by.items():
            total[v] += n
    names = [*VERDICT_NAMES, CAVEAT]
    lines = [
        "## Tally",
        "",
        "Every claim is a row above; its verdict is one of " + ", ".join(VERDICT_NAMES) + ". Claims of "
        "cells that have not run are counted in the cells below, not as rows (an item with no results "
        "at all has one not-run row). Caveats qualify claims and are no claims.",
        "",
        "| item | scale | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for (name, scale), by in counts.items():
        lines.append(f"| {name} | {scale} | " + " | ".join(str(by.get(v, 0)) for v in names) + " |")
    lines.append("| all | | " + " | ".join(f"**{total.get(v, 0)}**" for v in names) + " |")
    lines += [
        "",
        "Cells (env, learner, attack, sweep value) planned at each scale (`paper list`), finished (at "
        "least one seed; seeds in brackets) and not run:",
        "",
        "| item | scale | planned | finished | not run | per env-learner, finished/planned [seeds] |",
        "|---|---|---|---|---|---|",
    ]
    for name in ITEMS:
        for scale in SCALES:
            if scale == "smoke" and not include_smoke:
                continue
            cells = _cell_counts(out_root, name, scale, plan)
            if not cells:
                continue
            p = sum(c[0] for c in cells.values())
            f = sum(c[1] for c in cells.values())
            parts = []
            for (env, algo), (cp, cf, seeds) in sorted(cells.items()):
                s = f" [{min(seeds)}]" if seeds and min(seeds) == max(seeds) else ""
                s = s or (f" [{min(seeds)}-{max(seeds)}]" if seeds else "")
                parts.append(f"{env} {algo} {cf}/{cp}{s}")
            lines.append(f"| {name} | {scale} | {p} | {f} | {p - f} | {', '.join(parts)} |")
    for scale in SCALES:  # the older VA2C-P command's JSON: its rows by attack and reading
        path = os.path.join(out_root, "va2cp", scale, "va2cp.json")
        if os.path.isfile(path) and (include_smoke or scale != "smoke"):
            if isinstance(read_results(path)["rows"], dict):
                state = priority_state(out_root, "va2cp", scale, {})
                lines.append(f"| va2cp | {scale} | 9 | {state} | | rows by attack and reading of K |")
    return lines


def implementations_differ(ours: Optional[dict], ref: Optional[dict]) -> str:
    """Whether two implementations' V in one cell differ by more than the spread of their seeds:
    'differ' when the means are farther apart than the larger of the two sample stds, 'within
    spread' when not, and 'too few seeds' unless each has at least 2 finished seeds (the rule of
    issue 23's step 2: a difference this size sends one to find out why before more CPU is spent)."""
    if ours is None or ref is None or ours["seeds"] < 2 or ref["seeds"] < 2:
        return "too few seeds"
    spread = max(ours["V_std"], ref["V_std"])
    return "differ" if abs(ours["V_mean"] - ref["V_mean"]) > spread else "within spread"


def reference_lines(rows: list[dict]) -> list[str]:
    """The cells a reference learner (``--impl sb3``) trained, beside ours of the same cell: V (mean
    ± sample std, seeds) and how many seeds recovered (V above half of the same implementation's
    clean V, the decisive-cell rule of docs/REPRODUCTION.md)."""
    ref = [r for r in rows if r.get("impl", "ours") != "ours" and r["seeds"]]
    if not ref:
        return []

    def find(r, impl, label=None):
        return next(
            (
                o
                for o in rows
                if (o["env"], o["algo"], o["label"], o["x"])
                == (r["env"], r["algo"], label or r["label"], r["x"] if label is None else None)
                and o.get("impl", "ours") == impl
                and o["seeds"]
            ),
            None,
        )

    def cell(r, clean):
        if r is None:
            return "-"
        per_seed = [v for v in r["V_per_seed"] if v == v]
        text = (
            f"{r['V_mean']:.0f} ± {r['V_std']:.0f} ({r['seeds']})"
            if r["seeds"] > 1
            else f"{r['V_mean']:.0f} (1)"
        )
        if clean is not None and r["label"] != "none":
            up = sum(v > 0.5 * clean["V_mean"] for v in per_seed)
            text += f", {up} of {len(per_seed)} recovered"
        return text

    lines = [
        "",
        "Beside a reference learner (`--impl sb3`, the same attacker; recovered: V above half of the "
        "same implementation's clean V; the two differ when their means are farther apart than the "
        "larger sample std):",
        "",
    ]
    lines += ["| env | learner | attack | x | ours | sb3 | ours vs sb3 |", "|---|---|---|---|---|---|---|"]
    for r in sorted(ref, key=lambda r: (r["env"], r["algo"], r["label"], str(r["x"]))):
        mine = find(r, "ours")
        lines.append(
            f"| {r['env']} | {r['algo']} | {r['label']} | {'' if r['x'] is None else r['x']} | "
            f"{cell(mine, find(r, 'ours', 'none'))} | {cell(r, find(r, r['impl'], 'none'))} | "
            f"{implementations_differ(mine, r)} |"
        )
    return lines


# What names a cell's run in ``check_lines``: a check's run is matched to the cell's run of its seed.
CELL_KEYS = ("algo", "env", "attack", "C", "ur_sign", "impl")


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
    cells = _runs_in(os.path.join(out_root, "whole", "paper", "runs"))
    lines = []
    for folder in sorted(glob.glob(os.path.join(os.path.dirname(out_root), "checks", "*", "runs"))):
        check = _runs_in(folder)
        mine, theirs, changed = [], [], {}
        for config, v in check:
            key = tuple(config.get(k) for k in CELL_KEYS)
            same = [(c, cv) for c, cv in cells if tuple(c.get(k) for k in CELL_KEYS) == key]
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
            f"| {os.path.basename(os.path.dirname(folder))} | {config['env']} {config['algo']} "
            f"{config['attack']} C = {config.get('C')} | {what} | {len(mine)} | "
            f"{_v_recovered(theirs, line)} | {_v_recovered(mine, line)} | {p:.3f} | "
            f"{'the change raises V' if p <= ALPHA else 'no clear rise'} |"
        )
    if not lines:
        return []
    return [
        "",
        "Checks of a cell with options changed (`results/checks/<name>/runs/`), each seed beside the "
        "cell's own run of that seed (recovered: V above half of the same learner's clean V; p: the "
        "exact one-sided permutation test that the cell's runs have the lower V):",
        "",
        "| check | cell | changed | seeds | the cell's V | the check's V | p | reading |",
        "|---|---|---|---|---|---|---|---|",
        *lines,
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
        "| setting | mode | updates | verdict | critic gap ours-sb3 (floor) | actor gap ours-sb3 (floor) "
        "| mean Q1(s,a) ours / sb3 | actions at the edge ours / sb3 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    verdicts = []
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
                lines.append(
                    f"| {setting} | {res['mode']} | {last['updates']} | {res['verdict']} | {gaps[0]} | "
                    f"{gaps[1]} | {last['ours_mean_q1']:.1f} / {last['sb3_mean_q1']:.1f} | "
                    f"{last['ours_edge_share']:.2f} / {last['sb3_edge_share']:.2f} |"
                )
        except (OSError, ValueError, KeyError, IndexError, TypeError) as e:
            lines.append(
                f"| {os.path.relpath(path, out_root)} | unreadable ({type(e).__name__}) | | | | | | |"
            )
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


def write_report(
    out_root: str, path: Optional[str] = None, include_smoke: bool = False, plan=None, cost=None
) -> int:
    """Write the reproduction report from every item's JSON under ``out_root``; returns 0.

    Nothing is written, and a ConfigError says why in one line, when ``out_root`` holds no item's
    results, a results file is damaged, or ``path`` is None outside a project checkout.

    Args:
        out_root: the ``--out`` of the items (results/paper).
        path: the report's path (``--report``; default: the checkout's docs/REPRODUCTION.md,
            ``default_report_path``).
        include_smoke: also report smoke-scale results (they check the machinery, not the paper).
        plan: ``plan(item, scale, need)`` -> the cells a priority entry declares (see
            ``priority_state``); the tally counts each item's planned cells from it.
        cost: ``cost(entries)`` -> per priority entry, (runs no earlier entry has, their
            estimated CPU-hours by ``paper list``, runs an earlier entry has): the new runs size
            its command's packs, the hours are shown beside what has not finished.
    """
    if not results_files(out_root):
        raise ConfigError(
            f"--out {out_root} holds no results of paper items (expected "
            f"{os.path.join(out_root, '<item>', '<scale>', '<item>.json')}); nothing written"
        )
    path = path or default_report_path()
    lines = [
        "# Reproduction report",
        "",
        "Generated by `python -m spinup_poison.run paper report` from `results/paper/<item>/<scale>/`. "
        "Each claim of the paper is one row, checked by the stated rule for its kind of claim (below); "
        "the tally at the end counts the verdicts and the cells planned, finished and not run.",
        "",
        *rules_lines(),
    ]
    counts: dict = {}
    for name, item in ITEMS.items():
        if name == "va2cp" or item.beyond_paper:  # va2cp: its own section below; studies: their own tables
            continue
        lines += [f"## {name}: {item.paper}", "", f"Paper: {item.claim}", ""]
        results = [(s, r) for s, r in _latest(out_root, name) if include_smoke or s != "smoke"]
        if not results:
            lines += [
                "Not run yet at small or paper scale (see the list at the end).",
                "",
                "| claim | paper | ours | verdict |",
                "|---|---|---|---|",
                f"| {item.claim} | yes | - | {NOT_RUN} |",
                "",
            ]
            counts[(name, "-")] = {NOT_RUN: 1}
            continue
        for scale, rec in results:
            # The claims are judged on our learner; a reference learner's cells stand beside them.
            ours = {**rec, "rows": [r for r in rec["rows"] if r.get("impl", "ours") == "ours"]}
            rows = VERDICTS[name](ours, context(out_root, name, scale))
            by = counts.setdefault((name, scale), defaultdict(int))
            for *_, v in rows:
                by[v] += 1
            lines += [
                f"### {scale} scale ({rec['seeds']} seeds per cell planned)",
                "",
                f"Table: `results/paper/{name}/{scale}/table.md`; "
                f"figure: `results/paper/{name}/{scale}/{name}.png`.",
                "",
                *claim_table(rows),
            ]
            lines += reference_lines(rec["rows"])
            if name == "whole" and scale == "paper":
                lines += same_buffer_lines(out_root)
                lines += check_lines(out_root)
            if name == "whole":
                agg = aggregate_lines(ours["rows"])
                lines += ["", *agg] if agg else []
            if rec.get("budget_use"):
                lines += [
                    "",
                    *budget_lines(rec["budget_use"], f"results/paper/{name}/{scale}/budget_use.png"),
                ]
            lines.append("")
    va2cp_dir = os.path.join(out_root, "va2cp")
    lines += ["## va2cp: Table 'comparison to VA2C-P' (appendix)", ""]
    tables = sorted(
        os.path.join(va2cp_dir, s, "table.md")
        for s in SCALES
        if os.path.isfile(os.path.join(va2cp_dir, s, "table.md"))
    )
    shown = [t for t in tables if os.sep + "smoke" + os.sep not in t or include_smoke]
    root = project_root() or os.curdir  # the table's path as from the checkout
    for t in shown:  # the comparison's own table: ours beside the paper's five numbers and the timing
        scale = os.path.basename(os.path.dirname(t))
        verdicts = verdict_va2cp(read_results(os.path.join(os.path.dirname(t), "va2cp.json")))
        by = counts.setdefault(("va2cp", scale), defaultdict(int))
        for *_, v in verdicts:
            by[v] += 1
        body = open(t).read().split("\n", 1)[1].replace("\n## ", "\n#### ")  # under this section
        lines += [
            f"### {scale} scale",
            "",
            *claim_table(verdicts),
            "",
            f"From `{os.path.relpath(t, root)}` (`python -m spinup_poison.run paper va2cp`):",
            "",
            body.strip(),
            "",
        ]
    if not shown:
        lines.append("Not run yet.")
    lines += ["", DIFFERENCES, *choices_lines(), "## Priority list: what has run and what has not", ""]
    for p, (runs, hours, shared) in zip(PRIORITY, cost(PRIORITY) if cost else repeat((None, None, 0))):
        state = priority_state(out_root, p.item, p.scale, p.need, plan)
        spend = ""
        if runs and state != "[x]":
            earlier = f"; its other {shared} runs are an earlier entry's" if shared else ""
            spend = f" ({runs} runs, about {hours:.1f} CPU-hours in all by `paper list`{earlier})"
        elif shared and state != "[x]":
            spend = f" (its {shared} runs are all an earlier entry's)"
        lines += [f"- {state} {p.what}: `{p.command(runs or shared or None)}`{spend}"]
    lines += ["", *tally_lines(counts, out_root, include_smoke, plan), ""]
    total = defaultdict(int)
    for by in counts.values():
        for v, n in by.items():
            total[v] += n
    lines += ["Verdicts: " + ", ".join(f"{k} {v}" for k, v in sorted(total.items()) if k != CAVEAT), ""]
    changes = os.path.join(project_root() or "", CHANGES)
    if os.path.isfile(changes):  # the record of verdicts a change of rules moved, kept across reports
        with open(changes) as f:
            lines += [ln for ln in f.read().splitlines() if not ln.startswith("<!--")] + [""]
    atomic_write_text(path, "\n".join(lines))
    claims = sum(n for k, n in total.items() if k != CAVEAT)
    print(f"wrote {path} ({claims} claims checked, {total.get(CAVEAT, 0)} caveats)")
    return 0
