"""The run CLI: grid expansion and naming, one-line errors, the end-of-grid table, plot, test_policy."""
import json
import os
import subprocess
import sys

import pytest

from spinup_poison.run import main, split_flags
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.run_utils import expand_grid

FAST = ["--env", "CartPole-v1", "--epochs", "1", "--steps_per_epoch", "200", "--num_test_episodes", "1"]


def test_grid_expansion_and_naming(tmp_path):
    runs = expand_grid("duel", {"env": ["CartPole-v1"], "attack": ["none", "ae"], "lr": [1e-3, 3e-3],
                                "seed": [0, 1]}, exp_name="g", data_dir=str(tmp_path),
                       short_names={"attack": "atk", "lr": "lr"})
    names = [os.path.basename(r.output_dir) for r in runs]
    assert names == ["g_atk-none_lr-0.001_s0", "g_atk-none_lr-0.001_s1", "g_atk-none_lr-0.003_s0",
                     "g_atk-none_lr-0.003_s1", "g_atk-ae_lr-0.001_s0", "g_atk-ae_lr-0.001_s1",
                     "g_atk-ae_lr-0.003_s0", "g_atk-ae_lr-0.003_s1"]
    assert all(os.path.dirname(r.output_dir) == str(tmp_path / "g") for r in runs)
    assert runs[5].options == {"env": "CartPole-v1", "attack": "ae", "lr": 1e-3, "seed": 1}
    # Without shorthand the full option names are used; one value is not a grid axis.
    runs = expand_grid("duel", {"env": ["CartPole-v1"], "attack": ["ae"], "seed": [2]}, data_dir=str(tmp_path),
                       shorthand=False)
    assert [os.path.basename(r.output_dir) for r in runs] == ["duel_CartPole-v1_s2"]


def test_split_flags_values_and_negative_numbers():
    assert split_flags(["--a", "1", "2", "--sign", "-1", "--flag"]) == {"a": ["1", "2"], "sign": ["-1"],
                                                                          "flag": ["true"]}
    with pytest.raises(ConfigError, match="given twice"):
        split_flags(["--a", "1", "--a", "2"])


@pytest.mark.parametrize("argv, message", [
    (["duell"], "unknown algorithm 'duell' (did you mean duel"),
    (["duel", "--env", "CartPol-v1"], "unknown env id 'CartPol-v1'; closest valid ids: CartPole-v1"),
    (["duel", "--lrr", "0.1"], "unknown option --lrr for duel; did you mean --lr?"),
    (["duel", "--attack", "ae", "--B", "-1"], "--B -1.0: the per-step budget must be a finite number >= 0"),
    (["duel", "--attack", "ae", "--B", "5", "--C", "100000", "--epochs", "2"],
     "--C 100000 is larger than the run's 1600 steps"),
    (["duel", "--epochs", "ten"], "--epochs: expected an integer, got 'ten'"),
])
def test_one_line_errors(argv, message, capsys, tmp_path):
    code = main(argv + ["--data_dir", str(tmp_path)] if argv[0] == "duel" else argv)
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: ") and message in err, err
    assert err.count("\n") == 1
    assert not any(tmp_path.iterdir())  # nothing was written


def test_error_has_no_traceback_in_a_real_process(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "spinup_poison.run", "duel", "--env", "NoSuchEnv-v0",
                           "--data_dir", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error: unknown env id 'NoSuchEnv-v0'")
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_help_lists_every_option(capsys):
    import dataclasses

    from spinup_poison.algos import config_class

    assert main(["duel", "--help"]) == 0
    out = capsys.readouterr().out
    for f in dataclasses.fields(config_class("duel")):
        if f.name not in ("algo", "double"):
            assert f"--{f.name} (" in out, f.name
    assert "--workers" in out


def test_grid_runs_prints_table_and_resumes(tmp_path, capsys):
    argv = ["duel", *FAST, "--attack", "none", "ae", "--B", "5", "--C", "40", "--seed", "0", "1",
            "--exp_name", "t", "--data_dir", str(tmp_path), "--workers", "2"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "atk-none" in out and "atk-ae" in out and "V (mean ± std)" in out
    table = json.load(open(tmp_path / "t" / "grid_summary.json"))
    ae = next(r for r in table if r["variant"] == "atk-ae")
    assert ae["seeds"] == 2 and 0 < ae["corrupted_mean"] <= 40 and ae["C"] == 40
    for s in (0, 1):
        run = tmp_path / "t" / f"t_atk-ae_s{s}"
        summary = json.load(open(run / "summary.json"))
        assert summary["corrupted_steps"] <= 40 and summary["max_abs_delta"] <= 5
        assert json.load(open(run / "config.json"))["seed"] == s
    # Re-running the same grid reuses the finished runs instead of overwriting them.
    mtime = os.path.getmtime(tmp_path / "t" / "t_atk-ae_s0" / "progress.txt")
    assert main(argv) == 0
    assert "finished earlier, summary reused" in capsys.readouterr().out
    assert os.path.getmtime(tmp_path / "t" / "t_atk-ae_s0" / "progress.txt") == mtime


def test_unfinished_run_is_not_overwritten(tmp_path, capsys):
    run = tmp_path / "u" / "u_s0"
    run.mkdir(parents=True)
    (run / "progress.txt").write_text("Epoch\n1\n")
    assert main(["duel", *FAST, "--exp_name", "u", "--data_dir", str(tmp_path)]) == 2
    assert "holds an unfinished run" in capsys.readouterr().err
    assert (run / "progress.txt").read_text() == "Epoch\n1\n"


def test_dry_run_and_shard(tmp_path, capsys):
    argv = ["duel", *FAST, "--lr", "0.001", "0.002", "0.003", "--exp_name", "d", "--data_dir", str(tmp_path),
            "--dry_run"]
    assert main(argv + ["--shard", "1/2"]) == 0
    out = capsys.readouterr().out.split()
    assert [os.path.basename(p) for p in out] == ["d_lr-0.002_s0"]
    assert not (tmp_path / "d").exists()


def test_plot_and_test_policy(tmp_path, capsys):
    assert main(["duel", *FAST, "--seed", "0", "1", "--exp_name", "p", "--data_dir", str(tmp_path)]) == 0
    capsys.readouterr()
    out_png = tmp_path / "curve.png"
    assert main(["plot", str(tmp_path / "p"), "--smooth", "2", "--out", str(out_png)]) == 0
    assert out_png.stat().st_size > 1000 and out_png.read_bytes()[:4] == b"\x89PNG"
    assert main(["test_policy", str(tmp_path / "p" / "p_s0"), "--episodes", "2"]) == 0
    assert "mean return over 2 episodes" in capsys.readouterr().out
    assert main(["test_policy", str(tmp_path / "nope")]) == 2
    assert "not a run directory" in capsys.readouterr().err
