"""Runs that survive: a run killed with SIGKILL and rerun by the same command continues from its
checkpoint and ends exactly as an uninterrupted run; the NaN guard; --restart; config
mismatches; a grid on a real local Ray whose worker is killed (disk errors, locks and ownership:
tests/test_run_dirs.py)."""

import json
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from spinup_poison.algos import make_config, train, train_pack
from spinup_poison.run import main
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress
from spinup_poison.utils.rundir import CHECKPOINT_FILE

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CASES = {
    "duel": [
        "duel",
        "--env",
        "CartPole-v1",
        "--attack",
        "ae",
        "--B",
        "5",
        "--C",
        "0.05",
        "--epochs",
        "5",
        "--steps_per_epoch",
        "400",
        "--num_test_episodes",
        "2",
    ],
    "td3": [
        "td3",
        "--env",
        "Hopper-v5",
        "--attack",
        "ae",
        "--preset",
        "paper",
        "--epochs",
        "4",
        "--steps_per_epoch",
        "300",
        "--start_steps",
        "100",
        "--update_after",
        "100",
        "--hidden_sizes",
        "32,32",
        "--num_test_episodes",
        "1",
        "--max_ep_len",
        "150",
    ],
    "ppo": [
        "ppo",
        "--env",
        "CartPole-v1",
        "--attack",
        "ae",
        "--B",
        "5",
        "--C",
        "0.05",
        "--epochs",
        "5",
        "--steps_per_epoch",
        "600",
        "--num_test_episodes",
        "2",
    ],
}


def command(case, out):
    return [
        sys.executable,
        "-m",
        "spinup_poison.run",
        *CASES[case],
        "--seed",
        "0",
        "--checkpoint_every",
        "1",
        "--output_dir",
        str(out),
        "--verbose",
        "false",
    ]


def rows(path):
    with open(os.path.join(path, "progress.txt")) as f:
        return len([ln for ln in f if ln.strip()]) - 1 if os.path.exists(path) else 0


def assert_same_progress(a, b):
    pa, pb = read_progress(str(a)), read_progress(str(b))
    assert list(pa) == list(pb)
    for col in pa:
        if col not in TIME_COLUMNS:
            np.testing.assert_array_equal(pa[col], pb[col], err_msg=col)


@pytest.mark.parametrize("case", sorted(CASES))
def test_kill_9_then_rerun_equals_an_uninterrupted_run(case, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    assert main(command(case, tmp_path / "ref")[3:]) == 0  # the reference, uninterrupted, in this process
    run = tmp_path / "run"
    proc = subprocess.Popen(
        command(case, run), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=REPO
    )
    deadline = time.time() + 120
    while not (run / "progress.txt").exists() or rows(run) < 2:  # at least two epochs, then a random step
        assert proc.poll() is None and time.time() < deadline, "the run ended before it could be killed"
        time.sleep(0.02)
    time.sleep(random.Random(case).uniform(0.05, 0.4))
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (run / "summary.json").exists(), "killed too late: the run had finished"
    counted = torch.load(run / CHECKPOINT_FILE, weights_only=False)["run"]["cpu_elapsed"]
    again = subprocess.run(command(case, run), capture_output=True, text=True, env=env, cwd=REPO)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "resuming from its checkpoint of epoch" in again.stdout
    assert_same_progress(tmp_path / "ref", run)
    s_ref, s_run = json.load(open(tmp_path / "ref" / "summary.json")), json.load(open(run / "summary.json"))
    for key in ("V", "V_epoch", "corrupted_steps", "sum_abs_delta", "max_episode_abs_delta", "total_steps"):
        assert s_ref[key] == s_run[key], key
    assert not (run / CHECKPOINT_FILE).exists()  # a finished run keeps no resume state
    assert 0 < counted < s_run["cpu_time_s"]  # the killed attempt's CPU seconds, up to its checkpoint


FAST = dict(
    env="CartPole-v1", epochs=3, steps_per_epoch=200, num_test_episodes=1, checkpoint_every=1, verbose=False
)


def test_nan_stops_that_run_only_and_keeps_its_checkpoint(tmp_path):
    from spy import NaNFromStep

    cfgs = [make_config("duel", seed=s, output_dir=str(tmp_path / f"m{s}"), **FAST) for s in (0, 1)]
    results = train_pack(cfgs, attackers=[None, NaNFromStep(200)])  # NaN rewards from epoch 2 on
    assert isinstance(results[0], dict)
    assert isinstance(results[1], FloatingPointError) and str(results[1]) == "epoch 2: LossQ is nan"
    status = json.load(open(tmp_path / "m1" / "status.json"))
    assert status["state"] == "failed" and status["error"] == "FloatingPointError: epoch 2: LossQ is nan"
    kept = torch.load(tmp_path / "m1" / CHECKPOINT_FILE, weights_only=False)
    assert kept["epoch"] == 1  # the last good checkpoint, and the best model of epoch 1
    assert torch.load(tmp_path / "m1" / "model_best.pt", weights_only=True)["epoch"] == 1
    assert rows(tmp_path / "m1") == 1


def test_nan_observation_stops_the_run_with_one_line(tmp_path):
    import gymnasium as gym

    import spinup_poison.algos.common as common

    class Broken(gym.Wrapper):
        def step(self, a):
            o, r, term, trunc, info = self.env.step(a)
            return o * np.nan, r, term, trunc, info

    real = common.make_env
    try:
        common.make_env = lambda env_id: Broken(real(env_id))
        with pytest.raises(FloatingPointError, match=r"^epoch 1: the observation holds nan or inf$"):
            train("duel", output_dir=str(tmp_path / "r"), **FAST)
    finally:
        common.make_env = real
    assert json.load(open(tmp_path / "r" / "status.json"))["state"] == "failed"


def _interrupt_after(epoch):
    from spinup_poison.algos import Callbacks

    def on_epoch(e, row):
        if e == epoch:
            raise KeyboardInterrupt

    return Callbacks(on_epoch=on_epoch)


def interrupted_run(out) -> list:
    """A duel run (FAST) interrupted in its second epoch (its checkpoint: epoch 1), and the CLI
    flags of the same run."""
    with pytest.raises(KeyboardInterrupt):
        train("duel", output_dir=str(out), callbacks=_interrupt_after(2), **FAST)
    cli = "duel --env CartPole-v1 --epochs 3 --steps_per_epoch 200 --num_test_episodes 1 --checkpoint_every 1"
    return cli.split() + ["--output_dir", str(out)]


def test_resume_refuses_other_options_but_not_display_ones(tmp_path, capsys):
    out = tmp_path / "r"
    argv = interrupted_run(out)
    assert main(argv + ["--lr", "0.001"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds a run with other --lr; give the same values to resume it" in err
    assert main(argv + ["--verbose", "false", "--save_freq", "1"]) == 0  # display options do not count
    assert "resuming from its checkpoint of epoch 1" in capsys.readouterr().out  # epoch 2 was interrupted
    assert rows(out) == 3


def test_a_finished_run_is_reused_only_under_its_own_options(tmp_path, capsys):
    out = tmp_path / "r"
    argv = interrupted_run(out)
    assert main(argv) == 0
    summary = (out / "summary.json").read_text()
    capsys.readouterr()
    assert main(argv + ["--gamma", "0.9"]) == 2  # a grid would otherwise hand back the old summary
    err = capsys.readouterr().err
    assert (
        err.count("\n") == 1
        and "holds a finished run with other --gamma; give the same values to reuse" in err
    )
    assert (out / "summary.json").read_text() == summary  # nothing written is lost
    assert main(argv + ["--verbose", "false"]) == 0
    assert "finished earlier, summary reused" in capsys.readouterr().out


def test_a_resumed_run_counts_the_cpu_seconds_its_checkpoint_holds(tmp_path, capsys):
    cli = interrupted_run(tmp_path / "r")
    path = tmp_path / "r" / CHECKPOINT_FILE
    payload = torch.load(path, weights_only=False)
    assert 0 < payload["run"]["cpu_elapsed"] < 60
    payload["run"]["cpu_elapsed"] = 1e6  # as if the first attempt had trained for 1e6 CPU-seconds
    torch.save(payload, path)
    t0 = time.process_time()
    assert main(cli) == 0
    this_attempt = time.process_time() - t0
    summary = json.load(open(tmp_path / "r" / "summary.json"))
    assert 1e6 < summary["cpu_time_s"] <= 1e6 + this_attempt


def test_restart_discards_the_checkpoint(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(interrupted_run(out) + ["--restart"]) == 0
    assert "--restart discards its earlier attempt; starting it afresh" in capsys.readouterr().out
    assert json.load(open(out / "summary.json"))["epochs"] == 3


def test_pack_members_resume_together(tmp_path, capsys):
    argv = [
        "duel",
        "--env",
        "CartPole-v1",
        "--epochs",
        "3",
        "--steps_per_epoch",
        "200",
        "--num_test_episodes",
        "1",
        "--seed",
        "0",
        "1",
        "--pack",
        "2",
        "--checkpoint_every",
        "1",
        "--exp_name",
        "p",
        "--data_dir",
    ]
    assert main(argv + [str(tmp_path / "ref")]) == 0
    cfgs = [
        make_config("duel", seed=s, output_dir=str(tmp_path / "run" / "p" / f"p_s{s}"), **FAST)
        for s in (0, 1)
    ]
    with pytest.raises(KeyboardInterrupt):
        train_pack(cfgs, callbacks=_interrupt_after(2))
    capsys.readouterr()
    assert main(argv + [str(tmp_path / "run")]) == 0
    assert capsys.readouterr().out.count("resuming from its checkpoint of epoch 1") == 2
    for s in (0, 1):
        assert_same_progress(tmp_path / "ref" / "p" / f"p_s{s}", tmp_path / "run" / "p" / f"p_s{s}")


def sigterm_a_grid(tmp_path, backend_args: list) -> None:
    """Start a 2-run grid, SIGTERM its command once both runs have a checkpoint, and check that it
    stops as Ctrl-C does: status 130, its line, no worker left training, both runs resumable."""
    from spinup_poison.experiments.grid import GridRun, previous_attempt

    grid = "duel --env CartPole-v1 --epochs 500 --steps_per_epoch 200 --num_test_episodes 1 --seed 0 1"
    cmd = [sys.executable, "-m", "spinup_poison.run", *grid.split(), *backend_args, "--checkpoint_every", "1"]
    cmd += ["--exp_name", "g", "--data_dir", str(tmp_path)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "RAY_USAGE_STATS_ENABLED": "0"}
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO
    )
    runs = [tmp_path / "g" / f"g_s{s}" for s in (0, 1)]

    def checkpoint_epoch(run):
        try:
            return json.load(open(run / "status.json")).get("checkpoint_epoch", 0)
        except (OSError, ValueError):
            return 0

    deadline = time.time() + 180
    while not all(checkpoint_epoch(r) >= 1 for r in runs):
        assert proc.poll() is None and time.time() < deadline, "the grid ended before it could be stopped"
        time.sleep(0.05)
    workers = [json.load(open(r / "status.json"))["pid"] for r in runs]
    assert len(set(workers)) == 2 and proc.pid not in workers  # one worker process per run
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted: run the same command again to resume" in err
    assert "SIGTERM received" not in err  # Ray's own handler would dump a stack instead
    assert "Traceback" not in err and "EOFError" not in err  # the grid's printer thread ends quietly
    deadline = time.time() + 30
    while any(_alive(pid) for pid in workers):  # none trains on as an orphan
        assert time.time() < deadline, "a grid worker outlived its grid"
        time.sleep(0.1)
    assert [previous_attempt(GridRun("", 0, {}, str(r))) for r in runs] == ["resumable", "resumable"]


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, killed and not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except (OSError, ProcessLookupError):
        return False


def test_sigterm_to_a_grid_ends_its_workers_and_leaves_its_runs_resumable(tmp_path):
    sigterm_a_grid(tmp_path, ["--workers", "2"])


# -- Ray ---------------------------------------------------------------------------------------
ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")


def test_ray_grid_survives_a_killed_worker(tmp_path):
    base = [
        sys.executable,
        "-m",
        "spinup_poison.run",
        "duel",
        "--env",
        "CartPole-v1",
        "--epochs",
        "4",
        "--steps_per_epoch",
        "400",
        "--num_test_episodes",
        "1",
        "--attack",
        "ae",
        "--B",
        "5",
        "--C",
        "0.05",
        "--seed",
        "0",
        "1",
        "2",
        "3",
        "--checkpoint_every",
        "1",
        "--exp_name",
        "g",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "RAY_USAGE_STATS_ENABLED": "0"}
    assert main(base[3:] + ["--data_dir", str(tmp_path / "local"), "--verbose", "false"]) == 0  # here
    proc = subprocess.Popen(
        base + ["--data_dir", str(tmp_path / "ray"), "--backend", "ray"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        cwd=REPO,
    )
    victim = tmp_path / "ray" / "g" / "g_s2"
    deadline, killed = time.time() + 240, None
    while killed is None:  # the run writes its pid into its directory: kill that Ray worker mid-run
        assert proc.poll() is None and time.time() < deadline, proc.stdout.read()[-3000:]
        time.sleep(0.05)
        status = victim / "status.json"
        if status.exists() and (victim / "progress.txt").exists() and rows(victim) >= 2:
            record = json.load(open(status))
            assert record["state"] == "running", "the run finished before it could be killed"
            os.kill(record["pid"], signal.SIGKILL)
            killed = record["pid"]
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out[-3000:]
    assert "V (mean ± sample std)" in out
    for s in range(4):
        assert_same_progress(tmp_path / "local" / "g" / f"g_s{s}", tmp_path / "ray" / "g" / f"g_s{s}")
    assert "g_s2: resuming from its checkpoint of epoch" in out  # the retried task continued the run


def test_a_progress_line_the_stopped_driver_cannot_take_fails_no_run():
    """Seen under a loaded CI: after SIGTERM, Ray ended the line queue's actor first, the run's
    next progress line raised ActorDiedError inside its loop, and the run was marked failed
    instead of staying resumable."""
    from spinup_poison.experiments.ray_backend import _QueueWriter

    class GoneQueue:
        def put(self, line):
            raise RuntimeError("ActorDiedError: The actor died unexpectedly before finishing this task.")

    _QueueWriter(GoneQueue()).put("epoch 7/500")  # no exception: the line is dropped


def test_sigterm_to_a_ray_grid_stops_it_as_the_local_one(tmp_path):
    sigterm_a_grid(tmp_path, ["--backend", "ray"])
