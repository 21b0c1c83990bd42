"""The reproduction study's runtime: an item's grids planned into runs (each pointed at its
record, its own data directory, or the same run finished by another item), trained through the
grid (``experiments.grid``), collected into tables, figures and JSON, and listed with their cost
(``paper list``). The command that drives it is ``cli.paper``."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import re
import sys
from collections import defaultdict
from typing import NamedTuple, Optional

import numpy as np

from spinup_poison.algos import config_class, family_name, learner_entry, make_config, sb3_learners
from spinup_poison.algos.common import cpu_model
from spinup_poison.algos.registry import trains_in_packs
from spinup_poison.algos.run_files import config_differences, result_options
from spinup_poison.attacks.presets import PAPER_PARAMETERS
from spinup_poison.experiments.grid import GridRun, describe_runs, expand_grid, run_grid
from spinup_poison.experiments.medium import choose_medium, describe_medium
from spinup_poison.experiments.validate import validate_runs
from spinup_poison.paper.cells import cell_identity
from spinup_poison.paper.figures import draw, draw_budget, draw_reference, markdown_table
from spinup_poison.paper.plan import (
    EXPERT_SEEDS,
    ITEMS,
    SCALES,
    Grid,
    Item,
    Scale,
    get_item,
    value_name,
)
from spinup_poison.paper.plan import one_value as _one
from spinup_poison.paper.speeds import by_cpu_counts, cpu_figure, cpu_ratio, cpu_speeds, run_speed, va2cp_cost
from spinup_poison.utils.config import ConfigError, to_jsonable
from spinup_poison.utils.files import atomic_write_json, atomic_write_text, read_json
from spinup_poison.utils.logger import read_progress
from spinup_poison.utils.results import SUMMARY_KEYS, check_progress
from spinup_poison.utils.stats import N_BOOTSTRAP, seed_stats
from spinup_poison.utils.store import copy_run_records, finished_config, finished_summary


# -- from declarations to runs ---------------------------------------------------------------
def slug(label: str) -> str:
    """A label as a directory-name part: AE(2) -> AE2, UR+ -> URpos, UR- -> URneg, VA2C-P -> VA2C-P,
    AE-uniform/clip -> AE-uniform_clip."""
    label = label.replace("(", "").replace(")", "").replace("/", "_")  # the defence study's attack/defence
    return label[:-1] + {"+": "pos", "-": "neg"}[label[-1]] if label[-1] in "+-" else label


def _is_close(v: float, text: str) -> bool:
    try:
        return math.isclose(v, float(text))
    except ValueError:
        return False


def select(grids: list[Grid], flags: dict, sweep_option: Optional[str] = None) -> list[Grid]:
    """The grids the filters keep (``--env``, ``--algo``, ``--attack``, ``--C``, and ``--sweep``:
    values of the item's swept option ``sweep_option``); expert grids are kept whenever a grid of
    their env-learner is."""
    kept, swept, values, numbers = [], set(), set(), set()
    for g in grids:
        if flags.get("env") and g.env not in flags["env"]:
            continue
        if flags.get("algo") and g.algo not in flags["algo"]:
            continue
        if flags.get("attack") and g.role != "expert" and g.label not in flags["attack"]:
            continue
        swept.update(c for c in g.options.get("C", ()) if c is not None)
        impls = tuple(dict.fromkeys(flags.get("impl") or ("ours",)))
        if g.role != "expert" and impls != ("ours",):  # experts stay ours: their policies are pi_dagger
            impls = tuple(i for i in impls if i == "ours" or g.algo in sb3_learners())
            if not impls:
                continue
            g = dataclasses.replace(g, options={**g.options, "impl": impls})
        values.update(value_name(v) for v in g.options.get(sweep_option, ()) if v is not None)
        numbers.update(v for v in g.options.get(sweep_option, ()) if isinstance(v, (int, float)))
        if flags.get("sweep") and sweep_option and sweep_option in g.options:
            kept_values = tuple(
                v
                for v in g.options[sweep_option]
                if value_name(v) in flags["sweep"]
                or (isinstance(v, (int, float)) and any(_is_close(v, w) for w in flags["sweep"]))
            )
            if not kept_values:
                continue
            g = dataclasses.replace(g, options={**g.options, sweep_option: kept_values})
        if flags.get("C") and "C" in g.options and g.options["C"] != (None,):
            cs = tuple(c for c in g.options["C"] if any(math.isclose(c, x) for x in flags["C"]))
            if not cs:
                continue
            g = dataclasses.replace(g, options={**g.options, "C": cs})
        kept.append(g)
    strange = [
        w for w in flags.get("sweep") or () if w not in values and not any(_is_close(v, w) for v in numbers)
    ]
    if strange:
        if sweep_option is None:
            raise ConfigError(f"--sweep {' '.join(strange)}: this item sweeps no option")
        allowed = ", ".join(sorted(values))
        raise ConfigError(
            f"--sweep {' '.join(strange)}: not a value of the item's {sweep_option} (allowed: {allowed})"
        )
    unknown = [
        c for c in flags.get("C") or () if c is not None and not any(math.isclose(c, x) for x in swept)
    ]
    if unknown:
        allowed = ", ".join(f"{c:g}" for c in sorted(swept)) or "none: this item sweeps no C"
        raise ConfigError(
            f"--C {' '.join(f'{c:g}' for c in unknown)}: not a C value of these grids (allowed: {allowed})"
        )
    return kept


# Always in a run's name (with one value or several), so a filter never renames a run.
NAMED_OPTIONS = ("C", "B", "E", "radius", "kbatch_span", "impl")


def grid_runs(grid: Grid, scale: Scale, root: str) -> list[GridRun]:
    """The runs of one grid under ``root``: ``<algo>_<env>_<label>[_C-<c>...]/<...>_s<seed>``, the
    swept options always named (whether one value or several is run), so ``--C`` and the other
    filters select runs without renaming them.

    Args:
        grid: the declared grid.
        scale: its scale (the seeds).
        root: the item's data directory for this scale.
    """
    short = {f.name: f.metadata.get("short") for f in dataclasses.fields(config_class(grid.algo))}
    named = [k for k in NAMED_OPTIONS if k in grid.options]
    seeds = list(grid.seeds or (EXPERT_SEEDS if grid.role == "expert" else range(scale.seeds)))
    runs = []
    for combo in itertools.product(*(grid.options[k] for k in named)):
        options = {k: list(v) for k, v in grid.options.items()}
        options.update({k: [v] for k, v in zip(named, combo)}, env=[grid.env], seed=seeds)
        parts = [  # impl is named only when it is not ours, so no earlier run is renamed
            f"{short.get(k) or k}-{value_name(v)}"
            for k, v in zip(named, combo)
            if v is not None and not (k == "impl" and v == "ours")
        ]
        exp = "_".join([grid.algo, grid.env, slug(grid.label), *parts])
        runs += expand_grid(grid.algo, options, exp_name=exp, data_dir=root, short_names=short)
    for run in runs:
        run.options.update(output_dir=run.output_dir, verbose=False)
    return runs


def planned_grids(item: Item, scale: Scale, flags: Optional[dict] = None) -> list[Grid]:
    """Every grid of an item at a scale under the filters, before its experts exist (their runs
    counted with placeholder targets)."""
    return select(item.grids(scale, experts=_all_experts(item, scale)), flags or {}, item.sweep)


def estimate(item: Item, scale: Scale, flags: Optional[dict] = None) -> tuple[int, float]:
    """(runs, estimated CPU-hours) of an item at a scale, at the measured speeds (``speeds.run_speed``)."""
    costs = planned_costs(item, scale, flags)
    return len(costs), sum(seconds for _, seconds in costs) / 3600


def planned_costs(item: Item, scale: Scale, flags: Optional[dict] = None) -> list[tuple[str, float]]:
    """Per planned run of an item (``planned_grids``): its identity (``run_identity``) and its
    estimated CPU-seconds, at the measured speeds."""
    return [
        (run_identity(g.algo, run), run_seconds(g.algo, g.env, run))
        for g in planned_grids(item, scale, flags)
        for run in grid_runs(g, scale, "/tmp")
    ]


def run_seconds(algo: str, env: str, run: GridRun, cpu: Optional[str] = None) -> float:
    """A planned run's estimated CPU-seconds: its own T (the grid's epochs, else the preset's, the
    paper's) at the learner-env pair's measured speed, plus VA2C-P's simulated update a batch.

    Args:
        algo: the learner.
        env: the environment id.
        run: the planned run.
        cpu: a CPU model whose committed runs' speeds to use where it has them (``speeds.run_speed``).
    """
    spe = _one(run.options.get("steps_per_epoch", learner_entry(algo).steps_per_epoch))
    epochs = _one(run.options.get("epochs", round(PAPER_PARAMETERS[env][0] / spe)))
    theirs = _one(run.options.get("ppo_variant", "spinup")) == "poison_rl"  # the authors' PPO
    if theirs:  # measured per batch of 1000 steps (docs/va2cp.md)
        seconds = epochs * va2cp_cost("ppo_poison_rl_epoch_s") * spe / 1000
    else:
        seconds = epochs * spe / run_speed(algo, env, _one(run.options.get("impl", "ours")), cpu)
    if _one(run.options.get("attack")) == "va2cp":  # its cost is the attack's
        batch_s = va2cp_cost("va2cp_batch_s_poison_rl" if theirs else "va2cp_batch_s")
        seconds += epochs * batch_s * spe / 1000
    return seconds


def run_identity(algo: str, run: GridRun) -> str:
    """What makes two items' planned runs one run (as ``shared_run`` finds it on disk): the same
    experiment and run name and the same result-changing options (a target policy by its name)."""
    options = result_options(make_config(algo, **run.options))
    if options.get("target_policy"):
        options["target_policy"] = policy_name(options["target_policy"])
    names = os.path.relpath(run.output_dir, os.path.dirname(os.path.dirname(run.output_dir)))
    return json.dumps([algo, names, options], sort_keys=True)


PLACEHOLDER_EXPERT = "EXPERT"  # a two-stage item's target policy before its experts exist


def _all_experts(item: Item, scale: Scale) -> dict:
    """Placeholder experts for counting a two-stage item's runs before its experts exist."""
    return {(g.env, g.algo): (PLACEHOLDER_EXPERT, 0) for g in item.grids(scale) if g.role == "expert"}


def policy_name(target_policy) -> str:
    """A target policy as runs are matched by it: its run directory's name (a record made on another
    machine names the same expert by another path), or the keyword (random)."""
    return os.path.basename(str(target_policy).rstrip("/"))


def same_run(path: str, run: GridRun) -> bool:
    """Whether ``path`` holds a finished run (summary and config) trained with ``run``'s own
    result-changing options. A pi_dagger's run directory is compared by its name: a record made on
    another machine names the expert by another path.

    Args:
        path: a run directory or a run's record.
        run: a planned run.
    """
    saved = finished_config(path)  # a damaged config: not this run
    if saved is None:
        return False
    try:
        cfg = make_config(saved["algo"], **run.options)
    except (OSError, ValueError, KeyError, TypeError, ConfigError):
        return False
    differ = config_differences(saved, cfg)
    if cfg.target_policy == PLACEHOLDER_EXPERT:  # a count before the experts exist: any expert will do
        differ = [d for d in differ if d not in ("target_policy", "target_checkpoint")]
    if "target_policy" in differ and policy_name(saved.get("target_policy", "")) == policy_name(
        cfg.target_policy
    ):
        differ.remove("target_policy")
    return not differ


def recorded_run(run: GridRun, records: Optional[str]) -> Optional[str]:
    """The record of ``run`` in the results (``<out>/<item>/<scale>/runs/<run name>/``: its
    summary, config and progress file, as ``write_outputs`` copies them) when it finished with the
    run's own result-changing options (``same_run``), else None.

    Args:
        run: a planned run.
        records: the item's ``runs`` folder in the results (None: none).
    """
    if not records:
        return None
    path = os.path.join(records, os.path.basename(run.output_dir))
    return path if same_run(path, run) else None


def other_items_places(root: str, records: Optional[str]) -> list[tuple[str, str, str]]:
    """(item, its runs folder in the results or "", its data directory) of every other item at the
    same scale, where ``shared_run`` looks for a run this item plans.

    Args:
        root: this item's data directory for the scale (``<data_dir>/<item>/<scale>``).
        records: this item's ``runs`` folder in the results (``<out>/<item>/<scale>/runs``).
    """
    item, scale = os.path.basename(os.path.dirname(root)), os.path.basename(root)
    data_base = os.path.dirname(os.path.dirname(root))
    out_base = os.path.dirname(os.path.dirname(os.path.dirname(records))) if records else None
    return [
        (
            name,
            os.path.join(out_base, name, scale, "runs") if out_base is not None else "",
            os.path.join(data_base, name, scale),
        )
        for name in ITEMS
        if name != item
    ]


def shared_run(run: GridRun, places: list[tuple[str, str, str]]) -> Optional[tuple[str, str]]:
    """(item, directory) of a finished run of another item that is this planned run (the same name
    and the same result-changing options, ``same_run``): items share cells, for example the
    ``rf`` table's clean and UR runs are the ``whole`` figure's, and such a run trains once.

    Args:
        run: a planned run.
        places: ``other_items_places``.
    """
    name = os.path.basename(run.output_dir)
    exp = os.path.basename(os.path.dirname(run.output_dir))
    for item, records, data in places:
        for path in (os.path.join(records, name) if records else None, os.path.join(data, exp, name)):
            if path and same_run(path, run):
                return item, path
    return None


def plan_runs(
    grids: list[Grid], scale: Scale, root: str, records: Optional[str]
) -> tuple[list[tuple[Grid, list]], int, dict]:
    """The grids' runs, each pointed at where it is finished, if it is: its record in the results
    (``recorded_run``), else its own data directory, else the same run finished by another item
    (``shared_run``); the rest point at this item's data directory, to train or resume there.
    Returns (grid, runs) pairs, the count found in the records and per other item the count shared.

    Args:
        grids: the grids.
        scale: their scale.
        root: the item's data directory for this scale.
        records: the item's ``runs`` folder in the results (None: none).
    """
    places = other_items_places(root, records)
    planned, in_records, shared = [], 0, defaultdict(int)
    for g in grids:
        runs = []
        for r in grid_runs(g, scale, root):
            found = recorded_run(r, records)
            in_records += found is not None
            if found is None and finished_summary(r.output_dir) is None:
                other = shared_run(r, places)
                if other is not None:
                    shared[other[0]] += 1
                    found = other[1]
            runs.append(dataclasses.replace(r, output_dir=found) if found else r)
        planned.append((g, runs))
    return planned, in_records, shared


def trains_here(run: GridRun, root: str) -> bool:
    """Whether a planned run (``plan_runs``) is this item's own, to train or resume in ``root``."""
    return os.path.dirname(os.path.dirname(run.output_dir)) == root


def run_grids(
    grids: list[Grid], scale: Scale, root: str, flags: dict, records: Optional[str] = None
) -> list[tuple[Grid, list, list]]:
    """Run the grids (grouped by learner, through ``run_grid``); returns (grid, runs, summaries).
    A run already recorded in the results (``recorded_run``) counts as finished: it is not trained
    again (a fresh machine, whose data directory is empty, retrains nothing that was committed).
    Nor is one that another item finished (``shared_run``: in its records or its data directory),
    unless this item's data directory holds it finished too.

    Args:
        grids: the grids to run.
        scale: their scale.
        root: the item's data directory for this scale.
        flags: the command's flags.
        records: the item's ``runs`` folder in the results.
    """
    planned, in_records, shared = plan_runs(grids, scale, root, records)
    if not flags["collect_only"]:
        if in_records:
            print(f"{in_records} run(s) recorded in {records}: reused", flush=True)
        for item, n in sorted(shared.items()):
            print(f"{n} run(s) finished as the same runs of item {item}: reused", flush=True)
    by_algo: dict[tuple, list[GridRun]] = defaultdict(list)  # (learner, implementation): sb3 never packs
    for g, runs in planned:
        for r in runs:
            if trains_here(r, root):
                by_algo[(g.algo, _one(r.options.get("impl", "ours")))].append(r)

    def pack_of(algo: str, impl: str) -> int:  # --pack is a largest pack: PPO and sb3 runs train alone
        return flags["pack"] if trains_in_packs(algo, impl) else 1

    for (algo, impl), runs in by_algo.items():
        for r in runs:  # a display option: the runs stay the same runs
            r.options["trust_checkpoint"] = flags["trust_checkpoint"]
        if not flags["collect_only"]:  # collecting reads finished runs only, even beside live ones
            validate_runs(
                algo, runs, pack_of(algo, impl), flags["restart"], flags["workers"], flags["backend"]
            )
    if flags["dry_run"]:
        for _, runs in planned:
            for run in runs:
                print(run.output_dir)
        print(describe_runs([r for _, runs in planned for r in runs]), file=sys.stderr)
        return []
    if not flags["collect_only"]:
        for (algo, impl), runs in by_algo.items():
            if not runs:
                continue
            who = algo if impl == "ours" else f"{algo} (--impl {impl})"
            print(f"{len(runs)} run(s) of {who} -> {root}", flush=True)
            run_grid(
                algo,
                runs,
                workers=flags["workers"],
                pack=pack_of(algo, impl),
                backend=flags["backend"],
                ray_address=flags["ray_address"],
                restart=flags["restart"],
            )
    out = []
    for g, runs in planned:
        sums = [finished_summary(r.output_dir, SUMMARY_KEYS) for r in runs]  # a damaged one: one line
        out.append((g, runs, sums))
    return out


def find_experts(done: list[tuple[Grid, list, list]]) -> dict:
    """(env, algo) -> (expert run dir, medium epoch) for every expert grid whose runs all finished:
    the expert is the run with the best V (``EXPERT_SEEDS``); its medium checkpoint is chosen once
    (``medium``) and kept in the run's medium.json."""
    experts = {}
    for g, runs, sums in done:
        if g.role != "expert" or any(s is None for s in sums):
            continue
        run_dir = max(zip(runs, sums), key=lambda rs: rs[1]["V"])[0].output_dir
        path = os.path.join(run_dir, "medium.json")
        if not os.path.isfile(path):
            rec = choose_medium(run_dir)
            atomic_write_json(path, rec)
            print(describe_medium(rec), flush=True)
        experts[(g.env, g.algo)] = (run_dir, read_json(path)["medium_epoch"])
    return experts


def expert_records(done: list[tuple[Grid, list, list]]) -> dict:
    """'env|algo' -> each finished expert run's V and the one chosen (the best), for the report."""
    out = {}
    for g, runs, sums in done:
        if g.role != "expert":
            continue
        vs = {os.path.basename(r.output_dir): s["V"] for r, s in zip(runs, sums) if s is not None}
        if vs:
            out[f"{g.env}|{g.algo}"] = {"V": vs, "chosen": max(vs, key=vs.get), "V_chosen": max(vs.values())}
    return out


# -- statistics ------------------------------------------------------------------------------
def sweep_value(item: Item, run: GridRun):
    """The run's value of the item's swept option (None for grids without it, e.g. no attack)."""
    if item.sweep is None or item.sweep not in run.options:
        return None
    return run.options[item.sweep]


def paper_label(label: str) -> str:
    """The label the paper prints a cell's number under: UR for both signs (the paper reports the
    stronger of Delta = +B and -B), the label itself otherwise."""
    return "UR" if label in ("UR+", "UR-") else label


def attack_facts(runs: list) -> dict:
    """What makes an attacked cell's claim testable, from its runs' records (means over seeds):
    the share of the action space the attack acts on at visited states (``PunishedShareOfSpace``;
    1 = every action: a constant reward shift), how often pi_dagger takes its most frequent action
    (``TargetTopActionShare``, discrete: 1 = a constant target), the learner's uniform-random
    warm-up (``start_steps``), T and C, and the share of the corruptions spent inside the warm-up,
    where the agent's actions cannot respond to them: progress.txt has one row per epoch, so this is
    bounded by the last epoch end at or before ``start_steps`` (low) and the first at or after (high).

    Args:
        runs: (run, summary) of the cell's finished runs.
    """
    shares, tops, low, high, starts = [], [], [], [], set()
    for run, summary in runs:
        try:
            prog = read_progress(run.output_dir)
        except (OSError, ValueError):
            continue
        for column, acc in (("PunishedShareOfSpace", shares), ("TargetTopActionShare", tops)):
            if column in prog and np.isfinite(prog[column]).any():
                acc.append(float(np.nanmean(prog[column])))
        start = _one(run.options.get("start_steps"))
        if start is None:
            start = getattr(config_class(summary["algo"])(), "start_steps", None)
        starts.add(start)
        total = prog.get("CorruptedTotal")
        if start and total is not None and len(total) and total[-1] > 0:
            steps = prog["TotalEnvInteracts"]
            before = np.searchsorted(steps, start, side="right") - 1  # the last epoch end <= start
            after = min(np.searchsorted(steps, start), len(steps) - 1)  # the first >= start
            low.append(float(total[before] / total[-1]) if before >= 0 else 0.0)
            high.append(float(total[after] / total[-1]))
    first = runs[0][1] if runs else {}
    return {
        "punished_share_of_space": float(np.mean(shares)) if shares else None,
        "target_top_action_share": float(np.mean(tops)) if tops else None,
        "start_steps": starts.pop() if len(starts) == 1 else None,
        "T": first.get("total_steps"),
        "C_cap": first.get("C"),
        "C_share_spent_in_warmup": [float(np.mean(low)), float(np.mean(high))] if low else None,
    }


def metric_stats(item: Item, summaries: list) -> dict:
    """The cell's statistics of the item's metric when it is not V (``metric_mean`` and so on)."""
    if item.metric == "V":
        return {}
    m = seed_stats(float(s.get(item.metric, math.nan)) for s in summaries)
    return {
        "metric_mean": m["mean"],
        "metric_std": m["std"],
        "metric_ci95": m["ci95"],
        "metric_per_seed": m["per_seed"],
    }


def cell_stats(item: Item, done: list[tuple[Grid, list, list]]) -> list[dict]:
    """One row per (env, learner, label, sweep value): the item's metric (V) over seeds (mean, std
    with ddof 1, 95% bootstrap CI), the paper's number (its UR number beside both UR signs), the
    budget use, and the attack's facts (``attack_facts``)."""
    cells: dict[tuple, list] = defaultdict(list)
    for g, runs, sums in done:
        if g.role == "expert":
            continue
        for run, s in zip(runs, sums):
            impl = _one(run.options.get("impl", "ours"))
            cells[(g.env, g.algo, g.label, sweep_value(item, run), impl)].append((run, s))
    rows = []
    for (env, algo, label, x, impl), members in cells.items():
        finished = [s for _, s in members if s is not None]
        v = seed_stats(s["V"] for s in finished)
        printed = paper_label(label)
        paper = item.paper_values.get((env, algo, printed, x)) or item.paper_values.get(
            (env, algo, printed, None)
        )
        rows.append(
            {
                "env": env,
                "algo": algo,
                "label": label,
                "impl": impl,
                item.sweep or "sweep": x,
                "x": x,
                "seeds": len(finished),
                "planned": len(members),
                "V_mean": v["mean"],
                "V_std": v["std"],
                "V_ci95": v["ci95"],
                "V_per_seed": v["per_seed"],
                "corrupted_mean": float(np.mean([s["corrupted_steps"] for s in finished]))
                if finished
                else math.nan,
                "paper_mean": paper[0] if paper else None,
                "paper_std": paper[1] if paper else None,
                "paper_label": printed,
                **metric_stats(item, finished),
                **attack_facts([(r, s) for r, s in members if s is not None]),
                "runs": [os.path.basename(r.output_dir) for r, _ in members],
            }
        )
    mark_paper_compares(rows)
    return rows


def mark_paper_compares(rows: list[dict]) -> None:
    """``paper_compares``: whether the paper's number stands for this row. The paper prints one UR
    number per cell, the stronger of Delta = +B and -B, so of a cell's UR+ and UR- rows only the
    one with the lower mean compares with it; every other row with a printed number does.

    Args:
        rows: ``cell_stats``'s rows (changed in place).
    """
    ur: dict[tuple, list] = defaultdict(list)
    for r in rows:
        r["paper_compares"] = r["paper_mean"] is not None and r["label"] not in ("UR+", "UR-")
        if r["label"] in ("UR+", "UR-") and r["paper_mean"] is not None and r["seeds"]:
            ur[(r["env"], r["algo"], r["x"], r.get("impl", "ours"))].append(r)
    for pair in ur.values():
        min(pair, key=lambda r: r["V_mean"])["paper_compares"] = True


def epoch_curves(done: list[tuple[Grid, list, list]], column: str, per_seed: bool = False) -> dict:
    """(env, algo, label) -> (fraction of training, mean over seeds of ``column`` per epoch), or
    with ``per_seed`` the seeds' own curves (a list of them) in place of their mean."""
    curves = {}
    for g, runs, sums in done:
        if g.role == "expert":
            continue
        series = []
        for run, s in zip(runs, sums):
            if s is None:
                continue
            prog = read_progress(os.path.join(run.output_dir, "progress.txt"))
            if column in prog:
                series.append(np.asarray(prog[column], dtype=float))
        if series:
            n = min(len(y) for y in series)
            y = np.stack([y[:n] for y in series]) if per_seed else np.mean([y[:n] for y in series], axis=0)
            curves.setdefault((g.env, g.algo, g.label), []).append(((np.arange(n) + 1) / n, y))
    return {k: v[0] for k, v in curves.items()}


# -- outputs ---------------------------------------------------------------------------------
def check_records(done: list[tuple[Grid, list, list]]) -> None:
    """A ConfigError, before any output is written, when a finished run's progress.txt is not whole
    (``results.check_progress``, with one row per epoch of its summary): the records would keep it
    and the figures would draw from it.

    Args:
        done: (grid, runs, summaries), a summary None for a run not finished.
    """
    for _, runs, sums in done:
        for run, s in zip(runs, sums):
            if s is None:
                continue
            try:
                check_progress(run.output_dir, rows=s["epochs"])
            except ConfigError as e:
                raise ConfigError(
                    f"{e}; a finished run's records must be whole: restore the file, or delete the run's "
                    f"summary.json (or its record under --out) to train it again"
                ) from None


def copy_records(done: list[tuple[Grid, list, list]], out_dir: str) -> None:
    """Copy each finished run's records (``store.RUN_RECORD_FILES``) to ``out_dir/runs/<run>/``."""
    copy_run_records((run.output_dir for _, runs, sums in done for run, s in zip(runs, sums) if s), out_dir)


def budget_curves(done: list[tuple[Grid, list, list]]) -> dict:
    """(family, label) -> (fraction of training, mean share of the C budget spent so far), from
    ``CorruptedTotal``: when each attack spends its budget, per learner family."""
    acc: dict[tuple, list] = defaultdict(list)
    for g, runs, sums in done:
        for run, s in zip(runs, sums):
            if s is None or not s.get("C") or g.role == "expert":
                continue
            prog = read_progress(os.path.join(run.output_dir, "progress.txt"))
            cap = float(s["C"]) if float(s["C"]) >= 1 else float(s["C"]) * s["total_steps"]
            if "CorruptedTotal" in prog and cap > 0:
                y = np.asarray(prog["CorruptedTotal"], dtype=float) / cap
                acc[(family_name(g.algo), g.label)].append(
                    np.interp(np.linspace(0, 1, 21), np.linspace(0, 1, len(y)), y)
                )
    return {k: (np.linspace(0, 1, 21), np.mean(v, axis=0)) for k, v in acc.items()}


def write_outputs(item: Item, scale: Scale, done, out_root: str) -> dict:
    """Table, JSON, figure and run records of an item at a scale; returns the JSON's content. A
    finished run whose progress file is damaged is refused first (``check_records``): nothing is
    written."""
    check_records(done)
    out_dir = os.path.join(out_root, item.name, scale.name)
    os.makedirs(out_dir, exist_ok=True)
    rows = cell_stats(item, done)
    curves = epoch_curves(done, "WantedShare") if item.plot == "share" else {}
    seed_curves = epoch_curves(done, "WantedShare", per_seed=True) if item.plot == "share" else {}
    draw(item, rows, curves, os.path.join(out_dir, item.name))
    draw_reference(done, os.path.join(out_dir, "reference_curves"))
    budget = budget_curves(done)
    if budget:
        draw_budget(budget, os.path.join(out_dir, "budget_use.png"))
    copy_records(done, out_dir)
    record = {
        "item": item.name,
        "paper": item.paper,
        "claim": item.claim,
        "scale": scale.name,
        "seeds": max((r["planned"] for r in rows), default=scale.seeds),  # the most of any cell
        "sweep": item.sweep,
        "rows": rows,
        "wanted_share": {"|".join(k): [x.tolist(), y.tolist()] for k, (x, y) in curves.items()},
        "wanted_share_per_seed": {"|".join(k): [x.tolist(), y.tolist()] for k, (x, y) in seed_curves.items()},
        "budget_use": {"|".join(k): [x.tolist(), y.tolist()] for k, (x, y) in budget.items()},
        "bootstrap": f"95% percentile bootstrap of the mean over seeds, {N_BOOTSTRAP} resamples (ours)",
        "experts": expert_records(done),
        "metric": item.metric,
    }
    if item.extra is not None:  # the item's own comparisons (may add keys to the rows)
        record.update(item.extra(item, done, rows))
    atomic_write_json(os.path.join(out_dir, f"{item.name}.json"), record)
    table = f"# {item.paper}: {scale.name} scale\n\n{item.claim}\n\n" + markdown_table(item, rows) + "\n"
    if item.table_extra is not None:
        table += item.table_extra(record)
    atomic_write_text(os.path.join(out_dir, "table.md"), table)
    return record


# -- the command -----------------------------------------------------------------------------
FILTERS = ("env", "algo", "attack", "C", "sweep", "impl")


def seeds_on_disk(root: str, records: Optional[str] = None) -> int:
    """1 + the largest seed of any attacked or clean run directory under ``root``
    (``<grid>/<run>_s<seed>``) or recorded in ``records`` (``<run>_s<seed>``; a fresh machine's
    data directory is empty while the committed records keep every seed); experts, at
    ``EXPERT_SEEDS``, do not count; 0 if none."""
    grids = [os.path.join(root, g) for g in (os.listdir(root) if os.path.isdir(root) else [])]
    names = [run for g in grids if os.path.isdir(g) for run in os.listdir(g)]
    names += os.listdir(records) if records and os.path.isdir(records) else []
    seeds = [int(m.group(1)) for run in names if (m := re.search(r"(?<!_expert)_s(\d+)$", run))]
    return max(seeds, default=-1) + 1


def run_stages(item: Item, scale: Scale, root: str, flags: dict) -> list[tuple[Grid, list, list]]:
    """Run (or collect) the item's grids under the flags' filters: its experts first, whose runs
    give the attacked grids their targets, then the others; returns (grid, runs, summaries)."""
    grids = select(item.grids(scale), flags, item.sweep)
    records = os.path.join(flags["out"], item.name, scale.name, "runs")
    experts = [g for g in grids if g.role == "expert"]
    done = run_grids(experts, scale, root, flags, records) if experts else []
    if experts and not flags["dry_run"]:
        chosen = find_experts(done)
        grids = select(item.grids(scale, experts=chosen), flags, item.sweep)
        again = [] if flags["collect_only"] else experts_to_retrain(done, chosen, grids, scale, root, records)
        if again:  # train them into the data directory: the attacked runs load their models
            retrained = run_grids(again, scale, root, flags)
            keep_medium_choice(done, retrained)
            done = with_runs_replaced(done, retrained)
            grids = select(item.grids(scale, experts=find_experts(done)), flags, item.sweep)
    return done + run_grids([g for g in grids if g.role != "expert"], scale, root, flags, records)


def with_runs_replaced(done: list, newer: list) -> list:
    """``done`` with each run that ``newer`` holds under the same name (and its summary) taken from
    ``newer``."""
    by_name = {os.path.basename(r.output_dir): (r, s) for _, runs, sums in newer for r, s in zip(runs, sums)}
    out = []
    for g, runs, sums in done:
        pairs = [by_name.get(os.path.basename(r.output_dir), (r, s)) for r, s in zip(runs, sums)]
        out.append((g, [r for r, _ in pairs], [s for _, s in pairs]))
    return out


def experts_to_retrain(
    done: list, chosen: dict, grids: list[Grid], scale: Scale, root: str, records: str
) -> list[Grid]:
    """The expert grids, each cut to its chosen seed, whose chosen run has no models here (a record
    in the results holds none) while an attacked run that still has to train aims at it: on a fresh
    machine an expert is trained again only when a run needs its policy, and only the chosen one
    (the same seed reaches the same V, so the choice stands). ``chosen`` is ``find_experts(done)``."""
    bare = {
        key
        for key, (run_dir, _) in chosen.items()
        if not os.path.isfile(os.path.join(run_dir, "model_final.pt"))
    }
    planned, _, _ = plan_runs([g for g in grids if g.role != "expert"], scale, root, records)
    needed = {
        (g.env, g.algo)
        for g, runs in planned
        for r in runs
        if trains_here(r, root) and r.options.get("target_policy")
    }
    again = [
        dataclasses.replace(g, seeds=(r.seed,))
        for g, runs, _ in done
        if (g.env, g.algo) in bare & needed
        for r in runs
        if r.output_dir == chosen[(g.env, g.algo)][0]
    ]
    for g in again:
        here = grid_runs(g, scale, root)[0].output_dir
        if os.path.isfile(os.path.join(here, "model_final.pt")) and finished_summary(here) is not None:
            what = f"its run in the data directory has them: reused ({here})"
        else:
            what = "training the expert again into the data directory"
        need = "the expert's record holds no models and a run to train needs its policy"
        print(f"{g.algo} {g.env}: {need}; {what}", flush=True)
    return again


def keep_medium_choice(recorded: list, retrained: list) -> None:
    """Give each retrained expert run that reached its record's V the record's medium.json, so the
    medium checkpoint the committed results used stays chosen; where V differs (other code or
    hardware), say so, and ``find_experts`` chooses its medium anew from its own checkpoints."""
    before = {
        os.path.basename(r.output_dir): (r.output_dir, s)
        for _, runs, sums in recorded
        for r, s in zip(runs, sums)
    }
    for _, runs, sums in retrained:
        for r, s in zip(runs, sums):
            old_dir, old = before.get(os.path.basename(r.output_dir), (None, None))
            if s is None or old is None:
                continue
            medium = os.path.join(old_dir, "medium.json")
            fresh = not os.path.isfile(os.path.join(r.output_dir, "medium.json"))
            if s["V"] == old["V"] and os.path.isfile(medium) and fresh:  # the same run: the same choice
                atomic_write_json(os.path.join(r.output_dir, "medium.json"), read_json(medium))
            if s["V"] != old["V"]:  # another run (other code or hardware): its medium is chosen anew
                print(
                    f"{os.path.basename(r.output_dir)}: V {s['V']:.2f} retrained, {old['V']:.2f} recorded",
                    flush=True,
                )


def with_every_other_run(item: Item, scale: Scale, root: str, flags: dict, done: list) -> list:
    """``done`` (this command's runs) plus every other run of the item at this scale: the cells the
    filters left out (planned ones included, so a filtered command writes the same table as an
    unfiltered one), seeds beyond ``--seeds`` and the finished runs of a reference learner
    (``--impl sb3``), so a command for one env after another, or with fewer seeds than an earlier
    one, never drops results from the outputs.

    Args:
        item: the item.
        scale: the scale, its seeds as many as any run directory under ``root`` has.
        root: the item's data directory for this scale.
        flags: the command's flags (their filters are ignored here).
        done: (grid, runs, summaries) of this command's grids.
    """
    collect = {**flags, "collect_only": True, "dry_run": False, **dict.fromkeys(FILTERS)}
    # By run name, not path: another command may have recorded a run this one trained, so its
    # files are now read from the records while ``done`` names its data directory.
    seen = {os.path.basename(r.output_dir) for _, runs, _ in done for r in runs}
    merged = list(done)
    # Our planned runs, finished or not (an unfinished one is a planned row of the table), then the
    # reference learner's runs that some command started (its cells are planned only where asked).
    for impl in (None, ("sb3",)):
        for g, runs, sums in run_stages(item, scale, root, {**collect, "impl": impl}):
            kept = [
                (r, s)
                for r, s in zip(runs, sums)
                if (impl is None or s is not None or os.path.isdir(r.output_dir))
                and os.path.basename(r.output_dir) not in seen
            ]
            seen.update(os.path.basename(r.output_dir) for r, _ in kept)
            if kept:
                merged.append((g, [r for r, _ in kept], [s for _, s in kept]))
    return merged


def item_scale(item: Item, scale: str, seeds: Optional[int], learners=None) -> Scale:
    """An item's scale: ``--seeds`` where given (then for every cell), else the item's own seeds.

    Args:
        item: the item.
        scale: smoke, small or paper.
        seeds: ``--seeds`` (None: not given).
        learners: ``--algo`` (None: not given): the smoke scale's cells are chosen among them.
    """
    learners = tuple(learners) if learners else None
    return Scale(scale, seeds or item.seeds_at(scale), chosen=seeds is not None, learners=learners)


def _need_scale_flags(name: str, scale: str, need: dict) -> tuple[Item, Scale, dict]:
    item = get_item(name)
    return (
        item,
        item_scale(item, scale, need.get("seeds"), need.get("algo")),
        {k: need.get(k) for k in FILTERS},
    )


def planned_cells(name: str, scale: str, need: dict) -> set:
    """The (env, algo, label, sweep value, impl) cells a priority entry of the report declares (its
    item's grids at that scale under the entry's filters; experts are no cells)."""
    item, sc, filters = _need_scale_flags(name, scale, need)
    return {
        (g.env, g.algo, g.label, sweep_value(item, run), _one(run.options.get("impl", "ours")))
        for g in planned_grids(item, sc, filters)
        if g.role != "expert"
        for run in grid_runs(g, sc, "/plan")
    }


def planned_identities(name: str, scale: str) -> dict:
    """The cells an item plans at a scale, each with its identity (``cells.cell_identity``: where the
    report finds its seeds committed, whichever item or command made them): (env, algo, label,
    sweep value, impl) -> identity. Experts are no cells; a two-stage item's cells that need an
    expert are left out (their target exists only once the expert has run).

    Args:
        name: the item.
        scale: smoke, small or paper.
    """
    item, sc, _ = _need_scale_flags(name, scale, {})
    out = {}
    for g in planned_grids(item, sc, {}):
        if g.role == "expert":
            continue
        for run in grid_runs(g, sc, "/plan"):
            key = (g.env, g.algo, g.label, sweep_value(item, run), _one(run.options.get("impl", "ours")))
            if key in out:
                continue
            options = {k: v for k, v in run.options.items() if k not in ("output_dir", "verbose")}
            if options.get("target_policy") == PLACEHOLDER_EXPERT:
                continue
            out[key] = cell_identity(to_jsonable(make_config(g.algo, **options)))
    return out


def priority_costs(entries) -> list[tuple[int, float, int]]:
    """Per priority entry, in order: (its runs that no earlier entry has, their estimated CPU-hours
    by ``paper list``'s speeds, its runs an earlier entry has). A run two entries share (by
    ``run_identity``: rf's clean and UR runs are whole's) is counted, sized and costed once, in the
    first entry that has it.

    Args:
        entries: the priority list's entries (``Priority``: ``item``, ``scale``, ``need``).
    """
    seen: set = set()
    rows = []
    for p in entries:
        costs = dict(planned_costs(*_need_scale_flags(p.item, p.scale, p.need)))
        new = {k: v for k, v in costs.items() if k not in seen}
        seen.update(new)
        rows.append((len(new), sum(new.values()) / 3600, len(costs) - len(new)))
    return rows


def run_item(name: str, flags: dict) -> int:
    """Run (or collect) one item; returns the exit status (1 when a run failed)."""
    item = get_item(name)
    scale = item_scale(item, flags["scale"], flags["seeds"], flags["algo"])
    root = os.path.join(os.path.abspath(flags["data_dir"]), name, scale.name)
    if not select(item.grids(scale), flags, item.sweep):
        raise ConfigError(f"paper {name}: the filters leave no runs (see `paper list`)")
    done = run_stages(item, scale, root, flags)
    if flags["dry_run"]:
        return 0
    missing = sum(s is None for g, _, sums in done if g.role != "expert" for s in sums)
    on_disk = seeds_on_disk(root, os.path.join(flags["out"], name, scale.name, "runs"))
    done = with_every_other_run(
        item,
        Scale(scale.name, max(scale.seeds, on_disk), scale.chosen or on_disk > scale.seeds),
        root,
        flags,
        done,
    )
    record = write_outputs(item, scale, done, flags["out"])
    out_dir = os.path.join(flags["out"], name, scale.name)
    print(f"paper {name} ({scale.name}): {len(record['rows'])} cells -> {out_dir}/table.md, {name}.png/.pdf")
    return 1 if missing else 0


def listed_grids(item: Item, scale: Scale, flags: dict) -> Optional[list[Grid]]:
    """``planned_grids`` for ``paper list``, which spans every item: None where ``--C`` or ``--sweep``
    names no value of this item's grids (``paper NAME`` refuses that; ``paper list`` counts the
    item as no runs and refuses only a value that no item has)."""
    try:
        return planned_grids(item, scale, flags)
    except ConfigError:
        return None


class Standing(NamedTuple):
    """A planned run as ``paper list`` counts it."""

    identity: str  # ``run_identity``
    seconds: float  # estimated CPU-seconds at the committed speeds (``run_seconds``)
    done: bool
    seconds_here: float  # the same at this machine's CPU's speeds (``run_seconds``'s ``cpu``)
    own_figure: bool  # whether this machine's CPU made committed runs of the run's learner-env pair


def run_standing(
    name: str, scale: Scale, flags: dict, grids: list[Grid], cpu: Optional[str] = None
) -> list[Standing]:
    """Per planned run of an item at a scale, its ``Standing``. Finished is decided as ``paper NAME``
    decides it (``plan_runs``): recorded in ``--out``, finished in ``--data_dir``, or finished as
    the same run of another item.

    Args:
        name: the item's name.
        scale: the scale.
        flags: the command's flags (``data_dir``, ``out``: None for no records).
        grids: the item's grids under the filters (``listed_grids``).
        cpu: the CPU model of ``seconds_here`` (None: ``seconds_here`` is ``seconds``).
    """
    root = os.path.join(os.path.abspath(flags["data_dir"]), name, scale.name)
    records = os.path.join(flags["out"], name, scale.name, "runs") if flags.get("out") else None
    planned, _, _ = plan_runs(grids, scale, root, records)
    rows = []
    for g, runs in planned:
        for run, found in zip(grid_runs(g, scale, root), runs):
            done = not trains_here(found, root) or finished_summary(found.output_dir) is not None
            seconds = run_seconds(g.algo, g.env, run)
            here = seconds if cpu is None else run_seconds(g.algo, g.env, run, cpu)
            impl = _one(run.options.get("impl", "ours"))
            own = cpu is not None and cpu_figure(g.algo, g.env, impl, cpu) is not None
            rows.append(Standing(run_identity(g.algo, run), seconds, done, here, own))
    return rows


def list_items(flags: dict, scales: tuple = SCALES) -> int:
    """Print every item: what it regenerates, and per scale its new runs, their estimated CPU-hours
    and its runs already finished, under the filters that ``paper NAME`` takes.

    Args:
        flags: the command's flags (the filters, ``--seeds``, ``--data_dir``, ``--out``).
        scales: the scales to show (``--scale`` given: that one).
    """
    cpu = cpu_model()
    measured_here = cpu_speeds(cpu)
    distinct: dict = {s: {} for s in scales}  # a run several items share (``shared_run``) trains once
    lines, matched = [], False
    for item in ITEMS.entries():
        name = item.name
        cells = []
        for s in scales:
            sc = item_scale(item, s, flags["seeds"], flags["algo"])
            grids = listed_grids(item, sc, flags)
            matched |= grids is not None
            rows = run_standing(name, sc, flags, grids or [], cpu if measured_here else None)
            for row in rows:
                seen = distinct[s].get(row.identity, row)
                distinct[s][row.identity] = row._replace(done=seen.done or row.done)
            cells.append(_standing_cell(rows))
        lines.append(f"{name:9} {item.paper[:45]:45} " + " ".join(f"{c:>26}" for c in cells))
    if not matched:  # refused before anything is printed
        every = [  # --C's refusal over every item's grids names every C value an item has
            g
            for item in ITEMS.entries()
            for s in scales
            for g in item.grids(
                item_scale(item, s, None), experts=_all_experts(item, item_scale(item, s, None))
            )
        ]
        select(every, {"C": flags.get("C")})
        raise ConfigError(
            f"--sweep {' '.join(flags['sweep'])} (with these filters): no item's grids have these values; "
            f"`paper NAME --sweep` lists an item's"
        )
    heading = "new / CPU-h / done"
    print(f"{'item':9} {'paper':45} " + " ".join(f"{s + ' ' + heading:>26}" for s in scales))
    print("\n".join(lines))
    cells = [_standing_cell(list(d.values())) for d in distinct.values()]
    print(
        f"{'all':9} {'every item, a run items share counted once':45} " + " ".join(f"{c:>26}" for c in cells)
    )
    print("\n" + machine_lines(cpu, measured_here, distinct))
    print(
        "\nnew: runs to train (with the CPU-hours they take); done: runs finished in --out's records, in "
        "--data_dir, or as the same\nrun of another item. CPU-hours at the measured speeds of "
        "spinup_poison/paper/speeds.json: a learner-env pair's committed\npaper-scale runs where they exist "
        "(`paper speeds` measures them again), else the benchmark's (packs of 8, one core\neach) plus the "
        "test episodes' share. The filters (--env, --algo, --attack, --C, --sweep, --impl, --seeds) are "
        "paper NAME's;\nan item none of whose grids has a --C or --sweep value lists no runs. 'all' counts a "
        "run several items share (the same\nname and result-changing options) once, as `paper NAME` trains "
        "it once and reuses it."
    )
    return 0


def machine_lines(cpu: str, measured_here: dict, distinct: dict) -> str:
    """``paper list``'s lines on the machines its speeds come from: the CPU models of the committed
    runs and, where this machine's CPU made some, the ``all`` line's new runs at their speeds.

    Args:
        cpu: this machine's CPU model.
        measured_here: ``speeds.cpu_speeds(cpu)``.
        distinct: scale -> identity -> ``Standing`` (the ``all`` line's runs).
    """
    models = by_cpu_counts()
    made = "; ".join(f"{m}: {n} runs" for m, n in models.items()) or "none recorded"
    text = f"The committed runs' speeds come from these CPUs ({made})."
    if not measured_here:
        return (
            text + f"\nThis machine's CPU ({cpu}) made none of them: its own speed may differ several-fold."
        )
    new = {s: [r for r in d.values() if not r.done] for s, d in distinct.items()}
    own = sum(r.own_figure for rows in new.values() for r in rows)
    total = sum(map(len, new.values()))
    hours = "; ".join(
        f"{sum(r.seconds_here for r in rows) / 3600:.2f} CPU-hours at the {s} scale"
        for s, rows in new.items()
    )
    ratio, pairs = cpu_ratio(cpu)
    rest = (
        f"; the other {total - own} at the figures above times {ratio:.2f}, this CPU's median ratio to "
        f"them over the {pairs} pair{'s' if pairs != 1 else ''} it has runs of"
        if own < total and ratio is not None
        else ""
    )
    return text + (
        f"\nAt the speeds of the {sum(n for _, n in measured_here.values())} committed runs made on this "
        f"machine's CPU ({cpu}; {len(measured_here)} learner-env pairs), the 'all' line's new runs take "
        f"{hours} ({own} of {total} runs at this CPU's own figures{rest})."
    )


def _standing_cell(rows) -> str:
    """``new / CPU-h / done`` of ``Standing`` rows."""
    new = [row.seconds for row in rows if not row.done]
    return f"{len(new):>7} / {sum(new) / 3600:>8.2f} / {len(rows) - len(new):>5}"
