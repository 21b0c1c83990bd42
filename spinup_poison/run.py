"""Command line: ``python -m spinup_poison.run ALGO [--option v1 v2 ...]``, ``plot``, ``test_policy``.

Examples::

    python -m spinup_poison.run duel --env CartPole-v1 --attack none ae --preset paper --seed 0 1 --workers 2
    python -m spinup_poison.run td3 --env Hopper-v5 --attack ae ai --preset paper --C 0.01 0.005
    python -m spinup_poison.run plot data/duel_CartPole-v1
    python -m spinup_poison.run test_policy data/duel_CartPole-v1/duel_CartPole-v1_atk-none_s0
    python -m spinup_poison.run medium data/td3_Hopper-v5/td3_Hopper-v5_s0

Several values for an option make a grid; ``--seed 0 1 2`` repeats every variant. Grid-only
options (not part of a run's config): ``--workers N`` (parallel runs, one torch thread each),
``--shard I/N`` (run only every N-th run starting at I, for cluster array jobs), ``--dry_run``
(list the runs and exit). Every mistake in the input is reported in one line, before anything runs.
"""
from __future__ import annotations

import dataclasses
import difflib
import os
import sys

from spinup_poison.utils.config import (
    ConfigError,
    field_docs,
    parse_value,
    resolved_hints,
)

GRID_FLAGS = {
    "workers": "Run this many grid runs in parallel processes (one torch thread each).",
    "shard": "I/N: run only the runs whose index is I modulo N (cluster array jobs).",
    "dry_run": "List the runs of the grid and exit.",
}
COMMANDS = ("plot", "test_policy", "medium")


def split_flags(argv: list[str]) -> dict[str, list[str]]:
    """``--a 1 2 --b x`` -> {'a': ['1', '2'], 'b': ['x']}; a flag with no values means 'true'."""
    out: dict[str, list[str]] = {}
    key = None
    for tok in argv:
        if tok.startswith("--") and len(tok) > 2 and not _is_number(tok):
            key = tok[2:].replace("-", "_")
            if "=" in key:
                key, val = key.split("=", 1)
                out.setdefault(key, []).append(val)
                continue
            if key in out:
                raise ConfigError(f"--{key} given twice; give all its values after one --{key}")
            out[key] = []
        elif key is None:
            raise ConfigError(f"unexpected argument {tok!r}: values must follow an --option")
        else:
            out[key].append(tok)
    return {k: (v if v else ["true"]) for k, v in out.items()}


def _is_number(tok: str) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


def check_env_id(env_id: str) -> None:
    import gymnasium as gym

    if env_id in gym.registry:
        return
    close = difflib.get_close_matches(env_id, list(gym.registry.keys()), n=4, cutoff=0.5)
    hint = f"; closest valid ids: {', '.join(close)}" if close else ""
    raise ConfigError(f"unknown env id {env_id!r}{hint}")


def algo_help(algo: str) -> str:
    from spinup_poison.algos import ALGOS, config_class
    from spinup_poison.utils.config import AttackConfig, RunConfig

    cls = config_class(algo)
    fixed = ALGOS[algo][2]
    attack_names = {f.name for f in dataclasses.fields(AttackConfig)}
    run_names = {f.name for f in dataclasses.fields(RunConfig)} - attack_names
    groups = {"learner": [], "run": [], "attack": []}
    for name, typ, default, help_text in field_docs(cls):
        if name in fixed:
            continue  # set by the learner's name (e.g. double = duel with the double target)
        group = "attack" if name in attack_names else "run" if name in run_names else "learner"
        groups[group].append(f"  --{name} ({typ}, default {default!r})\n      {help_text}")
    lines = [f"usage: python -m spinup_poison.run {algo} [--option value [value ...]] ...",
             "", "Several values for an option make a grid; --seed 0 1 2 repeats every variant."]
    for title, key in (("Learner options", "learner"), ("Run options", "run"), ("Attack options", "attack")):
        lines += ["", f"{title}:"] + groups[key]
    lines += ["", "Grid options:"] + [f"  --{k}\n      {v}" for k, v in GRID_FLAGS.items()]
    return "\n".join(lines)


def parse_algo_args(algo: str, argv: list[str]):
    """(options: name -> list of parsed values, grid flags) for ``run ALGO argv``."""
    from spinup_poison.algos import ALGOS, config_class

    cls = config_class(algo)
    hints = resolved_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    fixed = ALGOS[algo][2]
    raw = split_flags(argv)
    grid = {}
    options: dict[str, list] = {}
    for key, values in raw.items():
        if key in GRID_FLAGS:
            grid[key] = values
            continue
        if key not in fields or key in fixed:
            valid = [n for n in fields if n not in fixed] + list(GRID_FLAGS)
            close = difflib.get_close_matches(key, valid, n=3)
            hint = f"; did you mean {', '.join('--' + c for c in close)}?" if close else ""
            raise ConfigError(f"unknown option --{key} for {algo}{hint} (see --help)")
        parsed = [parse_value(v, hints[key], key) for v in values]
        options[key] = parsed
    short = {n: f.metadata.get("short") for n, f in fields.items()}
    return options, grid, short


def validate_runs(algo: str, runs) -> None:
    """Build each run's config and attacker once, so every input error shows before anything runs."""
    from spinup_poison.algos import make_config
    from spinup_poison.algos.common import make_env
    from spinup_poison.attacks import build_attacker

    checked_envs = set()
    for run in runs:
        cfg = make_config(algo, **{**run.options, "output_dir": run.output_dir})
        if cfg.env not in checked_envs:
            check_env_id(cfg.env)
            checked_envs.add(cfg.env)
        for name in ("epochs", "steps_per_epoch", "num_test_episodes", "max_ep_len"):
            if getattr(cfg, name) < (0 if name == "num_test_episodes" else 1):
                raise ConfigError(f"--{name} {getattr(cfg, name)} must be positive")
        env = make_env(cfg.env)
        try:
            build_attacker(cfg, env.observation_space, env.action_space, cfg.total_steps)
            module_check = getattr(__import__(f"spinup_poison.algos.{_module_name(algo)}", fromlist=["x"]),
                                   "check_config", None)
            if module_check is not None:
                module_check(cfg, env.observation_space, env.action_space)
        finally:
            env.close()
        progress = os.path.join(run.output_dir, "progress.txt")
        if os.path.exists(progress) and not os.path.exists(os.path.join(run.output_dir, "summary.json")):
            raise ConfigError(f"{run.output_dir} holds an unfinished run; move or delete it first "
                              f"(finished runs are skipped and their summaries reused)")


def _module_name(algo: str) -> str:
    from spinup_poison.algos import ALGOS

    return ALGOS[algo][0].rsplit(".", 1)[1]


def main_algo(algo: str, argv: list[str]) -> int:
    from spinup_poison.user_config import DEFAULT_WORKERS
    from spinup_poison.utils.files import atomic_write_json
    from spinup_poison.utils.run_utils import (
        expand_grid,
        format_table,
        run_grid,
        summarize,
    )

    if "--help" in argv or "-h" in argv:
        print(algo_help(algo))
        return 0
    options, grid, short = parse_algo_args(algo, argv)
    output_dir = options.pop("output_dir", [])
    exp_name = options.pop("exp_name", [""])
    data_dir = options.pop("data_dir", [""])
    if len(exp_name) > 1 or len(data_dir) > 1:
        raise ConfigError("--exp_name and --data_dir take one value")
    workers = int(parse_value(grid.get("workers", [str(DEFAULT_WORKERS)])[0], int, "workers"))
    if workers < 1:
        raise ConfigError(f"--workers {workers}: must be >= 1")
    runs = expand_grid(algo, options, exp_name=exp_name[0], data_dir=data_dir[0], short_names=short)
    if "shard" in grid:
        try:
            i, n = (int(x) for x in grid["shard"][0].split("/"))
            assert 0 <= i < n
        except (ValueError, AssertionError):
            raise ConfigError(f"--shard {grid['shard'][0]}: expected I/N with 0 <= I < N") from None
        runs = runs[i::n]
    if "verbose" not in options:
        verbose = len(runs) == 1
        for run in runs:
            run.options["verbose"] = verbose
    if output_dir:
        if len(runs) != 1 or len(output_dir) != 1:
            raise ConfigError("--output_dir names the directory of a single run; for a grid use "
                              "--exp_name and --data_dir")
        runs[0].output_dir = output_dir[0]
    for run in runs:
        run.options["output_dir"] = run.output_dir
    validate_runs(algo, runs)
    if "dry_run" in grid:
        for run in runs:
            print(run.output_dir)
        return 0
    print(f"{len(runs)} run(s) of {algo} on {workers} worker(s) -> {os.path.dirname(runs[0].output_dir)}", flush=True)
    results = run_grid(algo, runs, workers=workers)
    table = summarize(runs, results)
    root = os.path.dirname(runs[0].output_dir)
    print("\n" + format_table(table), flush=True)
    if output_dir:  # one run at an explicit place: its summary.json is the record
        print(f"\nV = best epoch's mean test return (clean env); summary in {runs[0].output_dir}/summary.json")
    else:
        atomic_write_json(os.path.join(root, "grid_summary.json"), table)
        print(f"\nV = best epoch's mean test return (clean env); per-variant table saved to {root}/grid_summary.json")
    return 1 if any(r is None for r in results) else 0


def main(argv=None) -> int:
    from spinup_poison.algos import available_algos

    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if not argv or argv[0] in ("-h", "--help"):
            print(__doc__)
            print(f"Learners: {', '.join(available_algos())}. Commands: {', '.join(COMMANDS)}.")
            return 0
        cmd, rest = argv[0], argv[1:]
        if cmd == "plot":
            from spinup_poison.utils.plot import main as plot_main

            return plot_main(rest)
        if cmd == "test_policy":
            from spinup_poison.utils.test_policy import main as tp_main

            return tp_main(rest)
        if cmd == "medium":
            from spinup_poison.attacks.medium import main as medium_main

            return medium_main(rest)
        if cmd not in available_algos():
            valid = available_algos() + list(COMMANDS)
            close = difflib.get_close_matches(cmd, valid, n=2)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ConfigError(f"unknown algorithm {cmd!r}{hint}; valid: {', '.join(valid)}")
        return main_algo(cmd, rest)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: finished epochs are in each run's progress.txt", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
