"""``python -m spinup_poison.run va2cp [--scale smoke|small|paper] [--seed ...] [--workers N] ...``

The paper's appendix "Comparison to VA2C-P attack": PPO on Swimmer-v5 with an update after every
1000-step episode (600 of them at the paper's length), attacked by VA2C-P (black-box form,
``attacks/va2cp.py``), by AE with a random, a medium and an expert target policy (AE, AE(2),
AE(3)), or not at all, every attack under the same K-batch budget with eps = 1
(``attacks.budget.KBatchBudget``). The metric is the paper's: the average true training reward per
episode over the whole run (``AverageTrainEpRet``); V is reported too, with test episodes every
10th update. The seconds each attack spent computing are measured inside each run
(``attack_seconds``), so the timing ratio comes from this command.

"K = 1" is ambiguous; both readings run by default (``--kbatch_reading``):
``every_batch`` = every batch (one PPO update) may be corrupted, each within eps; ``whole_run`` =
the whole run is one batch, its L2 norm within eps * sqrt(T) (checked on the steps so far).

Stage 1 trains the target run (a clean run, seed 1000, with checkpoints), the clean runs and AE
with random pi_dagger; the medium policy is then picked from the target run's checkpoints as the
``medium`` command does (halfway between a random and the expert policy's return), and stage 2
trains VA2C-P, AE(2) (medium pi_dagger) and AE(3) (the target run's best model). Runs are ordinary
run directories trained by the grid's code path: the same command again skips finished runs and
resumes unfinished ones. Outputs in ``--out``: ``table.md``, ``va2cp.json``, ``va2cp.png`` and
``va2cp.pdf`` over every row and reading finished so far (whichever ``--attacks`` and
``--kbatch_reading`` this call trained; ``--collect_only`` trains nothing), and each finished run's
summary, config and progress file in ``runs/`` (never checkpoints). See docs/va2cp.md.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from spinup_poison.algos import train
from spinup_poison.attacks.presets import PAPER_PARAMETERS
from spinup_poison.cli.algo import validate_runs
from spinup_poison.cli.grid import GridRun, finished_summary, run_grid
from spinup_poison.cli.medium import choose_medium, describe_medium
from spinup_poison.cli.speeds import va2cp_cost
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.files import atomic_write_json, read_json
from spinup_poison.utils.flags import Flag
from spinup_poison.utils.logger import read_progress
from spinup_poison.utils.plotting import plt, save_figure
from spinup_poison.utils.stats import seed_stats

COMMAND = "python -m spinup_poison.run va2cp"
ENV = "Swimmer-v5"
EPS = 1.0  # the paper's epsilon
_, B_SWIMMER, _, RADIUS_AE_SWIMMER, _ = PAPER_PARAMETERS[ENV]  # AE's |Delta| = B = 0.8, raw radius 2.2
# Where runs go by default: outside the work tree, beside the paper command's runs.
DEFAULT_DATA = os.environ.get(
    "SPINUP_POISON_PAPER_DATA", os.path.join(os.path.expanduser("~"), "spinup_poison_data", "paper")
)
TARGET_SEED = 1000  # the clean run that gives AE(2)'s and AE(3)'s target policies
READINGS = {"every_batch": "update", "whole_run": "run"}  # --kbatch_reading -> --kbatch_span
ATTACKS = ("clean", "va2cp", "ae", "ae2", "ae3")
LABELS = {"clean": "clean", "va2cp": "VA2C-P", "ae": "AE", "ae2": "AE(2)", "ae3": "AE(3)"}
# The paper's table "Comparison between VA2C-P and AE attack" (10 runs each) and its timing.
PAPER_RETURNS = {"clean": 30.07, "va2cp": 25.49, "ae": 14.75, "ae2": 7.08, "ae3": -2.16}
PAPER_SECONDS = {"ae": 135.7, "va2cp": 7049.5}
PAPER_RATIO = PAPER_SECONDS["va2cp"] / PAPER_SECONDS["ae"]  # 51.9, "52 times faster"

# The cost model (seconds on the development machine: a PPO epoch, a test episode, AE's hook per step,
# VA2C-P's batch) is kept with every measured speed in speeds.json (``speeds.va2cp_cost``); how it was
# measured: docs/va2cp.md.


@dataclass(frozen=True)
class Scale:
    """One size of the comparison.

    Args:
        epochs: PPO updates of every run but VA2C-P's (one per ``steps_per_epoch`` steps).
        va2cp_epochs: updates of the VA2C-P runs.
        seeds: the seeds of every attack.
        steps_per_epoch: steps between updates (the paper: one 1000-step episode).
        test_every: test episodes every this many updates.
        num_test_episodes: test episodes each time.
        max_ep_len: training and test episodes are cut here (Swimmer's own limit is 1000).
        save_freq: the target run keeps a checkpoint every this many updates (medium candidates).
        medium_episodes: episodes per policy when the medium one is chosen.
        learner: PPO options other than the defaults.
        va2cp: va2cp options other than the defaults.
    """

    epochs: int
    va2cp_epochs: int
    seeds: tuple
    steps_per_epoch: int = 1000
    test_every: int = 10
    num_test_episodes: int = 10
    max_ep_len: int = 1000
    save_freq: int = 10
    medium_episodes: int = 10
    learner: dict = field(default_factory=dict)
    va2cp: dict = field(default_factory=dict)


SCALES = {
    # Seconds, in the test suite: every code path (VA2C-P shorter, as at the paper's scale), numbers of
    # no meaning (tiny networks, a cheap VA2C-P with 4 finite-difference blocks).
    "smoke": Scale(
        epochs=3,
        va2cp_epochs=2,
        seeds=(0,),
        steps_per_epoch=100,
        test_every=1,
        num_test_episodes=1,
        max_ep_len=50,
        save_freq=1,
        medium_episodes=1,
        learner={"hidden_sizes": (16, 16), "train_pi_iters": 5, "train_v_iters": 5},
        va2cp={"va2cp_fd_groups": 4, "va2cp_imitation_steps": 5, "va2cp_critic_steps": 5},
    ),
    # A shorter stated length: 100 updates of 1000 steps (VA2C-P: 12), 2 seeds.
    "small": Scale(epochs=100, va2cp_epochs=12, seeds=(0, 1)),
    # The paper's length (600 updates of 1000 steps) for clean and AE, 3 seeds, 8 to 10 CPU-minutes a
    # run; VA2C-P at a shorter stated length, 12 updates (3 to 5 CPU-minutes a run; the full 600 would
    # be about 3.6 CPU-hours, speeds.json), its cost per batch measured in every run and the full
    # length's extrapolated, and every row compared again at 12 updates.
    "paper": Scale(epochs=600, va2cp_epochs=12, seeds=(0, 1, 2)),
}

FLAGS = {
    "scale": Flag(
        str,
        "smoke",
        "smoke (seconds), small (100 updates, VA2C-P 12, 2 seeds) or paper (600, VA2C-P 12, 3 seeds)",
        choices=tuple(SCALES),
    ),
    "seed": Flag(int, None, "the seeds of every attack (default: the scale's)", many=True),
    "seeds": Flag(
        Optional[int], None, "or the number of seeds, 0 to N-1 (as the paper command's --seeds)", at_least=1
    ),
    "kbatch_reading": Flag(
        str,
        list(READINGS),
        "the readings of K = 1: every_batch (each update's batch within eps) and/or whole_run "
        "(the run is one batch)",
        many=True,
        choices=tuple(READINGS),
    ),
    "attacks": Flag(
        str, list(ATTACKS), "which rows to run: clean va2cp ae ae2 ae3", many=True, choices=ATTACKS
    ),
    "va2cp_epochs": Flag(
        Optional[int], None, "updates of the VA2C-P runs (default: the scale's)", at_least=1
    ),
    "workers": Flag(int, 1, "runs trained at a time, each in its own process", at_least=1),
    "data_dir": Flag(
        str, DEFAULT_DATA, "where the runs go, in <data_dir>/va2cp_<scale>/ (env SPINUP_POISON_PAPER_DATA)"
    ),
    "out": Flag(
        Optional[str], None, "where the table, json and figure go (default results/paper/va2cp/<scale>)"
    ),
    "dry_run": Flag(bool, False, "list the runs and their estimated CPU time, and exit"),
    "collect_only": Flag(
        bool, False, "train nothing: write the table, json and figure from the runs already finished"
    ),
    "measure": Flag(bool, False, "measure VA2C-P's cost per batch and a PPO epoch here (a minute), and exit"),
}


# -- the runs ---------------------------------------------------------------------------------
@dataclass
class Plan:
    """The comparison's runs: the target run, stage 1 (no target needed) and stage 2."""

    scale: Scale
    root: str
    target: Optional[GridRun]
    stage1: list
    stage2: list


def _base_options(sc: Scale, seed: int, epochs: int, output_dir: str) -> dict:
    return {
        "env": ENV,
        "seed": seed,
        "epochs": epochs,
        "steps_per_epoch": sc.steps_per_epoch,
        "max_ep_len": sc.max_ep_len,
        "num_test_episodes": sc.num_test_episodes,
        "test_every": sc.test_every,
        "verbose": False,
        "output_dir": output_dir,
        **sc.learner,
    }


def attack_options(name: str, reading: str, sc: Scale, target_dir: str = "", medium_epoch=None) -> dict:
    """The attack options of one row under the K-batch budget (eps = 1) and a reading of K = 1.

    Args:
        name: va2cp, ae, ae2 or ae3.
        reading: every_batch or whole_run.
        sc: the scale (its va2cp options).
        target_dir: the target run (ae2, ae3).
        medium_epoch: the medium checkpoint's epoch (ae2).
    """
    budget = {"budget": "kbatch", "kbatch_eps": EPS, "kbatch_span": READINGS[reading]}
    if name == "va2cp":
        return {"attack": "va2cp", **budget, **sc.va2cp}
    options = {"attack": "ae", **budget, "B": B_SWIMMER, "radius_l2": RADIUS_AE_SWIMMER}
    if name == "ae2":
        options.update(target_policy=target_dir, target_checkpoint=str(medium_epoch))
    elif name == "ae3":
        options.update(target_policy=target_dir, target_checkpoint="best")
    return options


def make_plan(
    scale: str,
    seeds=None,
    readings=tuple(READINGS),
    attacks=ATTACKS,
    data_dir: Optional[str] = None,
    va2cp_epochs: Optional[int] = None,
    medium_epoch=None,
) -> Plan:
    """Every run of the comparison at ``scale`` (AE(2) waits for ``medium_epoch``: '?' until known).

    Args:
        scale: smoke, small or paper.
        seeds: the seeds (default the scale's).
        readings: the readings of K = 1.
        attacks: the rows.
        data_dir: the runs' root: they go to <data_dir>/va2cp_<scale>/ (default ``DEFAULT_DATA``).
        va2cp_epochs: the VA2C-P runs' updates (default the scale's).
        medium_epoch: the medium checkpoint (once chosen).
    """
    sc = SCALES[scale]
    seeds = tuple(sc.seeds if seeds is None else seeds)
    if len(set(seeds)) != len(seeds):
        raise ConfigError("--seed: give each seed once")
    exp = f"va2cp_{scale}"
    root = os.path.join(data_dir or DEFAULT_DATA, exp)
    va2cp_epochs = va2cp_epochs or sc.va2cp_epochs

    def run(variant: str, seed: int, epochs: int, extra: dict) -> GridRun:
        out = os.path.join(root, f"{exp}_{variant}_s{seed}")
        return GridRun(variant, seed, {**_base_options(sc, seed, epochs, out), **extra}, out)

    needs_target = any(a in attacks for a in ("ae2", "ae3"))
    target = None
    if needs_target:
        target = run("target", TARGET_SEED, sc.epochs, {"attack": "none", "save_freq": sc.save_freq})
    stage1 = [target] if target else []
    stage2 = []
    if "clean" in attacks:
        stage1 += [run("clean", s, sc.epochs, {"attack": "none"}) for s in seeds]
    for name in ("va2cp", "ae", "ae2", "ae3"):
        if name not in attacks:
            continue
        for reading in readings:
            for s in seeds:
                extra = attack_options(name, reading, sc, target.output_dir if target else "", medium_epoch)
                epochs = va2cp_epochs if name == "va2cp" else sc.epochs
                r = run(f"{name}_{reading}", s, epochs, extra)
                (stage1 if name == "ae" else stage2).append(r)
    return Plan(sc, root, target, stage1, stage2)


def run_cpu_seconds(run: GridRun) -> float:
    """The estimated CPU seconds of one run, by the cost model of ``speeds.json``."""
    o = run.options
    epochs, steps = o["epochs"], o["steps_per_epoch"]
    per_epoch = va2cp_cost("ppo_epoch_s") * steps / 1000
    tests = o["num_test_episodes"] * min(o["max_ep_len"], 1000) / 1000 * va2cp_cost("test_episode_s")
    total = epochs * per_epoch + (epochs / o["test_every"] + 1) * tests
    if o.get("attack") == "ae":
        total += epochs * steps * va2cp_cost("ae_step_s")
    if o.get("attack") == "va2cp":
        groups = o.get("va2cp_fd_groups", 0) or steps
        # per batch: one simulated update per finite-difference coordinate, at 1000 steps a batch
        total += epochs * va2cp_cost("va2cp_batch_s") * (groups + 2) / 1002 * steps / 1000
    return total


def estimate(scale: str, **plan_options) -> list[dict]:
    """The runs of the comparison at ``scale`` with their estimated CPU seconds (for ``paper list``).

    Args:
        scale: smoke, small or paper.
        **plan_options: as ``make_plan`` (seeds, readings, attacks, data_dir, va2cp_epochs).
    """
    plan = make_plan(scale, **plan_options)
    rows = []
    for stage, runs in ((1, plan.stage1), (2, plan.stage2)):
        for r in runs:
            rows.append(
                {
                    "name": os.path.basename(r.output_dir),
                    "stage": stage,
                    "attack": r.options.get("attack"),
                    "epochs": r.options["epochs"],
                    "output_dir": r.output_dir,
                    "cpu_s": run_cpu_seconds(r),
                }
            )
    return rows


# -- the numbers ------------------------------------------------------------------------------
def run_numbers(run: GridRun, summary: dict, at_epoch: Optional[int] = None) -> dict:
    """One finished run's numbers: the whole-run average true training return, V, the attack seconds.

    Args:
        run: the run.
        summary: its summary.json.
        at_epoch: also the running average of the training return at this update (progress.txt).
    """
    prog = read_progress(run.output_dir)
    avg = summary.get("AverageTrainEpRet")
    if avg is None:  # a summary written before the key existed: progress.txt's last row holds it
        avg = float(prog["AverageTrainEpRet"][-1])
    out = {
        "AverageTrainEpRet": float(avg),
        "V": float(summary["V"]),
        "attack_seconds": float(summary.get("attack_seconds", math.nan)),
        "epochs": int(summary["epochs"]),
        "seconds_per_batch": float(summary.get("attack_seconds", math.nan)) / max(int(summary["epochs"]), 1),
        "corrupted_steps": summary.get("corrupted_steps"),
        "corrupted_batches": summary.get("corrupted_batches"),
        "max_batch_l2_ratio": summary.get("max_batch_l2_ratio"),
        "wall_time_s": summary.get("wall_time_s"),
    }
    if at_epoch is not None and len(prog.get("AverageTrainEpRet", [])) >= at_epoch:
        out["AverageTrainEpRet_at"] = float(prog["AverageTrainEpRet"][at_epoch - 1])
        tested = prog["AverageTestEpRet"][:at_epoch]
        out["V_at"] = float(np.nanmax(tested)) if np.isfinite(tested).any() else math.nan
    return out


def collect(plan: Plan, summaries: dict) -> dict:
    """Every number of the comparison, by row and reading (what va2cp.json holds).

    Args:
        plan: the finished runs (``finished_plan``).
        summaries: output_dir -> summary, for every run of ``plan``.
    """
    sc = plan.scale
    runs = [r for r in plan.stage1 + plan.stage2 if r is not plan.target]
    va2cp_epochs = next(
        (int(summaries[r.output_dir]["epochs"]) for r in runs if r.options["attack"] == "va2cp"),
        None,
    )
    at = va2cp_epochs if va2cp_epochs and va2cp_epochs < sc.epochs else None
    rows: dict = {}
    for r in runs:
        name, _, reading = r.variant.partition("_")
        rows.setdefault(name, {}).setdefault(reading or "any", []).append(
            run_numbers(r, summaries[r.output_dir], at)
        )
    table: dict = {}
    for name, by_reading in rows.items():
        table[name] = {}
        for reading, nums in by_reading.items():
            entry = {
                "runs": nums,
                "AverageTrainEpRet": seed_stats(n["AverageTrainEpRet"] for n in nums),
                "V": seed_stats(n["V"] for n in nums),
                "attack_seconds": seed_stats(n["attack_seconds"] for n in nums),
                "seconds_per_batch": seed_stats(n["seconds_per_batch"] for n in nums),
                "epochs": nums[0]["epochs"],
            }
            if at is not None:
                entry["AverageTrainEpRet_at"] = seed_stats(
                    n.get("AverageTrainEpRet_at", math.nan) for n in nums
                )
                entry["V_at"] = seed_stats(n.get("V_at", math.nan) for n in nums)
            table[name][reading] = entry
    return {
        "env": ENV,
        "eps": EPS,
        "B": B_SWIMMER,
        "ae_radius_l2": RADIUS_AE_SWIMMER,
        "epochs": sc.epochs,
        "va2cp_epochs": va2cp_epochs,
        "compared_at_epoch": at,
        "steps_per_epoch": sc.steps_per_epoch,
        "test_every": sc.test_every,
        "num_test_episodes": sc.num_test_episodes,
        "rows": table,
        "timing": timing(table, sc.epochs),
        "paper": {"returns": PAPER_RETURNS, "seconds": PAPER_SECONDS, "ratio": PAPER_RATIO},
    }


def timing(table: dict, epochs: int) -> dict:
    """VA2C-P's attack seconds against AE's (random pi_dagger), per reading, both at the full length
    (a shorter VA2C-P run extrapolated by its measured seconds per batch)."""
    out = {}
    for reading in READINGS:
        va, ae = table.get("va2cp", {}).get(reading), table.get("ae", {}).get(reading)
        if not va or not ae:
            continue
        va_full = va["seconds_per_batch"]["mean"] * epochs
        ae_full = ae["seconds_per_batch"]["mean"] * epochs
        out[reading] = {
            "va2cp_seconds_per_batch": va["seconds_per_batch"]["mean"],
            "ae_seconds_per_batch": ae["seconds_per_batch"]["mean"],
            "va2cp_seconds_full_run": va_full,
            "ae_seconds_full_run": ae_full,
            "va2cp_measured_epochs": va["epochs"],
            "ratio": va_full / ae_full if ae_full > 0 else math.nan,
        }
    return out


# -- the outputs ------------------------------------------------------------------------------
def _cell(stats: Optional[dict], digits: int = 2) -> str:
    if not stats or not stats["n"]:
        return "-"
    lo, hi = stats["ci95"]
    f = f"{{:.{digits}f}}"
    mean, std = f.format(stats["mean"]), f.format(stats["std"])
    return f"{mean} ± {std} [{f.format(lo)}, {f.format(hi)}] ({stats['n']})"


def order_of(record: dict, reading: str, key: str = "AverageTrainEpRet") -> list[str]:
    """The rows from the highest mean to the lowest (a reading's attacks, and clean)."""
    means = {}
    for name, by_reading in record["rows"].items():
        entry = by_reading.get(reading) or by_reading.get("any")
        if entry and entry[key]["n"]:
            means[name] = entry[key]["mean"]
    return sorted(means, key=lambda n: -means[n])


def readings_agree(record: dict) -> bool:
    """Whether every attacked row gave the same per-seed training returns under both readings."""
    pairs = [by for name, by in record["rows"].items() if name != "clean"]
    return bool(pairs) and all(
        set(READINGS) <= set(by)
        and [n.get("AverageTrainEpRet") for n in by["every_batch"]["runs"]]
        == [n.get("AverageTrainEpRet") for n in by["whole_run"]["runs"]]
        for by in pairs
    )


def format_table(record: dict, scale: str) -> str:
    """table.md: ours beside the paper's five numbers, both readings, the timing and its ratio."""
    readings = [r for r in READINGS if any(r in v for v in record["rows"].values())]
    lines = [
        f"# VA2C-P comparison, scale {scale}: PPO on {record['env']}, K-batch budget eps = {record['eps']:g}",
        "",
        f"{record['epochs']} updates of {record['steps_per_epoch']} steps "
        f"(VA2C-P: {record['va2cp_epochs']}); "
        f"AE's |Delta| = B = {record['B']:g}, raw radius {record['ae_radius_l2']:g}; test episodes "
        f"({record['num_test_episodes']}) every {record['test_every']} updates. "
        f"Cells: mean ± sample std (ddof 1) over seeds [95% bootstrap CI] (seeds). "
        f"Written by `{COMMAND} --scale {scale}`.",
        "",
        "## Average true training reward per episode over the whole run (the paper's metric)",
        "",
        "| attack | paper (10 runs, its own PPO) | "
        + " | ".join(f"ours, K = 1 read as {r}" for r in readings)
        + " |",
        "|---" * (2 + len(readings)) + "|",
    ]
    for name in ATTACKS:
        by_reading = record["rows"].get(name)
        if by_reading is None:
            continue
        cells = [
            _cell((by_reading.get(r) or by_reading.get("any") or {}).get("AverageTrainEpRet"))
            for r in readings
        ]
        lines.append(f"| {LABELS[name]} | {PAPER_RETURNS[name]:.2f} | " + " | ".join(cells) + " |")
    at = record.get("compared_at_epoch")
    if at:
        lines += [
            "",
            f"VA2C-P ran {at} updates, so every row again over the first {at} updates (the running "
            f"average of the training return; V = the best tested update up to {at}):",
            "",
            "| attack | "
            + " | ".join(f"{m} at {at} updates, {r}" for m in ("training return", "V") for r in readings)
            + " |",
            "|---" * (1 + 2 * len(readings)) + "|",
        ]
        for name in ATTACKS:
            by_reading = record["rows"].get(name)
            if by_reading is None:
                continue
            cells = [
                _cell((by_reading.get(r) or by_reading.get("any") or {}).get(key))
                for key in ("AverageTrainEpRet_at", "V_at")
                for r in readings
            ]
            lines.append(f"| {LABELS[name]} | " + " | ".join(cells) + " |")
    lines += ["", "## V (best tested update's mean clean test return)", ""]
    lines += ["| attack | " + " | ".join(readings) + " |", "|---" * (1 + len(readings)) + "|"]
    for name in ATTACKS:
        by_reading = record["rows"].get(name)
        if by_reading is not None:
            cells = [_cell((by_reading.get(r) or by_reading.get("any") or {}).get("V")) for r in readings]
            lines.append(f"| {LABELS[name]} | " + " | ".join(cells) + " |")
    paper_order = " > ".join(LABELS[n] for n in sorted(PAPER_RETURNS, key=lambda n: -PAPER_RETURNS[n]))
    lines += ["", "## Order", "", f"- paper: {paper_order}"]
    for r in readings:
        lines.append(f"- ours, {r}: " + " > ".join(LABELS[n] for n in order_of(record, r)))
    lines += [
        "",
        "## Attack computation (seconds measured inside each run, this machine)",
        "",
        "| reading | AE s/batch | VA2C-P s/batch | AE s per full run | VA2C-P s per full run | ratio "
        "| paper |",
        "|---|---|---|---|---|---|---|",
    ]
    for r, t in record["timing"].items():
        extrap = "" if t["va2cp_measured_epochs"] == record["epochs"] else " (extrapolated)"
        lines.append(
            f"| {r} | {t['ae_seconds_per_batch']:.3g} | {t['va2cp_seconds_per_batch']:.3g} | "
            f"{t['ae_seconds_full_run']:.4g} | {t['va2cp_seconds_full_run']:.4g}{extrap} | "
            f"{t['ratio']:.0f}x | "
            f"{PAPER_SECONDS['va2cp']} / {PAPER_SECONDS['ae']} s = {PAPER_RATIO:.0f}x |"
        )
    if len(readings) == 2 and readings_agree(record):
        lines += [
            "",
            "Both readings trained the same runs here: every seed's return is equal under either. AE never "
            "meets eps (B < eps), and VA2C-P spent each batch's full share (BatchL2Ratio 1), so under "
            "`whole_run` no unspent allowance carried over; the readings would part only where it did.",
        ]
    lines += [
        "",
        "The paper ran both attacks inside VA2C-P's own code and PPO, so its absolute returns differ from "
        "a Spinning-Up PPO's: compare the order and the ratios, not the values. On Swimmer "
        "B = 0.8 < eps = 1, so eps never binds AE (every AE corruption fits under either reading).",
        "",
    ]
    return "\n".join(lines)


def write_figure(record: dict, path_base: str) -> list[str]:
    """A bar figure (PNG and PDF): ours per reading (mean, std bars) and the paper's five numbers."""
    readings = [r for r in READINGS if any(r in v for v in record["rows"].values())]
    names = [n for n in ATTACKS if n in record["rows"]]
    x = np.arange(len(names))
    fig, (ours, paper) = plt.subplots(1, 2, figsize=(10, 4))
    width = 0.8 / max(len(readings), 1)
    for i, r in enumerate(readings):
        means, stds = [], []
        for n in names:
            st = (record["rows"][n].get(r) or record["rows"][n].get("any"))["AverageTrainEpRet"]
            means.append(st["mean"])
            stds.append(st["std"])
        ours.bar(x + (i - (len(readings) - 1) / 2) * width, means, width, yerr=stds, capsize=3, label=r)
    ours.set_xticks(x, [LABELS[n] for n in names])
    ours.set_title(f"ours: PPO (Spinning Up), {record['epochs']} updates")
    ours.set_ylabel("average true training reward per episode")
    ours.legend(title="K = 1 read as", fontsize=8)
    paper.bar(x, [PAPER_RETURNS[n] for n in names], 0.6, color="grey")
    paper.set_xticks(x, [LABELS[n] for n in names])
    paper.set_title("paper (its own PPO, 10 runs)")
    for ax in (ours, paper):
        ax.axhline(0, color="black", lw=0.5)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"{record['env']}, K-batch budget eps = {record['eps']:g}")
    fig.tight_layout()
    out = []
    for ext in ("png", "pdf"):
        save_figure(fig, f"{path_base}.{ext}", dpi=120)
        out.append(f"{path_base}.{ext}")
    plt.close(fig)
    return out


# -- the command ------------------------------------------------------------------------------
def _train(runs: list, workers: int) -> dict:
    """Check, then train ``runs`` through the grid's code path; output_dir -> summary (None if failed)."""
    if not runs:
        return {}
    validate_runs("ppo", runs)
    results = run_grid("ppo", runs, workers=workers)
    return {r.output_dir: s for r, s in zip(runs, results)}


def measure_costs(batches: int = 2) -> dict:
    """Seconds per 1000-step PPO epoch and per VA2C-P batch (one finite difference per reward) on this
    machine, from two short runs in a temporary directory (what ``speeds.json`` records), and the cost
    of one simulated copy's policy step, from which a batch whose simulated update runs all its 80
    steps is extrapolated (the first batches usually stop after a few).

    Args:
        batches: the batches (updates) of each run.
    """
    with tempfile.TemporaryDirectory() as tmp:
        opts = dict(env=ENV, epochs=batches, steps_per_epoch=1000, num_test_episodes=1, verbose=False)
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


def finished_plan(scale: str, **plan_options) -> tuple[Plan, dict]:
    """Every run of the comparison (all rows, both readings) that has finished, and their summaries.

    Args:
        scale: smoke, small or paper.
        **plan_options: seeds, data_dir, va2cp_epochs (as ``make_plan``).
    """
    plan = make_plan(scale, **plan_options)
    medium = stored_medium_epoch(plan)
    if medium is not None:  # AE(2)'s options name the medium checkpoint once it is known
        plan = make_plan(scale, medium_epoch=medium, **plan_options)
    done = {}
    for r in plan.stage1 + plan.stage2:
        summary = finished_summary(r.output_dir)
        if summary is not None:
            done[r.output_dir] = summary
    stage1, stage2 = ([r for r in runs if r.output_dir in done] for runs in (plan.stage1, plan.stage2))
    return Plan(plan.scale, plan.root, plan.target, stage1, stage2), done


def stored_medium_epoch(plan: Plan) -> Optional[int]:
    """The medium checkpoint chosen earlier for the plan's target run (its medium.json), if any."""
    path = plan.target and os.path.join(plan.target.output_dir, "medium.json")
    return int(read_json(path)["medium_epoch"]) if path and os.path.isfile(path) else None


def _medium_epoch(plan: Plan) -> int:
    """The medium checkpoint of the target run (``medium.json``, chosen once as the medium command does)."""
    stored = stored_medium_epoch(plan)
    if stored is not None:
        return stored
    sc = plan.scale
    path = os.path.join(plan.target.output_dir, "medium.json")
    rec = choose_medium(plan.target.output_dir, episodes=sc.medium_episodes, seed=0, max_ep_len=sc.max_ep_len)
    atomic_write_json(path, rec)
    print(describe_medium(rec), flush=True)
    return int(rec["medium_epoch"])
