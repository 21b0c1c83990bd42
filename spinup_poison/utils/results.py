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
import reprlib
from collections import defaultdict
from typing import Optional

from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.files import atomic_write_json, damaged_file, read_json_object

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


# What every run's summary.json holds (every version of the tool wrote these): the grid's table and
# the paper's records read them. null is "no limit" for C, B and E, and nan for SUMMARY_NUMBERS.
SUMMARY_KEYS = (
    "algo",
    "env",
    "seed",
    "V",
    "epochs",
    "total_steps",
    "C",
    "B",
    "E",
    "corrupted_steps",
    "max_abs_delta",
    "max_episode_abs_delta",
    "wall_time_s",
)
_SUMMARY_NAMES = ("algo", "env")
_SUMMARY_NULLABLE = ("C", "B", "E", *SUMMARY_NUMBERS)
SUMMARY_FIX = "restore it, or delete it and rerun with --restart to train the run again"


def load_summary(run_dir: str, keys: tuple = ("V",)) -> dict:
    """The run's ``summary.json`` (V, budget use, wall time); a measured number written as null (nan
    or inf when the run ended) reads as nan. A damaged file (not JSON, not an object, without one
    of ``keys``, or a name or number of ``SUMMARY_KEYS`` that is not one) is one ``DamagedFile``
    line naming it, never a traceback in a table later.

    Args:
        run_dir: the run directory (or its record in a results folder).
        keys: the keys the caller reads (``SUMMARY_KEYS`` for the grid's table and the paper).
    """
    path = os.path.join(run_dir, "summary.json")
    summary = read_json_object(path, SUMMARY_FIX)
    missing = [k for k in keys if k not in summary]
    if missing:
        raise damaged_file(path, f"it has no {', '.join(missing)}", SUMMARY_FIX)
    for key in dict.fromkeys((*SUMMARY_KEYS, *SUMMARY_NUMBERS)):
        if key not in summary:
            continue
        value = summary[key]
        if key in _SUMMARY_NAMES:
            if not isinstance(value, str):
                raise damaged_file(path, f"its {key} is {reprlib.repr(value)}, not a name", SUMMARY_FIX)
        elif not (_is_number(value) or (value is None and key in _SUMMARY_NULLABLE)):
            raise damaged_file(path, f"its {key} is {reprlib.repr(value)}, not a number", SUMMARY_FIX)
    for key in SUMMARY_NUMBERS:
        if key in summary and summary[key] is None:
            summary[key] = float("nan")
    return summary


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def load_config(run_dir: str) -> dict:
    """The run's ``config.json`` (every option it ran with); a damaged one (not JSON, not an
    object) is one ``DamagedFile`` line naming it."""
    return read_json_object(os.path.join(run_dir, "config.json"), "restore it, or leave this run out")


def check_progress(run_dir: str, rows: Optional[int] = None) -> None:
    """A ConfigError naming the run's progress.txt and its first damaged line unless the file is
    whole: one number per column of its header in every row, at least one row (the header is
    written with the first epoch's row), a last line that ends (a cut one may still parse, as a
    wrong number) and, with ``rows``, exactly that many rows.

    Args:
        run_dir: the run directory (or its record in a results folder).
        rows: the rows it must hold (a finished run's: its summary's ``epochs``); None: any.
    """
    path = os.path.join(run_dir, "progress.txt")
    try:
        with open(path, errors="replace") as f:
            text = f.read()
    except OSError as e:
        raise ConfigError(f"cannot read {path}: {e.strerror or e}") from None
    numbered = [(n, ln.rstrip("\r")) for n, ln in enumerate(text.split("\n"), 1) if ln.strip()]
    if not numbered:
        if rows:
            raise ConfigError(f"{path}: empty, where its run finished {rows} epochs (a damaged file?)")
        return
    if not text.endswith("\n"):  # every row is written with its newline
        raise ConfigError(f"{path} line {numbered[-1][0]}: cut off (no newline at its end; a damaged file?)")
    header = numbered[0][1].split("\t")
    if len(numbered) == 1:
        raise ConfigError(
            f"{path} line 1: a header and no row after it (a damaged file? its header is written with "
            f"the first epoch's row)"
        )
    for n, line in numbered[1:]:
        fields = line.split("\t")
        if len(fields) != len(header):
            k = len(fields)
            raise ConfigError(
                f"{path} line {n}: {k} field{'s' if k != 1 else ''} where the header has "
                f"{len(header)} (a damaged file?)"
            )
        for column, field in zip(header, fields):
            try:
                float(field)
            except ValueError:
                raise ConfigError(
                    f"{path} line {n}: {field!r} in column {column} is not a number (a damaged file?)"
                ) from None
    if rows is not None and len(numbered) - 1 != rows:
        raise ConfigError(
            f"{path}: {len(numbered) - 1} rows where its run's summary.json says {rows} epochs (a damaged "
            f"file?)"
        )


# Options that name a run rather than its experiment: excluded when runs are grouped into variants.
IDENTITY_OPTIONS = (
    "seed",
    "output_dir",
    "exp_name",
    "data_dir",
    "verbose",
    "n_ranks",
    "trust_checkpoint",
    "imports",
)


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


STATUS_STATES = ("running", "failed", "finished")
STATUS_FIX = (
    "the tool writes it: restore it, or delete it (the run then resumes from its checkpoint or starts afresh)"
)


def read_status(run_dir: str) -> Optional[dict]:
    """The run's status record, or None when it has none (or it cannot be opened). What it says
    decides whether a run is reused, resumed or kept as failed, so a damaged one (not JSON, not an
    object, a state the tool never writes, an epoch that is not a whole number) is one
    ``DamagedFile`` line naming it, never guessed at.

    Args:
        run_dir: the run directory.
    """
    path = os.path.join(run_dir, STATUS_FILE)
    try:
        status = read_json_object(path, STATUS_FIX)
    except OSError:
        return None
    wrong = None
    state = status.get("state")
    if state not in (*STATUS_STATES, None):  # none: says nothing of how the run ended
        wrong = f"its state is {reprlib.repr(state)}, not one of {', '.join(STATUS_STATES)}"
    for key in ("checkpoint_epoch", "epoch", "epochs"):
        value = status.get(key)
        if wrong is None and value is not None and not (type(value) is int and value >= 0):
            wrong = f"its {key} is {reprlib.repr(value)}, not a whole number >= 0"
    if wrong is None and not isinstance(status.get("error", ""), (str, type(None))):
        wrong = f"its error is {reprlib.repr(status['error'])}, not a line of text"
    if wrong is not None:
        raise damaged_file(path, wrong, STATUS_FIX)
    return status
