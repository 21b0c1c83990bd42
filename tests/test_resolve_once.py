"""A run is resolved once: the grid plans each run into a ``RunSpec`` (its config made and checked
once, in the parent, which builds no attacker and loads no target network), and the worker trains
from it: it builds no config, checks nothing again, builds the attacker once and loads a saved
target policy once. A run's directory is read once per command in the parent and once in the worker
that trains it (under its lock)."""

import os

import pytest
from count_reads import COUNTS_ENV, counting_children, install, read_counts

import spinup_poison.algos.common as common
import spinup_poison.algos.policies as policies
import spinup_poison.algos.registry as registry
from spinup_poison.algos import train
from spinup_poison.experiments import grid
from spinup_poison.experiments.validate import validate_runs
from spinup_poison.run import main

FAST = dict(env="CartPole-v1", epochs=1, steps_per_epoch=200, num_test_episodes=1, verbose=False)


class Counter:
    def __init__(self, monkeypatch, module, name):
        self.calls = 0
        real = getattr(module, name)

        def counted(*a, **k):
            self.calls += 1
            return real(*a, **k)

        monkeypatch.setattr(module, name, counted)


@pytest.fixture
def target(tmp_path):
    """A saved policy to attack with (``--target_policy RUN_DIR``)."""
    out = tmp_path / "target"
    train("duel", output_dir=str(out), **FAST)
    return str(out)


def counters(monkeypatch):
    return {
        "make_config": Counter(monkeypatch, registry, "make_config"),
        "check_config": Counter(monkeypatch, registry, "check_config"),
        "build_attacker": Counter(monkeypatch, common, "build_attacker"),
        "target_loads": Counter(monkeypatch, policies, "load_policy"),
    }


@pytest.mark.parametrize("pack", [1, 2])
def test_the_worker_resolves_nothing_again(pack, tmp_path, target, monkeypatch):
    options = {**{k: [v] for k, v in FAST.items()}, "attack": ["ae"], "B": [1.0], "C": [20]}
    options.update(target_policy=[target], seed=[0, 1])
    runs = grid.expand_grid("duel", options, exp_name="g", data_dir=str(tmp_path / "d"))
    for run in runs:
        run.options["output_dir"] = run.output_dir
    validate_runs("duel", runs, pack=pack)  # the parent: plans and checks each run once
    assert all(run.spec is not None and run.spec.cfg.target_policy == target for run in runs)
    count = counters(monkeypatch)
    packs = grid.make_packs(runs, [0, 1], pack)
    assert len(packs) == 2 // pack
    for members in packs:  # what each worker process runs
        outcomes = grid.run_pack([runs[i].spec.cfg for i in members])
        assert all(isinstance(o, dict) and o["corrupted_steps"] > 0 for o in outcomes), outcomes
    assert count["make_config"].calls == 0 and count["check_config"].calls == 0
    assert count["build_attacker"].calls == 2  # once per run
    assert count["target_loads"].calls == 2  # the saved pi_dagger, once per run


def test_a_command_makes_and_checks_each_run_once(tmp_path, target, monkeypatch, capsys):
    count = counters(monkeypatch)
    argv = ["duel", "--env", "CartPole-v1", "--epochs", "1", "--steps_per_epoch", "200"]
    argv += ["--num_test_episodes", "1", "--attack", "ae", "--B", "1", "--C", "20", "--seed", "0", "1"]
    argv += ["--target_policy", target, "--data_dir", str(tmp_path / "d")]
    assert main(argv) == 0
    assert count["make_config"].calls == 2 and count["check_config"].calls == 2
    # each run's attacker and its saved pi_dagger: built once, to train with (the parent checks only)
    assert count["build_attacker"].calls == 2
    assert count["target_loads"].calls == 2


@pytest.mark.parametrize("workers", [1, 2])
def test_a_grid_command_reads_each_run_once_and_builds_each_attacker_once(
    workers, tmp_path, target, monkeypatch
):
    """A grid of 3 runs in packs of 2: every run's directory is read once in the parent (the
    command) and once in the worker that trains it, and its attacker and pi_dagger are built once,
    in that worker; with --workers 2 the workers are spawned processes, counted through a file."""
    counts = tmp_path / "counts.txt"
    monkeypatch.setenv(COUNTS_ENV, str(counts))
    install(monkeypatch.setattr)
    if workers > 1:
        counting_children(monkeypatch, tmp_path)
    argv = ["duel", "--env", "CartPole-v1", "--epochs", "1", "--steps_per_epoch", "200"]
    argv += ["--num_test_episodes", "1", "--attack", "ae", "--B", "1", "--C", "20", "--seed", "0", "1", "2"]
    argv += ["--target_policy", target, "--data_dir", str(tmp_path / "d"), "--pack", "2"]
    assert main([*argv, "--workers", str(workers)]) == 0
    seen = read_counts(counts)
    names = sorted(f"duel_CartPole-v1_s{seed}" for seed in range(3))
    reads = {
        side: sorted(d.split(" ", 1)[1] for _, w, d in seen if w == "read" and d.startswith(side))
        for side in ("parent", "worker")
    }
    assert reads == {"parent": names, "worker": names}, seen
    assert sum(w == "attacker" for _, w, _ in seen) == 3 and sum(w == "target" for _, w, _ in seen) == 3
    parent = os.getpid()
    assert all(pid == parent for pid, w, d in seen if d.startswith("parent"))
    if workers > 1:  # all of a run's building happens in the spawned process that trains it
        trained_in = {pid for pid, w, d in seen if w != "read" or d.startswith("worker")}
        assert parent not in trained_in and len(trained_in) == 2, seen  # two packs: s0 and s1, s2


def test_pack_compatibility_is_one_rule(tmp_path):
    """The grid groups runs by ``pack_key`` and ``check_pack`` refuses by the same rule."""
    from spinup_poison.algos import make_config, pack_key
    from spinup_poison.algos.offpolicy import check_pack
    from spinup_poison.utils.config import ConfigError

    a = make_config("duel", seed=0, attack="ae", B=1.0, C=10, **FAST)
    b = make_config("duel", seed=3, attack="ur", B=2.0, C=5, output_dir=str(tmp_path), **FAST)
    c = make_config("duel", seed=0, lr=0.01, **FAST)
    assert pack_key(a) == pack_key(b) != pack_key(c)
    check_pack([a, b])
    with pytest.raises(ConfigError, match="they differ in --lr"):
        check_pack([a, c])


def test_a_run_finished_meanwhile_by_another_process_is_done_not_failed(tmp_path, target):
    """A grid plans its runs at start; a second command may finish some of them before the grid's
    pack reaches them. The pack then reuses their summaries and trains only the others."""
    options = {**{k: [v] for k, v in FAST.items()}, "attack": ["ae"], "B": [1.0], "C": [20]}
    options.update(target_policy=[target], seed=[0, 1])
    runs = grid.expand_grid("duel", options, exp_name="g", data_dir=str(tmp_path / "d"))
    for run in runs:
        run.options["output_dir"] = run.output_dir
    validate_runs("duel", runs, pack=2)  # planned while both are new
    first = grid.run_pack([runs[0].spec.cfg])  # "another process" finishes seed 0
    assert isinstance(first[0], dict)
    lines = []
    outcomes = grid.run_pack([run.spec.cfg for run in runs], lines.append)
    assert outcomes[0] == first[0] and isinstance(outcomes[1], dict) and outcomes[1]["corrupted_steps"] > 0
    assert any("g_s0: finished meanwhile by another process" in line for line in lines)
