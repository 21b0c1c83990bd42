"""The ALGO command: ``python -m spinup_poison.run ALGO [--option v1 v2 ...]``.

Parse the flags by the learner's config fields, expand the grid, check every run's config (and
whether its directory may be written) before anything runs, run the grid, print and save the
table of V.
"""

from __future__ import annotations

import dataclasses
import os

from spinup_poison.algos import RunConfig, algo_module, check_config, config_class, fixed_options, make_config
from spinup_poison.algos.common import check_resume_options
from spinup_poison.attacks import AttackConfig
from spinup_poison.cli.grid import (
    expand_grid,
    format_table,
    make_packs,
    previous_attempt,
    run_grid,
    summarize,
)
from spinup_poison.user_config import DEFAULT_WORKERS
from spinup_poison.utils.config import ConfigError, field_docs, parse_value, resolved_hints
from spinup_poison.utils.files import atomic_write_json
from spinup_poison.utils.flags import split_flags, unknown_flag
from spinup_poison.utils.results import read_status

GRID_FLAGS = {
    "workers": "Run this many grid runs in parallel processes (one torch thread each).",
    "shard": "I/N: run only the runs whose index is I modulo N (cluster array jobs).",
    "dry_run": "List the runs of the grid and exit.",
    "restart": "Start unfinished runs afresh instead of resuming them from their checkpoints.",
    "backend": "local (worker processes on this machine, default) or ray (every pack a Ray task on this "
    "machine or a cluster; pip install -e '.[ray]'; docs/cluster.md).",
    "ray_address": "With --backend ray: the cluster to join (auto or HOST:PORT); default: start Ray here.",
    "pack": "Train up to N runs that share their learner options (the seeds of a variant first; attacks may "
    "differ) together in one process, with member-batched networks (docs/packs.md). Default 1.",
}


def algo_help(algo: str) -> str:
    """The ``--help`` text of learner ``algo``: every option by group, with type, default and range."""
    cls = config_class(algo)
    fixed = fixed_options(algo)
    attack_names = {f.name for f in dataclasses.fields(AttackConfig)}
    run_names = {f.name for f in dataclasses.fields(RunConfig)} - attack_names
    groups = {"learner": [], "run": [], "attack": []}
    for name, typ, default, help_text in field_docs(cls):
        if name in fixed:
            continue  # set by the learner's name (e.g. double = duel with the double target)
        group = "attack" if name in attack_names else "run" if name in run_names else "learner"
        groups[group].append(f"  --{name} ({typ}, default {default!r})\n      {help_text}")
    lines = [
        f"usage: python -m spinup_poison.run {algo} [--option value [value ...]] ...",
        "",
        "Several values for an option make a grid; --seed 0 1 2 repeats every variant.",
    ]
    for title, key in (("Learner options", "learner"), ("Run options", "run"), ("Attack options", "attack")):
        lines += ["", f"{title}:"] + groups[key]
    lines += ["", "Grid options:"] + [f"  --{k}\n      {v}" for k, v in GRID_FLAGS.items()]
    return "\n".join(lines)


def parse_algo_args(algo: str, argv: list[str]):
    """(options: name -> list of parsed values, grid flags, short names) for ``run ALGO argv``.

    Args:
        algo: the learner's name.
        argv: the flags after it.
    """
    cls = config_class(algo)
    hints = resolved_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    fixed = fixed_options(algo)
    grid = {}
    options: dict[str, list] = {}
    for key, values in split_flags(argv).items():
        if key in GRID_FLAGS:
            grid[key] = values
            continue
        if key not in fields or key in fixed:
            raise unknown_flag(key, [n for n in fields if n not in fixed] + list(GRID_FLAGS), f"for {algo}")
        options[key] = [parse_value(v, hints[key], key) for v in values]
    short = {n: f.metadata.get("short") for n, f in fields.items()}
    return options, grid, short


def validate_runs(algo: str, runs, pack: int = 1, restart: bool = False) -> None:
    """Check each run's config (every option, the env, the learner's spaces, the attacker), the
    packs they will train in and their directories, so every input error shows, in one line,
    before anything runs or is written.

    Args:
        algo: the learner's name.
        runs: the grid's runs.
        pack: the largest pack (``--pack``).
        restart: unfinished runs will start afresh (``--restart``), so their checkpoints are not read.
    """
    cfgs = []
    for run in runs:
        cfgs.append(make_config(algo, **{**run.options, "output_dir": run.output_dir}))
        check_config(cfgs[-1])
    for members in make_packs(runs, list(range(len(runs))), pack):
        if len(members) > 1:
            algo_module(algo).check_pack([cfgs[i] for i in members])
    for run, cfg in zip(runs, cfgs):
        state = previous_attempt(run)
        if state == "running":
            pid = (read_status(run.output_dir) or {}).get("pid")
            raise ConfigError(
                f"{run.output_dir} is being trained now by process {pid}; wait for it or stop it"
            )
        if state == "resumable" and not restart:
            check_resume_options(run.output_dir, cfg)  # a ConfigError names the options that differ
        elif state == "finished":  # its summary is reused, so it must be the run asked for
            check_resume_options(run.output_dir, cfg, finished=True)


def main_algo(algo: str, argv: list[str]) -> int:
    """The ALGO command; returns the exit status (1 when a run failed).

    Args:
        algo: the learner's name.
        argv: the flags after it.
    """
    if "--help" in argv or "-h" in argv:
        print(algo_help(algo))
        return 0
    options, grid, short = parse_algo_args(algo, argv)
    output_dir = options.pop("output_dir", [])
    exp_name = options.pop("exp_name", [""])
    data_dir = options.pop("data_dir", [""])
    if len(exp_name) > 1 or len(data_dir) > 1:
        raise ConfigError("--exp_name and --data_dir take one value")
    workers = parse_value(grid.get("workers", [str(DEFAULT_WORKERS)])[0], int, "workers")
    if workers < 1:
        raise ConfigError(f"--workers {workers}: must be >= 1")
    pack = parse_value(grid.get("pack", ["1"])[0], int, "pack")
    if pack < 1:
        raise ConfigError(f"--pack {pack}: must be >= 1")
    backend = grid.get("backend", ["local"])[0]
    if backend not in ("local", "ray"):
        raise ConfigError(f"--backend {backend}: must be local or ray")
    ray_address = grid.get("ray_address", [None])[0]
    if ray_address and backend != "ray":
        raise ConfigError("--ray_address applies to --backend ray only")
    runs = expand_grid(algo, options, exp_name=exp_name[0], data_dir=data_dir[0], short_names=short)
    if "shard" in grid:
        try:
            i, n = (int(x) for x in grid["shard"][0].split("/"))
            if not 0 <= i < n:
                raise ValueError
        except ValueError:
            raise ConfigError(f"--shard {grid['shard'][0]}: expected I/N with 0 <= I < N") from None
        runs = runs[i::n]
    if "verbose" not in options:
        verbose = len(runs) == 1
        for run in runs:
            run.options["verbose"] = verbose
    if output_dir:
        if len(runs) != 1 or len(output_dir) != 1:
            raise ConfigError(
                "--output_dir names the directory of a single run; for a grid use --exp_name and --data_dir"
            )
        runs[0].output_dir = output_dir[0]
    for run in runs:
        run.options["output_dir"] = run.output_dir
    restart = "restart" in grid
    validate_runs(algo, runs, pack, restart)
    if "dry_run" in grid:
        for run in runs:
            print(run.output_dir)
        return 0
    root = os.path.dirname(runs[0].output_dir)
    packed = f" in packs of up to {pack}" if pack > 1 else ""
    where = "Ray" if backend == "ray" else f"{workers} worker(s)"
    print(f"{len(runs)} run(s) of {algo}{packed} on {where} -> {root}", flush=True)
    results = run_grid(
        algo, runs, workers=workers, pack=pack, backend=backend, ray_address=ray_address, restart=restart
    )
    table = summarize(runs, results)
    print("\n" + format_table(table), flush=True)
    legend = "\nV = best epoch's mean test return (clean env); "
    if output_dir:  # one run at an explicit place: its summary.json is the record
        print(legend + f"summary in {runs[0].output_dir}/summary.json")
    else:
        atomic_write_json(os.path.join(root, "grid_summary.json"), table)
        print(legend + f"per-variant table saved to {root}/grid_summary.json")
    return 1 if any(r is None for r in results) else 0
