"""Logger and files: progress.txt flushed per epoch, atomic config/summary, summary contents."""

import json
import os

import numpy as np
import pytest

from spinup_poison.algos import train
from spinup_poison.utils import logger
from spinup_poison.utils.files import atomic_write_json
from spinup_poison.utils.logger import EpochLogger, Progress, read_progress


def test_progress_rows_are_on_disk_as_each_epoch_ends(tmp_path):
    lg = EpochLogger(str(tmp_path), verbose=False)
    for epoch in (1, 2):
        lg.store(EpRet=[1.0 * epoch, 3.0 * epoch])
        lg.log("Epoch", epoch)
        lg.log_stats("EpRet", min_max=True)
        lg.dump()
        # Read back before close: the row is already flushed (a killed run keeps it).
        prog = read_progress(str(tmp_path))
        assert list(prog["Epoch"]) == list(range(1, epoch + 1))
        assert prog["AverageEpRet"][-1] == 2.0 * epoch and prog["MaxEpRet"][-1] == 3.0 * epoch
    lg.log("Other", 1)
    with pytest.raises(RuntimeError, match="columns changed"):
        lg.dump()
    lg.close()


def test_atomic_write_leaves_old_file_on_failure(tmp_path):
    path = tmp_path / "s.json"
    atomic_write_json(str(path), {"a": 1})

    class Boom:
        def item(self):  # fails half-way through serialisation
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        atomic_write_json(str(path), {"a": Boom()})
    assert json.load(open(path)) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["s.json"]  # no temp file left behind


def test_summary_and_config(tmp_path):
    s = train(
        "duel",
        env="CartPole-v1",
        epochs=3,
        steps_per_epoch=300,
        num_test_episodes=2,
        verbose=False,
        output_dir=str(tmp_path),
        attack="ae",
        B=5.0,
        C=30,
        E=20.0,
        seed=4,
    )
    on_disk = json.load(open(tmp_path / "summary.json"))
    prog = read_progress(str(tmp_path))
    assert on_disk["V"] == pytest.approx(np.max(prog["AverageTestEpRet"]))
    assert on_disk["V_epoch"] == int(np.argmax(prog["AverageTestEpRet"])) + 1
    assert on_disk["total_steps"] == 900 and on_disk["corrupted_steps"] == prog["CorruptedTotal"][-1] <= 30
    assert on_disk["max_abs_delta"] <= 5.0 and on_disk["max_episode_abs_delta"] <= 20.0
    assert on_disk["wall_time_s"] > 0 and s["V"] == on_disk["V"]
    import gymnasium
    import torch

    versions = on_disk["versions"]  # what the numbers depend on
    assert versions["torch"] == torch.__version__ and versions["gymnasium"] == gymnasium.__version__
    assert versions["numpy"] == np.__version__
    assert versions["cpu"] and versions["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    cfg = json.load(open(tmp_path / "config.json"))
    assert cfg["B"] == 5.0 and cfg["C"] == 30 and cfg["algo"] == "duel" and cfg["hidden_sizes"] == [128]
    assert sorted(p for p in os.listdir(tmp_path) if not p.startswith(".")) == [
        "config.json",
        "model_best.pt",
        "model_final.pt",
        "progress.txt",
        "status.json",
        "summary.json",
    ]


def test_progress_of_a_resumed_run_counts_earlier_time_and_this_attempts_pace(monkeypatch):
    clock = [1000.0]
    monkeypatch.setattr(logger.time, "time", lambda: clock[0])
    lines = []
    progress = Progress(100, "r", write=lines.append)
    progress.resumed(epoch=60, elapsed=600.0)  # 60 epochs took 10 minutes before the stop
    clock[0] += 40.0  # 2 epochs here, 20 s each: 38 left take 760 s
    progress.epoch_done(62, 6200, 1.0, 2.0)
    assert lines[-1].endswith("elapsed 10:40  left 12:40"), lines[-1]
