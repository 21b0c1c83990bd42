"""Display options. --tensorboard and --wandb mirror every progress.txt row value for value (read
back with TensorBoard's own reader and from W&B's offline run file), a resumed run's replayed
epochs shown once, each pack member its own run, and a missing package is refused in one line;
they and the package version recorded in config.json never change a run's identity."""

from __future__ import annotations

import glob
import importlib.util
import math
import os
import struct

import pytest

from spinup_poison.algos import Callbacks, make_config, train
from spinup_poison.algos.run_files import result_options
from spinup_poison.run import main
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.logger import read_progress

FAST = dict(
    env="CartPole-v1", epochs=3, steps_per_epoch=200, num_test_episodes=1, checkpoint_every=1, verbose=False
)


def tensorboard_series(run_dir: str) -> dict:
    """column -> [(step, value)] as TensorBoard shows it (its EventAccumulator, purges applied)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(os.path.join(run_dir, "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def wandb_history(run_file: str) -> list[dict]:
    """The history rows of a W&B offline run file (``run-ID.wandb``): a 7-byte header, then
    LevelDB-log records in 32 KiB blocks (7-byte headers: crc, length, type 1 full / 2 first /
    3 middle / 4 last), each a serialized ``Record``."""
    from wandb.proto import wandb_internal_pb2 as pb

    data, block, pos, records, part = open(run_file, "rb").read(), 32768, 7, [], b""
    assert data[:4] == b":W&B"
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # a block's tail too short for a header is padding
            pos += block - pos % block
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
        chunk, pos = data[pos + 7 : pos + 7 + length], pos + 7 + length
        if kind == 0:
            break
        part = chunk if kind in (1, 2) else part + chunk
        if kind in (1, 4):
            records.append(part)
    rows = []
    for raw in records:
        record = pb.Record()
        record.ParseFromString(raw)
        if record.WhichOneof("record_type") == "history":
            rows.append(
                {
                    item.key or "/".join(item.nested_key): float(item.value_json)
                    for item in record.history.item
                }
            )
    return rows


def same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-6, abs=1e-6)


def assert_mirrors_progress(series: dict, progress: dict) -> None:
    """Every progress.txt column is a series at TotalEnvInteracts with the file's values (float32:
    TensorBoard stores scalars as such)."""
    steps = [int(s) for s in progress["TotalEnvInteracts"]]
    assert set(series) == set(progress)
    for column, values in progress.items():
        got = series[column]
        assert [s for s, _ in got] == steps, column
        assert all(same(v, float(w)) for (_, v), w in zip(got, values)), column


def test_tensorboard_mirrors_progress_and_a_resume_shows_each_epoch_once(tmp_path):
    pytest.importorskip("tensorboard")
    out = str(tmp_path / "run")

    def stop_after_second(e, row):
        if e == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):  # epoch 2 written to both, then lost with the kill
        train(
            "duel", output_dir=out, tensorboard=True, callbacks=Callbacks(on_epoch=stop_after_second), **FAST
        )
    assert len(glob.glob(os.path.join(out, "tensorboard", "events.*"))) == 1
    train("duel", output_dir=out, tensorboard=True, **FAST)  # resumes from its checkpoint
    assert len(glob.glob(os.path.join(out, "tensorboard", "events.*"))) == 2
    assert_mirrors_progress(tensorboard_series(out), read_progress(out))


def test_the_mirror_check_says_not_for_a_replayed_epoch(tmp_path):
    progress = {"TotalEnvInteracts": [200.0, 400.0], "AverageTestEpRet": [9.0, 10.0]}
    series = {
        "TotalEnvInteracts": [(200, 200.0), (400, 400.0)],
        "AverageTestEpRet": [(200, 9.0), (400, 10.0)],
    }
    assert_mirrors_progress(series, progress)
    series["AverageTestEpRet"].append((400, 11.0))  # an epoch shown twice, as without the purge
    with pytest.raises(AssertionError):
        assert_mirrors_progress(series, progress)
    series["AverageTestEpRet"] = [(200, 9.0), (400, 10.5)]
    with pytest.raises(AssertionError):
        assert_mirrors_progress(series, progress)


def test_wandb_offline_mirrors_progress_for_each_pack_member(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_SILENT", "true")
    args = "duel --env CartPole-v1 --epochs 2 --steps_per_epoch 200 --num_test_episodes 1 --verbose false"
    args += f" --seed 0 1 --pack 2 --wandb true --tensorboard true --data_dir {tmp_path}"
    assert main(args.split()) == 0
    runs = sorted(glob.glob(str(tmp_path / "*" / "*_s[01]")))
    assert len(runs) == 2
    for run in runs:
        (run_file,) = glob.glob(os.path.join(run, "wandb", "offline-run-*", "run-*.wandb"))
        progress = read_progress(run)
        rows = wandb_history(run_file)
        assert [int(r["_step"]) for r in rows] == [int(s) for s in progress["TotalEnvInteracts"]]
        for row, i in zip(rows, range(len(rows))):
            assert all(same(row[k], float(v[i])) for k, v in progress.items()), run
        assert_mirrors_progress(tensorboard_series(run), progress)


def test_trackers_are_display_options(tmp_path, capsys):
    plain = make_config("duel", **FAST)
    tracked = make_config("duel", tensorboard=True, wandb=True, wandb_mode="disabled", **FAST)
    assert result_options(plain) == result_options(tracked)
    out = str(tmp_path / "run")
    first = train("duel", output_dir=out, **FAST)
    # a finished run is reused, by the grid, under display options it was not made with
    args = (
        "duel --env CartPole-v1 --epochs 3 --steps_per_epoch 200 --num_test_episodes 1 --checkpoint_every 1"
    )
    assert main([*args.split(), "--output_dir", out, "--tensorboard", "true", "--verbose", "false"]) == 0
    assert "finished" in capsys.readouterr().out
    assert not os.path.exists(os.path.join(out, "tensorboard"))  # nothing retrained
    assert first["V"] == read_progress(out)["AverageTestEpRet"].max()


@pytest.mark.parametrize("package", ["tensorboard", "wandb"])
def test_a_missing_tracker_package_is_one_line(package, monkeypatch, tmp_path):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == package else real(name, *a)
    )
    with pytest.raises(
        ConfigError, match=rf"^--{package} true needs the {package} package, which is not installed"
    ):
        train("duel", output_dir=str(tmp_path / "run"), **{package: True}, **FAST)
    assert not os.path.exists(tmp_path / "run")  # refused before anything is written


def test_the_version_is_recorded_and_never_part_of_a_runs_identity(tmp_path):
    import json

    from spinup_poison import __version__
    from spinup_poison.paper.cells import cell_identity

    out = tmp_path / "run"
    train("duel", output_dir=str(out), **{**FAST, "epochs": 1})
    config = json.loads((out / "config.json").read_text())
    assert config["spinup_poison_version"] == __version__
    older = {k: v for k, v in config.items() if k != "spinup_poison_version"}  # a run made before
    assert (
        cell_identity(older)
        == cell_identity(config)
        == cell_identity({**config, "spinup_poison_version": "9"})
    )
    assert cell_identity({**config, "batch_size": 32}) != cell_identity(config)  # can say "not"
