"""PPO on 2 MPI ranks: identical parameters, a run-wide C, one set of files; --cpu 1 needs no MPI."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from spinup_poison.algos import train
from spinup_poison.utils import mpi
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.logger import read_progress
from spinup_poison.utils.mpi import find_mpiexec

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HAVE_MPI = find_mpiexec() is not None and importlib.util.find_spec("mpi4py") is not None


@pytest.mark.mpi
@pytest.mark.skipif(not HAVE_MPI, reason="needs mpi4py and an mpiexec (pip install -e '.[mpi]')")
def test_two_ranks_share_parameters_budget_and_files(tmp_path, monkeypatch):
    digests = tmp_path / "digests"
    monkeypatch.setenv(mpi.PARAM_DIGEST_DIR_VAR, str(digests))
    out = tmp_path / "run"
    # ur with probability 1 wants to corrupt every step, so C = 7 binds within the first steps:
    # rank 0 may corrupt 4 steps and rank 1 3 (HardBudget.split).
    s = train(
        "ppo",
        cpu=2,
        env="CartPole-v1",
        seed=0,
        epochs=2,
        steps_per_epoch=400,
        attack="ur",
        B=1.0,
        C=7,
        ur_prob=1.0,
        output_dir=str(out),
        verbose=False,
    )
    assert s["n_ranks"] == 2
    assert s["total_steps"] == 800
    assert s["C"] == 7
    assert s["corrupted_steps"] == 7
    assert s["max_abs_delta"] == 1.0

    # Both ranks end with bitwise-identical networks (broadcast at start, averaged gradients).
    files = sorted(digests.glob("rank*.txt"))
    assert [f.name for f in files] == ["rank0.txt", "rank1.txt"]
    assert files[0].read_text() == files[1].read_text()

    # One writer: exactly one set of files, one progress row per epoch with pooled statistics.
    assert sorted(os.listdir(out)) == [
        ".lock",
        ".spinup_poison_run",
        "config.json",
        "model_best.pt",
        "model_final.pt",
        "progress.txt",
        "status.json",
        "summary.json",
    ]
    with open(out / "progress.txt") as f:
        assert len(f.read().strip().splitlines()) == 3  # header + 2 epochs
    prog = read_progress(str(out))
    np.testing.assert_array_equal(prog["TotalEnvInteracts"], [400, 800])
    assert prog["CorruptedSteps"].sum() == 7 and prog["CorruptedTotal"][-1] == 7
    assert not [p for p in tmp_path.rglob("*") if p.name.startswith(".tmp_")]


@pytest.mark.mpi
def test_uneven_split_is_refused_before_launch(tmp_path, monkeypatch):
    # The refusal comes before anything needs MPI: it holds with no MPI installed at all.
    monkeypatch.setattr(mpi, "find_mpiexec", lambda: None)
    with pytest.raises(ConfigError, match="does not split evenly over 2"):
        train("ppo", cpu=2, env="CartPole-v1", epochs=1, steps_per_epoch=401, output_dir=str(tmp_path / "r"))
    assert not (tmp_path / "r").exists()


def test_missing_mpi_is_one_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(mpi, "find_mpiexec", lambda: None)
    with pytest.raises(ConfigError) as e:
        train("ppo", cpu=2, env="CartPole-v1", epochs=1, steps_per_epoch=400, output_dir=str(tmp_path / "r"))
    assert str(e.value) == "--cpu 2 needs mpi4py and an MPI: pip install -e '.[mpi]'"


@pytest.mark.mpi
@pytest.mark.skipif(not HAVE_MPI, reason="needs mpi4py and an mpiexec (pip install -e '.[mpi]')")
def test_the_command_line_launches_two_ranks(tmp_path):
    out = tmp_path / "cli"
    cmd = [sys.executable, "-m", "spinup_poison.run", "ppo", "--env", "CartPole-v1", "--cpu", "2"]
    cmd += ["--epochs", "2", "--steps_per_epoch", "400", "--num_test_episodes", "1", "--output_dir", str(out)]
    run = subprocess.run(
        cmd, capture_output=True, text=True, cwd=REPO, env={**os.environ, "OMP_NUM_THREADS": "1"}
    )
    assert run.returncode == 0, (run.stdout + run.stderr)[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_ranks"] == 2 and summary["total_steps"] == 800
    assert re.findall(r"\|\s+Epoch \|\s+(\d+) \|", run.stdout) == ["1", "2"]  # rank 0 alone prints


def test_cpu_1_never_imports_mpi4py(tmp_path):
    code = (
        "import sys, torch; torch.set_num_threads(1)\n"
        "from spinup_poison.algos import train\n"
        f"train('ppo', env='CartPole-v1', epochs=1, steps_per_epoch=200, num_test_episodes=1, "
        f"output_dir={str(tmp_path / 'r')!r}, verbose=False)\n"
        "assert 'mpi4py' not in sys.modules, 'mpi4py imported'\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (REPO, env.get("PYTHONPATH", "")) if p)
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
