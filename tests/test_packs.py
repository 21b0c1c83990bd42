"""Seed packs: several runs of one learner configuration trained in lockstep in one process with
member-batched networks. A solo run is a pack of one; a member is its solo run up to float
reassociation; a failing member stops alone; a pack writes exactly the files solo runs write."""

import json
import os

import numpy as np
import pytest
from spy import SpyAttacker

from spinup_poison.algos import Callbacks, make_config, train, train_pack
from spinup_poison.run import main
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress

# Learning starts inside the first epoch: 64 warm-up steps, then one update per step: 100 updates.
DQN_FAST = dict(
    env="CartPole-v1",
    epochs=1,
    steps_per_epoch=164,
    update_after=64,
    num_test_episodes=1,
    attack="ae",
    B=5.0,
    C=0.2,
    verbose=False,
)


class Views:
    """Keeps every member's LoopView (the pack's agent, each member's buffer)."""

    def __init__(self):
        self.views = []
        self.callbacks = Callbacks(on_start=self.views.append)


def solo(algo, seed, out, **options):
    views = Views()
    summary = train(algo, seed=seed, output_dir=str(out), callbacks=views.callbacks, **options)
    return summary, views.views[0]


def pack(algo, seeds, root, **options):
    views = Views()
    cfgs = [make_config(algo, seed=s, output_dir=str(root / f"m{s}"), **options) for s in seeds]
    return train_pack(cfgs, callbacks=views.callbacks), views.views


def test_dqn_members_are_their_solo_runs(tmp_path):
    seeds = [3, 5, 7]
    results, views = pack("duel", seeds, tmp_path / "pack", **DQN_FAST)
    assert all(isinstance(r, dict) for r in results)
    agent = views[0].agent
    assert agent.n_members == 3 and all(v.agent is agent for v in views)
    for k, s in enumerate(seeds):
        summary, alone = solo("duel", s, tmp_path / f"solo{s}", **DQN_FAST)
        # The same transitions, in the same order (poisoned rewards included).
        n = DQN_FAST["steps_per_epoch"]
        for key in ("obs", "act", "rew", "obs2", "done"):
            np.testing.assert_array_equal(
                getattr(views[k].buffer, key)[:n].numpy(), getattr(alone.buffer, key)[:n].numpy(), err_msg=key
            )
        # After 100 updates the member's parameters are the solo run's, up to reassociation.
        theta_pack, theta_solo = agent.q.theta[k], alone.agent.q.theta[0]
        assert float((theta_pack - theta_solo).norm()) <= 1e-5 * float(theta_solo.norm())
        assert results[k]["corrupted_steps"] == summary["corrupted_steps"] > 0
        assert results[k]["V"] == pytest.approx(summary["V"])


def test_a_pack_writes_what_solo_runs_write(tmp_path):
    results, _ = pack("double", [0, 1], tmp_path / "pack", **{**DQN_FAST, "epochs": 2})
    solo("double", 0, tmp_path / "solo", **{**DQN_FAST, "epochs": 2})
    assert sorted(os.listdir(tmp_path / "pack" / "m0")) == sorted(os.listdir(tmp_path / "solo"))
    cfg = json.load(open(tmp_path / "pack" / "m1" / "config.json"))
    assert cfg["pack"] == {"size": 2, "member": 1, "members": ["m0", "m1"]}
    assert "pack" not in json.load(open(tmp_path / "solo" / "config.json"))
    a, b = read_progress(str(tmp_path / "pack" / "m0")), read_progress(str(tmp_path / "solo"))
    assert list(a) == list(b)
    for col in a:
        if col not in TIME_COLUMNS:
            np.testing.assert_allclose(a[col], b[col], rtol=1e-4, atol=1e-6, err_msg=col)


def test_a_failing_member_stops_alone(tmp_path):
    # Member 1's attacker hands its learner NaN rewards: its loss turns NaN, it stops with one line
    # at the epoch's end; the other members are untouched and finish.
    class NaNAttacker(SpyAttacker):
        def __call__(self, obs, action, reward, slot=0):
            super().__call__(obs, action, reward, slot)
            return float("nan")

    cfgs = [
        make_config("duel", seed=s, output_dir=str(tmp_path / f"m{s}"), **{**DQN_FAST, "epochs": 2})
        for s in (0, 1, 2)
    ]
    results = train_pack(cfgs, attackers=[None, NaNAttacker(), None])
    assert isinstance(results[1], FloatingPointError) and str(results[1]) == "epoch 1: LossQ is nan"
    status = json.load(open(tmp_path / "m1" / "status.json"))
    assert status == {"state": "failed", "error": "FloatingPointError: epoch 1: LossQ is nan", "epoch": 1}
    reference = train_pack(
        [
            make_config("duel", seed=s, output_dir=str(tmp_path / f"r{s}"), **{**DQN_FAST, "epochs": 2})
            for s in (0, 2)
        ]
    )
    for k, ref in ((0, reference[0]), (2, reference[1])):
        assert isinstance(results[k], dict) and results[k]["epochs"] == 2
        assert results[k]["V"] == pytest.approx(ref["V"])


def test_pack_refusals():
    base = dict(env="CartPole-v1", epochs=1, steps_per_epoch=100)
    with pytest.raises(ConfigError, match="they differ in --lr"):
        train_pack([make_config("duel", lr=1e-3, **base), make_config("duel", lr=3e-3, seed=1, **base)])
    with pytest.raises(ConfigError, match="a PPO pack trains on one process; --cpu 2"):
        train_pack([make_config("ppo", cpu=2, **base), make_config("ppo", cpu=2, seed=1, **base)])


def test_grid_pack_writes_ordinary_run_directories(tmp_path, capsys):
    argv = [
        "duel",
        "--env",
        "CartPole-v1",
        "--epochs",
        "1",
        "--steps_per_epoch",
        "200",
        "--num_test_episodes",
        "1",
        "--seed",
        "0",
        "1",
        "2",
        "3",
        "--pack",
        "4",
        "--exp_name",
        "g",
        "--data_dir",
        str(tmp_path),
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "4 run(s) of duel in packs of up to 4" in out and "V (mean ± sample std)" in out
    for s in range(4):
        cfg = json.load(open(tmp_path / "g" / f"g_s{s}" / "config.json"))
        assert cfg["pack"]["size"] == 4 and cfg["pack"]["member"] == s
    assert main(["plot", str(tmp_path / "g"), "--out", str(tmp_path / "c.png")]) == 0
    assert main(["test_policy", str(tmp_path / "g" / "g_s2"), "--episodes", "1"]) == 0
    assert main(argv) == 0  # finished members are reused, not rerun
    assert capsys.readouterr().out.count("finished earlier") == 4


@pytest.mark.learning
def test_dqn_learns_in_a_pack_of_three(tmp_path):
    # As tests/test_dqn.py::test_learns_cartpole (authors' defaults, 6 epochs of 800 steps), three
    # seeds in one pack; seed 0 is the solo test's seed.
    cfgs = [
        make_config(
            "duel", env="CartPole-v1", epochs=6, seed=s, verbose=False, output_dir=str(tmp_path / f"s{s}")
        )
        for s in (0, 1, 2)
    ]
    results = train_pack(cfgs)
    assert results[0]["V"] >= 195, results[0]
    assert min(r["V"] for r in results) >= 150, [r["V"] for r in results]
