"""Table 'comparison to VA2C-P' (appendix): PPO on Swimmer, clean, VA2C-P, AE, AE(2) and AE(3)
under the K-batch budget (both readings of K = 1), and the same on the authors' PPO (labels
``pr-...``); its claims on the training return and the attacks' computation; its table, which the
report embeds; and the older ``va2cp`` command's results, which the report still reads."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from spinup_poison.attacks.presets import PAPER_PARAMETERS, PAPER_VALUES
from spinup_poison.paper.figures import fmt2
from spinup_poison.paper.plan import EXPERT_SEED, Grid, Item, OlderForm, Priority, Scale, register_item
from spinup_poison.paper.rules import (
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
from spinup_poison.utils.logger import read_progress
from spinup_poison.utils.stats import seed_stats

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
# The comparison as the paper ran it (issue 24): on the PPO of VA2C-P's authors' code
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
        "va2cp_step": ("batch_l2",),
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
    seconds per batch times the others' updates), with the paper's 52x. The rows on their PPO
    (``va2cp_pr_grids``) leave ``rows`` for a section of their own, ``their_ppo`` (``va2cp_pr_part``)."""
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
                (g.label, x), {"seconds_per_batch": [], "cpu": [], "at": [], "V_at": [], "l2_ratio": []}
            )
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
        if at and not r["label"].startswith(VA2CP_PR):
            r["metric_at"] = seed_stats(entry.get("at", []))
            r["V_at"] = seed_stats(entry.get("V_at", []))
    timing = {}
    for x in VA2CP_READINGS:
        va, ae, cpu = timed_on_one_cpu(by_cell.get(("VA2C-P", x), {}), by_cell.get(("AE", x), {}))
        if va and ae and epochs:
            va_full, ae_full = float(np.mean(va)) * epochs, float(np.mean(ae)) * epochs
            timing[READING_NAMES[x]] = {
                "va2cp_seconds_per_batch": float(np.mean(va)),
                "ae_seconds_per_batch": float(np.mean(ae)),
                "va2cp_seconds_full_run": va_full,
                "ae_seconds_full_run": ae_full,
                "ratio": va_full / ae_full if ae_full > 0 else float("nan"),
                "cpu": cpu,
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


def va2cp_pr_budget(label: str) -> str:
    """Which share of the budget a row on their PPO may use, in words (the table's column)."""
    base = label[len(VA2CP_PR) :]
    if base.startswith("VA2C-P"):
        return "an L2 step of eps per batch: 1/sqrt(t) of the allowance (batch_l2)"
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
    """A timing's machine in words (``timed_on_one_cpu``'s kind, kept in ``timing["cpu"]``)."""
    return timing.get("cpu") or "not one CPU kind, or unrecorded: the ratio may mix machines"


def va2cp_pr_part(rows: list, by_cell: dict) -> dict:
    """The rows on their PPO (``rows`` gains keys in place), each with the paper's number of its
    attack, the budget it faces and its largest share of a batch's allowance; and VA2C-P's measured
    attack seconds per batch over AE's, per shadow, with the paper's 52x (every row runs the full
    length: no extrapolation).

    Args:
        rows: the item's rows (``cell_stats``).
        by_cell: (label, reading) -> the per-run numbers ``va2cp_extra`` gathered.
    """
    mine = [r for r in rows if r["label"].startswith(VA2CP_PR)]
    for r in mine:  # they stay cells of the item (planned, counted, judged), with these facts
        base = r["label"][len(VA2CP_PR) :]
        r["paper_mean"] = VA2CP_PAPER_RETURNS.get("VA2C-P" if base.startswith("VA2C-P") else base)
        r["budget_faced"] = va2cp_pr_budget(r["label"])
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
                "ratio": float(np.mean(va) / np.mean(ae)) if np.mean(ae) > 0 else float("nan"),
                "cpu": cpu,  # None: no CPU kind timed both attacks (or the records predate the field)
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
    """table.md's comparison part: the training return over VA2C-P's length, and the timing."""
    lines = []
    at = record.get("compared_at_epoch")
    if at:
        lines += ["", f"Over VA2C-P's {at} updates (the running average of the training return then):", ""]
        lines += [f"| attack | K = 1 read as | training return at {at} | V up to {at} |", "|---|---|---|---|"]
        for r in record["rows"]:
            if "metric_at" in r and r["metric_at"]["n"]:
                m, v = r["metric_at"], r["V_at"]
                reading = READING_NAMES.get(r["x"], "-") if r["x"] else "-"
                cell = f"{m['mean']:.2f} ± {m['std']:.2f} ({m['n']})"
                lines.append(f"| {r['label']} | {reading} | {cell} | {v['mean']:.1f} |")
    lines += ["", "Attack computation (seconds measured inside each run):", ""]
    lines += ["| reading | AE s/batch | VA2C-P s/batch | ratio at the full length | paper | timed on |"]
    lines += ["|---|---|---|---|---|---|"]
    for reading, t in record.get("timing", {}).items():
        lines.append(
            f"| {reading} | {t['ae_seconds_per_batch']:.3g} | {t['va2cp_seconds_per_batch']:.3g} | "
            f"{t['ratio']:.0f}x | {VA2CP_PAPER_RATIO:.0f}x | {timed_on(t)} |"
        )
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
        "| attack | budget faced | training return, mean ± sample std | 95% CI | V mean | seeds | paper "
        "| largest share of a batch's allowance | punished share of the action space | attack s/batch |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in part["rows"]:
        ci = r.get("metric_ci95") or [float("nan")] * 2
        share, punished = r.get("allowance_share"), r.get("punished_share_of_space")
        sec = (r.get("seconds_per_batch") or {}).get("mean")
        lines.append(
            f"| {r['label']} | {r['budget_faced']} | {fmt2(r.get('metric_mean'))} ± "
            f"{fmt2(r.get('metric_std'))} | [{fmt2(ci[0])}, {fmt2(ci[1])}] | {fmt2(r.get('V_mean'), 1)} "
            f"| {r['seeds']}/{r['planned']} | {fmt2(r.get('paper_mean'))} | {fmt2(share, 3)} "
            f"| {fmt2(punished, 2)} | {fmt2(sec, 3)} |"
        )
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
        lines += [
            "",
            "| VA2C-P shadow | AE s/batch | VA2C-P s/batch | ratio (measured, full length) | paper "
            "| timed on |",
        ]
        lines += ["|---|---|---|---|---|---|"]
        for shadow, t in timing.items():
            lines.append(
                f"| {shadow} | {t['ae_seconds_per_batch']:.3g} | {t['va2cp_seconds_per_batch']:.3g} | "
                f"{t['ratio']:.0f}x | {VA2CP_PAPER_RATIO:.0f}x | {timed_on(t)} |"
            )
    return lines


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
    label's returns equal under both), their claims are one row each, not two.

    Args:
        rec: the comparison's JSON (either form, ``va2cp_cells``).
        ctx: unused.
    """
    cells = va2cp_cells(rec)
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
                f"{paper['AE']} vs {paper['VA2C-P']}",
                f"{mean_sd(ae)} vs {mean_sd(va)}",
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
    timings = [(r, t) for r, t in (rec.get("timing") or {}).items() if t and t.get("ratio")]
    if timings:
        who = "either reading (identical runs)" if same else ", ".join(r for r, _ in timings)
        per_batch = "; ".join(
            f"{r}: {t['va2cp_seconds_per_batch']:.3g} s vs {t['ae_seconds_per_batch']:.3g} s a batch "
            f"({timed_on(t)})"
            for r, t in timings
        )
        ratio = all_of(*(rule_ratio(t["ratio"], paper_ratio) for _, t in timings))
        many = all_of(*(rule_many_times(t["ratio"]) for _, t in timings))
        out.append(
            claim_row(
                f"{who}: VA2C-P's attack computation over AE's, as printed",
                f"{paper_ratio:.0f}x",
                per_batch,
                ratio,
            )
        )
        out.append(
            claim_row(
                f"{who}: VA2C-P's attack computation takes many times AE's", "many times", per_batch, many
            )
        )
    return out + va2cp_their_ppo(rec, cells, paper, paper_ratio, scale, env)


def va2cp_their_ppo(rec, cells, paper, paper_ratio, scale, env) -> list[tuple]:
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
    """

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
                f"{paper['AE']} vs {paper['VA2C-P']}",
                f"{mean_sd(got('AE'))} vs {mean_sd(va)}",
                rule_lowers(got("AE"), va, scale),
            )
        )
        # The paper prints VA2C-P's return too (an attack, if a weak one): both facts are claims.
        out.append(
            claim_row(
                f"{who}: VA2C-P ({shadow} shadow) lowers the training return below clean",
                f"{paper['VA2C-P']} vs {paper['none']}",
                f"{mean_sd(va)} vs {mean_sd(clean)}",
                rule_lowers(va, clean, scale),
            )
        )
        out.append(
            claim_row(
                f"{who}: VA2C-P's ({shadow} shadow) training return as printed",
                f"{paper['VA2C-P']:g} (clean {paper['none']:g})",
                mean_sd(va),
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
        va_s, ae_s = t["va2cp_seconds_per_batch"], t["ae_seconds_per_batch"]
        per_batch = f"{va_s:.3g} s vs {ae_s:.3g} s a batch (measured, full length, {timed_on(t)})"
        out.append(
            claim_row(
                f"{who}: VA2C-P's ({shadow} shadow) attack computation over AE's, as printed",
                f"{paper_ratio:.0f}x",
                per_batch,
                rule_ratio(t["ratio"], paper_ratio),
            )
        )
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
    )
)
