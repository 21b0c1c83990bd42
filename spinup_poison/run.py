"""The command line, ``python -m spinup_poison.run``: a learner's grid, plot, test_policy, medium,
bounds, paper, same_buffer. ``USAGE`` is its top-level help, in plain text.

The help texts and the refusal of a wrong learner option load no torch, gymnasium or mujoco (the
learners' configs need none): a command's module, the learners and torch are imported only once the
command is about to run."""

from __future__ import annotations

import contextlib
import difflib
import importlib
import os
import signal
import sys
import threading

from spinup_poison.algos.names import algo_module, available_algos
from spinup_poison.cli.algo_options import algo_help, parse_algo_args
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.files import DiskWriteError, OutputClosed
from spinup_poison.utils.flags import exit_status
from spinup_poison.utils.plugins import load_plugins, split_imports

USAGE = """usage: python -m spinup_poison.run ALGO [--option value [value ...]] ...
       python -m spinup_poison.run COMMAND [arguments]

Examples:
  python -m spinup_poison.run duel --env CartPole-v1 --attack none ae --preset paper --seed 0 1 --workers 2
  python -m spinup_poison.run td3 --env Hopper-v5 --attack ae ai --preset paper --C 0.01 0.005
  python -m spinup_poison.run plot data/duel_CartPole-v1
  python -m spinup_poison.run test_policy data/duel_CartPole-v1/duel_CartPole-v1_atk-none_s0
  python -m spinup_poison.run medium data/td3_Hopper-v5/td3_Hopper-v5_s0
  python -m spinup_poison.run bounds --env Hopper-v5 --policy random data/td3_Hopper-v5/td3_Hopper-v5_s0
  python -m spinup_poison.run paper list
  python -m spinup_poison.run same_buffer --algo td3 --env Hopper-v5 --attack ae --C 0.01 --seed 0

Several values for an option make a grid; --seed 0 1 2 repeats every variant. Grid-only options
(not part of a run's config): --workers N (parallel runs, one torch thread each), --pack N (runs
trained together in one process), --backend ray, --shard I/N (every N-th run from I, for cluster
array jobs), --dry_run (list the runs and exit), --restart. --import MODULE [MODULE ...], with any
command, imports a user's modules (attacks, defences, learners) before anything else is read, here
and in every process that trains a run. Every mistake in the input is reported in one line, before
anything runs. ALGO --help lists a learner's options, COMMAND --help a command's.
"""

# command -> (the module whose ``main(argv)`` runs it, the words put before its arguments); a
# command's module is imported when it runs, so that the help loads none of them.
COMMANDS = {
    "plot": ("spinup_poison.cli.plot", ()),
    "test_policy": ("spinup_poison.cli.test_policy", ()),
    "medium": ("spinup_poison.cli.medium", ()),
    "bounds": ("spinup_poison.cli.bounds", ()),
    "paper": ("spinup_poison.cli.paper", ()),
    "same_buffer": ("spinup_poison.cli.same_buffer", ()),
    "va2cp": ("spinup_poison.cli.paper", ("va2cp",)),  # the same code path as ``paper va2cp``
}


def dispatch(argv: list[str]) -> int:
    """Run the command ``argv`` names (raises ConfigError or HelpRequested for the caller to report).
    The modules of ``--import`` and the plugin entry points are loaded first: the learner names, the
    options and their values may be theirs. The help and a wrong learner option are answered before
    the learners (and torch) are loaded."""
    imports, argv = split_imports(argv)
    load_plugins(imports)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        print(f"Learners: {', '.join(available_algos())}.\nCommands: {', '.join(COMMANDS)}.")
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd in COMMANDS:
        module, first = COMMANDS[cmd]
        prepare_to_run()
        return importlib.import_module(module).main([*first, *rest])
    if cmd not in available_algos():
        valid = available_algos() + list(COMMANDS)
        close = difflib.get_close_matches(cmd, valid, n=2)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise ConfigError(f"unknown algorithm {cmd!r}{hint}; valid: {', '.join(valid)}")
    if "--help" in rest or "-h" in rest:
        print(algo_help(cmd))
        return 0
    parse_algo_args(cmd, rest)  # an unknown option or a malformed value: refused before any import
    prepare_to_run()
    return importlib.import_module("spinup_poison.cli.algo").main_algo(cmd, rest, imports)


def prepare_to_run() -> None:
    """Before a command runs: every learner's module imported (``load_learners``), and one torch
    thread, as every learner process: planning a paper grid builds a target policy per AE/AI run,
    and two threads' elementwise ops beside other busy processes took 30 ms a call instead of 1 (a
    paper-scale dry run of 'whole' beside two busy processes: 60 s against 8)."""
    load_learners()
    importlib.import_module("torch").set_num_threads(1)  # here, not at the top: the help needs no torch


@contextlib.contextmanager
def sigterm_as_interrupt():
    """SIGTERM (``kill``, Slurm's time limit, a cluster's preemption) stops a command as Ctrl-C does:
    its grid workers end with it and the unfinished runs resume from their checkpoints next time."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv=None) -> int:
    """Dispatch to a learner's grid command or to a command (plot, test_policy, medium, bounds, ...);
    returns the exit status.

    Args:
        argv: the arguments (default: ``sys.argv[1:]``).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    trains = not (argv and argv[0] in NO_RUNS)  # only a command that trains leaves runs to resume
    try:
        with sigterm_as_interrupt():
            return exit_status(lambda: dispatch(argv))
    except KeyboardInterrupt:
        _say(f"interrupted: {RESUME}" if trains else f"interrupted: {argv[0]} stopped")
        return 130
    except DiskWriteError as e:  # the runs stay resumable from their last checkpoints
        _say(f"error: {e}; free space (or make it writable), then {RESUME}")
        return EXIT_DISK
    except (BrokenPipeError, OutputClosed):  # the reader went away (``... | head``): no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # so exit's flush cannot fail
        _say(f"stdout was closed: stopped; {RESUME}" if trains else "stdout was closed: stopped")
        return 141


def load_learners() -> None:
    """Import every learner's module now, not when a grid first needs it: a grid that runs for hours
    then finishes on the code it started with, even if the files change underneath it (a lazy import
    at its end would mix modules of two versions)."""
    for name in available_algos():
        algo_module(name)


RESUME = "run the same command again to resume the unfinished runs from their checkpoints"
NO_RUNS = ("plot", "test_policy", "medium", "bounds")  # commands that train no run: nothing to resume
EXIT_DISK = 75  # EX_TEMPFAIL: try again later (after freeing space); docs/resume.md


def _say(message: str) -> None:
    """One line to stderr, if stderr is still open."""
    try:
        print(message, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
