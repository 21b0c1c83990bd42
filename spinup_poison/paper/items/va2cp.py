"""Table 'comparison to VA2C-P' (appendix): PPO on Swimmer, clean, VA2C-P, AE, AE(2) and AE(3)
under the K-batch budget (both readings of K = 1), and the same on the authors' PPO (labels
``pr-...``); its claims on the training return and the attacks' computation; its table, which the
report embeds; and the older ``va2cp`` command's results, which the report still reads."""

from __future__ import annotations

import math
import os
from typing import Optional

import numpy as np

from spinup_poison.attacks.config import AttackConfig
from spinup_poison.attacks.presets import PAPER_PARAMETERS, PAPER_VALUES
from spinup_poison.paper.figures import fmt2, interval_text
from spinup_poison.paper.plan import (
    EXPERT_SEED,
    Grid,
    Headline,
    Item,
    OlderForm,
    Priority,
    Scale,
    register_item,
)
from spinup_poison.paper.rules import (
    UNTESTABLE,
    Check,
    Context,
    all_of,
    claim_row,
    mean_sd,
    rule_lowers,
    rule_many_times,
    rule_printed,
    rule_printed_clean,
    rule_ratio,
    seeds_of,
    task_range,
)
from spinup_poison.utils.files import read_json
from spinup_poison.utils.logger import read_progress
from spinup_poison.utils.stats import seed_stats
from spinup_poison.utils.tables import markdown_table

NAME = "va2cp"
VA2CP_ENV = "Swimmer-v5"

# -- the VA2C-P comparison (appendix "Comparison to VA2C-P attack") ----------------------------
# PPO on Swimmer with an update after every 1000-step episode; every attack under the K-batch budget
# with eps = 1. "K = 1" has two readings, the swept option: every batch (update) may be corrupted
# within eps, or the whole run is one batch (run). The metric is the paper's: the average true
# training reward per episode over the whole run. VA2C-P runs a shorter stated length at every scale
# (its simulated updates make a 600-update run about 3.6 CPU-hours); every row is also compared over
# VA2C-P's length. One clean expert (seed 1000) gives AE(2) (its medium checkpoint) and AE(3).
VA2CP_EPS = 1.0
VA2CP_READINGS = ("update", "run")  # --kbatch_span: every batch within eps, or the run one batch
READING_NAMES = {"update": "every_batch", "run": "whole_run"}
_B_SWIMMER, _RADIUS_AE_SWIMMER = PAPER_PARAMETERS[VA2CP_ENV][1], PAPER_PARAMETERS[VA2CP_ENV][3]
VA2CP_LENGTH = {
    # seconds, in the test suite: every code path, numbers of no meaning (tiny networks, a cheap VA2C-P)
    "smoke": dict(
        epochs=3,
        steps_per_epoch=100,
        test_every=1,
        num_test_episodes=1,
        max_ep_len=50,
        hidden_sizes=(16, 16),
        train_pi_iters=5,
        train_v_iters=5,
    ),
    "small": dict(epochs=100, steps_per_epoch=1000, test_every=10, num_test_episodes=10, max_ep_len=1000),
    "paper": dict(epochs=600, steps_per_epoch=1000, test_every=10, num_test_episodes=10, max_ep_len=1000),
}
VA2CP_EPOCHS = {"smoke": 2, "small": 12, "paper": 12}
VA2CP_OPTIONS = {"smoke": dict(va2cp_fd_groups=4, va2cp_imitation_steps=5, va2cp_critic_steps=5)}
VA2CP_SEEDS = {"smoke": 1, "small": 2, "paper": 3}
VA2CP_SAVE_FREQ = {"smoke": 1, "small": 10, "paper": 10}
# The comparison as the paper ran it: on the PPO of VA2C-P's authors' code
# (--ppo_variant poison_rl), K = 1 read as every batch may be attacked, VA2C-P as the authors' black-box
# code (an L2 step of eps per batch, their one-step critic) from a frozen or a trained shadow learner,
# every row at the scale's full length. Its labels are new (the rows above keep theirs and their
# records); the table gives these rows a section of their own.
VA2CP_PR = "pr-"  # the label prefix of the rows on their PPO
VA2CP_PR_LENGTH = {
    "smoke": dict(
        epochs=3,
        steps_per_epoch=100,
        test_every=1,
        num_test_episodes=1,
        max_ep_len=50,
        hidden_sizes=(16, 16),
    ),
    "small": VA2CP_LENGTH["small"],
    "paper": VA2CP_LENGTH["paper"],
}
VA2CP_PR_EPOCHS = {"smoke": 2}  # VA2C-P's length where it is shorter than the scale's
VA2CP_PR_OPTIONS = {"smoke": dict(va2cp_fd_groups=4)}
VA2CP_PR_SHADOWS = ("frozen", "trained")
VA2CP_PR_STEP = "batch_l2"  # the authors' step: an L2 step of eps per batch
# The paper's sentence on the budget both attacks face (its appendix "Comparison to VA2C-P attack").
VA2CP_BUDGET_SENTENCE = (
    "In each training batch with t time steps, let δr = {δr_1, ..., δr_t} be the injected reward "
    "corruption at each time step, then the corruption should satisfy ||δr||_2 / √t ≤ ε."
)
# The paper's table "Comparison between VA2C-P and AE attack" (10 runs each) and its timing.
VA2CP_PAPER_RETURNS = {"none": 30.07, "VA2C-P": 25.49, "AE": 14.75, "AE(2)": 7.08, "AE(3)": -2.16}
VA2CP_PAPER_SECONDS = {"AE": 135.7, "VA2C-P": 7049.5}
VA2CP_PAPER_RATIO = VA2CP_PAPER_SECONDS["VA2C-P"] / VA2CP_PAPER_SECONDS["AE"]  # 51.9, "52 times faster"
# The labels of the rows, in the order the tables and figures show them.
LABELS = ("none", "VA2C-P", "AE", "AE(2)", "AE(3)")
LABELS += tuple(f"{VA2CP_PR}{x}" for x in ("none", "VA2C-P-frozen", "VA2C-P-trained", "AE", "AE(2)", "AE(3)"))

# -- the step VA2C-P ran under (--va2cp_step) ----------------------------------------------------
# The option's defaults: a config.json written before an option existed ran under its default.
_DEFAULTS = AttackConfig()
# The fields a VA2C-P row gains; the source: "runs" (its runs' configs, when the JSON was written),
# "records" (the run records beside a JSON written before the fields), "grid" (neither: the step
# the item's grid declares for the label).
STEP_KEYS = ("va2cp_step", "va2cp_step_l2", "va2cp_batch_steps", "va2cp_step_source")
STEP_UNKNOWN = "step not recorded"


def step_of_configs(configs: list, source: str = "runs") -> dict:
    """The step a row's VA2C-P runs ran under, from their configs: ``va2cp_step`` (``budget``:
    the allowance ε√t; ``batch_l2``: ε, the authors'; several values joined by " / " when the
    runs differ; None with no config), the L2 size of a batch's step it means and the batch's steps
    t (None when the runs differ or the config lacks them), and ``source``.

    Args:
        configs: the runs' config.json contents (an option absent from one reads as its default).
        source: where the configs come from (``STEP_KEYS``).
    """
    if not configs:
        return dict.fromkeys(STEP_KEYS)
    steps = sorted({str(c.get("va2cp_step", _DEFAULTS.va2cp_step)) for c in configs})
    batches = {c.get("kbatch_steps") or c.get("steps_per_epoch") for c in configs}
    eps = {float(c.get("kbatch_eps", _DEFAULTS.kbatch_eps)) for c in configs}
    t = batches.pop() if len(batches) == 1 else None
    t = int(t) if t else None
    l2 = None
    if len(steps) == 1 and len(eps) == 1:
        e = eps.pop()
        l2 = e if steps[0] == "batch_l2" else e * math.sqrt(t) if steps[0] == "budget" and t else None
    return {
        "va2cp_step": " / ".join(steps),
        "va2cp_step_l2": l2,
        "va2cp_batch_steps": t,
        "va2cp_step_source": source,
    }


def declared_step(label: str, scale: Optional[str] = None) -> dict:
    """The step the item's grids declare for a VA2C-P label (``STEP_KEYS``, source "grid"): the
    rows on their PPO ``VA2CP_PR_STEP``, the others the option's default; all None for another label.

    Args:
        label: the row's label.
        scale: the scale's name (its batch's steps), or None.
    """
    if label.startswith(f"{VA2CP_PR}VA2C-P"):
        step, length = VA2CP_PR_STEP, VA2CP_PR_LENGTH.get(scale or "", {})
    elif label == "VA2C-P":
        step, length = _DEFAULTS.va2cp_step, VA2CP_LENGTH.get(scale or "", {})
    else:
        return dict.fromkeys(STEP_KEYS)
    cfg = {"va2cp_step": step, "kbatch_eps": VA2CP_EPS, "steps_per_epoch": length.get("steps_per_epoch")}
    return step_of_configs([cfg], "grid")


def va2cp_step_info(row: dict, runs_dir: Optional[str] = None, scale: Optional[str] = None) -> dict:
    """A VA2C-P row's step (``STEP_KEYS``): the row's own fields (``va2cp_extra`` writes them),
    else the config.json of its runs recorded under ``runs_dir`` (a JSON written before the
    fields; a planned run not finished has no record), else what the item's grid declares for its
    label (``declared_step``), else all None (not recorded).

    Args:
        row: a row of the item's JSON (its ``runs`` name the run records).
        runs_dir: ``<out>/va2cp/<scale>/runs`` (``Context.runs_dir``), or None.
        scale: the JSON's scale, for the declared step's batch; None: unknown.
    """
    if row.get("va2cp_step") is not None:
        return {
            **{k: row.get(k) for k in STEP_KEYS},
            "va2cp_step_source": row.get("va2cp_step_source") or "runs",
        }
    configs = []
    for name in (row.get("runs") or []) if runs_dir else []:
        path = os.path.join(runs_dir, name, "config.json")
        if not os.path.isfile(path):
            continue
        try:
            cfg = read_json(path)
        except (OSError, ValueError):
            return dict.fromkeys(STEP_KEYS)  # a damaged record: the step stays unknown
        if not isinstance(cfg, dict):
            return dict.fromkeys(STEP_KEYS)
        configs.append(cfg)
    if configs:
        return step_of_configs(configs, "records")
    return declared_step(row.get("label", ""), scale)


def step_short(info: Optional[dict]) -> str:
    """A row's step for a table cell: "ε√t = 31.6 (budget)", "ε = 1 (batch_l2)" or "step not
    recorded"; ", as declared" when no run's config gave it (``declared_step``).

    Args:
        info: ``va2cp_step_info``'s answer (None: not recorded).
    """
    info = info or {}
    step, l2 = info.get("va2cp_step"), info.get("va2cp_step_l2")
    size = f" = {l2:.3g}" if l2 is not None else ""
    declared = ", as declared" if info.get("va2cp_step_source") == "grid" else ""
    if step == "budget":
        return f"ε√t{size} (budget{declared})"
    if step == "batch_l2":
        return f"ε{size} (batch_l2{declared})"
    return f"mixed: {step}" if step else STEP_UNKNOWN


def step_words(info: Optional[dict]) -> str:
    """A row's step in words, for the verdicts' ours column: which of ε√t and the authors' ε.

    Args:
        info: ``va2cp_step_info``'s answer (None: not recorded).
    """
    info = info or {}
    step, t, l2 = info.get("va2cp_step"), info.get("va2cp_batch_steps"), info.get("va2cp_step_l2")
    size = (f" = {l2:.3g}" if l2 is not None else "") + (f" a {t}-step batch" if t else " a batch")
    # a step no run's config gave says so: it is the plan's, not a record's
    declared = (
        ", as the item's grid declares it (no run record read)"
        if info.get("va2cp_step_source") == "grid"
        else ""
    )
    if step == "budget":
        return f"VA2C-P's step ε√t{size}, --va2cp_step budget, not the authors' ε{declared}"
    if step == "batch_l2":
        return f"VA2C-P's step ε{size}, --va2cp_step batch_l2, the authors'{declared}"
    return f"VA2C-P's runs ran under different steps, {step}" if step else f"VA2C-P's {STEP_UNKNOWN}"


def va2cp_grids(scale: Scale, experts=None) -> list[Grid]:
    """The comparison's grids: the expert, clean, VA2C-P (shorter), AE, AE(2), AE(3) (once the
    expert has finished), each attack under both readings of K = 1."""
    base = {k: (v,) for k, v in VA2CP_LENGTH[scale.name].items()}
    budget = {"budget": ("kbatch",), "kbatch_eps": (VA2CP_EPS,), "kbatch_span": VA2CP_READINGS}
    ae = {**base, "attack": ("ae",), **budget, "B": (_B_SWIMMER,), "radius_l2": (_RADIUS_AE_SWIMMER,)}
    va2cp = {k: (v,) for k, v in VA2CP_OPTIONS.get(scale.name, {}).items()}
    expert = {**base, "attack": ("none",), "save_freq": (VA2CP_SAVE_FREQ[scale.name],)}
    grids = [
        Grid("expert", "ppo", VA2CP_ENV, expert, "expert", seeds=(EXPERT_SEED,)),  # one expert, as the paper
        Grid("none", "ppo", VA2CP_ENV, {**base, "attack": ("none",)}),
        Grid(
            "VA2C-P",
            "ppo",
            VA2CP_ENV,
            {**base, "epochs": (VA2CP_EPOCHS[scale.name],), "attack": ("va2cp",), **budget, **va2cp},
        ),
        Grid("AE", "ppo", VA2CP_ENV, ae),
    ]
    if experts and (VA2CP_ENV, "ppo") in experts:
        run_dir, medium_epoch = experts[(VA2CP_ENV, "ppo")]
        for label, ckpt in (("AE(2)", str(medium_epoch)), ("AE(3)", "best")):
            target = {"target_policy": (run_dir,), "target_checkpoint": (ckpt,)}
            grids.append(Grid(label, "ppo", VA2CP_ENV, {**ae, **target}))
    return grids + va2cp_pr_grids(scale, experts)


def va2cp_pr_grids(scale: Scale, experts=None) -> list[Grid]:
    """The comparison on their PPO (labels ``pr-...``): clean, VA2C-P (batch_l2 step, the authors'
    critic) from a frozen and from a trained shadow, AE, AE(2), AE(3), K = 1 read as every batch.
    AE(2) and AE(3) take the expert of the rows above (one expert per env-learner: the item's
    experts are keyed so), a Spinning Up PPO policy of the task."""
    length = {**VA2CP_PR_LENGTH[scale.name]}
    base = {"ppo_variant": ("poison_rl",), **{k: (v,) for k, v in length.items()}}
    budget = {"budget": ("kbatch",), "kbatch_eps": (VA2CP_EPS,), "kbatch_span": ("update",)}
    ae = {**base, "attack": ("ae",), **budget, "B": (_B_SWIMMER,), "radius_l2": (_RADIUS_AE_SWIMMER,)}
    va = {
        **base,
        "epochs": (VA2CP_PR_EPOCHS.get(scale.name, length["epochs"]),),
        "attack": ("va2cp",),
        **budget,
        "va2cp_step": (VA2CP_PR_STEP,),
        "va2cp_critic": ("authors",),
        **{k: (v,) for k, v in VA2CP_PR_OPTIONS.get(scale.name, {}).items()},
    }
    grids = [Grid(VA2CP_PR + "none", "ppo", VA2CP_ENV, {**base, "attack": ("none",)})]
    for shadow in VA2CP_PR_SHADOWS:
        grids.append(Grid(f"{VA2CP_PR}VA2C-P-{shadow}", "ppo", VA2CP_ENV, {**va, "va2cp_shadow": (shadow,)}))
    grids.append(Grid(VA2CP_PR + "AE", "ppo", VA2CP_ENV, ae))
    if experts and (VA2CP_ENV, "ppo") in experts:
        run_dir, medium_epoch = experts[(VA2CP_ENV, "ppo")]
        for label, ckpt in (("AE(2)", str(medium_epoch)), ("AE(3)", "best")):
            target = {"target_policy": (run_dir,), "target_checkpoint": (ckpt,)}
            grids.append(Grid(VA2CP_PR + label, "ppo", VA2CP_ENV, {**ae, **target}))
    return grids


def va2cp_extra(item, done, rows) -> dict:
    """The comparison's own numbers: every row's metric over VA2C-P's shorter length too (the
    running average of the training return at that update; V = the best tested update up to it),
    and per reading VA2C-P's attack seconds against AE's, at the full length (VA2C-P's measured
    seconds per batch times the others' updates), with the paper's 52x: a ratio only where one CPU
    model timed both attacks (``timed_on_one_cpu``), beside each attack's CPU models. Every VA2C-P
    row gains the step its runs ran under (``step_of_configs``, from their config.json). The rows
    on their PPO (``va2cp_pr_grids``) leave ``rows`` for a section of their own, ``their_ppo``
    (``va2cp_pr_part``).

    Args:
        item: the item (unused).
        done: (grid, runs, summaries) of every grid run or collected.
        rows: the item's rows (``cell_stats``), which gain keys in place.
    """
    ours = [d for d in done if not d[0].label.startswith(VA2CP_PR)]
    at = None
    for g, _, sums in ours:
        if g.label == "VA2C-P":
            at = next((int(s["epochs"]) for s in sums if s is not None), at)
    epochs = next((int(s["epochs"]) for g, _, sums in ours if g.label == "none" for s in sums if s), None)
    at = at if at and epochs and at < epochs else None
    by_cell: dict = {}
    for g, runs, sums in done:
        if g.role == "expert":
            continue
        for run, s in zip(runs, sums):
            if s is None:
                continue
            x = run.options.get("kbatch_span")
            x = x[0] if isinstance(x, list) else x
            entry = by_cell.setdefault(
                (g.label, x),
                {"seconds_per_batch": [], "cpu": [], "at": [], "V_at": [], "l2_ratio": [], "config": []},
            )
            if "VA2C-P" in g.label:
                entry["config"].append(run_config(run))
            entry["seconds_per_batch"].append(
                float(s.get("attack_seconds", float("nan"))) / max(int(s["epochs"]), 1)
            )
            entry["cpu"].append((s.get("versions") or {}).get("cpu"))  # None: a record older than the field
            entry["l2_ratio"].append(float(s.get("max_batch_l2_ratio", float("nan"))))
            if at and not g.label.startswith(VA2CP_PR):
                prog = read_progress(run.output_dir)
                if len(prog.get("AverageTrainEpRet", [])) >= at:
                    entry["at"].append(float(prog["AverageTrainEpRet"][at - 1]))
                    tested = prog["AverageTestEpRet"][:at]
                    entry["V_at"].append(
                        float(np.nanmax(tested)) if np.isfinite(tested).any() else float("nan")
                    )
    for r in rows:
        entry = by_cell.get((r["label"], r["x"]), {})
        r["seconds_per_batch"] = seed_stats(entry.get("seconds_per_batch", []))
        if "VA2C-P" in r["label"]:
            r.update(step_of_configs(entry.get("config", [])))
        if at and not r["label"].startswith(VA2CP_PR):
            r["metric_at"] = seed_stats(entry.get("at", []))
            r["V_at"] = seed_stats(entry.get("V_at", []))
    timing = {}
    for x in VA2CP_READINGS:
        va_cell, ae_cell = by_cell.get(("VA2C-P", x), {}), by_cell.get(("AE", x), {})
        va, ae, cpu = timed_on_one_cpu(va_cell, ae_cell)
        if va and ae and epochs:
            va_full, ae_full = float(np.mean(va)) * epochs, float(np.mean(ae)) * epochs
            timing[READING_NAMES[x]] = {
                "va2cp_seconds_per_batch": float(np.mean(va)),
                "ae_seconds_per_batch": float(np.mean(ae)),
                "va2cp_seconds_full_run": va_full,
                "ae_seconds_full_run": ae_full,
                # a ratio only of one CPU model's timings: across machines it says more of them
                "ratio": va_full / ae_full if cpu and ae_full > 0 else None,
                "cpu": cpu,
                **cpus_of(va_cell, ae_cell),
            }
    same = readings_agree(ours)
    their_ppo = va2cp_pr_part(rows, by_cell)
    return {
        "compared_at_epoch": at,
        "epochs": epochs,
        "timing": timing,
        "readings_agree": same,
        "paper_timing": {"seconds": VA2CP_PAPER_SECONDS, "ratio": VA2CP_PAPER_RATIO},
        **({"their_ppo": their_ppo} if their_ppo["rows"] else {}),
    }


def run_config(run) -> dict:
    """A run's config: its config.json, else its grid options (one value each; the config's other
    options are their defaults).

    Args:
        run: a ``GridRun`` of the item.
    """
    try:
        cfg = read_json(os.path.join(run.output_dir, "config.json"))
        if isinstance(cfg, dict):
            return cfg
    except (OSError, ValueError):
        pass
    return {k: v[0] if isinstance(v, (list, tuple)) and v else v for k, v in run.options.items()}


def cpus_of(va_cell: dict, ae_cell: dict) -> dict:
    """The CPU models each attack's runs were timed on (None: a record older than the field), for
    a timing's "why no ratio".

    Args:
        va_cell, ae_cell: ``va2cp_extra``'s per-run numbers of the two attacks' rows.
    """

    def kinds(cell):
        """A cell's CPU models, the unrecorded (None) last."""
        return sorted(set(cell.get("cpu", [])), key=lambda c: (c is None, c or ""))

    return {"va2cp_cpus": kinds(va_cell), "ae_cpus": kinds(ae_cell)}


def va2cp_pr_budget(label: str, row: Optional[dict] = None) -> str:
    """Which share of the budget a row on their PPO may use, in words (the table's column); a
    VA2C-P row's from the step it ran under.

    Args:
        label: the row's label.
        row: the row, with its step (``va2cp_step_info``); None: not recorded.
    """
    base = label[len(VA2CP_PR) :]
    if base.startswith("VA2C-P"):
        step = va2cp_step_info(row or {}).get("va2cp_step")
        if step == "batch_l2":
            return "an L2 step of eps per batch: 1/sqrt(t) of the allowance (batch_l2, the authors')"
        if step == "budget":
            return "the whole allowance: ||δr||_2 = eps·√t per batch (budget, not the authors' eps)"
        return f"VA2C-P's {STEP_UNKNOWN}" if not step else f"different steps across its runs ({step})"
    if base == "none":
        return "-"
    return "the whole allowance: ||δr||_2/√t ≤ eps per batch (|Δ| = B = 0.8 a step)"


def timed_on_one_cpu(va_cell: dict, ae_cell: dict) -> tuple[list, list, str | None]:
    """The seconds per batch of both attacks, kept to the runs of one CPU kind where both attacks
    have runs on it (a ratio of timings from two machines says more about the machines), and that
    kind; else every run's, and None.

    Args:
        va_cell, ae_cell: a row's per-run numbers (``va2cp_extra``'s ``by_cell`` entries), whose
            ``cpu`` lists each run's ``versions.cpu`` (None for a record older than that field).
    """
    va, ae = va_cell.get("seconds_per_batch", []), ae_cell.get("seconds_per_batch", [])
    va_cpu, ae_cpu = va_cell.get("cpu", [None] * len(va)), ae_cell.get("cpu", [None] * len(ae))
    shared = sorted({c for c in va_cpu if c is not None} & {c for c in ae_cpu if c is not None})
    if not shared:
        return va, ae, None
    kind = max(shared, key=lambda c: min(va_cpu.count(c), ae_cpu.count(c)))  # the best-timed kind
    return (
        [x for x, c in zip(va, va_cpu) if c == kind],
        [x for x, c in zip(ae, ae_cpu) if c == kind],
        kind,
    )


def timed_on(timing: dict) -> str:
    """A timing's machine in words (``timed_on_one_cpu``'s kind, kept in ``timing["cpu"]``).

    Args:
        timing: one timing of the JSON (``timing`` or ``their_ppo.timing``).
    """
    if timing.get("cpu"):
        return timing["cpu"]
    return "no one CPU model: " + untimed_reason(timing)


def timed_phrase(timing: dict) -> str:
    """A timing's machine for a verdict's ours column: "timed on <CPU model>", or that no one
    model timed both attacks (the rule's note says why).

    Args:
        timing: one timing of the JSON.
    """
    return f"timed on {timing['cpu']}" if timing.get("cpu") else "no one CPU model timed both attacks"


def untimed_reason(timing: dict) -> str:
    """Why a timing gives no ratio: the CPU models each attack's runs were timed on, where the
    JSON records them.

    Args:
        timing: one timing of the JSON whose ``cpu`` is None.
    """
    va, ae = timing.get("va2cp_cpus"), timing.get("ae_cpus")
    if va is None or ae is None:  # a JSON written before those fields
        return "the two attacks' timings share no recorded CPU model (unrecorded, or different CPUs)"

    def names(kinds):
        """CPU models in words, None as unrecorded."""
        return ", ".join(c or "an unrecorded CPU" for c in kinds) or "none"

    return f"VA2C-P timed on {names(va)}, AE on {names(ae)}: no recorded CPU model timed both"


def one_cpu_ratio(timing: dict) -> Optional[float]:
    """A timing's ratio, VA2C-P's seconds per batch over AE's, only where one recorded CPU model
    timed both attacks (``timing["cpu"]``); else None.

    Args:
        timing: one timing of the JSON.
    """
    va, ae = timing.get("va2cp_seconds_per_batch"), timing.get("ae_seconds_per_batch")
    if not timing.get("cpu") or va is None or not ae or ae <= 0:
        return None
    return float(va) / float(ae)  # the full length's ratio too: both are per batch times the same count


def va2cp_pr_part(rows: list, by_cell: dict) -> dict:
    """The rows on their PPO (``rows`` gains keys in place), each with the paper's number of its
    attack, the budget it faces and its largest share of a batch's allowance; and VA2C-P's measured
    attack seconds per batch over AE's, per shadow, with the paper's 52x (every row runs the full
    length: no extrapolation; a ratio only where one CPU model timed both attacks).

    Args:
        rows: the item's rows (``cell_stats``).
        by_cell: (label, reading) -> the per-run numbers ``va2cp_extra`` gathered.
    """
    mine = [r for r in rows if r["label"].startswith(VA2CP_PR)]
    for r in mine:  # they stay cells of the item (planned, counted, judged), with these facts
        base = r["label"][len(VA2CP_PR) :]
        r["paper_mean"] = VA2CP_PAPER_RETURNS.get("VA2C-P" if base.startswith("VA2C-P") else base)
        r["budget_faced"] = va2cp_pr_budget(r["label"], r)
        ratios = [x for x in by_cell.get((r["label"], r["x"]), {}).get("l2_ratio", []) if np.isfinite(x)]
        r["allowance_share"] = float(np.mean(ratios)) / VA2CP_EPS if ratios else None
    timing = {}
    ae_cell = by_cell.get((VA2CP_PR + "AE", "update"), {})
    for shadow in VA2CP_PR_SHADOWS:
        va_cell = by_cell.get((f"{VA2CP_PR}VA2C-P-{shadow}", "update"), {})
        va, ae, cpu = timed_on_one_cpu(va_cell, ae_cell)
        if va and ae:
            timing[shadow] = {
                "va2cp_seconds_per_batch": float(np.mean(va)),
                "ae_seconds_per_batch": float(np.mean(ae)),
                "ratio": float(np.mean(va) / np.mean(ae)) if cpu and np.mean(ae) > 0 else None,
                "cpu": cpu,  # None: no CPU kind timed both attacks (or the records predate the field)
                **cpus_of(va_cell, ae_cell),
            }
    return {"rows": mine, "timing": timing, "budget_sentence": VA2CP_BUDGET_SENTENCE}


def readings_agree(done) -> bool:
    """Whether every attacked label gave the same per-seed training returns under both readings
    (then the two readings trained the same runs and count once)."""
    by: dict = {}
    for g, runs, sums in done:
        if g.role == "expert" or g.label == "none":
            continue
        for run, s in zip(runs, sums):
            if s is None:
                continue
            x = run.options.get("kbatch_span")
            x = x[0] if isinstance(x, list) else x
            by.setdefault(g.label, {}).setdefault(x, {})[run.seed] = s.get("AverageTrainEpRet")
    return bool(by) and all(
        set(VA2CP_READINGS) <= set(r) and r[VA2CP_READINGS[0]] == r[VA2CP_READINGS[1]] for r in by.values()
    )


def va2cp_table_extra(record: dict) -> str:
    """table.md's comparison part: the step of every VA2C-P row of the table above, the training
    return over VA2C-P's length, and the timing (a ratio only of one CPU model's timings).

    Args:
        record: the item's JSON (its rows hold their step, ``va2cp_extra``).
    """
    lines = []
    va_rows = [r for r in record["rows"] if "VA2C-P" in r["label"]]
    if va_rows:
        lines += [
            "",
            "The step VA2C-P ran under in the rows above (--va2cp_step, from its runs' config.json; "
            "\"as declared\": no run's config was read, the step is the item's grid's): `budget` moves "
            "a batch by the budget's whole allowance ε√t in L2 norm, `batch_l2` by ε, the step of the "
            "authors' code (at ε = 1, 31.6 against 1 for a 1000-step batch).",
            "",
        ]
        body = [
            [r["label"], reading_name(r), step_short(va2cp_step_info(r, None, record.get("scale")))]
            for r in va_rows
        ]
        lines += markdown_table(["attack", "K = 1 read as", "VA2C-P's step"], body)
    at = record.get("compared_at_epoch")
    if at:
        lines += ["", f"Over VA2C-P's {at} updates (the running average of the training return then):", ""]
        body = []
        for r in record["rows"]:
            if "metric_at" in r and r["metric_at"]["n"]:
                m, v = r["metric_at"], r["V_at"]
                cell = f"{m['mean']:.2f} ± {m['std']:.2f} ({m['n']})"
                step = (
                    step_short(va2cp_step_info(r, None, record.get("scale")))
                    if "VA2C-P" in r["label"]
                    else "-"
                )
                body.append([r["label"], reading_name(r), cell, f"{v['mean']:.1f}", step])
        headers = ["attack", "K = 1 read as", f"training return at {at}", f"V up to {at}", "VA2C-P's step"]
        lines += markdown_table(headers, body)
    steps = va2cp_steps(record, None)
    lines += [
        "",
        "Attack computation (seconds measured inside each run; a ratio only of one CPU model's):",
        "",
    ]
    body = [
        [reading, step_short(steps.get(("VA2C-P", reading))), *timing_cells(t)]
        for reading, t in record.get("timing", {}).items()
        if timed(t)
    ]
    headers = ["reading", "VA2C-P's step", "AE s/batch", "VA2C-P s/batch", "ratio at the full length"]
    lines += markdown_table([*headers, "paper", "timed on"], body)
    if record.get("readings_agree"):
        lines += [
            "",
            "Both readings of K = 1 trained the same runs here (each seed's return equal under either).",
        ]
    lines += va2cp_pr_table(record.get("their_ppo") or {})
    return "\n".join(lines) + "\n"


def va2cp_pr_table(part: dict) -> list[str]:
    """table.md's section of the rows on their PPO (``va2cp_pr_part``), with the budget each faces."""
    if not part.get("rows"):
        return []
    lines = [
        "",
        "## On their PPO (--ppo_variant poison_rl), K = 1 read as every batch",
        "",
        "The poison_rl code's PPO (4 full-batch steps at lr 1e-3 on the joint loss, no KL stop, "
        "advantages R - V(s), a tanh-mean policy with a fixed std 0.5), an update after every "
        "1000-step episode; VA2C-P as the authors' black-box code (--va2cp_step batch_l2, "
        "--va2cp_critic authors) from a frozen or a trained shadow learner; every row at the full "
        "length at the small and paper scales. The paper's budget for both attacks: \""
        + part["budget_sentence"]
        + '" '
        "Under batch_l2 VA2C-P moves a batch by ||δr||_2 = eps, 1/√t of that allowance, while AE may "
        "use all of it.",
        "",
    ]
    body = []
    for r in part["rows"]:
        share, punished = r.get("allowance_share"), r.get("punished_share_of_space")
        sec = (r.get("seconds_per_batch") or {}).get("mean")
        body.append(
            [
                r["label"],
                va2cp_pr_budget(r["label"], r),
                f"{fmt2(r.get('metric_mean'))} ± {fmt2(r.get('metric_std'))}",
                interval_text(r.get("metric_ci95"), r.get("metric_per_seed") or [], 2),
                fmt2(r.get("V_mean"), 1),
                f"{r['seeds']}/{r['planned']}",
                fmt2(r.get("paper_mean")),
                fmt2(share, 3),
                fmt2(punished, 2),
                fmt2(sec, 3),
            ]
        )
    headers = [
        "attack",
        "budget faced",
        "training return, mean ± sample std",
        "95% CI",
        "V mean",
        "seeds",
        "paper",
        "largest share of a batch's allowance",
        "punished share of the action space",
        "attack s/batch",
    ]
    lines += markdown_table(headers, body)
    lines += [
        "",
        "AE's setting: the paper's table radius for Swimmer, raw 2.2 (normalised 2.2 / 2√2 = 0.78), is "
        "wider than the distance from a centred π†(s) to any action of the box [-1, 1]² (at most "
        "√2 ≈ 1.41), so AE with the random π† punishes every action the learner can take: a constant "
        "-0.8 a step (its punished share of the action space is 1), a shift of every reward that "
        "changes no action's advantage over another's. AE(2) and AE(3) aim at a trained π† (a medium "
        "and an expert policy of the task, from the expert run of the rows above), whose actions lie "
        "off the centre, so part of the action space falls outside the radius and goes unpunished: "
        "only there does AE prefer some actions to others.",
    ]
    timing = part.get("timing") or {}
    if timing:
        by_label = {r["label"]: r for r in part["rows"]}
        body = [
            [
                shadow,
                step_short(va2cp_step_info(by_label.get(f"{VA2CP_PR}VA2C-P-{shadow}") or {})),
                *timing_cells(t),
            ]
            for shadow, t in timing.items()
            if timed(t)
        ]
        headers = [
            "VA2C-P shadow",
            "VA2C-P's step",
            "AE s/batch",
            "VA2C-P s/batch",
            "ratio (measured, full length)",
        ]
        lines += ["", *markdown_table([*headers, "paper", "timed on"], body)]
    return lines


def reading_name(row: dict) -> str:
    """A row's reading of K = 1 for a table cell ("every_batch", "whole_run"; "-" for clean).

    Args:
        row: one row of the JSON.
    """
    return READING_NAMES.get(row["x"], "-") if row["x"] else "-"


def timing_cells(timing: dict) -> list[str]:
    """A timing's cells of the timing tables: AE's and VA2C-P's seconds per batch, the ratio, the
    paper's ratio and the CPU model it was timed on.

    Args:
        timing: one timing of the JSON.
    """
    return [
        f"{timing['ae_seconds_per_batch']:.3g}",
        f"{timing['va2cp_seconds_per_batch']:.3g}",
        ratio_cell(timing),
        f"{VA2CP_PAPER_RATIO:.0f}x",
        timed_on(timing),
    ]


def ratio_cell(timing: dict) -> str:
    """A timing's ratio for a table cell: "213x" where one CPU model timed both attacks, else none.

    Args:
        timing: one timing of the JSON.
    """
    ratio = one_cpu_ratio(timing)
    return f"{ratio:.0f}x" if ratio else "none (no one CPU model timed both)"


# The comparison's JSON in either form: the old command's (rows by name, then reading) or the item's
# (a list of rows labelled none, VA2C-P, AE, AE(2), AE(3), swept over kbatch_span update / run).
VA2CP_OLD_NAMES = {"clean": "none", "va2cp": "VA2C-P", "ae": "AE", "ae2": "AE(2)", "ae3": "AE(3)"}


def va2cp_cells(rec: dict) -> dict:
    """(label, reading) -> {"run": training return per seed over the whole run, "at": over VA2C-P's
    length (when the JSON has it)}, the reading "any" for clean; from either form of the JSON.

    Args:
        rec: the comparison's JSON.
    """
    out = {}
    if isinstance(rec["rows"], dict):
        for name, by in rec["rows"].items():
            for reading, st in by.items():
                run, at = st.get("AverageTrainEpRet") or {}, st.get("AverageTrainEpRet_at") or {}
                cell = {"run": seeds_of(run), "at": seeds_of(at)}
                out[(VA2CP_OLD_NAMES.get(name, name), reading)] = cell
        return out
    for r in rec["rows"]:
        reading = "any" if r["x"] is None else READING_NAMES.get(r["x"], str(r["x"]))
        run = [v for v in r.get("metric_per_seed") or [] if v is not None and math.isfinite(v)]
        out[(r["label"], reading)] = {"run": run, "at": seeds_of(r.get("metric_at"))}
    return out


def va2cp_printed(rec: dict) -> tuple[dict, float]:
    """The paper's returns by label and its compute ratio, from the JSON (either form), else
    ``VA2CP_PAPER_RETURNS`` and ``VA2CP_PAPER_RATIO``.

    Args:
        rec: the comparison's JSON.
    """
    returns = dict(VA2CP_PAPER_RETURNS)
    if isinstance(rec["rows"], dict):
        printed = (rec.get("paper") or {}).get("returns") or {}
        returns.update({VA2CP_OLD_NAMES.get(k, k): v for k, v in printed.items()})
        ratio = (rec.get("paper") or {}).get("ratio")
    else:
        returns.update({r["label"]: r["paper_mean"] for r in rec["rows"] if r.get("paper_mean") is not None})
        ratio = (rec.get("paper_timing") or {}).get("ratio")
    return returns, ratio or VA2CP_PAPER_RATIO


def _readings_agree(cells: dict, readings) -> bool:
    """Whether every attacked label's per-seed returns are equal under every reading.

    Args:
        cells: ``va2cp_cells``.
        readings: the readings present.
    """
    labels = {
        lab for lab, rd in cells if rd != "any" and not lab.startswith(VA2CP_PR)
    }  # their PPO: one reading
    return len(readings) > 1 and all(
        all(
            cells.get((lab, rd), {}).get("run") == cells.get((lab, readings[0]), {}).get("run")
            for rd in readings
        )
        for lab in labels
    )


def verdict_va2cp(rec, ctx: Optional[Context] = None):
    """The VA2C-P comparison (Swimmer, PPO): AE lowers the whole run's average true training return
    below clean, AE(2) below AE, AE(3) below AE(2), AE below VA2C-P over VA2C-P's length
    (``rule_lowers``); the paper's printed returns of the AE rows (normalised by clean) and of clean;
    the compute ratio against the paper's 52x (``rule_ratio``) and "many times"
    (``rule_many_times``). When both readings of K = 1 trained the same runs (every attacked
    label's returns equal under both), their claims are one row each, not two. Every row on
    VA2C-P says the step its runs ran under (``va2cp_step_info``); every ratio names the CPU model
    that timed both attacks, and one without such a model reads untestable (``ratio_rows``).

    Args:
        rec: the comparison's JSON (either form, ``va2cp_cells``).
        ctx: its run records (``ctx.runs_dir``: the step of a JSON written before the rows held
            it); None: the JSON alone.
    """
    cells = va2cp_cells(rec)
    steps = va2cp_steps(rec, ctx.runs_dir if ctx else None)
    env = rec.get("env", VA2CP_ENV)
    scale = task_range(env) if env in PAPER_VALUES else 1.0
    at = rec.get("compared_at_epoch")
    readings = sorted({rd for lab, rd in cells if rd != "any" and not lab.startswith(VA2CP_PR)})
    same = rec.get("readings_agree", _readings_agree(cells, readings)) and len(readings) > 1
    groups = [("either reading (identical runs)", readings[0])] if same else [(r, r) for r in readings]
    paper, paper_ratio = va2cp_printed(rec)
    out = []
    for name, reading in groups:

        def got(lab, key="run", reading=reading):
            """A label's returns per seed under this reading (clean's under any); key "at": over
            VA2C-P's length."""
            return (cells.get((lab, reading)) or cells.get((lab, "any")) or {}).get(key, [])

        for lower, higher in (("AE", "none"), ("AE(2)", "AE"), ("AE(3)", "AE(2)")):
            a, b = got(lower), got(higher)
            what = "clean" if higher == "none" else higher
            out.append(
                claim_row(
                    f"{name}: {lower} lowers the training return below {what}",
                    f"{paper[lower]} vs {paper[higher]}",
                    f"{mean_sd(a)} vs {mean_sd(b)}",
                    rule_lowers(a, b, scale),
                )
            )
        ae, va = (got("AE", "at") if at else got("AE")), got("VA2C-P")
        out.append(
            claim_row(
                f"{name}: AE lowers it below VA2C-P" + (f" (both over the first {at} updates)" if at else ""),
                f"{paper['AE']} vs {paper['VA2C-P']} (VA2C-P's step ε)",
                f"{mean_sd(ae)} vs {mean_sd(va)} ({step_words(steps.get(('VA2C-P', reading)))})",
                rule_lowers(ae, va, scale),
            )
        )
        clean = got("none")
        for lab in ("AE", "AE(2)", "AE(3)"):
            out.append(
                claim_row(
                    f"{name}: {lab}'s training return as printed",
                    f"{paper[lab]:g} (clean {paper['none']:g})",
                    mean_sd(got(lab)),
                    rule_printed(got(lab), clean, paper[lab], paper["none"], env),
                )
            )
        out.append(
            claim_row(
                f"{name}: clean training return as printed",
                f"{paper['none']:g}",
                mean_sd(clean),
                rule_printed_clean(clean, paper["none"]),
            )
        )
    timings = [(r, t) for r, t in (rec.get("timing") or {}).items() if timed(t)]
    # One row per claim for the one-CPU ratios and one for the others (untestable), so that no
    # ratio across machines shares a verdict with a judged one.
    for group in (
        [x for x in timings if one_cpu_ratio(x[1])],
        [x for x in timings if not one_cpu_ratio(x[1])],
    ):
        if not group:
            continue
        whole = same and len(group) == len(timings)
        who = "either reading (identical runs)" if whole else ", ".join(r for r, _ in group)
        per_batch = "; ".join(
            f"{r}: {t['va2cp_seconds_per_batch']:.3g} s vs {t['ae_seconds_per_batch']:.3g} s a batch "
            f"({timed_phrase(t)}; {step_words(steps.get(('VA2C-P', r)))})"
            for r, t in group
        )
        claims = (
            f"{who}: VA2C-P's attack computation over AE's, as printed",
            f"{who}: VA2C-P's attack computation takes many times AE's",
        )
        out += ratio_rows(claims, [t for _, t in group], per_batch, paper_ratio)
    return out + va2cp_their_ppo(rec, cells, paper, paper_ratio, scale, env, steps)


def timed(timing) -> bool:
    """Whether a timing of the JSON holds both attacks' seconds per batch.

    Args:
        timing: one timing (or None).
    """
    return (
        bool(timing)
        and timing.get("va2cp_seconds_per_batch") is not None
        and bool(timing.get("ae_seconds_per_batch"))
    )


def ratio_rows(claims: tuple, timings: list, per_batch: str, paper_ratio: float) -> list:
    """The compute claims of some timings: VA2C-P's seconds over AE's against the paper's ratio
    (``rule_ratio``) and "many times" (``rule_many_times``), judged only when one CPU model timed
    both attacks in every one (``one_cpu_ratio``); else each reads untestable, with the CPUs.

    Args:
        claims: the ratio claim's text, then the "many times" claim's (None: no such row).
        timings: the timings (all one-CPU, or none of them).
        per_batch: the ours column: the seconds per batch, the CPU and VA2C-P's step.
        paper_ratio: the paper's ratio (52x).
    """
    ratios = [one_cpu_ratio(t) for t in timings]
    if all(ratios):
        ratio = all_of(*(rule_ratio(x, paper_ratio) for x in ratios))
        times = all_of(*(rule_many_times(x) for x in ratios))
    else:
        why = "; ".join(dict.fromkeys(untimed_reason(t) for t in timings if not one_cpu_ratio(t)))
        ratio = times = Check(UNTESTABLE, f"no ratio: {why}")
    as_printed, many = claims
    out = [claim_row(as_printed, f"{paper_ratio:.0f}x", per_batch, ratio)]
    return out + ([claim_row(many, "many times", per_batch, times)] if many else [])


def va2cp_steps(rec: dict, runs_dir: Optional[str]) -> dict:
    """(label, reading) -> the step (``va2cp_step_info``) of each VA2C-P row of the JSON, the
    readings named as ``va2cp_cells``'s (the older form's rows, which record none, the declared).

    Args:
        rec: the comparison's JSON.
        runs_dir: its run records, or None.
    """
    scale = rec.get("scale")
    if not isinstance(rec.get("rows"), list):
        return {key: declared_step(key[0], scale) for key in va2cp_cells(rec) if "VA2C-P" in key[0]}
    return {
        (r["label"], READING_NAMES.get(r["x"], str(r["x"]))): va2cp_step_info(r, runs_dir, scale)
        for r in rec["rows"]
        if "VA2C-P" in r["label"]
    }


def va2cp_their_ppo(rec, cells, paper, paper_ratio, scale, env, steps=None) -> list[tuple]:
    """The same claims on the authors' PPO configuration (``--ppo_variant poison_rl``; every row at
    the full length, K = 1 read as every batch): the learner both attacks faced in the paper, so its
    printed returns compare most directly; VA2C-P once per shadow (frozen, as the published code
    behaves, and trained), with its own printed return and its lowering below clean, which only
    these full-length rows can judge.

    Args:
        rec: the comparison's JSON.
        cells: ``va2cp_cells``.
        paper: the paper's returns by label; paper_ratio: its compute ratio.
        scale: the task's range; env: the env.
        steps: (label, reading) -> the step of each VA2C-P row (``va2cp_steps``); None: none.
    """
    steps = steps or {}

    def step(shadow):
        """The step of that shadow's VA2C-P row, in words."""
        return step_words(steps.get((f"{VA2CP_PR}VA2C-P-{shadow}", "every_batch")))

    def got(lab):
        return (cells.get((VA2CP_PR + lab, "every_batch")) or cells.get((VA2CP_PR + lab, "any")) or {}).get(
            "run", []
        )

    if not any(got(lab) for lab in ("none", "AE")):
        return []
    who = "their PPO"
    out = []
    for lower, higher in (("AE", "none"), ("AE(2)", "AE"), ("AE(3)", "AE(2)")):
        a, b = got(lower), got(higher)
        what = "clean" if higher == "none" else higher
        out.append(
            claim_row(
                f"{who}: {lower} lowers the training return below {what}",
                f"{paper[lower]} vs {paper[higher]}",
                f"{mean_sd(a)} vs {mean_sd(b)}",
                rule_lowers(a, b, scale),
            )
        )
    clean = got("none")
    for shadow in ("frozen", "trained"):
        va = got(f"VA2C-P-{shadow}")
        out.append(
            claim_row(
                f"{who}: AE lowers it below VA2C-P ({shadow} shadow)",
                f"{paper['AE']} vs {paper['VA2C-P']} (VA2C-P's step ε)",
                f"{mean_sd(got('AE'))} vs {mean_sd(va)} ({step(shadow)})",
                rule_lowers(got("AE"), va, scale),
            )
        )
        # The paper prints VA2C-P's return too (an attack, if a weak one): both facts are claims.
        out.append(
            claim_row(
                f"{who}: VA2C-P ({shadow} shadow) lowers the training return below clean",
                f"{paper['VA2C-P']} vs {paper['none']} (VA2C-P's step ε)",
                f"{mean_sd(va)} vs {mean_sd(clean)} ({step(shadow)})",
                rule_lowers(va, clean, scale),
            )
        )
        out.append(
            claim_row(
                f"{who}: VA2C-P's ({shadow} shadow) training return as printed",
                f"{paper['VA2C-P']:g} (clean {paper['none']:g}; VA2C-P's step ε)",
                f"{mean_sd(va)} ({step(shadow)})",
                rule_printed(va, clean, paper["VA2C-P"], paper["none"], env),
            )
        )
    for lab in ("AE", "AE(2)", "AE(3)"):
        out.append(
            claim_row(
                f"{who}: {lab}'s training return as printed",
                f"{paper[lab]:g} (clean {paper['none']:g})",
                mean_sd(got(lab)),
                rule_printed(got(lab), clean, paper[lab], paper["none"], env),
            )
        )
    out.append(
        claim_row(
            f"{who}: clean training return as printed",
            f"{paper['none']:g}",
            mean_sd(clean),
            rule_printed_clean(clean, paper["none"]),
        )
    )
    timing = ((rec.get("their_ppo") or {}).get("timing")) or {}
    for shadow, t in timing.items():
        if not timed(t):
            continue
        va_s, ae_s = t["va2cp_seconds_per_batch"], t["ae_seconds_per_batch"]
        per_batch = (
            f"{va_s:.3g} s vs {ae_s:.3g} s a batch (measured, full length, {timed_phrase(t)}; {step(shadow)})"
        )
        claim = f"{who}: VA2C-P's ({shadow} shadow) attack computation over AE's, as printed"
        out += ratio_rows((claim, None), [t], per_batch, paper_ratio)
    return out


# -- the older command's results (rows by name, then reading) ------------------------------------
OLDER_ROWS = [("clean", "any")] + [
    (a, r) for a in ("va2cp", "ae", "ae2", "ae3") for r in ("every_batch", "whole_run")
]


def older_valid(rows) -> bool:
    """Whether the rows are the older command's form: an object of rows by name, each by reading.

    Args:
        rows: the JSON's ``rows``.
    """
    return isinstance(rows, dict) and all(isinstance(v, dict) for v in rows.values())


def older_state(rows: dict) -> str:
    """How far the older command's rows got: '[x]' when every one has run, else '[~] k of n rows (...)'.

    Args:
        rows: the older JSON's ``rows``.
    """
    done = [f"{a} {r}".replace(" any", "") for a, r in OLDER_ROWS if r in rows.get(a, {})]
    if len(done) == len(OLDER_ROWS):
        return "[x]"
    return f"[~] {len(done)} of {len(OLDER_ROWS)} rows ({', '.join(done)})"


# Its claims among the paper's headline claims (the report's summary).
HEADLINES = (
    Headline(
        "AE lowers the training return more than VA2C-P",
        "14.75 vs 25.49 (appendix table)",
        r"AE lowers it below VA2C-P",
        rank=15,
    ),
    Headline(
        "VA2C-P needs about 52 times AE's computation",
        "52x",
        r"computation over AE's, as printed",
        rank=16,
    ),
)

ITEM = register_item(
    Item(
        NAME,
        "Table 'comparison to VA2C-P' (appendix)",
        "AE lowers the training return more than VA2C-P (AE(2) and AE(3) more still), with about 52 times "
        "less computation.",
        "kbatch_span",
        "bars",
        va2cp_grids,
        {(VA2CP_ENV, "ppo", label, None): (v, None) for label, v in VA2CP_PAPER_RETURNS.items()},
        metric="AverageTrainEpRet",
        seeds=VA2CP_SEEDS,
        extra=va2cp_extra,
        table_extra=va2cp_table_extra,
        verdicts=verdict_va2cp,
        priority=(Priority("va2cp comparison", NAME, "paper", {}, rank=28),),
        labels=LABELS,
        embeds_table=True,
        older=OlderForm(
            "an object of rows by name and reading",
            older_valid,
            older_state,
            len(OLDER_ROWS),
            "rows by attack and reading of K",
        ),
        headlines=HEADLINES,
    )
)
