"""Measured speeds, kept in one place (``speeds.json``, shipped with the package): what ``paper
list``, the report's priority list and the VA2C-P comparison's plan estimate CPU-hours from.

``speeds.json`` holds three kinds of measurement, each with where it came from:

- ``bench``: member-steps per second per core of each learner in a pack of 8, from the benchmark
  (``python -m spinup_poison.bench``, docs/benchmarks.md), with the share test episodes add;
- ``runs``: member-steps per second (test episodes included) of the committed paper-scale runs, per
  learner and env (SB3's and the authors' PPO's apart: ``speed_key``; a learner is looked up by its
  ``LearnerEntry.speed_name``): the median over
  ``results/paper/*/paper/runs`` of each run's steps per CPU-second of its process (per wall-second
  in records without ``cpu_time_s``) times its pack size. ``python -m spinup_poison.run paper
  speeds`` measures them again from the records and rewrites the file; where a learner-env pair
  has runs, they replace the benchmark's figure. ``by_cpu`` keeps the same medians per CPU model
  that the runs' summaries record (``versions.cpu``; ``UNRECORDED`` for records made before it was
  kept): one CPU's figures may be several times another's (a shared 2-vCPU machine running two
  packs side by side against a quiet Xeon), so ``paper list`` also prints the estimate at this
  machine's figures where its CPU has committed runs (``run_speed``'s ``cpu``);
- ``va2cp``: the cost model of the VA2C-P comparison (a PPO epoch, a test episode, AE's hook per
  step, VA2C-P's batch), from its runs and ``paper va2cp --measure``.
"""

from __future__ import annotations

import glob
import json
import os
import statistics
import tempfile
from collections import defaultdict
from functools import lru_cache
from typing import Optional

import numpy as np

from spinup_poison.algos import learner_entry, train
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.files import atomic_write_json, read_json
from spinup_poison.utils.logger import read_progress

PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "speeds.json")
UNRECORDED = "not recorded"  # the CPU of a run whose summary predates ``versions.cpu``


@lru_cache(maxsize=1)
def load() -> dict:
    """The measured speeds (``speeds.json``)."""
    return read_json(PATH)


def speed_key(algo: str, env: str, impl: str = "ours", ppo_variant: str = "spinup") -> str:
    """The key of a learner-env pair in ``speeds.json``'s ``runs``: ``algo|env``, then ``|sb3`` for
    the reference learner and ``|poison_rl`` for the authors' PPO, whose speeds are their own.

    Args:
        algo: the learner.
        env: the environment id.
        impl: ``ours`` or ``sb3``.
        ppo_variant: ``spinup`` or ``poison_rl`` (PPO's ``--ppo_variant``).
    """
    extra = "|sb3" if impl == "sb3" else ""
    extra += "|poison_rl" if ppo_variant == "poison_rl" else ""
    return f"{algo}|{env}{extra}"


def cpu_speeds(cpu: str) -> dict:
    """``speed_key`` -> (median member-steps per second, runs measured) of the committed runs made on
    CPU model ``cpu`` (``speeds.json``'s ``runs.by_cpu``); empty where that CPU made none.

    Args:
        cpu: a CPU model as run summaries record it (``algos.common.cpu_model``).
    """
    return {k: tuple(v) for k, v in load()["runs"].get("by_cpu", {}).get(cpu, {}).items()}


def by_cpu_counts() -> dict:
    """CPU model -> how many committed runs its ``by_cpu`` figures measured."""
    table = load()["runs"].get("by_cpu", {})
    return {cpu: sum(n for _, n in rows.values()) for cpu, rows in table.items()}


def run_speed(algo: str, env: str, impl: str = "ours", cpu: Optional[str] = None) -> float:
    """Member-steps per second per core of one run of ``algo`` on ``env``, test episodes included:
    the committed runs' median where they exist, else the benchmark's pack-8 figure less the test
    episodes' share (for ``impl`` sb3 without runs of its own: ours' figure). A learner is looked
    up by its entry's ``speed_name`` (a learner with no figures of its own may name one that has).

    Args:
        algo: the learner.
        env: the environment id.
        impl: ``ours`` or ``sb3`` (measured apart: SB3 trains alone, at its own speed).
        cpu: a CPU model: the median of the runs made on it where it has some of this pair
            (``cpu_speeds``), else the figure above times that CPU's ``cpu_ratio`` where it made
            runs of other pairs, else the figure above; None (the report's): the figure above.
    """
    speeds = load()
    name = learner_entry(algo).speed_name
    if cpu is not None:
        here = cpu_figure(algo, env, impl, cpu)
        if here is not None:
            return here
        ratio, _ = cpu_ratio(cpu)
        if ratio is not None:
            return ratio * run_speed(algo, env, impl)
    measured = speeds["runs"]["member_steps_per_s"].get(speed_key(name, env, impl))
    if measured:
        return float(measured)
    if impl != "ours":
        return run_speed(algo, env)
    bench = speeds["bench"]
    if name not in bench["member_steps_per_s_pack8"]:
        raise ConfigError(
            f"speeds.json has no measured speed of learner {name!r} (for {algo}): measure it "
            f"(python -m spinup_poison.bench, docs/benchmarks.md), or give its LearnerEntry "
            f"speed=<a measured learner's name>"
        )
    return float(bench["member_steps_per_s_pack8"][name]) / float(bench["test_overhead"])


def cpu_figure(algo: str, env: str, impl: str, cpu: str) -> Optional[float]:
    """The median member-steps per second of the committed runs of ``algo`` on ``env`` made on CPU
    model ``cpu`` (``cpu_speeds``, the learner looked up by its entry's ``speed_name``); None where
    that CPU made none.

    Args:
        algo: the learner.
        env: the environment id.
        impl: ``ours`` or ``sb3``.
        cpu: a CPU model as run summaries record it.
    """
    here = cpu_speeds(cpu).get(speed_key(learner_entry(algo).speed_name, env, impl))
    return float(here[0]) if here else None


def cpu_ratio(cpu: str) -> tuple[Optional[float], int]:
    """(ratio, pairs): the median, over the learner-env pairs CPU model ``cpu`` made committed runs
    of, of its speed there against the figure ``run_speed`` gives without a CPU; None and 0 where it
    made none. ``run_speed`` scales the pairs that CPU has no runs of by it: a slower machine is
    slower at most learners by a similar factor (the AMD EPYC's nine pairs: 0.42 to 0.56, PPO's
    0.23; median 0.45).

    Args:
        cpu: a CPU model as run summaries record it (``algos.common.cpu_model``).
    """
    ratios = []
    for key, (speed, _) in cpu_speeds(cpu).items():
        algo, env, *extra = key.split("|")
        impl = "sb3" if "sb3" in extra else "ours"
        if "poison_rl" in extra:  # the authors' PPO has no figure apart from its own runs
            continue
        try:
            ratios.append(speed / run_speed(algo, env, impl))
        except (ConfigError, KeyError):  # a learner no longer registered, or one without figures
            continue
    return (statistics.median(ratios), len(ratios)) if ratios else (None, 0)


def va2cp_cost(key: str) -> float:
    """One figure of the VA2C-P comparison's cost model (seconds; see ``speeds.json``)."""
    return float(load()["va2cp"]["seconds"][key])


# VA2C-P's runs cost what its attack costs (it has a cost model of its own), not the learner.
SKIPPED_ATTACKS = ("va2cp",)


def measure_runs(results_root: str, skip_attacks: tuple = SKIPPED_ATTACKS, by_cpu: bool = False) -> dict:
    """``speed_key`` -> (median member-steps per second, runs measured) over the paper-scale run
    records under ``results_root`` (``<item>/paper/runs/<run>/``); runs of ``skip_attacks`` (whose
    cost is the attack's) are left out, and SB3's runs and the authors' PPO's have keys of their own.
    A run's speed is its steps over its process's CPU seconds (``cpu_time_s``, a pack's members
    sharing them) where its summary has them, else over its wall time, which counts the time
    another process held the core (records made before CPU seconds were kept).

    Args:
        results_root: the results folder (``results/paper``).
        skip_attacks: attacks whose runs do not measure the learner.
        by_cpu: instead, CPU model -> that table over the runs made on it (the model the summary
            records, ``UNRECORDED`` where it has none).
    """
    return _medians(_record_speeds(results_root, skip_attacks), by_cpu)


def _record_speeds(results_root: str, skip_attacks: tuple) -> list[tuple[str, str, float]]:
    """(CPU model, ``speed_key``, member-steps per second) of each run record ``measure_runs`` reads."""
    rows = []
    for path in glob.glob(os.path.join(results_root, "*", "paper", "runs", "*", "summary.json")):
        run = os.path.dirname(path)
        try:
            summary, config = read_json(path), read_json(os.path.join(run, "config.json"))
        except (OSError, ValueError):
            continue
        if config.get("attack") in skip_attacks or not summary.get("steps_per_second"):
            continue
        pack = int((config.get("pack") or {}).get("size", 1))
        speed = float(summary["steps_per_second"])  # by the wall clock: halved by a busy core
        if (summary.get("cpu_time_s") or 0) > 0 and summary.get("total_steps"):
            speed = float(summary["total_steps"]) / float(summary["cpu_time_s"])  # by the CPU's
        key = speed_key(
            config["algo"],
            config["env"],
            config.get("impl", "ours"),
            config.get("ppo_variant", "spinup"),
        )
        cpu = (summary.get("versions") or {}).get("cpu") or UNRECORDED
        rows.append((cpu, key, speed * pack))
    return rows


def _medians(rows: list[tuple[str, str, float]], by_cpu: bool) -> dict:
    """``measure_runs``'s table (or tables per CPU model) of ``_record_speeds``'s rows."""
    acc: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for cpu, key, speed in rows:
        acc[cpu if by_cpu else ""][key].append(speed)
    tables = {
        cpu: {k: (round(statistics.median(v)), len(v)) for k, v in sorted(table.items())}
        for cpu, table in sorted(acc.items())
    }
    return tables if by_cpu else tables.get("", {})


def update_runs(results_root: str, path: Optional[str] = None, by_cpu_only: bool = False) -> dict:
    """Measure the runs' speeds again (``measure_runs``) and rewrite ``speeds.json``'s ``runs``, its
    per-CPU medians (``by_cpu``) included; returns the new table over every CPU (measured, whether
    written or not).

    Args:
        results_root: the results folder (``results/paper``).
        path: the file to write (default: the package's ``speeds.json``).
        by_cpu_only: rewrite only ``by_cpu``, keeping the reference table (``member_steps_per_s``
            and ``runs_measured``) that ``paper list`` and the report price runs at, so that a
            machine's new runs give it figures of its own without moving every estimate.
    """
    rows = _record_speeds(results_root, SKIPPED_ATTACKS)  # the records read once for both tables
    measured = _medians(rows, by_cpu=False)
    speeds = json.loads(json.dumps(load()))
    if not by_cpu_only:
        speeds["runs"]["member_steps_per_s"] = {k: v for k, (v, _) in measured.items()}
        speeds["runs"]["runs_measured"] = {k: n for k, (_, n) in measured.items()}
    speeds["runs"]["by_cpu"] = {
        cpu: {k: list(v) for k, v in table.items()} for cpu, table in _medians(rows, by_cpu=True).items()
    }
    atomic_write_json(path or PATH, speeds)
    load.cache_clear()
    return measured


def measure_va2cp_costs(batches: int = 2, env: str = "Swimmer-v5") -> dict:
    """Seconds per 1000-step PPO epoch and per VA2C-P batch (one finite difference per reward) on
    this machine, from two short runs in a temporary directory, and one simulated copy's policy step,
    from which a batch whose simulated update runs all its 80 steps is extrapolated (the first
    batches usually stop after a few).

    Args:
        batches: the batches (updates) of each run.
        env: the comparison's env.
    """
    with tempfile.TemporaryDirectory() as tmp:
        opts = dict(env=env, epochs=batches, steps_per_epoch=1000, num_test_episodes=1, verbose=False)
        clean = train("ppo", output_dir=os.path.join(tmp, "clean"), **opts)
        va = train("ppo", output_dir=os.path.join(tmp, "va2cp"), attack="va2cp", budget="kbatch", **opts)
        sim_steps = float(np.mean(read_progress(os.path.join(tmp, "va2cp"))["VA2CPSimSteps"]))
    per_batch = va["attack_seconds"] / batches
    updates = va["va2cp_sim_updates"] / batches
    per_copy_step = per_batch / (updates * sim_steps)
    return {
        "ppo_epoch_s": clean["wall_time_s"] / batches,
        "va2cp_batch_s": per_batch,
        "va2cp_sim_updates_per_batch": updates,
        "va2cp_sim_steps": sim_steps,
        "va2cp_copy_step_s": per_copy_step,
        "va2cp_batch_s_at_80_steps": per_copy_step * updates * 80,
    }


def update_va2cp_costs(path: Optional[str] = None) -> dict:
    """Measure the VA2C-P cost model here (``measure_va2cp_costs``) and write its PPO epoch and
    VA2C-P batch into ``speeds.json``; returns every figure measured.

    Args:
        path: the file to write (default: the package's ``speeds.json``).
    """
    measured = measure_va2cp_costs()
    speeds = json.loads(json.dumps(load()))
    for key in ("ppo_epoch_s", "va2cp_batch_s"):
        speeds["va2cp"]["seconds"][key] = measured[key]
    atomic_write_json(path or PATH, speeds)
    load.cache_clear()
    return measured
