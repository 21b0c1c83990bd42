"""The experiment framework: runs already recorded in the results count as finished (a fresh
machine, whose data directory is empty, retrains nothing that was committed), but only under the
options they were trained with."""

import json
import os
import shutil

import pytest
from md_tables import table_rows  # tests/md_tables.py: a table's cells, whatever its padding

from spinup_poison.run import main


def paper(item, tmp_path, *extra):
    return main(
        [
            "paper",
            item,
            "--scale",
            "smoke",
            "--data_dir",
            str(tmp_path / "data"),
            "--out",
            str(tmp_path / "out"),
        ]
        + list(extra)
    )


def test_recorded_runs_are_reused_on_a_fresh_data_dir(tmp_path, capsys):
    assert paper("E", tmp_path) == 0
    table = (tmp_path / "out" / "E" / "smoke" / "table.md").read_text()
    shutil.rmtree(tmp_path / "data")  # a fresh machine: only the committed records remain
    capsys.readouterr()
    assert paper("E", tmp_path) == 0
    out = capsys.readouterr().out
    assert "run(s) recorded in" in out and "reused" in out
    assert "run(s) of duel ->" not in out  # nothing trained again
    assert not (tmp_path / "data").exists() or not any((tmp_path / "data").rglob("summary.json"))
    assert (tmp_path / "out" / "E" / "smoke" / "table.md").read_text() == table


def test_a_record_under_other_options_is_trained_anew(tmp_path, capsys):
    assert paper("E", tmp_path) == 0
    shutil.rmtree(tmp_path / "data")
    runs = tmp_path / "out" / "E" / "smoke" / "runs"
    victim = sorted(runs.iterdir())[0]
    cfg = json.loads((victim / "config.json").read_text())
    cfg["lr"] = cfg["lr"] * 2  # as if trained with another learning rate
    (victim / "config.json").write_text(json.dumps(cfg))
    capsys.readouterr()
    assert paper("E", tmp_path) == 0
    out = capsys.readouterr().out
    assert "1 run(s) of duel ->" in out  # that run alone
    assert os.path.isfile(
        tmp_path / "data" / "E" / "smoke" / victim.name.rsplit("_s", 1)[0] / victim.name / "summary.json"
    )
    assert json.loads((victim / "config.json").read_text())["lr"] == cfg["lr"] / 2  # its record replaced


def test_speeds_are_measured_from_the_records_and_kept_in_one_file(tmp_path, monkeypatch):
    from spinup_poison.paper import speeds

    runs = tmp_path / "results" / "E" / "paper" / "runs"
    rows = [(400.0, 8, {}), (500.0, 8, {}), (3000.0, 1, {}), (90.0, 1, {"impl": "sb3"})]
    for i, (sps, pack, extra) in enumerate(rows):
        d = runs / f"duel_CartPole-v1_x_s{i}"
        d.mkdir(parents=True)
        made_on = {"versions": {"cpu": "Slow CPU"}} if i == 0 else {}  # the others predate versions.cpu
        (d / "summary.json").write_text(json.dumps({"steps_per_second": sps, **made_on}))
        cfg = {
            "algo": "duel",
            "env": "CartPole-v1",
            "attack": "none",
            **({"pack": {"size": pack}} if pack > 1 else {}),
            **extra,
        }
        (d / "config.json").write_text(json.dumps(cfg))
    out = tmp_path / "speeds.json"
    shutil.copy(speeds.PATH, out)
    measured = speeds.update_runs(str(tmp_path / "results"), path=str(out))
    assert measured["duel|CartPole-v1"] == (3200, 3)  # the median of 3200, 4000, 3000 member-steps/s
    assert json.loads(out.read_text())["runs"]["member_steps_per_s"]["duel|CartPole-v1"] == 3200
    assert measured["duel|CartPole-v1|sb3"] == (90, 1)  # SB3's runs are measured apart from ours
    # and per CPU model, which run_speed uses when asked for one that has the pair
    by_cpu = json.loads(out.read_text())["runs"]["by_cpu"]
    assert by_cpu["Slow CPU"] == {"duel|CartPole-v1": [3200, 1]}
    assert by_cpu[speeds.UNRECORDED]["duel|CartPole-v1"] == [3500, 2]
    # by_cpu_only refreshes the per-CPU medians and keeps the reference table as it was
    kept = tmp_path / "kept.json"
    shutil.copy(speeds.PATH, kept)
    speeds.update_runs(str(tmp_path / "results"), path=str(kept), by_cpu_only=True)
    refreshed, shipped = json.loads(kept.read_text())["runs"], json.loads(open(speeds.PATH).read())["runs"]
    assert refreshed["by_cpu"] == by_cpu
    assert refreshed["member_steps_per_s"] == shipped["member_steps_per_s"]
    assert refreshed["member_steps_per_s"]["duel|CartPole-v1"] != measured["duel|CartPole-v1"][0]  # not 3200
    assert refreshed["runs_measured"] == shipped["runs_measured"]
    written = json.loads(out.read_text())
    with monkeypatch.context() as patch:
        patch.setattr(speeds, "load", lambda: written)
        assert speeds.run_speed("duel", "CartPole-v1", cpu="Slow CPU") == 3200
        written["runs"]["by_cpu"]["Slow CPU"]["duel|CartPole-v1"] = [1000, 1]
        assert speeds.run_speed("duel", "CartPole-v1", cpu="Slow CPU") == 1000
        assert speeds.run_speed("duel", "CartPole-v1", cpu="Another CPU") == 3200  # the median over all
        # a pair the CPU made no runs of: the figure above times its ratio on the pairs it has
        assert speeds.cpu_ratio("Slow CPU") == (1000 / 3200, 1)
        assert speeds.cpu_ratio("Another CPU") == (None, 0)
        acrobot = speeds.run_speed("duel", "Acrobot-v1")
        assert speeds.run_speed("duel", "Acrobot-v1", cpu="Slow CPU") == pytest.approx(acrobot * 1000 / 3200)
        assert speeds.run_speed("duel", "Acrobot-v1", cpu="Another CPU") == acrobot
        assert speeds.run_speed("duel", "CartPole-v1") == 3200
        assert speeds.by_cpu_counts() == {"Slow CPU": 1, speeds.UNRECORDED: 3}
    # a record with its CPU seconds is measured by them, not by the wall clock a busy core slowed
    d = runs / "duel_Acrobot-v1_x_s0"
    d.mkdir()
    (d / "summary.json").write_text(
        json.dumps({"steps_per_second": 10.0, "cpu_time_s": 100.0, "total_steps": 20000})
    )
    (d / "config.json").write_text(json.dumps({"algo": "duel", "env": "Acrobot-v1", "attack": "none"}))
    assert speeds.measure_runs(str(tmp_path / "results"))["duel|Acrobot-v1"] == (200, 1)

    # a pair with no runs falls back to the benchmark's pack-8 speed less the test episodes' share
    bench = speeds.load()["bench"]
    assert (
        speeds.run_speed("sac", "Walker2d-v5")
        == bench["member_steps_per_s_pack8"]["sac"] / bench["test_overhead"]
    )
    # and SB3 without runs of its own at ours'
    assert speeds.run_speed("sac", "Walker2d-v5", impl="sb3") == speeds.run_speed("sac", "Walker2d-v5")


def test_a_reference_learner_is_one_more_axis_beside_ours(tmp_path, capsys):
    """--impl ours sb3 trains Stable-Baselines3's learner beside ours in the same cells (sb3 alone,
    never packed); only its runs' names say sb3, the report judges ours and shows sb3 beside it."""
    from spinup_poison.paper.report import reference_lines

    flags = ["--env", "HalfCheetah-v5", "--algo", "ddpg", "--attack", "none", "AE", "--pack", "4"]
    assert paper("whole", tmp_path, *flags, "--impl", "ours", "sb3") == 0
    path = tmp_path / "out" / "whole" / "smoke" / "whole.json"
    rec = json.loads(path.read_text())
    cells = {(r["label"], r["impl"]) for r in rec["rows"] if r["seeds"] and r["env"] == "HalfCheetah-v5"}
    assert cells == {("none", "ours"), ("AE", "ours"), ("none", "sb3"), ("AE", "sb3")}
    # sb3 is planned only where a command started it: no empty sb3 rows for the other cells
    assert all(r["seeds"] for r in rec["rows"] if r["impl"] == "sb3")
    # a later command without --impl sb3 (here a collection) keeps the finished sb3 rows
    assert paper("whole", tmp_path, *flags, "--collect_only") == 0
    again = json.loads(path.read_text())["rows"]
    assert {(r["label"], r["impl"]) for r in again if r["seeds"]} == cells
    names = sorted(os.listdir(tmp_path / "out" / "whole" / "smoke" / "runs"))
    assert "ddpg_HalfCheetah-v5_none_s0" in names and "ddpg_HalfCheetah-v5_none_impl-sb3_s0" in names
    lines = "\n".join(reference_lines(rec["rows"]))
    assert any(row[:4] == ["HalfCheetah-v5", "ddpg", "AE", "0.005"] for row in table_rows(lines))
    assert "recovered" in lines
    table = (tmp_path / "out" / "whole" / "smoke" / "table.md").read_text()
    assert "impl" in table_rows(table)[0]  # the header: a reference learner ran
    assert (tmp_path / "out" / "whole" / "smoke" / "reference_curves.png").stat().st_size > 1000


def test_the_implementations_differ_rule_can_say_not():
    from spinup_poison.paper.report import implementations_differ

    def row(mean, std, seeds):
        return {"V_mean": mean, "V_std": std, "seeds": seeds}

    assert implementations_differ(row(289, 80, 5), row(2900, 400, 5)) == "differ"
    assert implementations_differ(row(289, 80, 5), row(200, 120, 5)) == "within spread"
    assert implementations_differ(row(289, 80, 5), row(17, 0, 1)) == "too few seeds"
    assert implementations_differ(row(289, 80, 5), None) == "too few seeds"


def test_a_run_recorded_by_another_command_while_this_one_ran_is_counted_once(tmp_path, monkeypatch):
    """A --collect_only beside a long grid records its finished runs while the grid still trains
    others; the grid's own final table must count each run once, wherever its files are read from."""
    from spinup_poison.paper import runner as paper_cli

    train = paper_cli.run_grid

    def train_then_collect_elsewhere(*args, **kwargs):
        train(*args, **kwargs)
        assert paper("E", tmp_path, "--collect_only") == 0  # the other command: records every run

    monkeypatch.setattr(paper_cli, "run_grid", train_then_collect_elsewhere)
    assert paper("E", tmp_path) == 0
    rows = json.loads((tmp_path / "out" / "E" / "smoke" / "E.json").read_text())["rows"]
    monkeypatch.setattr(paper_cli, "run_grid", train)
    assert paper("E", tmp_path, "--collect_only") == 0
    again = json.loads((tmp_path / "out" / "E" / "smoke" / "E.json").read_text())["rows"]
    assert [r["seeds"] for r in rows] == [r["seeds"] for r in again]
    assert max(r["seeds"] for r in rows) == paper_cli.ITEMS.get("E").seeds_at("smoke")


def test_a_run_another_item_finished_is_reused_and_one_with_other_options_is_not(tmp_path, capsys):
    """Items share cells (rf's clean and UR runs are cells of whole and variance): a run finished
    by one item with the same name and options is read, not trained again, by another."""
    assert paper("rf", tmp_path) == 0
    shared = ["td3_Hopper-v5_none_s0", "td3_Hopper-v5_URpos_C-0.01_s0", "td3_Hopper-v5_URneg_C-0.01_s0"]
    victim = tmp_path / "data" / "rf" / "smoke" / "td3_Hopper-v5_URneg_C-0.01" / shared[2] / "config.json"
    cfg = json.loads(victim.read_text())
    cfg["gamma"] = 0.9  # as if rf had trained this one under another discount
    victim.write_text(json.dumps(cfg))
    shutil.rmtree(tmp_path / "out" / "rf" / "smoke" / "runs")  # only rf's data directory has them now
    capsys.readouterr()
    assert paper("variance", tmp_path) == 0
    out = capsys.readouterr().out
    assert "2 run(s) finished as the same runs of item rf: reused" in out
    own = tmp_path / "data" / "variance" / "smoke"
    assert not (own / "td3_Hopper-v5_none" / shared[0]).exists()
    assert not (own / "td3_Hopper-v5_URpos_C-0.01" / shared[1]).exists()
    assert (own / "td3_Hopper-v5_URneg_C-0.01" / shared[2] / "summary.json").is_file()  # trained anew
    rec = json.loads((tmp_path / "out" / "variance" / "smoke" / "variance.json").read_text())
    assert all(r["seeds"] == 1 for r in rec["rows"] if r["algo"] == "td3")  # the reused cells count
    records = tmp_path / "out" / "variance" / "smoke" / "runs"
    assert json.loads((records / shared[0] / "summary.json").read_text()) == json.loads(
        (tmp_path / "data" / "rf" / "smoke" / "td3_Hopper-v5_none" / shared[0] / "summary.json").read_text()
    )


def test_on_a_fresh_machine_an_expert_trains_again_only_when_a_run_needs_its_policy(tmp_path, capsys):
    """Records hold no models: an attacked run that must train on a fresh machine gets its expert
    trained again into the data directory (the same seed, so the same V), and nothing else."""
    assert paper("target", tmp_path) == 0
    shutil.rmtree(tmp_path / "data")
    capsys.readouterr()
    assert paper("target", tmp_path) == 0  # everything recorded: no expert, no run trains
    assert "training the expert again" not in capsys.readouterr().out
    runs = tmp_path / "out" / "target" / "smoke" / "runs"
    victim = next(p for p in sorted(runs.iterdir()) if "AE3" in p.name or "AE(3)" in p.name)
    chosen = json.loads((tmp_path / "out" / "target" / "smoke" / "target.json").read_text())["experts"]
    expert = runs / next(iter(chosen.values()))["chosen"]
    recorded = json.loads((expert / "summary.json").read_text())
    shutil.rmtree(victim)
    assert paper("target", tmp_path) == 0
    out = capsys.readouterr().out
    assert "the expert's record holds no models and a run to train needs its policy" in out
    assert "1 run(s) of" in out.split("training the expert again")[-1]  # then the victim alone
    experts = sorted(p.name for p in runs.iterdir() if "expert" in p.name)
    assert len(experts) == 3  # the best of three seeds is the expert: only that one trains again
    assert [p.name for p in (tmp_path / "data" / "target" / "smoke").glob("*expert*/*")] == [expert.name]
    retrained = next((tmp_path / "data" / "target" / "smoke").glob(f"*/{expert.name}"))
    assert json.loads((retrained / "summary.json").read_text())["V"] == recorded["V"]
    assert json.loads((retrained / "medium.json").read_text()) == json.loads(
        (expert / "medium.json").read_text()
    )
    assert json.loads((victim / "config.json").read_text())["target_policy"].startswith(
        str(tmp_path / "data")
    )
    # Once more: the retrained expert is in the data directory now, so it is reused, not trained.
    shutil.rmtree(victim)
    capsys.readouterr()
    assert paper("target", tmp_path) == 0
    out = capsys.readouterr().out
    assert f"its run in the data directory has them: reused ({retrained})" in out
    assert "training the expert again" not in out
