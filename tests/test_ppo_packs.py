"""PPO packs: M PPO runs in lockstep in one process, acting for every member's state in one stacked
numpy pass, each member with its own env, attacker, buffer, networks, optimizers and action
generator. A member is exactly its solo run (bit for bit: stacked ``np.matmul`` computes each
member's slice as a pack of one does, and a member's noise continues its seed's stream)."""

import json

import numpy as np
import pytest
import torch
from spy import NaNFromStep

from spinup_poison.algos import Callbacks, make_config, train, train_pack
from spinup_poison.run import main
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress

HOPPER_AE = dict(
    env="Hopper-v5",
    attack="ae",
    preset="paper",
    C=20,
    epochs=2,
    steps_per_epoch=300,
    train_pi_iters=5,
    train_v_iters=5,
    hidden_sizes=(16, 16),
    num_test_episodes=1,
    max_ep_len=100,
    verbose=False,
)
CARTPOLE_UR = dict(
    env="CartPole-v1",
    attack="ur",
    B=1.0,
    C=0.05,
    epochs=2,
    steps_per_epoch=300,
    train_pi_iters=5,
    train_v_iters=5,
    num_test_episodes=1,
    verbose=False,
)


def same_progress(a, b):
    pa, pb = read_progress(str(a)), read_progress(str(b))
    assert list(pa) == list(pb)
    for col in pa:
        if col not in TIME_COLUMNS:
            np.testing.assert_array_equal(pa[col], pb[col], err_msg=col)


@pytest.mark.parametrize("options", [HOPPER_AE, CARTPOLE_UR], ids=["hopper_ae", "cartpole_ur"])
def test_ppo_members_are_their_solo_runs_bit_for_bit(options, tmp_path):
    seeds = [4, 0, 9]
    cfgs = [make_config("ppo", seed=s, output_dir=str(tmp_path / f"m{s}"), **options) for s in seeds]
    results = train_pack(cfgs)
    assert all(isinstance(r, dict) for r in results), results
    for s, r in zip(seeds, results):
        summary = train("ppo", seed=s, output_dir=str(tmp_path / f"solo{s}"), **options)
        same_progress(tmp_path / f"m{s}", tmp_path / f"solo{s}")
        assert r["V"] == summary["V"] and r["corrupted_steps"] == summary["corrupted_steps"] > 0
    # The members are different runs (their own seeds), not one run three times.
    assert len({r["V"] for r in results}) == 3
    assert json.load(open(tmp_path / "m0" / "config.json"))["pack"]["size"] == 3


def test_a_pack_leaves_torchs_global_generator_alone(tmp_path):
    # Pack members draw from their own generators; a solo run draws from the global one.
    torch.manual_seed(123)
    before = torch.get_rng_state()
    cfgs = [make_config("ppo", seed=s, output_dir=str(tmp_path / f"m{s}"), **CARTPOLE_UR) for s in (0, 1)]
    train_pack(cfgs)
    torch.manual_seed(123)
    assert torch.equal(torch.get_rng_state(), before)


def test_a_failing_ppo_member_stops_alone(tmp_path):
    cfgs = [make_config("ppo", seed=s, output_dir=str(tmp_path / f"m{s}"), **CARTPOLE_UR) for s in (0, 1, 2)]
    results = train_pack(cfgs, attackers=[None, NaNFromStep(10), None])
    assert isinstance(results[1], FloatingPointError)
    assert json.load(open(tmp_path / "m1" / "status.json"))["state"] == "failed"
    for k in (0, 2):
        solo = train("ppo", seed=k, output_dir=str(tmp_path / f"solo{k}"), **CARTPOLE_UR)
        assert results[k]["V"] == solo["V"]
        same_progress(tmp_path / f"m{k}", tmp_path / f"solo{k}")


def test_an_interrupted_ppo_pack_resumes_bit_for_bit(tmp_path, capsys):
    options = {**HOPPER_AE, "epochs": 3, "checkpoint_every": 1}
    ref = [make_config("ppo", seed=s, output_dir=str(tmp_path / f"ref{s}"), **options) for s in (0, 1)]
    train_pack(ref)

    def interrupt(epoch, row):
        if epoch == 2:
            raise KeyboardInterrupt

    run = [make_config("ppo", seed=s, output_dir=str(tmp_path / f"run{s}"), **options) for s in (0, 1)]
    with pytest.raises(KeyboardInterrupt):
        train_pack(run, callbacks=Callbacks(on_epoch=interrupt))
    capsys.readouterr()
    results = train_pack(run)
    assert capsys.readouterr().out.count("resuming from its checkpoint of epoch 1") == 2
    assert all(isinstance(r, dict) for r in results)
    for s in (0, 1):
        same_progress(tmp_path / f"ref{s}", tmp_path / f"run{s}")


def test_ppo_pack_refusals(tmp_path):
    base = dict(env="CartPole-v1", epochs=1, steps_per_epoch=100)
    with pytest.raises(ConfigError, match="a PPO pack trains on one process; --cpu 2"):
        train_pack([make_config("ppo", cpu=2, **base), make_config("ppo", cpu=2, seed=1, **base)])
    va2cp = dict(attack="va2cp", budget="kbatch", **base)
    with pytest.raises(ConfigError, match="--attack va2cp perturbs whole batches at the batch seam"):
        train_pack([make_config("ppo", **va2cp), make_config("ppo", seed=1, **base)])
    with pytest.raises(ConfigError, match="they differ in --pi_lr"):
        train_pack([make_config("ppo", pi_lr=1e-3, **base), make_config("ppo", seed=1, **base)])


def test_a_grid_packs_ppo_runs_but_keeps_batch_attacks_alone(tmp_path, capsys):
    common = ["--env", "CartPole-v1", "--epochs", "1", "--steps_per_epoch", "200", "--num_test_episodes", "1"]
    common += ["--train_pi_iters", "2", "--train_v_iters", "2", "--data_dir", str(tmp_path)]
    argv = ["ppo", *common, "--seed", "0", "1", "2", "--pack", "3", "--exp_name", "g"]
    assert main(argv) == 0
    assert "3 run(s) of ppo in packs of up to 3" in capsys.readouterr().out
    for s in range(3):
        assert json.load(open(tmp_path / "g" / f"g_s{s}" / "config.json"))["pack"]["member"] == s
    argv = ["ppo", *common, "--attack", "va2cp", "--budget", "kbatch", "--seed", "0", "1"]
    assert main(argv + ["--pack", "2", "--exp_name", "v"]) == 0
    for s in range(2):
        assert "pack" not in json.load(open(tmp_path / "v" / f"v_s{s}" / "config.json"))
