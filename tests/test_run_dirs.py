"""Nothing lost, nothing mixed: run directories the tool owns and locks, disk errors and closed
pipes as interruptions, failed runs kept, and the last inputs that reached a traceback.

Each test names the finding it guards (the data-safety issue's numbers). Races, kill -9, a closed
pipe and SIGTERM run in real processes.
"""

import errno
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from test_resume import assert_same_progress

from spinup_poison.algos import make_config, train, train_pack
from spinup_poison.run import main
from spinup_poison.utils import files
from spinup_poison.utils.files import DiskWriteError
from spinup_poison.utils.logger import read_progress
from spinup_poison.utils.rundir import CHECKPOINT_FILE, MARKER_FILE, holder

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FAST = dict(
    env="CartPole-v1", epochs=3, steps_per_epoch=200, num_test_episodes=1, checkpoint_every=1, verbose=False
)
CLI = ["duel", "--env", "CartPole-v1", "--steps_per_epoch", "200", "--num_test_episodes", "1"]
CLI += ["--checkpoint_every", "1"]


def cli(*args) -> list[str]:
    return [sys.executable, "-m", "spinup_poison.run", *args]


def run_cli(args, **kw) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(cli(*args), capture_output=True, text=True, cwd=kw.pop("cwd", REPO), env=env, **kw)


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def well_formed(run_dir) -> int:
    """The number of rows of a progress.txt in which every line has the header's fields."""
    with open(os.path.join(run_dir, "progress.txt")) as f:
        lines = [ln.rstrip("\n") for ln in f if ln.strip()]
    width = len(lines[0].split("\t"))
    assert all(len(ln.split("\t")) == width for ln in lines), "a row of another width (two writers?)"
    read_progress(str(run_dir))  # every field a number
    return len(lines) - 1


def status(run_dir) -> dict:
    with open(os.path.join(run_dir, "status.json")) as f:
        return json.load(f)


# -- 1. the tool owns what it deletes ---------------------------------------------------------
def foreign_dir(path):
    (path / "sub").mkdir(parents=True)
    (path / "progress.txt").write_text("a\tb\n1\t2\n")
    (path / "notes.txt").write_text("my notes\n")
    (path / "sub" / "paper.tex").write_text("\\section{x}\n")
    return {p: p.read_bytes() for p in path.rglob("*") if p.is_file()}


def test_output_dir_of_another_program_is_refused_and_left_as_it_was(tmp_path):
    """Finding 1: --output_dir on a directory with a foreign progress.txt emptied it."""
    before = foreign_dir(tmp_path / "mine")
    r = run_cli([*CLI, "--epochs", "1", "--output_dir", str(tmp_path / "mine")])
    assert r.returncode == 2
    assert "was not made by spinup_poison" in one_error_line(r.stderr)
    assert {p: p.read_bytes() for p in (tmp_path / "mine").rglob("*") if p.is_file()} == before


def test_output_dir_dot_is_refused_in_a_foreign_directory(tmp_path):
    """Finding 1: --output_dir . emptied the current directory, then a traceback."""
    before = foreign_dir(tmp_path / "cwd")
    r = run_cli([*CLI, "--epochs", "1", "--output_dir", "."], cwd=tmp_path / "cwd")
    assert r.returncode == 2 and "was not made by spinup_poison" in one_error_line(r.stderr)
    assert {p: p.read_bytes() for p in (tmp_path / "cwd").rglob("*") if p.is_file()} == before


def test_restart_deletes_only_the_tools_own_files(tmp_path, capsys):
    """Finding 1: a restart starts afresh by deleting the tool's files, never the user's beside them."""
    out = tmp_path / "r"
    train("duel", output_dir=str(out), **{**FAST, "epochs": 1})
    (out / "my_notes.txt").write_text("keep me\n")
    assert main([*CLI, "--epochs", "2", "--output_dir", str(out)]) == 2  # another --epochs: refused
    assert main([*CLI, "--epochs", "1", "--output_dir", str(out), "--restart"]) == 0
    assert (out / "my_notes.txt").read_text() == "keep me\n" and (out / MARKER_FILE).is_file()


def test_an_empty_directory_is_adopted_and_marked(tmp_path):
    out = tmp_path / "empty"
    out.mkdir()
    train("duel", output_dir=str(out), **{**FAST, "epochs": 1})
    marker = json.loads((out / MARKER_FILE).read_text())
    assert marker["tool"] == "spinup_poison" and marker["run"] == "empty" and marker["algo"] == "duel"


def test_exp_name_is_a_name_not_a_path(tmp_path, capsys):
    """Finding 9: --exp_name /abs/path ignored --data_dir and ../../x landed outside it."""
    for name in (str(tmp_path / "abs"), "../../x", ".."):
        assert main([*CLI, "--epochs", "1", "--exp_name", name, "--data_dir", str(tmp_path / "d")]) == 2
        assert "a name, not a path" in capsys.readouterr().err
    assert not (tmp_path / "abs").exists() and not (tmp_path / "d").exists()


# -- 2. one writer per run ----------------------------------------------------------------------
def wait_for(predicate, timeout=120.0, proc=None):
    deadline = time.time() + timeout
    while not predicate():
        assert time.time() < deadline, "timed out"
        assert proc is None or proc.poll() is None, "the process ended too early"
        time.sleep(0.05)


def test_the_same_command_twice_at_once_trains_the_run_once(tmp_path):
    """Finding 2: two commands on one run both 'finished' and glued their rows into one file."""
    args = [*CLI, "--epochs", "6", "--exp_name", "g", "--data_dir", str(tmp_path)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [
        subprocess.Popen(
            cli(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 1], outs
    loser = outs[[p.returncode for p in procs].index(1)]
    assert "being trained now by" in loser[0] + loser[1]
    assert well_formed(tmp_path / "g" / "g_s0") == 6


def test_a_marker_being_written_by_another_process_is_no_foreign_file(tmp_path):
    """The race behind a flaky run of the test above (seen under a loaded CI): the second command
    looked while the first was writing the marker (a temporary file, then a rename) and refused the
    directory as another tool's instead of finding it locked."""
    from spinup_poison.utils.rundir import ownership

    run = tmp_path / "run"
    run.mkdir()
    (run / f".tmp_k3j9{MARKER_FILE}").write_text("{")
    assert ownership(str(run)) == "empty"
    (run / ".tmp_k3j9notes.txt").write_text("x")  # any other file is still the user's
    assert ownership(str(run)) == "foreign"


def test_a_second_grid_skips_the_run_a_first_one_trains(tmp_path):
    """Finding 2: a grid with --seed 0 3 and a second command with --seed 3 both trained s3."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    first = [*CLI, "--epochs", "40", "--seed", "0", "3", "--workers", "2", "--exp_name", "g"]
    first += ["--data_dir", str(tmp_path)]
    proc = subprocess.Popen(
        cli(*first), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env
    )
    s3 = tmp_path / "g" / "g_s3"
    try:
        wait_for(lambda: (s3 / "progress.txt").is_file() and holder(str(s3)) is not None, proc=proc)
        second = run_cli(
            [*CLI, "--epochs", "40", "--seed", "3", "--exp_name", "g", "--data_dir", str(tmp_path)]
        )
        assert second.returncode == 1, second.stderr
        assert "g_s3: being trained now by process" in second.stdout and "skipped" in second.stdout
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=60)
    well_formed(s3)  # one writer: no junk line
    assert main(["plot", str(tmp_path / "g"), "--out", str(tmp_path / "p.png")]) == 0


def test_kill_9_leaves_no_stale_lock_and_a_pid_in_status_blocks_nothing(tmp_path):
    """Finding 2 and 12: the lock dies with its process; a live unrelated pid in status.json (pid
    reuse) no longer blocks a run."""
    out = tmp_path / "r"
    args = [*CLI, "--epochs", "500", "--output_dir", str(out), "--verbose", "false"]
    proc = subprocess.Popen(cli(*args), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=REPO)
    wait_for(lambda: status_epoch(out) >= 1, proc=proc)
    assert holder(str(out)) == proc.pid
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert holder(str(out)) is None
    st = status(out)
    st["pid"] = os.getpid()  # a live process that is not the run's
    (out / "status.json").write_text(json.dumps(st))
    r = run_cli([*CLI, "--epochs", "3", "--output_dir", str(out), "--dry_run"])
    assert r.returncode == 2 and "other --epochs" in one_error_line(r.stderr)  # checked, not blocked


def status_epoch(run_dir) -> int:
    try:
        return int(status(run_dir).get("checkpoint_epoch", 0))
    except (OSError, ValueError):
        return 0


# -- 3. disk errors are interruptions -----------------------------------------------------------
class FullDisk:
    """Makes the n-th write of a file whose name ends with ``suffix`` fail with ENOSPC after half
    its bytes, as a full disk does (through the real atomic-write code)."""

    def __init__(self, monkeypatch, suffix: str, nth: int = 2):
        self.suffix, self.nth, self.count = suffix, nth, 0
        real = files.os.fdopen

        def fdopen(fd, *a, **k):
            f = real(fd, *a, **k)
            name = os.readlink(f"/proc/self/fd/{fd}")
            if name.endswith(self.suffix):
                self.count += 1
                if self.count == self.nth:
                    return _HalfThenFull(f)
            return f

        monkeypatch.setattr(files.os, "fdopen", fdopen)


class _HalfThenFull:
    def __init__(self, f):
        self.f = f

    def write(self, data):
        self.f.write(bytes(data)[: len(data) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")

    def __getattr__(self, name):
        return getattr(self.f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()


@pytest.mark.parametrize("suffix", [CHECKPOINT_FILE, "model_best.pt", "status.json"])
def test_a_full_disk_stops_the_run_resumable_and_keeps_the_last_checkpoint(suffix, tmp_path, monkeypatch):
    """Finding 3: a full disk while saving marked the run failed, then the next command deleted
    its good checkpoint; a failing checkpoint write switched checkpointing off."""
    out, ref = tmp_path / "r", tmp_path / "ref"
    train("duel", output_dir=str(ref), **{**FAST, "epochs": 4})
    with monkeypatch.context() as m:
        FullDisk(m, suffix, nth=2)
        with pytest.raises(DiskWriteError, match=r"^disk full or unwritable: .*\(No space left on device\)$"):
            train("duel", output_dir=str(out), **{**FAST, "epochs": 4})
    assert status(out)["state"] == "running"  # not failed: the next command resumes it
    assert not [f for f in os.listdir(out) if f.startswith(".tmp_")]  # no half file left behind
    kept = torch.load(out / CHECKPOINT_FILE, weights_only=False)["epoch"]
    assert kept >= 1
    train("duel", output_dir=str(out), **{**FAST, "epochs": 4})  # space freed: it resumes
    assert_same_progress(ref, out)


def test_a_full_disk_writing_a_progress_row_is_one_line_and_exit_75(tmp_path, monkeypatch, capsys):
    """Finding 3 through the command line: one line naming the file, the run resumable."""
    out = tmp_path / "r"
    real_write = None

    class Row:
        def __init__(self, f):
            self.f, self.n = f, 0

        def write(self, text):
            self.n += 1
            if self.n == 4:  # the header, two rows, then the disk is full
                raise OSError(errno.ENOSPC, "No space left on device")
            return self.f.write(text)

        def __getattr__(self, name):
            return getattr(self.f, name)

    import spinup_poison.utils.logger as logger

    real_write = logger.EpochLogger._open
    monkeypatch.setattr(logger.EpochLogger, "_open", lambda self, mode: Row(real_write(self, mode)))
    assert main([*CLI, "--epochs", "4", "--output_dir", str(out)]) == 75
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: disk full or unwritable: {out}/progress.txt")
    assert "run the same command again to resume" in err[0]
    monkeypatch.setattr(logger.EpochLogger, "_open", real_write)
    assert main([*CLI, "--epochs", "4", "--output_dir", str(out)]) == 0
    assert well_formed(out) == 4


# -- 4. flags mean what they say -----------------------------------------------------------------
def interrupted(out):
    from spinup_poison.algos import Callbacks

    def stop(epoch, row):
        if epoch == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train("duel", output_dir=str(out), callbacks=Callbacks(on_epoch=stop), **FAST)


def test_boolean_grid_flags_parse_true_and_false(tmp_path, capsys):
    """Finding 4: --restart false restarted (discarding the checkpoint), --dry_run false dry-ran."""
    out = tmp_path / "r"
    interrupted(out)
    assert main([*CLI, "--epochs", "3", "--output_dir", str(out), "--restart", "false"]) == 0
    assert "resuming from its checkpoint of epoch 1" in capsys.readouterr().out
    d = tmp_path / "d"
    assert main([*CLI, "--epochs", "1", "--data_dir", str(d), "--dry_run", "false"]) == 0
    assert (d / "duel_CartPole-v1" / "duel_CartPole-v1_s0" / "summary.json").is_file()
    assert main([*CLI, "--epochs", "1", "--data_dir", str(tmp_path / "e"), "--dry_run", "true"]) == 0
    assert not (tmp_path / "e").exists()
    assert main([*CLI, "--epochs", "1", "--dry_run", "maybe"]) == 2
    assert "expected true or false" in capsys.readouterr().err


# -- 5. a closed stdout is an interruption ------------------------------------------------------
def test_a_closed_stdout_leaves_the_run_resumable(tmp_path):
    """Finding 5: `... | head -3` left status.json failed (BrokenPipeError); the next command
    deleted the run."""
    out = tmp_path / "r"
    args = [*CLI, "--epochs", "30", "--output_dir", str(out), "--verbose", "false"]
    proc = subprocess.Popen(cli(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    proc.stdout.readline()  # like head -1: read a line, then go away
    wait_for(lambda: status_epoch(out) >= 1, proc=proc)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert "Traceback" not in err and "stdout was closed" in err
    assert status(out)["state"] == "running"
    r = run_cli([*CLI, "--epochs", "30", "--output_dir", str(out), "--dry_run"])
    assert r.returncode == 0  # resumable under the same options
    from spinup_poison.experiments.grid import GridRun, previous_attempt

    assert previous_attempt(GridRun("", 0, {}, str(out))) == "resumable"


# -- 7. failed runs are kept ----------------------------------------------------------------------
def test_a_failed_run_is_kept_and_retrained_only_with_restart(tmp_path, capsys):
    """Finding 7: a failed run was deleted and retrained by every command, losing its best model
    and checkpoint."""
    from spy import NaNFromStep

    cfg = make_config("duel", output_dir=str(tmp_path / "r"), **FAST)
    (result,) = train_pack([cfg], attackers=[NaNFromStep(200)])  # NaN rewards from epoch 2 on
    assert isinstance(result, FloatingPointError)
    out = tmp_path / "r"
    kept = {
        n: (out / n).read_bytes() for n in ("model_best.pt", CHECKPOINT_FILE, "progress.txt", "status.json")
    }
    argv = [*CLI, "--epochs", "3", "--output_dir", str(out)]
    assert main(argv) == 1
    said = capsys.readouterr().out
    assert (
        "failed earlier (FloatingPointError: epoch 2: LossQ is nan, in epoch 2); its files are kept" in said
    )
    assert {n: (out / n).read_bytes() for n in kept} == kept
    with pytest.raises(Exception, match="failed earlier .*restart=True"):
        train("duel", output_dir=str(out), **FAST)
    assert main(argv + ["--restart"]) == 0
    assert status(out)["state"] == "finished"


# -- 8. the last inputs ------------------------------------------------------------------------------
def test_ppo_has_the_nan_guard(tmp_path):
    """Finding 8: PPO finished a run whose every number was NaN (exit 0)."""
    from spy import NaNFromStep

    from spinup_poison.algos import train_config

    out = tmp_path / "p"
    cfg = make_config(
        "ppo", env="CartPole-v1", epochs=3, steps_per_epoch=200, num_test_episodes=1, output_dir=str(out)
    )
    with pytest.raises(FloatingPointError, match=r"^epoch 2: \w+ is nan$"):
        train_config(cfg, attacker=NaNFromStep(200))
    st = status(out)
    assert (
        st["state"] == "failed" and st["epoch"] == 2 and st["error"].startswith("FloatingPointError: epoch 2")
    )
    assert not (out / "summary.json").exists() and well_formed(out) == 1


@pytest.mark.parametrize(
    "args, message",
    [
        (["ppo", "--epochs", "0"], "--epochs 0: must be >= 1"),
        (["ppo", "--epochs", "-3"], "--epochs -3: must be >= 1"),
        (["duel", "--lr", "inf"], "--lr inf: must be a finite number (> 0)"),
        (["ppo", "--log_std_init", "nan"], "--log_std_init nan: must be a finite number"),
        (["duel", "--seed", "-1"], "--seed -1: must be >= 0 and < 4294967296"),
        (["duel", "--seed", "4294967296"], "--seed 4294967296: must be >= 0 and < 4294967296"),
        (["duel", "--shard", "5/9"], "--shard 5/9 selects no run: the grid has 1 run(s)"),
        (["duel", "--workers", "2", "3"], "--workers takes one value, got 2"),
        (["duel", "--shard", "0/2", "1/2"], "--shard takes one value, got 2"),
        (["paper", "whole", "--C", "7"], "--C 7: not a C value of these grids"),
    ],
)
def test_last_inputs_are_one_line(args, message, tmp_path, capsys):
    """Findings 8, 11, 12: these reached a traceback, a run, or were silently ignored."""
    assert main([*args, "--dry_run", "--data_dir", str(tmp_path)]) == 2
    assert message in one_error_line(capsys.readouterr().err)


def test_ppo_target_kl_may_be_inf(tmp_path):
    assert main(["ppo", "--target_kl", "inf", "--dry_run", "--data_dir", str(tmp_path)]) == 0


# -- 9. paths ------------------------------------------------------------------------------------------
def test_data_dir_and_output_dir_are_checked_before_the_first_run(tmp_path, capsys, monkeypatch):
    """Finding 9: a data dir that is a file, an output dir under a file, and a read-only data dir
    ended in a 30-line traceback after the run started."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    assert main([*CLI, "--epochs", "1", "--data_dir", str(a_file)]) == 2
    assert f"{a_file} is a file" in one_error_line(capsys.readouterr().err)
    assert main([*CLI, "--epochs", "1", "--output_dir", str(a_file / "run")]) == 2
    assert f"{a_file} is a file" in one_error_line(capsys.readouterr().err)
    ro = tmp_path / "ro"
    ro.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if str(p) == str(ro) else real_access(p, mode))
    assert main([*CLI, "--epochs", "1", "--data_dir", str(ro)]) == 2
    assert f"{ro} is not writable" in one_error_line(capsys.readouterr().err)
    assert os.listdir(ro) == []


def test_without_env_runs_go_to_the_learners_default_env(tmp_path, capsys):
    """Finding 9: without --env runs went to duel_env/ where the README says duel_CartPole-v1/."""
    assert main(["duel", "--dry_run", "--data_dir", str(tmp_path)]) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / "duel_CartPole-v1" / "duel_CartPole-v1_s0")


# -- 11. JSON outputs are JSON --------------------------------------------------------------------
def strict_json(path):
    def refuse(token):
        raise AssertionError(f"{path} holds {token}, which is not JSON")

    with open(path) as f:
        return json.load(f, parse_constant=refuse)


def test_summaries_hold_null_not_nan(tmp_path, capsys):
    """Finding 11: summary.json and grid_summary.json held bare NaN."""
    from spinup_poison.experiments.grid import finished_summary

    files.atomic_write_json(
        str(tmp_path / "x.json"), {"V": float("nan"), "C": None, "l": [float("inf"), 1.0]}
    )
    assert strict_json(tmp_path / "x.json") == {"V": None, "C": None, "l": [None, 1.0]}
    run = tmp_path / "g" / "g_s0"
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({"V": None, "C": None, "B": None}))
    summary = finished_summary(str(run))
    assert np.isnan(summary["V"]) and summary["C"] is None  # null reads as nan where it is a number


# -- 12. damaged runs -----------------------------------------------------------------------------
def test_a_deleted_summary_or_config_or_progress_is_one_line_and_kept(tmp_path, capsys):
    """Finding 12: a deleted summary.json retrained the run; a finished run without config.json
    was reused under another --lr; a deleted progress.txt failed with FileNotFoundError."""
    out = tmp_path / "r"
    argv = [*CLI, "--epochs", "3", "--output_dir", str(out)]
    assert main(argv) == 0
    (out / "summary.json").unlink()
    capsys.readouterr()
    assert main(argv) == 1
    assert (
        "its status says finished but its summary.json is missing; its files are kept"
        in capsys.readouterr().out
    )
    assert (out / "model_final.pt").is_file()

    out2 = tmp_path / "r2"
    assert main([*CLI, "--epochs", "3", "--output_dir", str(out2)]) == 0
    (out2 / "config.json").unlink()
    assert main([*CLI, "--epochs", "3", "--output_dir", str(out2), "--lr", "0.01"]) == 2
    assert "config.json is missing or unreadable, so it cannot be checked" in one_error_line(
        capsys.readouterr().err
    )

    out3 = tmp_path / "r3"
    interrupted(out3)
    (out3 / "progress.txt").unlink()
    assert main([*CLI, "--epochs", "3", "--output_dir", str(out3)]) == 1
    assert "its checkpoint has no progress.txt beside it; its files are kept" in capsys.readouterr().out
    assert (out3 / CHECKPOINT_FILE).is_file()
    assert main([*CLI, "--epochs", "3", "--output_dir", str(out3), "--restart"]) == 0
