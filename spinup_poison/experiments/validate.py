"""A grid's runs checked before anything runs or is written (``validate_runs``), and why a single run
did not finish (``unfinished_reason``): the ALGO command and ``paper`` call them."""

from __future__ import annotations

from spinup_poison.algos import algo_module, sb3_impl
from spinup_poison.algos.run_files import check_resume_options
from spinup_poison.experiments.grid import check_workers_resolve, make_packs, plan_runs, previous_attempt
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.results import SUMMARY_KEYS
from spinup_poison.utils.rundir import check_ownable, check_writable
from spinup_poison.utils.store import RunState, finished_summary


def validate_runs(
    algo: str, runs, pack: int = 1, restart: bool = False, workers: int = 1, backend: str = "local"
) -> None:
    """Check each run's config (every option, the env, the learner's spaces, the attacker), the
    packs they will train in, whether the processes that train them can resolve their names, and
    their directories (the tool's own or new, writable, and a reused
    or resumed run's options), so every input error shows, in one line, before anything runs or is
    written. Each run's directory is read here once (``previous_attempt``), and the grid decides
    from that reading.

    Args:
        algo: the learner's name.
        runs: the grid's runs.
        pack: the largest pack (``--pack``).
        restart: unfinished runs will start afresh (``--restart``), so their checkpoints are not read.
        workers: the grid's worker processes (``--workers``).
        backend: ``local`` or ``ray`` (``--backend``).
    """
    plan_runs(algo, runs)  # every run resolved and checked once; its worker trains from the spec
    cfgs = [run.spec.cfg for run in runs]
    if pack > 1 and any(cfg.impl == "sb3" for cfg in cfgs):
        raise ConfigError(sb3_impl.pack_refusal(pack))
    for members in make_packs(runs, list(range(len(runs))), pack):
        if len(members) > 1:
            algo_module(algo).check_pack([cfgs[i] for i in members])
    for run, cfg in zip(runs, cfgs):
        state = previous_attempt(run)
        check_ownable(run.output_dir, owner=run.state.owner)
        check_writable(run.output_dir)
        if not restart and run.state.damaged_status is not None:  # --restart starts that run afresh
            raise run.state.damaged_status
        if state == "resumable" and not restart:
            check_resume_options(run.output_dir, cfg)  # a ConfigError names the options that differ
        elif state == "finished":  # its summary is reused, so it must be the run asked for, and whole
            check_resume_options(run.output_dir, cfg, finished=True)
            finished_summary(run.output_dir, SUMMARY_KEYS)
    check_workers_resolve(runs, workers, backend)


def unfinished_reason(run_dir: str) -> str:
    """Why a single run has no summary.json, in a few words: its recorded failure, else the line
    above (held by another process, damaged, or refused)."""
    found = RunState.read(run_dir, busy=False)  # after the run: the directory is read to report it
    if found.state == "failed":
        return f"it failed ({found.failure}); its files are kept in {run_dir}"
    return f"see the line above; no summary.json was written in {run_dir}"
