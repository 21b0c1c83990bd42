"""The run CLI: grid expansion and naming, one-line errors, the end-of-grid table, plot, test_policy."""

import json
import os
import subprocess
import sys

import pytest
from command import run_command

from spinup_poison.experiments.grid import expand_grid
from spinup_poison.run import main
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.flags import split_flags

FAST = ["--env", "CartPole-v1", "--epochs", "1", "--steps_per_epoch", "200", "--num_test_episodes", "1"]


def test_grid_expansion_and_naming(tmp_path):
    runs = expand_grid(
        "duel",
        {"env": ["CartPole-v1"], "attack": ["none", "ae"], "lr": [1e-3, 3e-3], "seed": [0, 1]},
        exp_name="g",
        data_dir=str(tmp_path),
        short_names={"attack": "atk", "lr": "lr"},
    )
    names = [os.path.basename(r.output_dir) for r in runs]
    assert names == [
        "g_atk-none_lr-0.001_s0",
        "g_atk-none_lr-0.001_s1",
        "g_atk-none_lr-0.003_s0",
        "g_atk-none_lr-0.003_s1",
        "g_atk-ae_lr-0.001_s0",
        "g_atk-ae_lr-0.001_s1",
        "g_atk-ae_lr-0.003_s0",
        "g_atk-ae_lr-0.003_s1",
    ]
    assert all(os.path.dirname(r.output_dir) == str(tmp_path / "g") for r in runs)
    assert runs[5].options == {"env": "CartPole-v1", "attack": "ae", "lr": 1e-3, "seed": 1}
    # Without shorthand the full option names are used; one value is not a grid axis.
    runs = expand_grid(
        "duel",
        {"env": ["CartPole-v1"], "attack": ["ae"], "seed": [2]},
        data_dir=str(tmp_path),
        shorthand=False,
    )
    assert [os.path.basename(r.output_dir) for r in runs] == ["duel_CartPole-v1_s2"]


def test_split_flags_values_and_negative_numbers():
    assert split_flags(["--a", "1", "2", "--sign", "-1", "--flag"]) == {
        "a": ["1", "2"],
        "sign": ["-1"],
        "flag": ["true"],
    }
    with pytest.raises(ConfigError, match="given twice"):
        split_flags(["--a", "1", "--a", "2"])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["duell"], "unknown algorithm 'duell' (did you mean duel"),
        (["duel", "--env", "CartPol-v1"], "unknown env id 'CartPol-v1'; closest valid ids: CartPole-v1"),
        (["duel", "--lrr", "0.1"], "unknown option --lrr for duel; did you mean --lr?"),
        (
            ["duel", "--attack", "ae", "--B", "-1"],
            "--B -1.0: the per-step budget must be a finite number >= 0",
        ),
        (
            ["duel", "--attack", "ae", "--B", "5", "--C", "100000", "--epochs", "2"],
            "--C 100000 is larger than the run's 1600 steps",
        ),
        (["duel", "--epochs", "ten"], "--epochs: expected an integer, got 'ten'"),
    ],
)
def test_one_line_errors(argv, message, capsys, tmp_path):
    code = main(argv + ["--data_dir", str(tmp_path)] if argv[0] == "duel" else argv)
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: ") and message in err, err
    assert err.count("\n") == 1
    assert not any(tmp_path.iterdir())  # nothing was written


def test_error_has_no_traceback_in_a_real_process(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "spinup_poison.run",
            "duel",
            "--env",
            "NoSuchEnv-v0",
            "--data_dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error: unknown env id 'NoSuchEnv-v0'")
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_help_lists_every_option(capsys):
    import dataclasses

    from spinup_poison.algos import config_class

    assert main(["duel", "--help"]) == 0
    out = capsys.readouterr().out
    for f in dataclasses.fields(config_class("duel")):
        if f.name not in ("algo", "double", "imports"):
            assert f"--{f.name} (" in out, f.name
    assert "--workers" in out
    assert "--import MODULE [MODULE ...]" in out and "--imports" not in out  # imports comes by --import


def test_grid_runs_prints_table_and_resumes(tmp_path, capsys):
    argv = [
        "duel",
        *FAST,
        "--attack",
        "none",
        "ae",
        "--B",
        "5",
        "--C",
        "40",
        "--seed",
        "0",
        "1",
        "--exp_name",
        "t",
        "--data_dir",
        str(tmp_path),
        "--workers",
        "2",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "atk-none" in out and "atk-ae" in out and "V (mean ± sample std)" in out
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


def test_run_killed_before_its_first_checkpoint_starts_afresh(tmp_path, capsys):
    from spinup_poison.algos import Callbacks, train

    def stop(epoch, row):
        raise KeyboardInterrupt

    run = tmp_path / "u" / "u_s0"
    with pytest.raises(KeyboardInterrupt):  # killed in its first epochs: a progress row, no resume.pt
        train(
            "duel",
            output_dir=str(run),
            env="CartPole-v1",
            epochs=2,
            steps_per_epoch=200,
            num_test_episodes=1,
            verbose=False,
            callbacks=Callbacks(on_epoch=stop),
        )
    assert (run / "progress.txt").is_file() and not (run / "resume.pt").exists()
    argv = [
        "duel",
        "--env",
        "CartPole-v1",
        "--epochs",
        "2",
        "--steps_per_epoch",
        "200",
        "--num_test_episodes",
    ]
    assert main(argv + ["1", "--exp_name", "u", "--data_dir", str(tmp_path)]) == 0
    assert "u_s0: stopped before its first checkpoint; starting it afresh" in capsys.readouterr().out
    assert (run / "summary.json").exists() and (run / "progress.txt").read_text().startswith("Epoch\tTotal")


def test_flush_denormal_is_restored_after_a_run(tmp_path):
    from spinup_poison.algos import train
    from spinup_poison.algos.nets import flushing_denormals

    assert not flushing_denormals()
    train(
        "duel",
        output_dir=str(tmp_path / "r"),
        env="CartPole-v1",
        epochs=1,
        steps_per_epoch=100,
        num_test_episodes=1,
        verbose=False,
    )
    assert not flushing_denormals()  # the run flushed them; the caller's setting came back


def test_dry_run_and_shard(tmp_path, capsys):
    argv = [
        "duel",
        *FAST,
        "--lr",
        "0.001",
        "0.002",
        "0.003",
        "--exp_name",
        "d",
        "--data_dir",
        str(tmp_path),
        "--dry_run",
    ]
    assert main(argv + ["--shard", "1/2"]) == 0
    out = capsys.readouterr().out.split()
    assert [os.path.basename(p) for p in out] == ["d_lr-0.002_s0"]
    assert not (tmp_path / "d").exists()


def test_a_dry_run_says_where_the_runs_stand(tmp_path, capsys):
    from spinup_poison.experiments.grid import GridRun, describe_runs

    argv = ["duel", *FAST, "--exp_name", "w", "--data_dir", str(tmp_path)]
    assert main([*argv, "--seed", "0"]) == 0
    capsys.readouterr()
    assert main([*argv, "--seed", "0", "1", "--dry_run"]) == 0
    out, err = capsys.readouterr()
    assert [os.path.basename(p) for p in out.split()] == ["w_s0", "w_s1"]  # stdout: the directories only
    assert err.strip().endswith("2 run(s): 1 finished, 1 new")
    # A checkpoint of an unfinished run, read from its files alone.
    paused = tmp_path / "paused"
    paused.mkdir()
    for name, text in (
        ("resume.pt", "x"),
        ("progress.txt", "Epoch\n"),
        ("status.json", '{"checkpoint_epoch": 4}'),
    ):
        (paused / name).write_text(text)
    runs = [
        GridRun("", s, {}, str(d)) for s, d in enumerate([tmp_path / "w" / "w_s0", paused, tmp_path / "none"])
    ]
    assert describe_runs(runs) == "3 run(s): 1 finished, 1 resumable (checkpoints at epoch 4), 1 new"


def test_plot_and_test_policy(tmp_path, capsys, monkeypatch):
    assert main(["duel", *FAST, "--seed", "0", "1", "--exp_name", "p", "--data_dir", str(tmp_path)]) == 0
    capsys.readouterr()
    out_png = tmp_path / "curve.png"
    assert main(["plot", str(tmp_path / "p"), "--smooth", "2", "--out", str(out_png)]) == 0
    assert out_png.stat().st_size > 1000 and out_png.read_bytes()[:4] == b"\x89PNG"
    from spinup_poison.utils import plotting

    drawn, save = [], plotting.save_figure
    monkeypatch.setattr(
        plotting, "save_figure", lambda fig, path, dpi=110: drawn.append(fig.axes[0]) or save(fig, path, dpi)
    )
    # the mean and a band, or the mean and each seed's own curve
    assert main(["plot", str(tmp_path / "p"), "--out", str(out_png)]) == 0
    assert main(["plot", str(tmp_path / "p"), "--per_seed", "true", "--out", str(out_png)]) == 0
    assert [(len(ax.lines), len(ax.collections)) for ax in drawn] == [(1, 1), (3, 0)]
    assert main(["test_policy", str(tmp_path / "p" / "p_s0"), "--episodes", "2"]) == 0
    assert "mean return over 2 episodes" in capsys.readouterr().out
    assert main(["test_policy", str(tmp_path / "nope")]) == 2
    assert "not a run directory" in capsys.readouterr().err


# -- every option checked before anything is created ------------------------------------------
BAD_OPTIONS = [
    (["duel", "--lr", "-1"], "--lr -1: must be > 0"),
    (["duel", "--batch_size", "0"], "--batch_size 0: must be >= 1"),
    (["duel", "--batch_size", "-3"], "--batch_size -3: must be >= 1"),
    (["duel", "--replay_size", "0"], "--replay_size 0: must be >= 1"),
    (["duel", "--update_every", "0"], "--update_every 0: must be >= 1"),
    (["duel", "--gamma", "1.5"], "--gamma 1.5: must be >= 0 and <= 1"),
    (["duel", "--gamma", "-0.1"], "--gamma -0.1: must be >= 0 and <= 1"),
    (["duel", "--num_test_episodes", "0"], "--num_test_episodes 0: must be >= 1"),
    (["duel", "--epochs", "0"], "--epochs 0: must be >= 1"),
    (["duel", "--hidden_sizes", "64,0"], "--hidden_sizes 64,0: must be >= 1"),
    (
        ["duel", "--attack", "ur", "--ur_sign", "2", "--C", "10", "--B", "1"],
        "--ur_sign 2: must be one of -1, 1",
    ),
    (["duel", "--attack", "ae", "--B", "inf"], "--attack ae needs a finite --B"),
    (["td3", "--env", "Hopper-v5", "--polyak", "1.5"], "--polyak 1.5: must be >= 0 and <= 1"),
    (
        ["sac", "--env", "Hopper-v5", "--alpha", "fast"],
        "--alpha: expected a number >= 0 or 'auto', got 'fast'",
    ),
    (
        ["ppo", "--env", "CartPole-v1", "--activation", "gelu"],
        "--activation 'gelu': must be one of tanh, relu",
    ),
    (["ppo", "--env", "CartPole-v1", "--target_kl", "0"], "--target_kl 0: must be > 0"),
    # every learner's space check runs before anything is written
    (["duel", "--env", "Hopper-v5"], "duel needs a discrete action space; Hopper-v5 has Box"),
    (["double", "--env", "Pendulum-v1"], "double needs a discrete action space; Pendulum-v1 has Box"),
    (
        ["td3", "--env", "CartPole-v1"],
        "td3 needs a continuous (Box) action space; CartPole-v1 has Discrete(2)",
    ),
    (["ddpg", "--env", "CartPole-v1"], "ddpg needs a continuous (Box) action space"),
    (["sac", "--env", "Acrobot-v1"], "sac needs a continuous (Box) action space"),
    (
        ["td3", "--env", "MountainCarContinuous-v0", "--attack", "ae", "--B", "1"],
        "--attack ae on a continuous action space needs --radius",
    ),
    (["plot", "DIR", "--smooth", "x"], "--smooth: expected an integer, got 'x'"),
    (["plot", "DIR", "--smooth", "0"], "--smooth 0: must be >= 1"),
    (
        ["plot", "DIR", "--smoth", "2"],
        "unknown option --smoth for python -m spinup_poison.run plot; did you mean --smooth?",
    ),
    (["test_policy", "RUN", "--episodes", "x"], "--episodes: expected an integer, got 'x'"),
    (["medium", "RUN", "--episodes", "0"], "--episodes 0: must be >= 1"),
]


@pytest.mark.parametrize("argv, message", BAD_OPTIONS, ids=[" ".join(a) for a, _ in BAD_OPTIONS])
def test_bad_options_are_one_line_before_anything_is_written(argv, message, capsys, tmp_path):
    argv = [str(tmp_path / "x") if a in ("DIR", "RUN") else a for a in argv]
    if argv[0] not in ("plot", "test_policy", "medium"):
        argv += ["--data_dir", str(tmp_path / "data")]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("error: ") and message in err, err
    assert err.count("\n") == 1
    assert not (tmp_path / "data").exists()  # no run directory, nothing that blocks a rerun


def test_bad_option_in_a_real_process_has_no_traceback_and_no_directory(tmp_path):
    # One flag in a real process (nothing an import prints reaches stderr), the others through main.
    for flags, real in (
        (["--lr", "-1"], True),
        (["--batch_size", "0"], False),
        (["--env", "Hopper-v5"], False),
    ):
        proc = run_command(["duel", *flags, "--data_dir", tmp_path], real_process=real)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_help_shows_ranges(capsys):
    assert main(["duel", "--help"]) == 0
    out = capsys.readouterr().out
    assert "Valid: > 0." in out and "Valid: >= 0 and <= 1." in out


# -- a failed run never blocks a rerun -----------------------------------------------------------
def test_failed_run_is_marked_kept_and_retrained_with_restart(tmp_path, capsys, monkeypatch):
    from spinup_poison.algos import dqn

    argv = ["duel", *FAST, "--seed", "0", "1", "--exp_name", "f", "--data_dir", str(tmp_path)]
    real_update = dqn.DQNAgent.update

    def failing_update(self, batch):
        if self.cfg.seed == 1:
            raise RuntimeError("critic loss is nan")
        return real_update(self, batch)

    monkeypatch.setattr(dqn.DQNAgent, "update", failing_update)
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert "f_s1 failed: RuntimeError: critic loss is nan" in captured.err
    assert "1 (1 failed)" in captured.out  # the table shows it
    status = json.load(open(tmp_path / "f" / "f_s1" / "status.json"))
    assert status["state"] == "failed" and status["error"] == "RuntimeError: critic loss is nan"
    assert status["epoch"] == 1
    assert json.load(open(tmp_path / "f" / "f_s0" / "status.json"))["state"] == "finished"
    monkeypatch.setattr(dqn.DQNAgent, "update", real_update)
    assert main(argv) == 1  # the same command: s0 is reused, s1 is kept as it failed, and said so
    out = capsys.readouterr().out
    assert "f_s0: finished earlier" in out
    assert "f_s1: failed earlier (RuntimeError: critic loss is nan, in epoch 1); its files are kept" in out
    assert json.load(open(tmp_path / "f" / "f_s1" / "status.json"))["state"] == "failed"
    assert main(argv + ["--restart"]) == 0  # s1 starts afresh and finishes; s0 is still reused
    assert "f_s0: finished earlier" in capsys.readouterr().out
    assert json.load(open(tmp_path / "f" / "f_s1" / "status.json"))["state"] == "finished"
    assert (tmp_path / "f" / "f_s1" / "summary.json").exists()


# -- fidelity: pi_dagger per seed, the stronger UR sign ------------------------------------------
def test_each_seed_draws_its_own_target_policy(tmp_path):
    argv = [
        "duel",
        *FAST,
        "--attack",
        "ae",
        "--B",
        "5",
        "--seed",
        "0",
        "1",
        "--exp_name",
        "ts",
        "--data_dir",
        str(tmp_path),
    ]
    assert main(argv) == 0
    seeds = [json.load(open(tmp_path / "ts" / f"ts_s{s}" / "config.json"))["target_seed"] for s in (0, 1)]
    assert seeds == [0, 1]
    assert (
        main(
            [
                "duel",
                *FAST,
                "--attack",
                "ae",
                "--B",
                "5",
                "--seed",
                "3",
                "--target_seed",
                "7",
                "--output_dir",
                str(tmp_path / "fixed"),
            ]
        )
        == 0
    )
    assert json.load(open(tmp_path / "fixed" / "config.json"))["target_seed"] == 7


def test_table_names_the_stronger_ur_sign(tmp_path, capsys):
    from spinup_poison.experiments.grid import GridRun, format_table, summarize

    runs, results = [], []
    for sign, v in ((1, 120.0), (-1, 80.0)):
        runs.append(GridRun(f"sign-{sign}", 0, {"attack": "ur", "ur_sign": sign, "C": 0.01, "seed": 0}, ""))
        results.append(
            {
                "V": v,
                "corrupted_steps": 3,
                "C": 8,
                "max_abs_delta": 5.0,
                "max_episode_abs_delta": 5.0,
                "B": 5.0,
                "E": None,
                "wall_time_s": 1.0,
            }
        )
    runs.append(GridRun("atk-ae", 0, {"attack": "ae", "seed": 0}, ""))
    results.append(dict(results[0], V=10.0))
    table = summarize(runs, results)
    stronger = {r["variant"]: r.get("ur_stronger") for r in table}
    assert stronger == {"sign-1": False, "sign--1": True, "atk-ae": None}
    text = format_table(table)
    assert "sign--1 (stronger UR sign)" in text and "sign-1 (stronger" not in text


def test_save_figure_writes_the_same_bytes_for_the_same_figure(tmp_path):
    from spinup_poison.utils.plotting import plt, save_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1, 2], [1, 0, 2])
    for ext in ("pdf", "png"):
        first, second = tmp_path / f"a.{ext}", tmp_path / f"b.{ext}"
        save_figure(fig, str(first))
        save_figure(fig, str(second))
        assert first.read_bytes() == second.read_bytes()  # no creation date: a regenerated figure diffs clean
        assert b"CreationDate" not in first.read_bytes()  # the two saves may share a second
    plt.close(fig)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "a.pdf",
        "a.png",
        "b.pdf",
        "b.png",
    ]  # no temporary left
