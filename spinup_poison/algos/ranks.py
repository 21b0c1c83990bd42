"""One run on several MPI ranks (PPO's ``--cpu N``): the launcher and the ranks' entry point.

``launch_on_ranks(cfg)`` writes the run's config to a payload file and runs
``mpiexec -n N python -m spinup_poison.algos.ranks PAYLOAD.json``; each rank imports the modules
of the config's ``imports``, rebuilds the config from the payload and trains it, now seeing that it
runs under MPI. The launching process holds the run's lock meanwhile, and rank 0 writes under it.
The entry point lives in this layer (the learners'), so nothing below the command line names a
module above it, not even by string;
``python -m spinup_poison.cli.mpi_entry`` is the command users start ranks with themselves.
"""

from __future__ import annotations

import os
import sys
import traceback

from spinup_poison.algos.names import config_class
from spinup_poison.algos.portable import check_resolvable
from spinup_poison.algos.registry import train_config
from spinup_poison.algos.run_files import (
    PARENT_LOCK_ENV,
    cannot_resume_on_ranks,
    default_output_dir,
    prepare_run_dir,
)
from spinup_poison.utils import mpi
from spinup_poison.utils.config import ConfigError, from_dict, to_jsonable
from spinup_poison.utils.files import read_json
from spinup_poison.utils.plugins import load_plugins
from spinup_poison.utils.rundir import claim, dump_identity

ENTRY = "spinup_poison.algos.ranks"  # this module, started by mpiexec on every rank


def launch_on_ranks(cfg, restart: bool = False) -> dict:
    """Train ``cfg`` on ``cfg.cpu`` MPI ranks in child processes (``--cpu N``); returns its summary.

    Args:
        cfg: a learner config with ``algo``, ``cpu`` (> 1) and the run's other options.
        restart: start the run afresh whatever its directory holds (its own files are deleted).
    """
    check_resolvable(cfg, "mpi")  # before the lock: a rank that cannot know a name writes nothing
    values = to_jsonable(cfg)
    # Fix the directory here so the parent and every rank agree on where the summary lands.
    values["output_dir"] = out = os.path.abspath(default_output_dir(cfg))
    lock = claim(out, dump_identity(values, out))
    try:
        if prepare_run_dir(out, restart) == "resume":
            raise ConfigError(cannot_resume_on_ranks(out, int(cfg.cpu)))
        payload = {"algo": cfg.algo, "config": values}
        mpi.launch_module(ENTRY, payload, int(cfg.cpu), extra_env={PARENT_LOCK_ENV: out})
        summary_path = os.path.join(out, "summary.json")
        if not os.path.isfile(summary_path):
            raise RuntimeError(f"the {cfg.cpu}-rank MPI run ended without writing {summary_path}")
        return read_json(summary_path)
    finally:
        lock.release()


def train_on_this_rank(cfg) -> int:
    """Train ``cfg`` on this MPI rank (every rank of the run calls it); returns the exit status.

    A ConfigError is one line from rank 0 (status 2); any other error takes the whole job down
    (the other ranks may wait in a collective for ever).

    Args:
        cfg: the run's config.
    """
    try:
        train_config(cfg)
    except ConfigError as e:
        if mpi.proc_id() == 0:
            print(f"error: {e}", file=sys.stderr, flush=True)
        return 2
    except BaseException:
        if mpi.comm() is None:
            raise
        traceback.print_exc()
        sys.stderr.flush()
        mpi.comm().Abort(1)
    return 0


def config_from_payload(path: str):
    """The config a launcher wrote to the payload file ``path`` (``{"algo": ..., "config": {...}}``),
    once the modules its ``imports`` names (a user's learner, attack, defence) are imported here."""
    payload = read_json(path)
    load_plugins(payload["config"].get("imports", ()))
    return from_dict(config_class(payload["algo"]), payload["config"])


def main(argv=None) -> int:
    """``python -m spinup_poison.algos.ranks PAYLOAD.json``: train the payload's run on this rank."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) != 1 or not argv[0].endswith(".json"):
        print(f"usage: python -m {ENTRY} PAYLOAD.json", file=sys.stderr)
        return 2
    try:
        cfg = config_from_payload(argv[0])
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return train_on_this_rank(cfg)


if __name__ == "__main__":
    sys.exit(main())
