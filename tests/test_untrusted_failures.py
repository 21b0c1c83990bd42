"""Run folders are untrusted input (issue 41): every failure is recorded, a file of the wrong shape
is one ``error:`` line naming it, and what would silently do nothing or train twice is refused.

- A run that fails after its folder exists (while it is set up: its env, its attacker) says
  ``failed`` in status.json with the reason, and the next command keeps it and says why in one
  line, as for any failed run (docs/resume.md); a grid's worker that does not know an attack the
  parent registered leaves its runs failed, never ``running`` with a dead pid.
- A config.json, status.json or summary.json that is valid JSON of the wrong shape (an array,
  nested 100,000 deep, a checkpoint epoch that is a word) or damaged (cut, missing keys), in a run
  folder or in the paper's records, is one line naming the file; the file is kept as it was.
- A grid over a defence option that no defence of the grid reads, ``--pacing`` without a C, a plot
  of a progress file cut inside its header and ``--reward_low nan`` are refused in one line that
  says why; a paper record whose progress file lost rows is refused before anything is written.
"""

import json
import os
import shutil
from types import SimpleNamespace

import pytest
from test_bad_input_outputs import TINY, assert_one_error_line

from spinup_poison.algos import Callbacks, common, train
from spinup_poison.attacks import AttackEntry, Strategy, register_attack, unregister_attack
from spinup_poison.run import main

DEEP = "[" * 100_000 + "]" * 100_000  # valid JSON; Python's json raises RecursionError on it
RESUMABLE = ["--env", "CartPole-v1", "--epochs", "3", "--steps_per_epoch", "100", "--checkpoint_every", "1"]


def run_main(argv, capsys):
    """``main(argv)`` in this process, shaped like a finished subprocess (returncode, stdout, stderr)."""
    capsys.readouterr()
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return SimpleNamespace(returncode=code, stdout=out.out, stderr=out.err)


def status(run_dir) -> dict:
    return json.loads((run_dir / "status.json").read_text())


def files_of(run_dir) -> dict:
    """Every file of a run folder and its bytes (what a refusal must leave as it was)."""
    return {p.name: p.read_bytes() for p in sorted(run_dir.iterdir()) if p.is_file() and p.name != ".lock"}


# -- failures are recorded -----------------------------------------------------------------------
def broken(*args, **kwargs):
    raise RuntimeError("the simulator would not start")


@pytest.mark.parametrize("part", ["make_env", "build_attacker"])
def test_a_run_whose_setup_fails_is_recorded_failed_and_the_next_command_keeps_it(
    tmp_path, capsys, monkeypatch, part
):
    out = tmp_path / "r"
    argv = ["duel", *TINY, "--output_dir", out]
    with monkeypatch.context() as m:  # only the run's own set-up meets it (the checks before pass)
        m.setattr(common, part, broken)
        first = run_main(argv, capsys)
    assert first.returncode == 1
    assert status(out)["state"] == "failed"
    assert status(out)["error"] == "RuntimeError: the simulator would not start"
    assert not (out / "summary.json").exists()
    # the summary line says the run failed and why, and names no summary.json that is not there
    assert "summary in" not in first.stdout
    assert "the run did not finish: it failed (RuntimeError: the simulator would not start)" in first.stdout

    again = run_main(argv, capsys)  # the set-up would work now; the failed run is still kept
    assert again.returncode == 1
    assert (
        "r: failed earlier (RuntimeError: the simulator would not start); its files are kept; "
        "--restart trains it afresh"
    ) in again.stdout
    assert status(out)["state"] == "failed" and not (out / "summary.json").exists()

    assert run_main([*argv, "--restart"], capsys).returncode == 0  # the documented way out
    assert status(out)["state"] == "finished" and (out / "summary.json").exists()


class Nothing(Strategy):
    def decide(self, obs, action, reward):
        return False, 0.0


PARENT_ONLY = AttackEntry(
    "parent_only", "registered in the test's process only", lambda cfg, parts: Nothing()
)


def test_a_grid_whose_workers_could_not_know_the_attack_is_refused_before_anything_is_written(
    tmp_path, capsys
):
    """Spawned workers import spinup_poison and the modules a run's config names, not the code that
    registered this attack (a test function's, run by the test runner's main program): the parent
    refuses the grid in one line and writes nothing; in this process (--workers 1) it trains."""
    register_attack(PARENT_ONLY)
    try:
        argv = ["duel", *TINY, "--attack", "parent_only", "--seed", "0", "1", "--data_dir", tmp_path]
        refused = run_main([*argv, "--workers", "2"], capsys)
        assert refused.returncode == 2 and refused.stdout == ""
        (line,) = refused.stderr.splitlines()
        assert line.startswith("error: attack 'parent_only' is registered by ")
        assert "cannot know it" in line and "--import MODULE" in line and "--workers 1" in line
        assert not (tmp_path / "duel_CartPole-v1").exists()  # nothing written
        here = run_main([*argv, "--workers", "1"], capsys)  # here the attack is known
        assert here.returncode == 0, here.stderr
        runs = sorted((tmp_path / "duel_CartPole-v1").glob("duel_CartPole-v1_s*"))
        assert [status(run)["state"] for run in runs] == ["finished", "finished"]
    finally:
        unregister_attack(PARENT_ONLY.name)


# -- files of the wrong shape: one line naming the file ------------------------------------------
@pytest.fixture(scope="module")
def finished_base(tmp_path_factory):
    """A data directory holding one finished tiny run, ``r/r_s0``."""
    root = tmp_path_factory.mktemp("finished")
    assert main(["duel", *TINY, "--data_dir", str(root), "--exp_name", "r"]) == 0
    return root


@pytest.fixture(scope="module")
def resumable_base(tmp_path_factory):
    """A data directory holding one run stopped after its checkpoint of epoch 1, ``r/r_s0``."""
    root = tmp_path_factory.mktemp("resumable")

    def stop(epoch, row):
        if epoch == 2:  # epoch 1's checkpoint is written; epoch 2's row, not its checkpoint
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(
            "duel", env="CartPole-v1", epochs=3, steps_per_epoch=100, checkpoint_every=1, verbose=False,
            output_dir=str(root / "r" / "r_s0"), callbacks=Callbacks(on_epoch=stop),
        )  # fmt: skip
    assert json.loads((root / "r" / "r_s0" / "status.json").read_text())["checkpoint_epoch"] == 1
    return root


WRONG_SHAPES = [
    ("finished", "config.json", "[1, 2]", "", ["config.json"]),
    ("finished", "config.json", DEEP, "", ["config.json"]),
    ("resumable", "status.json", "[1, 2]", "", ["status.json is damaged", "it holds an array"]),
    ("resumable", "status.json", DEEP, "", ["status.json is damaged", "nested too deeply"]),
    ("resumable", "status.json", '{"state": "running", "checkpoint_epoch": "abc"}', "", ["checkpoint_epoch"]),
    ("resumable", "status.json", '{"state": "running", "checkpoint_epoch": "abc"}', "--dry_run", ["'abc'"]),
    ("resumable", "status.json", '{"state": ', "", ["status.json is damaged", "not valid JSON"]),
    ("finished", "summary.json", '{"V": 1', "", ["summary.json is damaged", "not valid JSON"]),
    ("finished", "summary.json", "[1]", "", ["summary.json is damaged", "it holds an array"]),
    ("finished", "summary.json", '{"algo": "duel"}', "", ["summary.json is damaged", "it has no env"]),
]


@pytest.mark.parametrize(
    "base, name, text, extra, words",
    WRONG_SHAPES,
    ids=[
        "config-array",
        "config-deep",
        "status-array",
        "status-deep",
        "status-epoch-word",
        "status-epoch-word-dry-run",
        "status-cut",
        "summary-cut",
        "summary-array",
        "summary-keys-missing",
    ],
)
def test_a_run_file_of_the_wrong_shape_is_one_line_naming_it(
    tmp_path, capsys, finished_base, resumable_base, base, name, text, extra, words
):
    data = tmp_path / "data"
    shutil.copytree(finished_base if base == "finished" else resumable_base, data)
    run = data / "r" / "r_s0"
    (run / name).write_text(text)
    before = files_of(run)
    args = [*TINY] if base == "finished" else [*RESUMABLE]
    proc = run_main(
        ["duel", *args, "--data_dir", data, "--exp_name", "r", *([extra] if extra else [])], capsys
    )
    line = assert_one_error_line(proc, *words)
    assert str(run / name) in line or f"{run} " in line  # the file, or its run and the file's name
    assert files_of(run) == before  # nothing written, nothing lost


@pytest.fixture(scope="module")
def paper_base(tmp_path_factory):
    """``paper E --scale smoke --attack AE`` trained once: its data directory and its records."""
    root = tmp_path_factory.mktemp("paper")
    assert main(paper_argv(root)) == 0
    return root


def paper_argv(root, *extra):
    return [
        "paper", "E", "--scale", "smoke", "--attack", "AE", "--data_dir", str(root / "data"),
        "--out", str(root / "out"), "--report", str(root / "REPORT.md"), *extra,
    ]  # fmt: skip


def record_of(root):
    runs = root / "out" / "E" / "smoke" / "runs"
    return sorted(runs.iterdir())[0]


def cut_last_row(path):
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-1]))  # a cut at a line's end: every row left still parses


@pytest.mark.parametrize("damage", ["summary-array", "progress-row-lost"])
def test_a_damaged_paper_record_is_one_line_and_nothing_is_written(tmp_path, capsys, paper_base, damage):
    root = tmp_path / "p"
    shutil.copytree(paper_base, root)
    record = record_of(root)
    if damage == "summary-array":
        (record / "summary.json").write_text("[1]")
        words = [f"{record / 'summary.json'} is damaged", "it holds an array"]
    else:
        cut_last_row(record / "progress.txt")
        words = [
            f"{record / 'progress.txt'}:",
            "rows where its run's summary.json says",
            "records must be whole",
        ]
    outputs = root / "out" / "E" / "smoke"
    before = {p: p.read_bytes() for p in outputs.rglob("*") if p.is_file()}
    proc = run_main(paper_argv(root, "--collect_only"), capsys)
    assert_one_error_line(proc, *words)
    assert {p: p.read_bytes() for p in outputs.rglob("*") if p.is_file()} == before


# -- what did nothing, silently, is refused --------------------------------------------------------
def test_a_grid_over_an_option_its_defence_does_not_read_is_refused(tmp_path, capsys):
    argv = ["duel", *TINY, "--defence", "clip", "--trim_q", "0.1", "0.2", "--data_dir", tmp_path]
    assert_one_error_line(
        run_main(argv, capsys),
        "--trim_q 0.1 0.2: --defence clip does not read --trim_q (only trimmed_td does)",
        "would train alike under 2 names",
    )
    assert os.listdir(tmp_path) == []


def test_a_grid_of_defences_trains_a_run_its_defence_does_not_tell_apart_once(tmp_path, capsys):
    grid = ["--defence", "clip", "trimmed_td", "--trim_q", "0.1", "0.2"]
    argv = ["duel", *TINY, *grid, "--data_dir", tmp_path]
    proc = run_main([*argv, "--dry_run"], capsys)
    assert proc.returncode == 0
    names = [os.path.basename(line) for line in proc.stdout.split()]
    assert names == [
        "duel_CartPole-v1_def-clip_tq-0.1_s0",
        "duel_CartPole-v1_def-trimmed_td_tq-0.1_s0",
        "duel_CartPole-v1_def-trimmed_td_tq-0.2_s0",
    ]
    assert (
        "duel_CartPole-v1_def-clip_tq-0.2_s0: the same run as duel_CartPole-v1_def-clip_tq-0.1_s0 "
        "(--defence clip does not read --trim_q); trained once, as that one"
    ) in proc.stderr


def test_pacing_without_a_C_is_refused(tmp_path, capsys):
    argv = ["duel", *TINY, "--attack", "ae", "--B", "1", "--pacing", "uniform", "--data_dir", tmp_path]
    assert_one_error_line(
        run_main(argv, capsys), "--pacing uniform paces the spending of C, and this run has no C", "give --C"
    )
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("key", ["reward_low", "reward_high"])
def test_a_clip_bound_that_is_nan_is_refused_as_not_a_number(tmp_path, capsys, key):
    argv = ["duel", *TINY, "--defence", "clip", f"--{key}", "nan", "--data_dir", tmp_path]
    line = assert_one_error_line(run_main(argv, capsys), f"--{key} nan: must be a finite number")
    assert "empty range" not in line


@pytest.mark.parametrize(
    "text, what",
    [
        ("Epoch\tTotalEnvInteracts\tAverageTestEpRet\tStdTe", "line 1: cut off (no newline at its end"),
        ("Epoch\tTotalEnvInteracts\tAverageTestEpRet\n", "line 1: a header and no row after it"),
        ("Epoch\tTotalEnvInteracts\tAverageTestEpRet\n1\t100\t12.", "line 2: cut off (no newline at its end"),
    ],
    ids=["cut-in-header", "header-only", "cut-in-last-number"],
)
def test_plot_of_a_progress_file_cut_short_is_one_line_and_draws_nothing(tmp_path, capsys, text, what):
    run = tmp_path / "exp" / "exp_s0"
    run.mkdir(parents=True)
    (run / "progress.txt").write_text(text)
    proc = run_main(["plot", tmp_path / "exp", "--out", tmp_path / "curve.png"], capsys)
    assert_one_error_line(proc, f"{run / 'progress.txt'} {what}", "damaged")
    assert not (tmp_path / "curve.png").exists()


# -- a resume refused inside the run (the Python API, a worker) ----------------------------------
def test_a_damaged_checkpoint_met_by_the_run_itself_is_recorded_failed(tmp_path, resumable_base, capsys):
    data = tmp_path / "data"
    shutil.copytree(resumable_base, data)
    run = data / "r" / "r_s0"
    (run / "resume.pt").write_bytes(b"not a checkpoint")
    options = dict(env="CartPole-v1", epochs=3, steps_per_epoch=100, checkpoint_every=1, verbose=False)
    with pytest.raises(Exception, match="cannot read the checkpoint"):
        train("duel", output_dir=str(run), **options)  # no parent checked it first
    assert status(run)["state"] == "failed" and status(run)["stage"] == "resume"
    assert "DamagedCheckpoint: cannot read the checkpoint" in status(run)["error"]
    argv = ["duel", *RESUMABLE, "--data_dir", data, "--exp_name", "r"]
    again = run_main(argv, capsys)  # the next command keeps it and says why
    assert again.returncode == 1 and "r_s0: failed earlier (DamagedCheckpoint: cannot read" in again.stdout
    assert run_main([*argv, "--restart"], capsys).returncode == 0
    assert status(run)["state"] == "finished"


def test_a_resume_refused_for_its_options_leaves_the_run_resumable(tmp_path, resumable_base):
    # not a failure of the run: the same call with its own options resumes it
    data = tmp_path / "data"
    shutil.copytree(resumable_base, data)
    run = data / "r" / "r_s0"
    before = status(run)
    options = dict(env="CartPole-v1", epochs=3, steps_per_epoch=100, checkpoint_every=1, verbose=False)
    with pytest.raises(Exception, match="gamma"):
        train("duel", output_dir=str(run), gamma=0.5, **options)
    assert status(run) == before
    train("duel", output_dir=str(run), **options)
    assert status(run)["state"] == "finished"


@pytest.mark.parametrize("text", ["[1, 2]", '{"state": "bogus"}'])
def test_restart_gets_past_a_damaged_status(tmp_path, capsys, resumable_base, text):
    data = tmp_path / "data"
    shutil.copytree(resumable_base, data)
    run = data / "r" / "r_s0"
    (run / "status.json").write_text(text)
    argv = ["duel", *RESUMABLE, "--data_dir", data, "--exp_name", "r"]
    assert_one_error_line(run_main(argv, capsys), "status.json is damaged")  # not guessed at
    assert (run / "status.json").read_text() == text
    done = run_main([*argv, "--restart"], capsys)
    assert done.returncode == 0, done.stdout + done.stderr
    assert status(run)["state"] == "finished"
