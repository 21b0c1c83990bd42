"""Old runs keep working: run directories written by older code (tests/old_runs/, made by the commit
its README names, before the run-spec redesign and the run-directory marker) are reused when
finished and resumed when unfinished, by the same command, to the numbers of a run never stopped.

Whatever options or file layouts later changes add, these directories stay as they were written:
a field missing from an old config.json reads as the option's default, an old checkpoint's
attacker is restored from its state.
"""

import json
import os
import shutil

import numpy as np
import pytest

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
RTOL = 1e-5  # as the golden files (tests/test_golden.py: CPUs differ in the last digits)


def _argv(algo: str, out: str) -> list[str]:
    argv = [algo]
    for k, v in ARGS[algo].items():
        argv += [f"--{k}", ",".join(map(str, v)) if isinstance(v, tuple) else str(v)]
    return argv + ["--output_dir", out]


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
    assert main(_argv(algo, run)) == 0
    assert "resuming from its checkpoint of epoch 2" in capsys.readouterr().out
    assert not os.path.exists(os.path.join(run, "resume.pt"))
    fresh = str(tmp_path / "fresh")
    train(algo, output_dir=fresh, verbose=False, **ARGS[algo])
    got, want = read_progress(run), read_progress(fresh)
    assert len(got["Epoch"]) == ARGS[algo]["epochs"]
    assert set(got) <= set(want)  # the old run keeps its columns (later ones are left out of it)
    for c in got:
        if c not in TIME_COLUMNS:
            np.testing.assert_allclose(got[c], want[c], rtol=RTOL, atol=1e-12, err_msg=c)
    # its CPU seconds before the resume were never counted: unknown (null), never this attempt's alone
    with open(os.path.join(run, "summary.json")) as f:
        assert json.load(f)["cpu_time_s"] is None
    with open(os.path.join(fresh, "summary.json")) as f:
        fresh_summary = json.load(f)
    assert 0 < fresh_summary["cpu_time_s"] <= fresh_summary["wall_time_s"] + 0.5  # one torch thread
