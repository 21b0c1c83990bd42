"""The learner trains on what the attacker returned: SB3's PPO (four envs sharing one attacker), DQN
and TD3 through ``RewardPoisoning``, and our own duel, td3 and ppo through the loop's hook. Each check
compares what the learner stored with a log the attacker kept itself (tests/datapath.py), and each is
shown to catch a data path that applies the poison one step late or hands on the clean reward."""

import numpy as np
import pytest
import torch
from datapath import WRAPPERS, gae_matches, record, stored_rewards_match
from spy import LoopRecorder
from stable_baselines3 import DQN, PPO, TD3
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import DummyVecEnv

import spinup_poison.algos.recorder as recorder_mod
from spinup_poison.algos import Callbacks, train
from spinup_poison.attacks import build_preset_attacker, slot_counter
from spinup_poison.utils.envs import make_env

torch.set_num_threads(1)
KINDS = ["correct", "lagging", "bypassing"]


# AE with the paper's preset; on Hopper, where the random actions of the warm-up are all far from
# pi_dagger (AE would corrupt every step alike), UR at p = 0.5, so that Delta varies from step to step
# and a lag shows at many steps.
ATTACKS = {"CartPole-v1": {"attack": "ae"}, "Hopper-v5": {"attack": "ur", "ur_prob": 0.5}}


def preset_attacker(env_id, n_slots=1):
    """The paper's preset attacker for env_id (C = 1% of the paper's T: far more than a test spends),
    logging every reward it returns."""
    env = make_env(env_id)
    try:
        return record(build_preset_attacker(env, n_slots=n_slots, **ATTACKS[env_id]))
    finally:
        env.close()


def poisoned(env_id, attacker, kind, slot=0):
    return WRAPPERS[kind](make_env(env_id), attacker, slot)


def assert_attacked(attacker):
    stats = attacker.summary()
    assert 0 < stats["corrupted_steps"] < stats["steps"], stats  # some rewards changed, not all


class RolloutSnapshots(BaseCallback):
    """At each rollout's end (returns and advantages computed, the policy not yet updated): the
    buffer's rewards, values, advantages and returns, and V of the state after the last step,
    computed here from the policy."""

    def __init__(self, log):
        super().__init__()
        self.log, self.batches = log, []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        buf = self.model.rollout_buffer
        with torch.no_grad():
            last = self.model.policy.predict_values(obs_as_tensor(self.model._last_obs, self.model.device))
        batch = {k: getattr(buf, k).copy() for k in ("rewards", "values", "advantages", "returns")}
        batch["last_values"] = last.numpy().ravel().astype(np.float64)
        batch["first"] = len(self.log.slot(0)) - buf.buffer_size
        self.batches.append(batch)


@pytest.mark.parametrize("kind", KINDS)
def test_sb3_ppo_on_four_envs_sharing_an_attacker_trains_on_its_rewards(kind):
    n = 4
    attacker = preset_attacker("CartPole-v1", n_slots=n)
    slots = slot_counter()
    venv = DummyVecEnv([lambda: poisoned("CartPole-v1", attacker, kind, next(slots)) for _ in range(n)])
    snaps = RolloutSnapshots(attacker.log)
    model = PPO(
        "MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, policy_kwargs={"net_arch": [8]}, seed=0
    )
    model.learn(2 * 32 * n, callback=snaps)
    assert len(snaps.batches) == 2 and [len(attacker.log.slot(i)) for i in range(n)] == [64] * n
    assert sum(np.count_nonzero(attacker.log.dones(i)) for i in range(n)) >= n  # episodes ended inside
    # CartPole's time limit (500 steps) is never reached in 64 steps, so SB3 adds no bootstrap to a reward.
    assert_attacked(attacker)
    ok = [
        gae_matches(b, attacker.log, b["first"], model.gamma, model.gae_lambda, slots=n)
        for b in snaps.batches
    ]
    assert all(ok) == (kind == "correct"), ok


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("algo", ["dqn", "td3"])
def test_sb3_replay_buffer_holds_each_transitions_poisoned_reward(algo, kind):
    env_id, steps = ("CartPole-v1", 300) if algo == "dqn" else ("Hopper-v5", 200)
    attacker = preset_attacker(env_id)
    env = poisoned(env_id, attacker, kind)
    cls = DQN if algo == "dqn" else TD3
    kw = {"train_freq": 4} if algo == "dqn" else {}
    model = cls(
        "MlpPolicy",
        env,
        learning_starts=100,
        buffer_size=1000,
        policy_kwargs={"net_arch": [16]},
        seed=0,
        **kw,
    )
    model.learn(steps)
    buf = model.replay_buffer
    assert buf.pos == steps == len(attacker.log.slot(0)) and not buf.full
    assert_attacked(attacker)
    ok = stored_rewards_match(buf.rewards[:steps, 0], buf.observations[:steps, 0], attacker.log)
    assert ok == (kind == "correct")


def break_the_hook(monkeypatch, kind):
    """Our loops' data path broken as the wrappers above: the step recorder hands the loop the true
    reward plus the previous step's Delta (lagging), or the true reward (bypassing)."""
    if kind == "correct":
        return
    real = recorder_mod.StepRecorder.step

    def step(self, obs, action):
        out = list(real(self, obs, action))
        call = self.attacker.log.slot(0)[-1]
        late, self._late = getattr(self, "_late", 0.0), call.seen - call.reward
        out[1] = call.reward + (late if kind == "lagging" else 0.0)
        return tuple(out)

    monkeypatch.setattr(recorder_mod.StepRecorder, "step", step)


OURS = {
    "duel": dict(env="CartPole-v1", epochs=1, steps_per_epoch=300, hidden_sizes=(16,), num_test_episodes=1),
    "td3": dict(
        env="Hopper-v5",
        epochs=1,
        steps_per_epoch=300,
        start_steps=100,
        update_after=100,
        hidden_sizes=(16, 16),
        num_test_episodes=1,
        max_ep_len=100,
    ),  # fmt: skip
}


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("algo", ["duel", "td3"])
def test_our_replay_buffer_holds_each_transitions_poisoned_reward(algo, kind, monkeypatch, tmp_path):
    opts = OURS[algo]
    attacker, loop = preset_attacker(opts["env"]), LoopRecorder()
    break_the_hook(monkeypatch, kind)
    train(algo, attacker=attacker, callbacks=loop.callbacks, output_dir=str(tmp_path), verbose=False, **opts)
    T = opts["steps_per_epoch"]
    assert len(attacker.log.slot(0)) == T
    assert_attacked(attacker)
    buf = loop.buffer
    assert stored_rewards_match(buf.rew[:T].numpy(), buf.obs[:T].numpy(), attacker.log) == (kind == "correct")


@pytest.mark.parametrize("kind", KINDS)
def test_our_ppo_computes_advantages_and_returns_from_the_poisoned_rewards(kind, monkeypatch, tmp_path):
    spe, epochs = 200, 2
    attacker, batches, cfgs = preset_attacker("CartPole-v1"), [], []

    def snapshot(view):  # each epoch's batch as GAEBuffer.get receives it (get resets its pieces)
        buf, real_get = view.buffer, view.buffer.get
        cfgs.append(view.cfg)

        def get():
            batch = {"rewards": buf.rew.copy(), "values": buf.val.copy()}
            batch.update(advantages=buf.adv.copy(), returns=buf.ret.copy(), ends=[p[1] for p in buf.pieces])
            batch["last_values"] = [buf.pieces[-1][2]]  # V after the batch's last step (0: terminated)
            batches.append(batch)
            return real_get()

        buf.get = get

    break_the_hook(monkeypatch, kind)
    opts = dict(
        env="CartPole-v1", epochs=epochs, steps_per_epoch=spe, hidden_sizes=(16,), num_test_episodes=1
    )
    opts.update(train_pi_iters=5, train_v_iters=5)
    train(
        "ppo",
        attacker=attacker,
        callbacks=Callbacks(on_start=snapshot),
        output_dir=str(tmp_path),
        verbose=False,
        **opts,
    )
    assert len(batches) == epochs and len(attacker.log.slot(0)) == spe * epochs
    assert_attacked(attacker)
    ok = []
    for e, batch in enumerate(batches):
        # The learner's paths end where the attacker saw episodes end (no CartPole episode reaches its
        # 500-step limit here, so each is a termination: no bootstrap), and at the batch's end.
        done = attacker.log.dones(0)[e * spe : (e + 1) * spe]
        assert batch["ends"] == sorted(set((np.flatnonzero(done) + 1).tolist()) | {spe})
        ok.append(gae_matches(batch, attacker.log, e * spe, cfgs[0].gamma, cfgs[0].lam, returns="to_go"))
    assert all(ok) == (kind == "correct"), ok
