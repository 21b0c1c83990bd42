"""Where runs live: the one naming rule of a run directory, what a run directory holds (read once,
``RunState.read``), a finished run's identity (its config), and its records copied to a results folder.

The rules that protect a run directory (the marker, the lock, no links, what may be deleted) are
``utils.rundir``'s; the files the training process writes are ``algos.run_files``'. A run is named
``<data_dir>/<exp>/<exp>_<variant>_s<seed>`` (``run_path``), the variant left out when only the seed
varies, so a single run and a grid's run of the same experiment and seed are the same directory.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from typing import Optional

from spinup_poison.user_config import DEFAULT_DATA_DIR
from spinup_poison.utils.files import DamagedFile, atomic_write, read_json_object
from spinup_poison.utils.results import STATUS_FILE, load_summary, read_status
from spinup_poison.utils.rundir import CHECKPOINT_FILE, holder, holder_name, is_regular, ownership


def experiment_name(algo: str, envs: list, exp_name: str = "") -> str:
    """An experiment's name: ``exp_name``, else ``<algo>_<env>`` for one env, else ``<algo>``.

    Args:
        algo: the learner.
        envs: the env ids of its runs.
        exp_name: the name given (``--exp_name``; '' for none).
    """
    return exp_name or (f"{algo}_{envs[0]}" if len(envs) == 1 else algo)


def run_name(exp: str, seed, variant: str = "") -> str:
    """A run's directory name: ``<exp>_<variant>_s<seed>``, without the variant when it is ''.

    Args:
        exp: the experiment's name.
        seed: the run's seed.
        variant: what names the run's options among the grid's ('' when only the seed varies).
    """
    return "_".join(p for p in (exp, variant, f"s{seed}") if p)


def run_path(data_dir: str, exp: str, seed, variant: str = "") -> str:
    """A run's directory: ``<data_dir>/<exp>/<run_name>`` (``data_dir`` '' or None: the default).

    Args:
        data_dir: the root of the outputs (``--data_dir``).
        exp: the experiment's name.
        seed: the run's seed.
        variant: the run's variant ('' when only the seed varies).
    """
    return os.path.join(data_dir or DEFAULT_DATA_DIR, exp, run_name(exp, seed, variant))


@dataclass(frozen=True)
class RunState:
    """What a run directory holds, read once (``read``) and then asked as often as needed.

    Args:
        path: the run directory.
        owner: who it belongs to (``rundir.ownership``: missing, empty, ours, legacy, foreign, file).
        state: 'finished' (its summary.json); 'running' (another process holds its lock, when read
            with ``busy``); 'damaged' (its status.json does not read back as the tool writes it,
            says finished without a summary.json, or a checkpoint without the progress.txt it
            continues); 'failed' (its status says so); 'resumable' (a checkpoint of an unfinished
            run); 'unfinished' (stopped before its first checkpoint); 'new' (no run yet). A record
            that is a link counts as none (``rundir.claim`` refuses such a directory).
        status: its status.json ({} when none, or damaged).
        damaged_status: the one-line error of a status.json that does not read back, else None.
        pid: the process that holds its lock (0: unreadable), None when none does or not probed.
    """

    path: str
    owner: str
    state: str
    status: dict = field(default_factory=dict)
    damaged_status: Optional[DamagedFile] = None
    pid: Optional[int] = None

    @classmethod
    def read(cls, run_dir: str, busy: bool = True) -> "RunState":
        """Read what ``run_dir`` holds (its files alone, and with ``busy`` its lock's holder).

        Args:
            run_dir: the run directory.
            busy: probe the lock, so a run another process trains is 'running' (False in the
                process that holds the lock itself).
        """
        owner = ownership(run_dir)
        if owner in ("missing", "file"):
            return cls(run_dir, owner, "new")
        has = lambda name: is_regular(os.path.join(run_dir, name))  # noqa: E731
        status, damaged = {}, None
        if has(STATUS_FILE):
            try:
                status = read_status(run_dir) or {}
            except DamagedFile as e:  # nothing it says can be trusted; --restart clears it
                damaged = e
        finished = has("summary.json")
        pid = holder(run_dir) if busy and not finished else None  # a finished run is reused, held or not
        if finished:
            state = "finished"
        elif pid is not None:
            state = "running"
        elif damaged is not None or status.get("state") == "finished":
            state = "damaged"
        elif status.get("state") == "failed":
            state = "failed"
        elif has(CHECKPOINT_FILE):
            state = "resumable" if has("progress.txt") else "damaged"
        elif has("progress.txt") or has("config.json") or has(STATUS_FILE):
            state = "unfinished"
        else:
            state = "new"
        return cls(run_dir, owner, state, status, damaged, pid)

    @property
    def checkpoint_epoch(self) -> int:
        """The epoch of the last checkpoint its status records (0: none)."""
        return int(self.status.get("checkpoint_epoch", 0) or 0)

    @property
    def failure(self) -> str:
        """The one-line error and epoch a failed run's status.json records."""
        error = self.status.get("error") or "no error recorded"
        epoch = self.status.get("epoch")
        return f"{error}" + (f", in epoch {epoch}" if epoch else "")

    @property
    def damage(self) -> str:
        """Why a 'damaged' run cannot be reused or resumed, in a few words."""
        if self.damaged_status is not None:  # its own line, the folder's path left to the caller
            return "its " + str(self.damaged_status).replace(os.path.join(self.path, ""), "", 1)
        if self.status.get("state") == "finished":
            return "its status says finished but its summary.json is missing"
        return "its checkpoint has no progress.txt beside it"

    @property
    def holder_text(self) -> str:
        """Who trains a 'running' run, for a message: ``process PID`` or ``another process``."""
        return holder_name(self.pid)


def finished_summary(run_dir: str, keys: tuple = ("V",)) -> Optional[dict]:
    """The run's summary.json, or None while it has not finished (or when it failed); a damaged
    one is one ``DamagedFile`` line naming it (``results.load_summary``).

    Args:
        run_dir: the run directory (or its record in a results folder).
        keys: the keys the caller reads (``results.SUMMARY_KEYS``: the grid's table, the paper).
    """
    return load_summary(run_dir, keys) if os.path.isfile(os.path.join(run_dir, "summary.json")) else None


def finished_config(path: str) -> Optional[dict]:
    """The config.json of the finished run in ``path`` (a run directory or its record), or None when
    it has no summary.json or no config.json that reads back as an object (a damaged one is no run).

    Args:
        path: the run directory or record.
    """
    if not all(os.path.isfile(os.path.join(path, n)) for n in ("summary.json", "config.json")):
        return None
    try:
        return read_json_object(os.path.join(path, "config.json"))
    except (OSError, ValueError):
        return None


# What a results folder may hold of a run: its numbers, never checkpoints, models or buffers.
RUN_RECORD_FILES = ("summary.json", "config.json", "progress.txt", "medium.json")


def copy_run_records(run_dirs, out_dir: str) -> None:
    """Copy each run's ``RUN_RECORD_FILES`` that exist to ``out_dir/runs/<run name>/``.

    Args:
        run_dirs: the finished runs' directories.
        out_dir: the results folder.
    """
    for run_dir in run_dirs:
        dst = os.path.join(out_dir, "runs", os.path.basename(run_dir))
        os.makedirs(dst, exist_ok=True)
        for name in RUN_RECORD_FILES:
            src = os.path.join(run_dir, name)
            if os.path.isfile(src):  # atomic: a reader (or a second command) never sees half a file
                with open(src, "rb") as f:
                    atomic_write(os.path.join(dst, name), lambda out: shutil.copyfileobj(f, out))
