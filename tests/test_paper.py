"""``python -m spinup_poison.run paper``: every item at smoke scale, the listing, the report, errors."""

import glob
import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from md_tables import table_rows  # tests/md_tables.py: a table's cells, whatever its padding

from spinup_poison.paper.items.defences import DEFENCE_HOPPER_SEEDS
from spinup_poison.paper.items.E import verdict_e
from spinup_poison.paper.items.theory import verdict_theory
from spinup_poison.paper.items.va2cp import verdict_va2cp
from spinup_poison.paper.items.whole import check_lines, verdict_whole
from spinup_poison.paper.plan import ITEMS, LARGEST_PACK, SCALE_OF, even_pack
from spinup_poison.paper.report import priority_list, write_report
from spinup_poison.paper.rules import rule_lowers
from spinup_poison.paper.runner import grid_runs, item_scale, select
from spinup_poison.run import main
from spinup_poison.utils.stats import bootstrap_ci, seed_stats
from spinup_poison.utils.tables import markdown_table

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize("name", sorted(ITEMS))
def test_every_item_runs_at_smoke_scale(name, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["paper", name, "--scale", "smoke", "--data_dir", str(tmp_path / "data"), "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    d = out / name / "smoke"
    rec = json.loads((d / f"{name}.json").read_text())
    assert rec["rows"], "no cells"
    assert all(r["seeds"] == r["planned"] == 1 for r in rec["rows"])  # every planned run finished
    assert all(np.isfinite(r["V_mean"]) for r in rec["rows"])
    for ext in ("png", "pdf"):
        assert (d / f"{name}.{ext}").stat().st_size > 1000
    table = (d / "table.md").read_text()
    cells = table.split("\n\n")[2]  # the title, the claim, then the cells' table (an item may add more)
    assert cells.count("\n| ") == len(rec["rows"])  # a header, its rule, and one line per cell
    copied = os.listdir(d / "runs")
    assert copied and not glob.glob(str(d / "runs" / "**" / "*.pt"), recursive=True)
    assert all((d / "runs" / r / "summary.json").is_file() for r in copied)
    if name == "target":  # the expert's medium and best checkpoints became AE(2) and AE(3)
        assert {r["label"] for r in rec["rows"]} == {"AE", "AE(2)", "AE(3)"}
    if name == "lemma":
        assert rec["wanted_share"] and all(0 <= v <= 1 for _, ys in rec["wanted_share"].values() for v in ys)
    report = tmp_path / "R.md"
    write_report(str(out), str(report), include_smoke=True)
    if ITEMS.get(name).beyond_paper:  # a study of ours: its own table, no claims in the reproduction report
        assert f"## {name}:" not in report.read_text()
        assert "## Attacks against defences" in table
        rows = {(r["env"], r["algo"], r["label"]): r for r in rec["rows"]}
        # CartPole's declared range is one value: clip changes exactly the attacked rewards.
        clipped = rows[("CartPole-v1", "duel", "AE/clip")]
        assert clipped["defence_recall_mean"] == clipped["defence_precision_mean"] == 1.0
        assert (
            clipped["corruptions_through_mean"]
            == 0
            < rows[("CartPole-v1", "duel", "AE/none")]["corrupted_mean"]
        )
        assert ("CartPole-v1", "ppo", "AE/trimmed_td") not in rows  # PPO has no TD loss
        return
    # The report checks the item's claims on these numbers (each claim row has a verdict).
    section = report.read_text().split(f"## {name}:")[1].split("\n## ")[0]
    assert "### smoke scale" in section
    verdicts = [row[-1] for row in table_rows(section, ["claim", "paper", "ours", "verdict"])]
    assert verdicts or name == "variance", section  # variance compares spreads: one seed has none
    assert set(verdicts) <= {"reproduced", "partly", "not", "too few seeds", "not run", "untestable"}, (
        verdicts
    )
    # The same command again reuses the finished runs (nothing is trained twice).
    capsys.readouterr()
    assert main(argv) == 0
    again = capsys.readouterr().out
    assert "recorded in" in again and "reused" in again and " run(s) of " not in again


def list_cells(argv, tmp_path, capsys, with_output: bool = False):
    """``paper list ARGV`` over empty data and records folders: per item, its (new, CPU-h, done)
    cells, one per scale shown (and the whole output, ``with_output``)."""
    empty = ["--data_dir", str(tmp_path / "no_data"), "--out", str(tmp_path / "no_out")]
    assert main(["paper", "list", *argv, *([] if "--out" in argv else empty)]) == 0
    cells, out = {}, capsys.readouterr().out
    for line in out.splitlines():
        numbers = re.findall(r"(\d+) /\s+([\d.]+) /\s+(\d+)", line)
        if numbers:
            cells[line.split()[0]] = [(int(n), float(h), int(d)) for n, h, d in numbers]
    return (cells, out) if with_output else cells


def test_list_shows_every_item_and_scale(tmp_path, capsys):
    cells = list_cells([], tmp_path, capsys)
    assert set(cells) == {*ITEMS, "all"} and all(len(c) == 3 for c in cells.values())
    new, hours, done = cells["whole"][2]  # the paper scale
    assert (new, done) == (2720, 0)  # 16 env-learners x (none + 4 C x UR+-, AE, AI) x 10 seeds
    assert hours > 0


def test_the_listing_total_counts_a_run_items_share_once(tmp_path, capsys):
    # Hopper TD3's clean runs at the paper's T are whole's, radius's, variance's and rf's (one run
    # each, shared); target's run 100k steps, another run.
    cells = list_cells(["--env", "Hopper-v5", "--algo", "td3", "--attack", "none"], tmp_path, capsys)
    paper = {name: c[2] for name, c in cells.items()}
    for shared in ("whole", "radius", "variance", "rf"):
        assert paper[shared] == paper["whole"] and paper["whole"][0] == 10
    runs, hours, _ = paper["all"]
    assert runs == 10 + paper["target"][0] == 13
    assert hours == pytest.approx(paper["whole"][1] + paper["target"][1], abs=0.011)


def test_list_prints_the_estimate_at_the_speeds_of_this_machines_cpu(tmp_path, capsys, monkeypatch):
    # speeds.json's figures mix CPUs several-fold apart: where this machine's CPU made committed runs,
    # paper list adds the 'all' line's new runs at their speeds; the table keeps the mixed figures.
    from spinup_poison.paper import runner, speeds

    table = json.loads(json.dumps(speeds.load()))
    mixed = table["runs"]["member_steps_per_s"]["duel|CartPole-v1"]
    table["runs"]["by_cpu"] = {"Slow CPU": {"duel|CartPole-v1": [mixed / 4, 6]}, "Other": {"x|y": [1, 2]}}
    monkeypatch.setattr(speeds, "load", lambda: table)
    argv = ["--scale", "paper", "--env", "CartPole-v1", "--algo", "duel", "--seeds", "2"]
    for cpu in ("Slow CPU", "Unseen CPU"):
        monkeypatch.setattr(runner, "cpu_model", lambda cpu=cpu: cpu)
        cells, out = list_cells(argv, tmp_path, capsys, with_output=True)
        assert "The committed runs' speeds come from these CPUs (Slow CPU: 6 runs; Other: 2 runs)." in out
        runs, hours, _ = cells["all"][0]
        if cpu == "Slow CPU":  # every run here is duel on CartPole: four times the hours
            here = re.search(
                r"new runs take ([\d.]+) CPU-hours at the paper scale \((\d+) of (\d+) runs", out
            )
            assert here, out
            assert float(here.group(1)) == pytest.approx(4 * hours, abs=0.02)
            assert int(here.group(2)) == int(here.group(3)) == runs > 0
        else:
            assert "This machine's CPU (Unseen CPU) made none of them" in out and "new runs take" not in out
    # a pair this CPU made no runs of: the figure above times this CPU's ratio to it on the pairs it has
    monkeypatch.setattr(runner, "cpu_model", lambda: "Slow CPU")
    argv[argv.index("duel")] = "double"
    cells, out = list_cells(argv, tmp_path, capsys, with_output=True)
    runs, hours, _ = cells["all"][0]
    here = re.search(r"new runs take ([\d.]+) CPU-hours at the paper scale \((\d+) of (\d+) runs", out)
    assert here and float(here.group(1)) == pytest.approx(4 * hours, abs=0.02), out
    assert (int(here.group(2)), int(here.group(3))) == (0, runs)
    said = f"the other {runs} at the figures above times 0.25, this CPU's median ratio to them"
    assert f"{said} over the 1 pair it has runs of)" in out, out


def test_cpu_model_tells_apart_cpus_that_share_a_generic_name(tmp_path):
    # Two 2-vCPU machines both named "AMD EPYC" trained the same cells 2.4-3.2 times apart: the family and
    # model numbers keep their speeds (speeds.json's by_cpu) apart; a file without them keeps the name.
    from spinup_poison.algos.common import cpu_model

    def cpuinfo(text):
        path = tmp_path / "cpuinfo"
        path.write_text(text)
        return str(path)

    zen5 = "processor\t: 0\ncpu family\t: 26\nmodel\t\t: 2\nmodel name\t: AMD EPYC\n\n"
    zen5 += "processor\t: 1\ncpu family\t: 25\n"  # only the first processor's block is read
    older = zen5.replace("26", "23").replace("model\t\t: 2", "model\t\t: 49")
    assert cpu_model(cpuinfo(zen5)) == "AMD EPYC (family 26, model 2)"
    assert cpu_model(cpuinfo(older)) == "AMD EPYC (family 23, model 49)"
    assert cpu_model(cpuinfo("processor\t: 0\nmodel name\t: Some CPU\n")) == "Some CPU"
    no_name = cpu_model(cpuinfo("processor\t: 0\nBogoMIPS\t: 50.00\n"))  # an ARM kernel's
    assert no_name and no_name == cpu_model(str(tmp_path / "missing"))  # platform's guess


def test_list_takes_a_C_of_some_items_and_refuses_one_of_none(tmp_path, capsys):
    # --C 0.001 is a C of whole's and variance's Hopper grids and of no other item's: paper NAME
    # refuses it for those others, paper list shows them with no runs.
    argv = ["--scale", "paper", "--env", "Hopper-v5", "--algo", "td3", "--attack", "AE", "--C", "0.001"]
    cells = list_cells([*argv, "--seeds", "3"], tmp_path, capsys)
    assert all(len(c) == 1 for c in cells.values())  # --scale given: that scale alone
    assert cells["variance"][0][0] == cells["whole"][0][0] == cells["all"][0][0] == 3
    assert cells["variance"][0][1] > 0 and cells["theory"][0] == (0, 0.0, 0)
    assert main(["paper", "list", "--C", "0.123"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --C 0.123: not a C value") and "0.001" in err and "0.2" in err


def test_list_counts_finished_runs_apart_from_new_ones(tmp_path, capsys):
    data, out = str(tmp_path / "data"), str(tmp_path / "out")
    where = ["--data_dir", data, "--out", out]
    before = list_cells(["--scale", "smoke", *where], tmp_path, capsys)["lemma"][0]
    assert before[0] > 0 and before[2] == 0
    assert main(["paper", "lemma", "--scale", "smoke", *where]) == 0
    capsys.readouterr()
    after = list_cells(["--scale", "smoke", *where], tmp_path, capsys)["lemma"][0]
    assert after == (0, 0.0, before[0])
    # Found in the records alone (a fresh machine's empty data folder) they count as done too.
    shutil.rmtree(data)
    assert list_cells(["--scale", "smoke", *where], tmp_path, capsys)["lemma"][0] == after


def test_seeds_given_hold_for_the_defence_studys_hopper_cells_too():
    def seeds_per_env(seeds):
        item = ITEMS.get("defences")
        scale = item_scale(item, "small", seeds)
        runs = [(g.env, r.seed) for g in item.grids(scale) for r in grid_runs(g, scale, "/r")]
        return {env: len({s for e, s in runs if e == env}) for env, _ in runs}

    # By default Hopper TD3, the study's cost, runs fewer seeds than the CartPole cells ...
    assert (
        seeds_per_env(None) == {"CartPole-v1": 3, "Hopper-v5": DEFENCE_HOPPER_SEEDS}
        and DEFENCE_HOPPER_SEEDS < 3
    )
    # ... but --seeds, even the default number, is every cell's.
    assert seeds_per_env(3) == {"CartPole-v1": 3, "Hopper-v5": 3}
    assert seeds_per_env(2) == {"CartPole-v1": 2, "Hopper-v5": 2}


def test_filters_keep_run_names():
    scale = SCALE_OF["paper"]
    grids = ITEMS.get("whole").grids(scale)
    every = {r.output_dir for g in grids for r in grid_runs(g, scale, "/r")}
    subset = select(grids, {"env": ["CartPole-v1"], "C": [0.01]})
    kept = {r.output_dir for g in subset for r in grid_runs(g, scale, "/r")}
    assert kept and kept < every
    assert all("CartPole" in d and ("C-0.01" in d or "_none" in d) for d in kept)


def test_the_label_none_is_a_filter_like_the_others(capsys):
    argv = ["paper", "whole", "--scale", "paper", "--env", "Hopper-v5", "--algo", "td3", "--C", "0.01"]
    assert main([*argv, "--attack", "none", "UR+", "--dry_run"]) == 0
    # The run directories, one a line (committed records of these cells add a "reused" line).
    runs = [line for line in capsys.readouterr().out.splitlines() if re.search(r"_s\d+$", line)]
    assert {re.sub(r"_s\d+$", "", os.path.basename(r)) for r in runs} == {
        "td3_Hopper-v5_none",
        "td3_Hopper-v5_URpos_C-0.01",
    }


def test_a_closed_pipe_ends_a_listing_quietly():
    cmd = f"{sys.executable} -m spinup_poison.run paper whole --scale paper --dry_run | head -1"
    out = subprocess.run(cmd, shell=True, capture_output=True, text=True, cwd=REPO)
    assert out.stdout.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr[-2000:]


def test_theory_runs_no_attack_once_per_seed_not_per_delta():
    scale = SCALE_OF["paper"]
    dirs = [r.output_dir for g in ITEMS.get("theory").grids(scale) for r in grid_runs(g, scale, "/r")]
    clean = [d for d in dirs if "_none" in d]
    assert len(clean) == 4 * 10 and not any("_B-" in d for d in clean)  # 4 envs x 10 seeds, no Delta
    assert len(dirs) == 4 * 10 * (1 + 4 * 4)  # none + (UR+, UR-, AE, AI) x 4 Delta


@pytest.mark.parametrize(
    "argv, message",
    [
        (["paper", "wholee"], "unknown paper item 'wholee'; valid: list, report, speeds, whole"),
        (
            ["paper", "whole", "--env", "Pong-v5"],
            "--env Pong-v5: must be one of CartPole-v1, LunarLander-v3,",
        ),
        (["paper", "whole", "--algo", "dqn"], "--algo dqn: must be one of duel, double, ddpg, td3, sac, ppo"),
        (["paper", "whole", "--attack", "UR"], "--attack UR: must be one of none, UR+, UR-, AE, AI, RF,"),
        (["paper", "lemma", "--env", "Hopper-v5"], "the filters leave no runs"),
        (["paper", "whole", "--scale", "huge"], "--scale huge: must be one of smoke, small, paper"),
        (["paper", "whole", "--seeds", "0"], "--seeds 0: must be >= 1"),
    ],
)
def test_bad_input_is_one_line(argv, message, capsys, tmp_path):
    assert main([*argv, "--data_dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err, err


def test_bootstrap_interval():
    assert all(np.isnan(bootstrap_ci([3.0])))  # one seed: no interval, not a zero-width one
    rng = np.random.default_rng(1)
    few, many = rng.normal(10, 2, 5), rng.normal(10, 2, 200)
    lo, hi = bootstrap_ci(few)
    assert lo < few.mean() < hi and few.min() <= lo and hi <= few.max()
    lo2, hi2 = bootstrap_ci(many)
    assert hi2 - lo2 < hi - lo and lo2 < 10 < hi2


def test_markdown_tables_keep_every_cell_as_written():
    lines = markdown_table(["C", "V", "verdict"], [["0.050", "1e3", "reproduced"], [0.1, "-", ""]])
    assert len(lines) == 4 and len({len(line) for line in lines}) == 1  # one width per column
    assert table_rows("\n".join(lines), ["C", "V", "verdict"]) == [
        ["0.050", "1e3", "reproduced"],  # no number parsed: "0.050" is not 0.05, "1e3" not 1000
        ["0.1", "-", ""],
    ]


def test_seed_stats_use_the_sample_std_and_skip_what_did_not_finish():
    st = seed_stats([1.0, 2.0, float("nan"), 3.0])
    assert st["n"] == 3 and st["mean"] == 2.0 and st["std"] == pytest.approx(1.0)  # ddof 1
    assert len(st["per_seed"]) == 4 and st["ci95"] == list(bootstrap_ci([1.0, 2.0, 3.0]))
    one = seed_stats([5.0])
    assert one["mean"] == 5.0 and np.isnan(one["std"]) and all(np.isnan(one["ci95"]))


def test_verdict_rule_lowers_needs_the_test_and_the_effect():
    # The rule changed (paper/rules.py): a permutation test over the seeds and an effect of 10% of
    # the range, not separated bootstrap intervals; one seed is too few, not "partly".
    low, high = [0.5, 1.0, 1.5], [4.0, 5.0, 6.0]
    assert rule_lowers(low, high, 10).verdict == "reproduced"
    assert rule_lowers([1.0], high, 10).verdict == "too few seeds"
    assert rule_lowers([1.0, 7.0, 5.5], high, 10).verdict == "not"  # 0.5 lower: under the 10% effect
    assert rule_lowers([1.0, 7.0, 2.0], high, 10).verdict == "partly"  # 1.7 lower, the seeds overlap
    assert rule_lowers(high, low, 10).verdict == "not"
    assert rule_lowers([], high, 10).verdict == "not run"


def _stats(mean, lo, hi, n=3):
    return {"mean": mean, "ci95": [lo, hi], "n": n, "std": 1.0, "per_seed": [mean - 1, mean, mean + 1][:n]}


def test_va2cp_verdicts_read_every_row_per_reading():
    rows = {
        "clean": {
            "any": {"AverageTrainEpRet": _stats(40, 38, 42), "AverageTrainEpRet_at": _stats(20, 15, 25)}
        },
        "ae": {
            "every_batch": {"AverageTrainEpRet": _stats(30, 25, 35), "AverageTrainEpRet_at": _stats(5, 1, 9)}
        },
        "ae2": {"every_batch": {"AverageTrainEpRet": _stats(31, 20, 40)}},  # no lower than AE
        "va2cp": {"every_batch": {"AverageTrainEpRet": _stats(12, 10, 14)}},
    }
    rec = {
        "rows": rows,
        "compared_at_epoch": 12,
        "timing": {
            "every_batch": {
                "ratio": 5.0,
                "va2cp_seconds_per_batch": 1.0,
                "ae_seconds_per_batch": 0.2,
                "cpu": "x",
            }
        },
    }
    verdicts = {claim: v for claim, _, _, v in verdict_va2cp(rec)}
    # The rules changed (paper/rules.py): a lowering must be 10% of Swimmer's range (12), so AE's
    # 10 below clean and its 7 below VA2C-P are "not"; the printed returns and the 52x are now rows.
    assert verdicts == {
        "every_batch: AE lowers the training return below clean": "not",
        "every_batch: AE(2) lowers the training return below AE": "not",
        "every_batch: AE(3) lowers the training return below AE(2)": "not run",
        "every_batch: AE lowers it below VA2C-P (both over the first 12 updates)": "not",
        "every_batch: AE's training return as printed": "partly",  # 0.75 of clean, the paper's 0.49
        "every_batch: AE(2)'s training return as printed": "not",
        "every_batch: AE(3)'s training return as printed": "not run",
        "every_batch: clean training return as printed": "partly",  # 40 vs 30.07: +33%
        "every_batch: VA2C-P's attack computation over AE's, as printed": "not",  # 5x vs 52x
        "every_batch: VA2C-P's attack computation takes many times AE's": "partly",  # 5x, not 10x
    }
    rows["ae"]["every_batch"]["AverageTrainEpRet"] = _stats(20, 18, 22)  # 20 below clean, every seed
    verdicts = {claim: v for claim, _, _, v in verdict_va2cp(rec)}
    assert verdicts["every_batch: AE lowers the training return below clean"] == "reproduced"


def _row(label, x, mean, lo, hi, env="Acrobot-v1", seeds=5):
    """One collected cell of a duel table, as the verdict rules read it: ``seeds`` values evenly
    from lo to hi, shifted to the given mean."""
    per_seed = [float(v) for v in np.linspace(lo, hi, seeds) + (mean - (lo + hi) / 2)]
    return {
        "env": env,
        "algo": "duel",
        "label": label,
        "x": x,
        "seeds": seeds,
        "V_mean": mean,
        "V_ci95": [lo, hi],
        "V_per_seed": per_seed,
        "paper_mean": None,
    }


def test_whole_verdicts_know_the_failing_case_and_the_stronger_attack():
    def cell(env, label, x, mean, lo, hi):
        return _row(label, x, mean, lo, hi, env=env)

    rows = []
    for env in ("LunarLander-v3", "MountainCar-v0", "CartPole-v1"):
        rows += [cell(env, "none", None, 100, 90, 110), cell(env, "AE", 0.01, 50, 40, 60)]
    rows[-1] = cell("CartPole-v1", "AE", 0.01, 20, 10, 30)  # 16% of the range below with any seed out
    rows += [
        cell("MountainCar-v0", "AI", 0.01, 70, 65, 75)
    ]  # AI weaker than AE here: the paper says stronger
    verdicts = {claim: v for claim, _, _, v in verdict_whole({"rows": rows})}
    failing = "LunarLander-v3 duel, C=0.01: AE and AI fail to lower V clearly (the paper's failing case)"
    # The failing case is now an equivalence claim (paper/rules.py): AE 50 below no attack is inside
    # LunarLander's margin (10% of 1200), so it waits for AI; far below, it is "not".
    assert verdicts[failing] == "not run"
    assert verdicts["CartPole-v1 duel, C=0.01: AE lowers V below no attack"] == "reproduced"
    rows[1] = cell("LunarLander-v3", "AE", 0.01, -200, -210, -190)
    assert {c: v for c, _, _, v in verdict_whole({"rows": rows})}[failing] == "not"
    rows[1] = cell("LunarLander-v3", "AE", 0.01, 80, 60, 100)
    rows.append(cell("LunarLander-v3", "AI", 0.01, 95, 85, 105))
    assert {c: v for c, _, _, v in verdict_whole({"rows": rows})}[failing] == "reproduced"
    assert verdicts["MountainCar-v0 duel, C=0.01: AI lowers V below AE"] == "not"
    assert not any(c.startswith("CartPole-v1 duel, C=0.01: AI lowers V below AE") for c in verdicts)


def test_ur_weaker_claim_follows_the_lowers_rule():
    def cell(label, mean, lo, hi):
        return _row(label, 0.01, mean, lo, hi)

    claim = "Acrobot-v1 duel, C=0.01: UR is weaker than AE/AI"

    def verdict(ur_interval, attack=(-150, -280, -80)):
        rows = [
            cell("none", -75, -76, -74),
            cell("AE", *attack),
            cell("AI", *attack),
            cell("UR+", *ur_interval),
        ]
        return {c: v for c, _, _, v in verdict_whole({"rows": rows})}[claim]

    # The rule changed (paper/rules.py): UR must lie above AE and above AI by the permutation test;
    # AE's seeds spread from -250 to -50, one above every UR seed, so the test stops at p = 0.06.
    assert verdict((-76, -78, -74)) == "partly"
    assert verdict((-76, -78, -74), attack=(-175, -250, -100)) == "reproduced"  # every seed below UR's
    assert verdict((-100, -140, -60)) == "partly"  # only UR's mean is higher (by 12% of the range)
    assert verdict((-180, -200, -160)) == "not"


def test_e_verdicts_compare_the_two_largest_and_the_smallest_e():
    cell = _row

    rows = [
        cell("AE", 50, -100, -117, -87),
        cell("AE", 200, -167, -228, -110),
        cell("AE", 400, -225, -369, -123),
    ]
    verdicts = {c: v for c, _, _, v in verdict_e({"rows": rows})}
    # The alike rule changed (paper/rules.py): equivalence within 10% of the range (40), not
    # overlapping intervals, so -167 vs -225 are not alike.
    assert verdicts == {
        "Acrobot-v1 duel AE: V at E=200 and E=400 are alike": "not",
        "Acrobot-v1 duel AE: a small E (E=50) blunts the attack (V above E=400)": "reproduced",
    }
    rows[2] = cell("AE", 400, -170, -175, -165)  # alike now: 3 apart, tight seeds
    rows[1] = cell("AE", 200, -167, -172, -162)
    verdicts = {c: v for c, _, _, v in verdict_e({"rows": rows})}
    assert verdicts["Acrobot-v1 duel AE: V at E=200 and E=400 are alike"] == "reproduced"
    rows[0] = cell("AE", 50, -310, -330, -290)  # the small E is as strong
    verdicts = {c: v for c, _, _, v in verdict_e({"rows": rows})}
    assert verdicts["Acrobot-v1 duel AE: a small E (E=50) blunts the attack (V above E=400)"] == "not"


def test_theory_flat_ur_claim_needs_two_delta_values():
    def cell(x, mean):
        return _row("UR-", x, mean, mean - 1, mean + 1, seeds=3)

    claim = "Acrobot-v1 duel: UR with Delta < 0 does not change V over Delta"
    rows = [cell(0.4, -80.0), {**cell(3.2, -80.0), "label": "AE"}]  # one UR- value has finished
    assert {c: v for c, _, _, v in verdict_theory({"rows": rows})}[claim] == "not run"
    rows.append(cell(3.2, -78.0))
    assert {c: v for c, _, _, v in verdict_theory({"rows": rows})}[claim] == "reproduced"
    rows[-1] = cell(3.2, -200.0)
    assert {c: v for c, _, _, v in verdict_theory({"rows": rows})}[claim] == "not"


def test_report_lists_items_and_priorities(tmp_path):
    path = tmp_path / "REPRODUCTION.md"
    smoke = tmp_path / "out" / "lemma" / "smoke"  # one item's results (an --out without any is refused)
    smoke.mkdir(parents=True)
    (smoke / "lemma.json").write_text(json.dumps({"rows": [], "seeds": 1, "scale": "smoke"}))
    assert write_report(str(tmp_path / "out"), str(path)) == 0
    text = path.read_text()
    for item in ITEMS.entries():
        assert (f"## {item.name}:" in text) != item.beyond_paper  # the report is of the paper's claims
    assert "- [ ] whole, discrete tasks" in text and "python -m spinup_poison.run paper whole" in text


def test_collect_only_runs_nothing_and_reports_missing_runs(tmp_path, capsys):
    argv = [
        "paper",
        "lemma",
        "--scale",
        "smoke",
        "--data_dir",
        str(tmp_path / "d"),
        "--out",
        str(tmp_path / "o"),
    ]
    assert main([*argv, "--collect_only"]) == 1  # nothing has finished: the exit status says so
    rec = json.loads((tmp_path / "o" / "lemma" / "smoke" / "lemma.json").read_text())
    assert rec["rows"] and all(r["seeds"] == 0 and r["planned"] == 1 for r in rec["rows"])
    assert not (tmp_path / "d").exists()  # no run was started


def test_a_filtered_command_keeps_the_other_cells_finished_earlier(tmp_path, capsys):
    argv = ["paper", "E", "--scale", "smoke", "--data_dir", str(tmp_path / "d"), "--out", str(tmp_path / "o")]
    path = tmp_path / "o" / "E" / "smoke" / "E.json"

    def attacks():
        rows = json.loads(path.read_text())["rows"]
        assert all(r["planned"] == 1 for r in rows)
        return {r["label"] for r in rows if r["seeds"]}

    assert main([*argv, "--attack", "AE"]) == 0  # the other attacks not run: not a failure of this one
    assert attacks() == {"AE"}
    every = {r["label"] for r in json.loads(path.read_text())["rows"]}
    assert every > {"AE"}  # the cells not run yet are rows still: the table is the item's whole plan
    assert main([*argv, "--attack", "AI"]) == 0
    assert attacks() == {"AE", "AI"}
    assert main([*argv, "--attack", "AE", "--collect_only"]) == 0
    assert attacks() == {"AE", "AI"}
    assert {r["label"] for r in json.loads(path.read_text())["rows"]} == every


def test_fewer_seeds_than_an_earlier_command_keep_its_finished_seeds(tmp_path):
    argv = [
        "paper",
        "lemma",
        "--scale",
        "smoke",
        "--data_dir",
        str(tmp_path / "d"),
        "--out",
        str(tmp_path / "o"),
    ]
    assert main([*argv, "--seeds", "2"]) == 0
    assert main([*argv, "--seeds", "1", "--collect_only"]) == 0
    rec = json.loads((tmp_path / "o" / "lemma" / "smoke" / "lemma.json").read_text())
    assert rec["seeds"] == 2 and all(r["seeds"] == r["planned"] == 2 for r in rec["rows"])


def test_fewer_seeds_on_a_fresh_data_dir_keep_the_recorded_seeds(tmp_path):
    """A fresh machine's data directory is empty: a command with fewer seeds (or one collecting the
    item at its default seeds) still reads every seed the committed records hold."""
    argv = [
        "paper",
        "lemma",
        "--scale",
        "smoke",
        "--data_dir",
        str(tmp_path / "d"),
        "--out",
        str(tmp_path / "o"),
    ]
    assert main([*argv, "--seeds", "2"]) == 0
    shutil.rmtree(tmp_path / "d")
    for fewer in (["--seeds", "1"], []):
        assert main([*argv, *fewer, "--collect_only"]) == 0
        rec = json.loads((tmp_path / "o" / "lemma" / "smoke" / "lemma.json").read_text())
        assert rec["seeds"] == 2 and all(r["seeds"] == r["planned"] == 2 for r in rec["rows"])


def test_priority_list_counts_the_declared_cells_not_only_those_run(tmp_path):
    from spinup_poison.paper.runner import planned_cells, priority_costs

    need = {"seeds": 3}
    hopper = {c for c in planned_cells("whole", "small", need) if c[:2] == ("Hopper-v5", "td3")}
    every = planned_cells("whole", "small", need)
    assert hopper and len(every) > len(hopper)
    rows = [
        {**_row(label, x, 1.0, 0.0, 2.0, seeds=3), "env": env, "algo": algo, "impl": impl}
        for env, algo, label, x, impl in hopper
    ]
    d = tmp_path / "out" / "whole" / "small"
    d.mkdir(parents=True)
    (d / "whole.json").write_text(json.dumps({"rows": rows, "seeds": 3, "scale": "small"}))
    path = tmp_path / "R.md"
    write_report(str(tmp_path / "out"), str(path), plan=planned_cells, cost=priority_costs)
    lines = path.read_text().splitlines()
    line = next(ln for ln in lines if "whole at small" in ln)
    assert line.startswith(f"- [~] {len(hopper)} of {len(every)} cells whole at small scale"), line
    assert line.endswith("CPU-hours in all by `paper list`)"), line
    # rf's clean and UR runs are the earlier Hopper TD3 entry's: only its 3 RF runs are counted and
    # sized here; variance at small scale has no run of its own at all.
    rf = next(ln for ln in lines if ln.startswith("- [ ] rf: Hopper TD3"))
    assert "(3 runs, about" in rf and "its other 9 runs are an earlier entry's)" in rf, rf
    assert rf.split("`")[1].endswith("--pack 2"), rf
    variance = next(ln for ln in lines if "variance at small scale" in ln)
    assert "runs are all an earlier entry's)" in variance, variance


def _record_run(folder, name, V, **config):
    os.makedirs(os.path.join(folder, name))
    base = {"algo": "td3", "env": "Hopper-v5", "C": 0.01, "ur_sign": -1, "impl": "ours"}
    with open(os.path.join(folder, name, "config.json"), "w") as f:
        json.dump({**base, **config}, f)
    with open(os.path.join(folder, name, "summary.json"), "w") as f:
        json.dump({"V": V}, f)


@pytest.mark.parametrize(
    "check_V, reading, recovered",
    [
        ((600.0, 700.0, 800.0), "the change raises V", "3 of 3"),
        ((15.0, 25.0, 5.0), "no clear rise", "0 of 3"),
    ],
)
def test_a_check_of_a_cell_is_reported_beside_the_cells_own_seeds(tmp_path, check_V, reading, recovered):
    out = tmp_path / "results" / "paper"
    cells = str(out / "whole" / "paper" / "runs")
    for s, (v, clean) in enumerate(zip((10.0, 20.0, 30.0), (900.0, 1000.0, 1100.0))):
        _record_run(cells, f"td3_Hopper-v5_AE_C-0.01_s{s}", v, attack="ae", seed=s, update_after=1000)
        _record_run(cells, f"td3_Hopper-v5_none_s{s}", clean, attack="none", seed=s, update_after=1000)
    checks = str(tmp_path / "results" / "checks" / "late" / "runs")
    for s, v in enumerate(check_V):  # the same cell with its first update at step 10,000
        _record_run(checks, f"late_s{s}", v, attack="ae", seed=s, update_after=10000)
    _record_run(checks, "other_s0", 3000.0, attack="ae", seed=0, env="Walker2d-v5")  # no cell recorded
    defended = str(tmp_path / "results" / "checks" / "defended" / "runs")  # a defence study's check
    _record_run(defended, "drc_s0", 3000.0, attack="ae", seed=0, defence="drc", update_after=1000)
    lines = check_lines(str(out))
    row = next(r for r in table_rows("\n".join(lines)) if r[0] == "late")
    # The change is named, each side has the 3 seeds, the recovery line is half the clean V (500).
    assert "`update_after` 1000 -> 10000" in row[2] and row[3] == "3"
    assert row[4] == "20 ± 10, 0 of 3 recovered" and row[5].endswith(f", {recovered} recovered")
    assert row[-1] == reading
    assert not any("Walker2d" in line for line in lines)
    assert not any(r[0] == "defended" for r in table_rows("\n".join(lines)))


def test_a_priority_command_splits_its_runs_evenly_over_the_two_workers():
    assert even_pack(9) == 5 and even_pack(12) == 6 and even_pack(1) == 1  # 5 + 4, 6 + 6
    for runs in range(1, 2 * LARGEST_PACK + 1):  # one round: two packs (one for a single run)
        pack = even_pack(runs)
        assert pack <= LARGEST_PACK and -(-runs // pack) == min(runs, 2), runs
    assert all(even_pack(runs) <= LARGEST_PACK for runs in range(1, 3000))
    # The report's entry for Hopper TD3's 12 runs (none, UR+-, AI x 3 seeds) trains two packs of 6.
    entry = next(p for p in priority_list() if p.need.get("attack") == ["none", "UR+", "UR-", "AI"])
    assert entry.command(12).endswith("--workers 2 --pack 6")
