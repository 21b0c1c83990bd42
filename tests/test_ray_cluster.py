"""``--backend ray`` on a cluster of several nodes: Ray's own ``ray.cluster_utils.Cluster`` starts a
head and two worker nodes on this machine (one logical CPU each, the head none, as Ray advises for
a cluster), a grid of packs joins it with ``--ray_address``, spreads over both workers, and loses
one of them mid-run (``Cluster.remove_node``: its raylet and workers killed). The lost node's pack
is retried on the other and resumes from its checkpoints; no run is lost or trained twice, the
progress queue (on the driver's node) survives, and every run equals the same pack run locally.
And a pack stopped between its members' checkpoints of one epoch stays resumable."""

import json
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from spinup_poison.algos import Callbacks, make_config, train_pack
from spinup_poison.algos.pack_runs import UnevenCheckpoints
from spinup_poison.run import main
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress
from spinup_poison.utils.store import RunState

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EPOCHS = 3
GRID = (
    "duel --env CartPole-v1 --attack ae --B 5 --C 0.05 --epochs 3 --steps_per_epoch 300 "
    "--num_test_episodes 1 --seed 0 1 2 3 --pack 2 --checkpoint_every 1 --exp_name g"
).split()
# The lost node is seen dead within about 2 s (Ray's default is about 30 s): the test's clock.
FAST_FAILURE = {"health_check_period_ms": 500, "health_check_failure_threshold": 3}


def _parent(pid: int) -> int:
    with open(f"/proc/{pid}/stat") as f:
        return int(f.read().rsplit(")", 1)[1].split()[1])


def _pids_named(text: str) -> list:
    """Processes whose command line holds ``text`` (Ray names each worker by what it runs)."""
    found = []
    for entry in os.listdir("/proc"):
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                if text in f.read().decode(errors="replace"):
                    found.append(int(entry))
        except (OSError, ValueError):
            continue
    return found


def _add_node(cluster, **args):
    """``cluster.add_node(**args)``, tried again when the node's start timed out: Ray waits a fixed
    30 s for a node to register, which a loaded 2-core CI machine does not always meet."""
    for attempt in range(3):
        try:
            return cluster.add_node(**args)
        except Exception as e:
            if "timed out during startup" not in str(e) or attempt == 2:
                raise


def _status(run):
    try:
        return json.load(open(run / "status.json"))
    except (OSError, ValueError):
        return {}


def test_a_grid_survives_a_lost_worker_node(tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
    from ray.cluster_utils import Cluster

    env = {**os.environ, "OMP_NUM_THREADS": "1", "RAY_USAGE_STATS_ENABLED": "0"}
    cmd = [sys.executable, "-m", "spinup_poison.run", *GRID]
    started = time.time()
    cluster, driver = Cluster(), None
    try:
        _add_node(cluster, num_cpus=0, include_dashboard=False, _system_config=FAST_FAILURE)  # the head
        workers = [_add_node(cluster, num_cpus=1) for _ in range(2)]
        raylets = {n.all_processes["raylet"][0].process.pid: n for n in (cluster.head_node, *workers)}
        log = open(tmp_path / "driver.log", "w+")
        driver = subprocess.Popen(
            cmd + ["--data_dir", str(tmp_path / "ray"), "--backend", "ray", "--ray_address", cluster.address],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=env,
            cwd=REPO,
        )
        runs = [tmp_path / "ray" / "g" / f"g_s{s}" for s in range(4)]
        node_of = {}  # run -> the worker node whose raylet started the process that trains it
        victim, deadline = None, time.time() + 240
        while victim is None:
            said = open(tmp_path / "driver.log").read()[-3000:]
            assert driver.poll() is None and time.time() < deadline, said
            time.sleep(0.05)
            for run in runs:
                record = _status(run)
                if record.get("state") == "running" and run not in node_of:
                    try:
                        node_of[run] = raylets.get(_parent(record["pid"]))
                    except OSError:  # that process ended meanwhile
                        continue
            # a pack of two on one node, both members checkpointed at the same epoch, mid-epoch
            for node in workers:
                pack = [r for r in runs if node_of.get(r) is node]
                epochs = {_status(r).get("checkpoint_epoch", 0) for r in pack}
                states = {_status(r).get("state") for r in pack}
                if len(pack) == 2 and len(epochs) == 1 and min(epochs) >= 1 and states == {"running"}:
                    victim = node
                    break
        assert len({node_of[r] for r in runs if r in node_of}) == 2  # both worker nodes trained runs
        queue = [pid for pid in _pids_named("_QueueActor") if _parent(pid) in raylets]
        assert queue and all(raylets[_parent(pid)] is cluster.head_node for pid in queue), queue
        lost = [r for r in runs if node_of[r] is victim]
        trainer = {r: _status(r)["pid"] for r in lost}
        cluster.remove_node(victim, allow_graceful=False)
        removed = time.time()
        retried = {}  # lost run -> the node of the process that trained it next
        while driver.poll() is None and len(retried) < len(lost) and time.time() < removed + 240:
            time.sleep(0.05)
            for run in lost:
                record = _status(run)
                if record.get("state") == "running" and record["pid"] != trainer[run] and run not in retried:
                    try:
                        retried[run] = raylets.get(_parent(record["pid"]))
                    except OSError:
                        continue
        assert driver.wait(timeout=240) == 0, open(tmp_path / "driver.log").read()[-3000:]
        out = open(tmp_path / "driver.log").read()
    finally:
        if driver is not None and driver.poll() is None:
            driver.kill()
        cluster.shutdown()
    # the same packs on the local backend, in this process (after the cluster: not to slow its
    # start down; a pack's numbers do not depend on the process that trains it, test_plugins.py)
    assert main(GRID + ["--data_dir", str(tmp_path / "local"), "--verbose", "false"]) == 0
    survivor = next(node for node in workers if node is not victim)
    for run in lost:  # retried on the other node, from its last checkpoint
        assert f"{run.name}: resuming from its checkpoint of epoch" in out, out[-3000:]
        assert retried.get(run) is survivor, retried
    assert "V (mean ± sample std)" in out
    assert not re.search(r"^run .* (failed|skipped): ", out, re.M), out[-3000:]
    for s in range(4):  # each run once, whole, and equal to the same pack run locally
        ours, theirs = tmp_path / "ray" / "g" / f"g_s{s}", tmp_path / "local" / "g" / f"g_s{s}"
        a, b = read_progress(str(ours)), read_progress(str(theirs))
        assert list(a["Epoch"]) == list(range(1, EPOCHS + 1))
        assert list(a) == list(b)
        for col in a:
            if col not in TIME_COLUMNS:
                np.testing.assert_array_equal(a[col], b[col], err_msg=f"s{s} {col}")
        assert json.load(open(ours / "summary.json"))["V"] == json.load(open(theirs / "summary.json"))["V"]
    took = time.time() - removed
    print(f"cluster test: {removed - started:.0f} s to the node's removal, then {took:.0f} s")


SMOKE = dict(
    env="CartPole-v1",
    epochs=3,
    steps_per_epoch=100,
    max_ep_len=50,
    num_test_episodes=1,
    update_after=32,
    batch_size=32,
    checkpoint_every=1,
)


def _stop_in_epoch(epoch):
    def on_epoch(e, row):
        if e == epoch:
            raise KeyboardInterrupt

    return Callbacks(on_epoch=on_epoch)


def test_a_pack_stopped_between_its_members_checkpoints_stays_resumable(tmp_path, capsys):
    """A worker (or node) lost between two members' checkpoints of one epoch leaves a pack whose
    retry cannot step in lockstep: once that failed both runs for good (--restart only); now they
    stay resumable and the next command packs them by their checkpoints' epochs."""
    cfgs = [
        make_config("duel", seed=s, verbose=False, output_dir=str(tmp_path / "p" / f"p_s{s}"), **SMOKE)
        for s in (0, 1)
    ]
    with pytest.raises(KeyboardInterrupt):
        train_pack(cfgs, callbacks=_stop_in_epoch(2))  # both checkpointed at epoch 1
    with pytest.raises(KeyboardInterrupt):
        train_pack(cfgs[:1], callbacks=_stop_in_epoch(3))  # the first on to epoch 2
    outcomes = train_pack(cfgs)  # what a retried task does
    assert all(isinstance(o, UnevenCheckpoints) for o in outcomes), outcomes
    assert "different epochs (1, 2)" in str(outcomes[0])
    assert [RunState.read(c.output_dir).state for c in cfgs] == ["resumable", "resumable"]
    capsys.readouterr()
    flags = [a for k, v in SMOKE.items() for a in (f"--{k}", str(v))]
    argv = ["duel", *flags, "--seed", "0", "1", "--pack", "2", "--exp_name", "p", "--data_dir", str(tmp_path)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "p_s0: resuming from its checkpoint of epoch 2" in out
    assert "p_s1: resuming from its checkpoint of epoch 1" in out
