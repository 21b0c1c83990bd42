"""The VA2C-P comparison's report rows and tables: every VA2C-P row says the step it ran under
(ε√t or the authors' ε, from the row, its run records or the item's grid), and a compute ratio is
judged only where one CPU model timed both attacks (else untestable)."""

import json

import pytest
from md_tables import table_rows  # tests/md_tables.py: a table's cells, whatever its padding

from spinup_poison.experiments.grid import GridRun
from spinup_poison.paper.items.va2cp import (
    STEP_UNKNOWN,
    va2cp_extra,
    va2cp_step_info,
    va2cp_table_extra,
    verdict_va2cp,
)
from spinup_poison.paper.plan import Grid
from spinup_poison.paper.rules import NOT, REPRODUCED, UNTESTABLE, Context

BUDGET = {"va2cp_step": "budget", "va2cp_step_l2": 1000**0.5, "va2cp_batch_steps": 1000}
AUTHORS = {"va2cp_step": "batch_l2", "va2cp_step_l2": 1.0, "va2cp_batch_steps": 1000}
STEPS = ("attack", "K = 1 read as", "VA2C-P's step")  # the headers of the tables of va2cp_table_extra
AT_12 = ("attack", "K = 1 read as", "training return at 12", "V up to 12", "VA2C-P's step")
TIMING = (
    "reading",
    "VA2C-P's step",
    "AE s/batch",
    "VA2C-P s/batch",
    "ratio at the full length",
    "paper",
    "timed on",
)
PR_TIMING = (
    "VA2C-P shadow",
    "VA2C-P's step",
    "AE s/batch",
    "VA2C-P s/batch",
    "ratio (measured, full length)",
    "paper",
    "timed on",
)
PR_ROWS = (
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
)


def _rec(step=None, pr_step=None, timing=None, pr_timing=None, runs=()):
    """A comparison's JSON (list form): clean, VA2C-P, AE, and the rows on their PPO; the VA2C-P
    rows hold ``step`` / ``pr_step`` (None: a JSON written before the fields)."""

    def row(label, x, v, extra=None):
        return {"label": label, "x": x, "metric_per_seed": v, "runs": list(runs), **(extra or {})}

    rows = [
        row("none", None, [40, 41, 42]),
        row("VA2C-P", "update", [30, 31, 32], step),
        row("AE", "update", [10, 11, 12]),
        row("pr-none", None, [30, 31, 29]),
        row("pr-VA2C-P-frozen", "update", [25, 26, 24], pr_step),
        row("pr-VA2C-P-trained", "update", [24, 25, 26], pr_step),
        row("pr-AE", "update", [12, 13, 14]),
    ]
    return {
        "rows": rows,
        "env": "Swimmer-v5",
        "scale": "paper",
        "timing": timing or {},
        "their_ppo": {"timing": pr_timing or {}},
    }


def _ours(rows, claim):
    """The ours column of the row whose claim is ``claim``."""
    found = [ours for c, _, ours, _ in rows if c == claim]
    assert len(found) == 1, (claim, [c for c, *_ in rows])
    return found[0]


def _timing(va, ae, cpu, **more):
    return {"va2cp_seconds_per_batch": va, "ae_seconds_per_batch": ae, "ratio": va / ae, "cpu": cpu, **more}


def test_every_va2cp_row_states_the_step_it_ran_under():
    t = {"every_batch": _timing(6.0, 0.1, "Intel Xeon")}
    rows = verdict_va2cp(
        _rec(BUDGET, AUTHORS, timing=t, pr_timing={"frozen": _timing(6.0, 0.1, "Intel Xeon")})
    )
    below = _ours(rows, "every_batch: AE lowers it below VA2C-P")
    assert "VA2C-P's step ε√t = 31.6 a 1000-step batch, --va2cp_step budget, not the authors' ε" in below
    compute = _ours(rows, "every_batch: VA2C-P's attack computation over AE's, as printed")
    assert "ε√t = 31.6" in compute and "timed on Intel Xeon" in compute
    for claim in (
        "their PPO: AE lowers it below VA2C-P (frozen shadow)",
        "their PPO: VA2C-P (trained shadow) lowers the training return below clean",
        "their PPO: VA2C-P's (frozen shadow) training return as printed",
        "their PPO: VA2C-P's (frozen shadow) attack computation over AE's, as printed",
    ):
        ours = _ours(rows, claim)
        assert "VA2C-P's step ε = 1 a 1000-step batch, --va2cp_step batch_l2, the authors'" in ours, claim
        assert "ε√t" not in ours and "declares" not in ours
    # the other way round: the steps follow the rows' records, not their labels
    swapped = verdict_va2cp(_rec(AUTHORS, BUDGET))
    assert "VA2C-P's step ε = 1" in _ours(swapped, "every_batch: AE lowers it below VA2C-P")
    assert "ε√t = 31.6" in _ours(swapped, "their PPO: AE lowers it below VA2C-P (frozen shadow)")
    # runs of one row under both steps
    mixed = verdict_va2cp(_rec({"va2cp_step": "batch_l2 / budget"}, AUTHORS))
    assert "different steps, batch_l2 / budget" in _ours(mixed, "every_batch: AE lowers it below VA2C-P")


def test_a_json_without_the_step_reads_its_run_records_else_the_grid(tmp_path):
    # config.json of the rows' runs: one written before --va2cp_step (its default, budget), one after
    (tmp_path / "va_s0").mkdir()
    (tmp_path / "va_s0" / "config.json").write_text(json.dumps({"steps_per_epoch": 100, "kbatch_eps": 1.0}))
    rec = _rec(runs=["va_s0", "va_s1"])  # s1 planned, never finished: no record
    rows = verdict_va2cp(rec, Context(runs_dir=str(tmp_path)))
    assert "VA2C-P's step ε√t = 10 a 100-step batch, --va2cp_step budget" in _ours(
        rows, "every_batch: AE lowers it below VA2C-P"
    )
    cfg = {"steps_per_epoch": 100, "kbatch_eps": 1.0, "va2cp_step": "batch_l2"}
    (tmp_path / "va_s0" / "config.json").write_text(json.dumps(cfg))
    rows = verdict_va2cp(rec, Context(runs_dir=str(tmp_path)))
    assert "VA2C-P's step ε = 1 a 100-step batch, --va2cp_step batch_l2" in _ours(
        rows, "every_batch: AE lowers it below VA2C-P"
    )
    # no records (the report's embedded section passes no context): the item's grid, said so
    rows = verdict_va2cp(rec)
    below = _ours(rows, "every_batch: AE lowers it below VA2C-P")
    assert "ε√t = 31.6 a 1000-step batch" in below and "as the item's grid declares it" in below
    assert "ε = 1 a 1000-step batch, --va2cp_step batch_l2, the authors', as the item's grid" in _ours(
        rows, "their PPO: AE lowers it below VA2C-P (frozen shadow)"
    )
    # neither a record nor a label the grid knows: not recorded
    assert va2cp_step_info({"label": "VA2C-P-other", "runs": ["va_s9"]}, str(tmp_path))["va2cp_step"] is None
    damaged = tmp_path / "va_s9"
    damaged.mkdir()
    (damaged / "config.json").write_text("{")
    assert va2cp_step_info({"label": "VA2C-P", "runs": ["va_s9"]}, str(tmp_path))["va2cp_step"] is None
    table = va2cp_table_extra({"rows": [{"label": "VA2C-P-other", "x": "update"}], "timing": {}})
    assert table_rows(table, STEPS) == [["VA2C-P-other", "every_batch", STEP_UNKNOWN]]


def test_the_tables_state_the_step_and_give_a_ratio_only_of_one_cpu():
    t = {
        "every_batch": _timing(6.0, 0.1, "Intel Xeon"),
        "whole_run": _timing(6.0, 0.1, None, va2cp_cpus=["AMD EPYC"], ae_cpus=["Intel Xeon"]),
    }
    rec = _rec(BUDGET, AUTHORS, timing=t)
    rec["rows"][1]["metric_at"] = {"n": 3, "mean": 1.0, "std": 0.5}
    rec["rows"][1]["V_at"] = {"mean": 2.0}
    rec["compared_at_epoch"] = 12
    rec["their_ppo"] = {
        "rows": [r for r in rec["rows"] if r["label"].startswith("pr-")],
        "budget_sentence": "",
        "timing": {"frozen": _timing(7.0, 0.035, "Intel Xeon")},
    }
    for r in rec["their_ppo"]["rows"]:
        r.update(seeds=3, planned=3)
    by = {r["label"]: r for r in rec["their_ppo"]["rows"]}
    by["pr-VA2C-P-frozen"]["metric_ci95"] = [22.5, 27.5]
    by["pr-VA2C-P-trained"].update(metric_per_seed=[24], metric_ci95=[24, 24], seeds=1)
    table = va2cp_table_extra(rec)
    assert ["VA2C-P", "every_batch", "ε√t = 31.6 (budget)"] in table_rows(table, STEPS)
    assert ["pr-VA2C-P-frozen", "every_batch", "ε = 1 (batch_l2)"] in table_rows(table, STEPS)
    assert table_rows(table, AT_12) == [
        ["VA2C-P", "every_batch", "1.00 ± 0.50 (3)", "2.0", "ε√t = 31.6 (budget)"]
    ]
    timing = {row[0]: row for row in table_rows(table, TIMING)}
    assert timing["every_batch"] == [
        "every_batch",
        "ε√t = 31.6 (budget)",
        "0.1",
        "6",
        "60x",
        "52x",
        "Intel Xeon",
    ]
    assert timing["whole_run"][4] == "none (no one CPU model timed both)"
    assert "VA2C-P timed on AMD EPYC, AE on Intel Xeon" in timing["whole_run"][6]
    assert table_rows(table, PR_TIMING) == [
        ["frozen", "ε = 1 (batch_l2)", "0.035", "7", "200x", "52x", "Intel Xeon"]
    ]
    frozen = next(row for row in table_rows(table, PR_ROWS) if row[0] == "pr-VA2C-P-frozen")
    assert frozen[1] == "an L2 step of eps per batch: 1/sqrt(t) of the allowance (batch_l2, the authors')"
    # the 95% interval in words where one seed gives none, never a zero-width "[x, x]"
    assert frozen[3] == "[22.50, 27.50]"
    trained = next(row for row in table_rows(table, PR_ROWS) if row[0] == "pr-VA2C-P-trained")
    assert trained[3:6] == ["one seed: no interval", "-", "1/3"]


def test_a_ratio_is_judged_only_when_one_cpu_model_timed_both_attacks():
    near = {"every_batch": _timing(5.2, 0.1, "Intel Xeon")}  # 52x
    far = {"every_batch": _timing(50.0, 0.1, "Intel Xeon")}  # 500x: 9.6 times the paper's
    two = {"every_batch": _timing(5.2, 0.1, None, va2cp_cpus=["AMD EPYC"], ae_cpus=["Intel Xeon"])}
    unrecorded = {"every_batch": {**_timing(5.2, 0.1, None), "va2cp_cpus": [None], "ae_cpus": [None]}}
    old = {"every_batch": {"ratio": 52.0, "va2cp_seconds_per_batch": 5.2, "ae_seconds_per_batch": 0.1}}
    claim = "every_batch: VA2C-P's attack computation over AE's, as printed"
    many = "every_batch: VA2C-P's attack computation takes many times AE's"

    def got(timing):
        return {c: (ours, v) for c, _, ours, v in verdict_va2cp(_rec(BUDGET, AUTHORS, timing=timing))}

    assert got(near)[claim][1] == REPRODUCED and got(near)[many][1] == REPRODUCED
    ours, verdict = got(far)[claim]
    assert verdict == NOT and "timed on Intel Xeon" in ours and "9.6 times above the paper's" in ours
    for timing, why in (
        (two, "VA2C-P timed on AMD EPYC, AE on Intel Xeon"),
        (unrecorded, "VA2C-P timed on an unrecorded CPU, AE on an unrecorded CPU"),
        (old, "the two attacks' timings share no recorded CPU model"),  # a JSON written before the CPU lists
    ):
        for c in (claim, many):
            ours, verdict = got(timing)[c]
            assert verdict == UNTESTABLE and "no ratio: " + why in ours, (c, ours)
            assert "times above" not in ours  # no ratio computed across machines
    # one reading on one CPU, the other not: each its own row, the judged one's verdict kept
    both = {**far, "whole_run": two["every_batch"]}
    rows = got(both)
    assert rows[claim][1] == NOT and rows["whole_run: VA2C-P's attack computation over AE's, as printed"][
        1
    ] == (UNTESTABLE)

    # their PPO's ratio per shadow, the same rule
    def pr(t):
        return {c: v for c, _, _, v in verdict_va2cp(_rec(BUDGET, AUTHORS, pr_timing={"frozen": t}))}

    pr_claim = "their PPO: VA2C-P's (frozen shadow) attack computation over AE's, as printed"
    assert pr(_timing(21.3, 0.1, "Intel Xeon"))[pr_claim] == NOT  # 213x: 4.1 times the paper's
    assert (
        pr(_timing(21.3, 0.1, None, va2cp_cpus=["Intel Xeon"], ae_cpus=["AMD EPYC"]))[pr_claim] == UNTESTABLE
    )


def test_the_rows_gain_the_step_and_the_cpus_when_collected(tmp_path):
    def cell(label, x, step, cpus, seconds):
        runs, sums = [], []
        for seed, cpu in enumerate(cpus):
            out = tmp_path / f"{label}_{x}_s{seed}"
            out.mkdir()
            cfg = {"steps_per_epoch": 1000, "kbatch_eps": 1.0, **({"va2cp_step": step} if step else {})}
            (out / "config.json").write_text(json.dumps(cfg))
            runs.append(GridRun("", seed, {"kbatch_span": [x]}, str(out)))
            sums.append(
                {
                    "epochs": 10,
                    "attack_seconds": seconds * 10,
                    "AverageTrainEpRet": 1.0,
                    "versions": {"cpu": cpu},
                }
            )
        return Grid(label, "ppo", "Swimmer-v5", {}), runs, sums

    done = [
        cell("none", None, None, ["Intel Xeon"], 0.0),
        cell("VA2C-P", "update", None, ["Intel Xeon", "Intel Xeon"], 6.0),  # before --va2cp_step
        cell("AE", "update", None, ["Intel Xeon", "AMD EPYC"], 0.1),
        cell("VA2C-P", "run", "budget", ["AMD EPYC"], 6.0),
        cell("AE", "run", None, [None], 0.1),  # a record older than versions.cpu
        cell("pr-VA2C-P-frozen", "update", "batch_l2", ["Intel Xeon"], 7.0),
        cell("pr-AE", "update", None, ["Intel Xeon"], 0.035),
    ]
    rows = [{"label": g.label, "x": runs[0].options["kbatch_span"][0]} for g, runs, _ in done]
    extra = va2cp_extra(None, done, rows)
    by = {(r["label"], r["x"]): r for r in rows}
    assert by[("VA2C-P", "update")]["va2cp_step"] == "budget"  # the option's default
    assert by[("VA2C-P", "update")]["va2cp_step_l2"] == pytest.approx(1000**0.5)
    assert by[("pr-VA2C-P-frozen", "update")]["va2cp_step"] == "batch_l2"
    assert "va2cp_step" not in by[("AE", "update")]
    one, mixed = extra["timing"]["every_batch"], extra["timing"]["whole_run"]
    assert one["cpu"] == "Intel Xeon" and one["ratio"] == pytest.approx(60.0)
    assert mixed["cpu"] is None and mixed["ratio"] is None
    assert mixed["va2cp_cpus"] == ["AMD EPYC"] and mixed["ae_cpus"] == [None]
    assert extra["their_ppo"]["timing"]["frozen"]["ratio"] == pytest.approx(200.0)
    rec = {"rows": rows, "env": "Swimmer-v5", "scale": "paper", **extra}
    rows_out = {c: (o, v) for c, _, o, v in verdict_va2cp(rec)}
    ours, verdict = rows_out["whole_run: VA2C-P's attack computation over AE's, as printed"]
    assert verdict == UNTESTABLE and "AE on an unrecorded CPU" in ours
