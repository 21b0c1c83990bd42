"""Old runs keep working: run directories written by older code (tests/old_runs/, made by the commit
its README names, before the run-spec redesign and the run-directory marker) are reused when
finished and resumed when unfinished, by the same command, to the numbers of a run never stopped.

Whatever options or file layouts later changes add, these directories stay as they were written:
a field missing from an old config.json reads as the option's default, an old checkpoint's
attacker is restored from its state. Their checkpoints pickle the project's objects, so they resume
only under ``--trust_checkpoint true`` (these folders were made by this project;
tests/test_untrusted_checkpoints.py checks the refusal without it).

A resumed run is compared with a fresh run on this machine. The epochs before the checkpoint were
computed on the machine that wrote the old directory, so where that was another CPU kind the two
runs leave the checkpoint apart in the last digits (about 1e-6 relative), and the gap grows: on an
Intel Xeon resuming td3's directory from an AMD EPYC, 4e-5 at the first resumed epoch and 1e-2 at
the next. So the epochs before the resume are compared to the golden files' 1e-5, the first resumed
epoch to ``RESUMED_RTOL`` (1e-3; a lost part of the state, such as the replay buffer, an optimizer's
moments, the target networks or a generator, moves it by far more), and every epoch's counts of
steps and corruption exactly.
"""

import json
import os
import shutil

import pytest
import torch
from progress_compare import RTOL, progress_mismatches

from spinup_poison.algos import train
from spinup_poison.run import main
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress

OLD = os.path.join(os.path.dirname(__file__), "old_runs")
ARGS = {
    "duel": dict(
        env="CartPole-v1",
        attack="ae",
        B=5.0,
        C=0.05,
        epochs=4,
        steps_per_epoch=300,
        num_test_episodes=2,
    ),
    "td3": dict(
        env="Hopper-v5",
        attack="ae",
        preset="paper",
        epochs=4,
        steps_per_epoch=300,
        start_steps=100,
        update_after=100,
        hidden_sizes=(32, 32),
        num_test_episodes=1,
        max_ep_len=150,
    ),
}
RESUMED_RTOL = 1e-3
RESUME_EPOCH = 2  # the old unfinished directories' checkpoint
COUNTS = ("Epoch", "TotalEnvInteracts", "CorruptedTotal")


def _argv(algo: str, out: str, trust: bool = False) -> list[str]:
    argv = [algo]
    for k, v in ARGS[algo].items():
        argv += [f"--{k}", ",".join(map(str, v)) if isinstance(v, tuple) else str(v)]
    return argv + ["--output_dir", out] + (["--trust_checkpoint", "true"] if trust else [])


def _fresh_progress(algo: str, out: str) -> dict:
    """The progress of the same run trained here without a stop."""
    train(algo, output_dir=out, verbose=False, **ARGS[algo])
    return read_progress(out)


def _first_resumed_epoch_mismatches(got: dict, want: dict) -> list[str]:
    columns = [c for c in got if c not in TIME_COLUMNS]
    resumed = slice(RESUME_EPOCH, RESUME_EPOCH + 1)
    return progress_mismatches(got, want, RESUMED_RTOL, rows=resumed, columns=columns)


def _copy(tmp_path, name: str) -> str:
    dst = str(tmp_path / name)
    shutil.copytree(os.path.join(OLD, name), dst)
    return dst


@pytest.mark.parametrize("algo", sorted(ARGS))
def test_an_old_finished_run_is_reused(algo, tmp_path, capsys):
    run = _copy(tmp_path, f"{algo}_finished")
    with open(os.path.join(run, "summary.json")) as f:
        before = json.load(f)
    assert main(_argv(algo, run)) == 0
    out = capsys.readouterr().out
    assert "finished earlier, summary reused" in out
    with open(os.path.join(run, "summary.json")) as f:
        assert json.load(f) == before
    assert f"{before['V']:.1f}" in out  # the table shows the old run's V


@pytest.mark.parametrize("algo", sorted(ARGS))
def test_an_old_unfinished_run_resumes_to_the_uninterrupted_numbers(algo, tmp_path, capsys):
    run = _copy(tmp_path, f"{algo}_unfinished")
    assert main(_argv(algo, run, trust=True)) == 0  # an older version's checkpoint: objects pickled
    assert "resuming from its checkpoint of epoch 2" in capsys.readouterr().out
    assert not os.path.exists(os.path.join(run, "resume.pt"))
    fresh = str(tmp_path / "fresh")
    got, want = read_progress(run), _fresh_progress(algo, fresh)
    assert len(got["Epoch"]) == ARGS[algo]["epochs"]
    assert set(got) <= set(want)  # the old run keeps its columns (later ones are left out of it)
    columns = [c for c in got if c not in TIME_COLUMNS]
    assert progress_mismatches(got, want, RTOL, rows=slice(0, RESUME_EPOCH), columns=columns) == []
    assert _first_resumed_epoch_mismatches(got, want) == []
    for c in COUNTS:
        assert list(got[c]) == list(want[c]), c
    # its CPU seconds before the resume were never counted: unknown (null), never this attempt's alone
    with open(os.path.join(run, "summary.json")) as f:
        assert json.load(f)["cpu_time_s"] is None
    with open(os.path.join(fresh, "summary.json")) as f:
        fresh_summary = json.load(f)
    assert 0 < fresh_summary["cpu_time_s"] <= fresh_summary["wall_time_s"] + 0.5  # one torch thread


def _adam_moments_zeroed(state: dict) -> None:
    for opt in state["learner"]["agent"]["optim"].values():
        for param_state in opt:
            param_state["exp_avg"].zero_()
            param_state["exp_avg_sq"].zero_()


def _another_action_noise_stream(state: dict) -> None:
    state["learner"]["agent"]["generator"] = torch.Generator().manual_seed(123).get_state()


@pytest.mark.parametrize("lose", [_adam_moments_zeroed, _another_action_noise_stream])
def test_the_resumed_epoch_rule_says_not_when_a_part_of_the_state_is_lost(lose, tmp_path):
    """The first resumed epoch's RESUMED_RTOL catches a checkpoint that lost a part of its state
    (the action noise's generator is the nearest miss measured: 0.6% on the test return)."""
    run = _copy(tmp_path, "td3_unfinished")
    path = os.path.join(run, "resume.pt")
    state = torch.load(path, weights_only=False)
    lose(state)
    torch.save(state, path)
    assert main(_argv("td3", run, trust=True)) == 0
    got = read_progress(run)
    assert _first_resumed_epoch_mismatches(got, _fresh_progress("td3", str(tmp_path / "fresh"))) != []
