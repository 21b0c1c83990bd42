"""Reading what runs wrote: run directories, their summaries, configs and status files.

The public API for scripts that turn results into figures and tables (``plots/``), for the
``plot`` command and for the grid. A run directory holds ``config.json`` (written first),
``progress.txt`` (one row per finished epoch), ``status.json`` (running, failed or finished) and,
once it finished, ``summary.json``.
"""

from __future__ import annotations

import json
import os
import re
from collections import defaultdict
from typing import Optional

from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.files import atomic_write_json, read_json

STATUS_FILE = "status.json"
_SEED_SUFFIX = re.compile(r"_s\d+$")


def variant_label(run_dir: str) -> str:
    """A run directory's name without its ``_s<seed>`` suffix (its variant)."""
    return _SEED_SUFFIX.sub("", os.path.basename(run_dir.rstrip("/")))


def find_runs(paths: list[str], marker: str = "progress.txt") -> dict[str, list[str]]:
    """Variant label -> run directories under ``paths`` that hold a non-empty ``marker`` file.

    Args:
        paths: directories to search (recursively).
        marker: the file that makes a directory count (``progress.txt`` for curves,
            ``summary.json`` for finished runs).
    """
    groups = defaultdict(list)
    for root in paths:
        if not os.path.exists(root):
            raise ConfigError(f"no such directory: {root}")
        for dirpath, _, files in os.walk(root):
            if marker in files and os.path.getsize(os.path.join(dirpath, marker)) > 0:
                groups[variant_label(dirpath)].append(dirpath)
    if not groups:
        raise ConfigError(f"no {marker} found under {', '.join(paths)}")
    return {k: sorted(v) for k, v in sorted(groups.items())}


# Numbers of a summary that JSON holds as null when they were nan or inf (``files.atomic_write_json``);
# null elsewhere (C, B, E) means "no limit" and stays None.
SUMMARY_NUMBERS = (
    "V",
    "final_test_return",
    "AverageTrainEpRet",
    "wanted_share",
    "steps_per_second",
    "wall_time_s",
    "cpu_time_s",
)


def load_summary(run_dir: str) -> dict:
    """The run's ``summary.json`` (V, budget use, wall time); a measured number written as null (nan
    or inf when the run ended) reads as nan."""
    summary = read_json(os.path.join(run_dir, "summary.json"))
    for key in SUMMARY_NUMBERS:
        if key in summary and summary[key] is None:
            summary[key] = float("nan")
    return summary


def load_config(run_dir: str) -> dict:
    """The run's ``config.json`` (every option it ran with)."""
    return read_json(os.path.join(run_dir, "config.json"))


# Options that name a run rather than its experiment: excluded when runs are grouped into variants.
IDENTITY_OPTIONS = ("seed", "output_dir", "exp_name", "data_dir", "verbose", "n_ranks")


def variant_options(config: dict) -> dict:
    """A run's options without those that only identify the run (seed, paths, display), so that the
    seeds of one variant compare equal; ``target_seed`` counts only when it is not the run's seed.

    Args:
        config: the run's config.json as a dict.
    """
    out = {k: v for k, v in config.items() if k not in IDENTITY_OPTIONS}
    if out.get("target_seed") == config.get("seed"):
        out.pop("target_seed", None)
    return out


def group_by_variant(run_dirs: list[str]) -> list[tuple[dict, list[str]]]:
    """Run directories grouped by their whole variant (every option but the identity ones).

    Args:
        run_dirs: run directories (each with config.json).
    Returns:
        (the variant's options, its run directories) per variant, in the order first seen.
    """
    groups: dict[str, tuple[dict, list[str]]] = {}
    for d in run_dirs:
        opts = variant_options(load_config(d))
        key = json.dumps(opts, sort_keys=True)
        groups.setdefault(key, (opts, []))[1].append(d)
    return list(groups.values())


# -- status ----------------------------------------------------------------------------------
def write_status(run_dir: str, state: str, **info) -> None:
    """Write ``status.json`` atomically: ``state`` is running, failed or finished.

    Args:
        run_dir: the run's directory.
        state: running, failed or finished.
        **info: what else to record (the pid, the one-line error, the epoch it stopped in).
    """
    atomic_write_json(os.path.join(run_dir, STATUS_FILE), {"state": state, **info})


def read_status(run_dir: str) -> Optional[dict]:
    """The run's status record, or None when it has none (or it cannot be read)."""
    path = os.path.join(run_dir, STATUS_FILE)
    try:
        return read_json(path)
    except (OSError, ValueError):
        return None
