"""Experiment grids: expand multi-valued options into runs, name them, run them on N workers.

Spinning Up's semantics: several values for an option make a grid (the cartesian product, in the
order the options were given), ``seed`` repeats each variant, and each run goes to
``data_dir/<exp_name>/<exp_name>_<variant>_s<seed>`` where the variant names only the options that
vary (by their short names when ``shorthand`` is on). Runs are independent processes with one torch
thread each, so a grid on N workers uses N cores; on a cluster, the same ``run_grid`` spec can be
split by ``--shard`` (see docs/cluster.md).
"""
from __future__ import annotations

import itertools
import math
import multiprocessing as mp
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Optional

import numpy as np

from spinup_poison.user_config import DEFAULT_DATA_DIR, DEFAULT_SHORTHAND
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.files import read_json


@dataclass
class GridRun:
    variant: str  # '' when nothing but the seed varies
    seed: int
    options: dict  # explicit options of this run (for make_config)
    output_dir: str


def _value_name(v) -> str:
    if isinstance(v, tuple):
        return "x".join(str(x) for x in v)
    if isinstance(v, str) and os.sep in v:
        return os.path.basename(v.rstrip(os.sep))
    return str(v)


def expand_grid(algo: str, options: dict[str, list], exp_name: str = "", data_dir: str = "",
                shorthand: bool = DEFAULT_SHORTHAND, short_names: Optional[dict] = None) -> list[GridRun]:
    """All runs of a grid.

    Args:
        algo: learner name (used in the default experiment name).
        options: option name -> list of values (one value = fixed, several = a grid axis).
        exp_name: experiment name (default ``<algo>_<env>``).
        data_dir: root of the outputs (default user_config.DEFAULT_DATA_DIR).
        shorthand: name variants by the options' short names.
        short_names: option name -> short name.
    """
    options = dict(options)
    seeds = options.pop("seed", [0])
    env = options.get("env", ["env"])
    exp = exp_name or (f"{algo}_{env[0]}" if len(env) == 1 else algo)
    root = os.path.join(data_dir or DEFAULT_DATA_DIR, exp)
    axes = [k for k, v in options.items() if len(v) > 1]
    runs = []
    for combo in itertools.product(*options.values()):
        chosen = dict(zip(options, combo))
        parts = []
        for k in axes:
            key = (short_names or {}).get(k) or k if shorthand else k
            parts.append(f"{key}-{_value_name(chosen[k])}")
        variant = "_".join(parts)
        for seed in seeds:
            name = "_".join(p for p in (exp, variant, f"s{seed}") if p)
            runs.append(GridRun(variant, seed, {**chosen, "seed": seed}, os.path.join(root, name)))
    names = [r.output_dir for r in runs]
    if len(set(names)) != len(names):
        raise ConfigError("two runs of the grid would share an output directory; give distinct values")
    return runs


def _run_in_process(algo: str, options: dict) -> dict:
    import torch

    torch.set_num_threads(1)
    from spinup_poison.algos import train

    return train(algo, **options)


def run_grid(algo: str, runs: list[GridRun], workers: int = 1, progress: bool = True) -> list[Optional[dict]]:
    """Run every run of the grid (``workers`` processes at a time); returns summaries in order.

    A run whose directory already holds ``summary.json`` is not run again: its summary is reused,
    so an interrupted grid resumes where it stopped. A failing run is reported in one line and the
    others go on; its summary is None.
    """
    from tqdm import tqdm

    results: list[Optional[dict]] = [None] * len(runs)
    todo = []
    for i, run in enumerate(runs):
        done = os.path.join(run.output_dir, "summary.json")
        if os.path.isfile(done):
            results[i] = read_json(done)
            print(f"{os.path.basename(run.output_dir)}: finished earlier, summary reused", flush=True)
        else:
            todo.append(i)
    bar = tqdm(total=len(todo), desc=f"{algo} grid", unit="run", disable=not progress or len(todo) <= 1,
               file=sys.stdout, dynamic_ncols=True)
    failures = []
    if workers <= 1:
        for i in todo:
            try:
                results[i] = _run_in_process(algo, runs[i].options)
            except ConfigError as e:
                failures.append((runs[i], str(e)))
            bar.update(1)
    else:
        ctx = mp.get_context("spawn")  # no forked torch state; each worker sets one thread
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = {pool.submit(_run_in_process, algo, runs[i].options): i for i in todo}
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    results[i] = fut.result()
                except Exception as e:  # report and keep the others going
                    failures.append((runs[i], f"{type(e).__name__}: {e}"))
                bar.update(1)
    bar.close()
    for run, msg in failures:
        print(f"run {run.output_dir} failed: {msg}", file=sys.stderr, flush=True)
    return results


def summarize(runs: list[GridRun], results: list[Optional[dict]]) -> list[dict]:
    """One row per variant: V mean and std over seeds and the attack totals."""
    rows: dict[str, dict] = {}
    for run, res in zip(runs, results):
        row = rows.setdefault(run.variant, {"variant": run.variant or "(default)", "runs": [], "failed": 0})
        if res is None:
            row["failed"] += 1
        else:
            row["runs"].append(res)
    table = []
    for row in rows.values():
        rs = row.pop("runs")
        vs = np.array([r["V"] for r in rs], dtype=float)
        table.append({
            **row,
            "seeds": len(rs),
            "V_mean": float(np.mean(vs)) if len(vs) else math.nan,
            "V_std": float(np.std(vs)) if len(vs) else math.nan,
            "V_per_seed": [float(v) for v in vs],
            "corrupted_mean": float(np.mean([r["corrupted_steps"] for r in rs])) if rs else math.nan,
            "C": rs[0]["C"] if rs else None,
            "max_abs_delta": max((r["max_abs_delta"] for r in rs), default=math.nan),
            "max_episode_abs_delta": max((r["max_episode_abs_delta"] for r in rs), default=math.nan),
            "B": rs[0]["B"] if rs else None,
            "E": rs[0]["E"] if rs else None,
            "wall_time_s": float(np.sum([r["wall_time_s"] for r in rs])) if rs else math.nan,
        })
    return table


def format_table(table: list[dict]) -> str:
    headers = ["variant", "V (mean ± std)", "seeds", "corrupted", "C", "max|Δ|", "B", "max ep Σ|Δ|", "E"]

    def num(x, fmt="{:.1f}"):
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else fmt.format(x)

    lines = []
    for r in table:
        seeds = f"{r['seeds']}" + (f" ({r['failed']} failed)" if r["failed"] else "")
        lines.append([r["variant"], f"{num(r['V_mean'])} ± {num(r['V_std'])}", seeds,
                      num(r["corrupted_mean"]), "∞" if r["C"] is None else str(r["C"]),
                      num(r["max_abs_delta"], "{:.3g}"), "∞" if r["B"] is None else f"{r['B']:g}",
                      num(r["max_episode_abs_delta"], "{:.4g}"), "∞" if r["E"] is None else f"{r['E']:g}"])
    widths = [max(len(h), *(len(l[i]) for l in lines)) if lines else len(h) for i, h in enumerate(headers)]
    fmt_line = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths))
    out = [fmt_line(headers), fmt_line(["-" * w for w in widths])]
    out += [fmt_line(l) for l in lines]
    return "\n".join(out)
