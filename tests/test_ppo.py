"""PPO: learning on a discrete and a continuous task, the attacker hook, GAE and bootstrapping."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from spy import LoopRecorder

from spinup_poison.algos import load_policy, train
from spinup_poison.attacks import Attacker, HardBudget
from spinup_poison.utils.logger import read_progress

torch.set_num_threads(1)


# -- learning ------------------------------------------------------------------------------
@pytest.mark.learning
def test_ppo_solves_cartpole(tmp_path):
    # Spinning Up's defaults except a 1000-step epoch (one update per 1000 steps): 8000 steps.
    # Without learning (train_pi_iters=0) V stays below 70 for seeds 0-3; with it, seeds 0-3
    # pass 195 by epoch 4.
    out = tmp_path / "run"
    s = train(
        "ppo", env="CartPole-v1", seed=0, epochs=8, steps_per_epoch=1000, output_dir=str(out), verbose=False
    )
    assert s["V"] >= 195, read_progress(str(out))["AverageTestEpRet"]


@pytest.mark.learning
def test_ppo_improves_on_continuous_task(tmp_path):
    pytest.importorskip("mujoco", reason="InvertedPendulum-v5 needs mujoco (pip install -e '.[mujoco]')")
    # Box actions, diagonal Gaussian policy, mean action in tests; 10 x 2000 = 20k steps.
    # Seeds 0-3 improved by 98 to 202 over the first epoch's test return.
    out = tmp_path / "run"
    s = train(
        "ppo",
        env="InvertedPendulum-v5",
        seed=0,
        epochs=10,
        steps_per_epoch=2000,
        output_dir=str(out),
        verbose=False,
    )
    test = read_progress(str(out))["AverageTestEpRet"]
    assert len(test) == 10
    assert s["V"] >= test[0] + 50, test


# -- the attacker hook ---------------------------------------------------------------------
class SequenceSpy(Attacker):
    """Records every (obs, action, reward) it is shown; poisons by an offset that varies by step
    (tests/spy.py's constant offset could not reveal a shifted reward on CartPole, where r = 1)."""

    def __init__(self):
        super().__init__(None, HardBudget())
        self.calls = []  # (obs, action, true reward, returned reward)
        self.episode_ends = []  # number of calls seen when each end_episode() came

    def __call__(self, obs, action, reward, slot: int = 0) -> float:
        super().__call__(obs, action, reward, slot)
        seen = float(reward) - 0.5 + 0.125 * (len(self.calls) % 5)
        self.calls.append((np.array(obs, copy=True), action, float(reward), seen))
        return seen

    def end_episode(self, slot: int = 0) -> None:
        super().end_episode(slot)
        self.episode_ends.append(len(self.calls))


def _capture_agents(monkeypatch):
    import spinup_poison.algos.ppo as ppo_mod

    agents = []
    real = ppo_mod.make_agent

    def capture(*args, **kwargs):
        agents.append(real(*args, **kwargs))
        return agents[-1]

    monkeypatch.setattr(ppo_mod, "make_agent", capture)
    return agents


def test_spy_sees_every_transition_once_in_order(tmp_path):
    spy, rec = SequenceSpy(), LoopRecorder()
    spe, epochs, seed = 300, 2, 3
    out = tmp_path / "run"
    s = train(
        "ppo",
        attacker=spy,
        callbacks=rec.callbacks,
        env="CartPole-v1",
        seed=seed,
        epochs=epochs,
        steps_per_epoch=spe,
        output_dir=str(out),
        verbose=False,
    )
    assert len(spy.calls) == spe * epochs == s["total_steps"]

    # Replaying the recorded actions in a fresh env reproduces every observation, reward and
    # episode end: the spy saw each transition exactly once and in order.
    env = gym.make("CartPole-v1")
    o, _ = env.reset(seed=seed)
    ends = set(spy.episode_ends)
    for i, (obs, a, r, _) in enumerate(spy.calls):
        np.testing.assert_array_equal(obs, o)
        o, r2, term, trunc, _ = env.step(a)
        assert r2 == r
        assert (term or trunc) == (i + 1 in ends), i
        if term or trunc:
            o, _ = env.reset()
    assert len(ends) == len(spy.episode_ends) > 5

    # The buffer of the last epoch holds the poisoned rewards, with the matching obs and actions.
    buf = rec.buffer
    last = spy.calls[-spe:]
    np.testing.assert_allclose(buf.rew, [c[3] for c in last], rtol=0, atol=1e-6)
    assert not np.allclose(buf.rew, [c[2] for c in last])
    np.testing.assert_allclose(buf.obs, np.stack([c[0] for c in last]), rtol=0, atol=1e-6)
    np.testing.assert_array_equal(buf.act, [c[1] for c in last])

    # progress.txt logs true and poisoned returns of the episodes that ended in each epoch.
    prog = read_progress(str(out))
    starts = [0] + spy.episode_ends[:-1]
    for epoch in range(epochs):
        eps = [(a, b) for a, b in zip(starts, spy.episode_ends) if epoch * spe < b <= (epoch + 1) * spe]
        true = [sum(c[2] for c in spy.calls[a:b]) for a, b in eps]
        seen = [sum(c[3] for c in spy.calls[a:b]) for a, b in eps]
        assert prog["AverageEpRet"][epoch] == pytest.approx(np.mean(true))
        assert prog["AveragePoisonedEpRet"][epoch] == pytest.approx(np.mean(seen))

    # The saved policy reloads and acts like the trained agent's deterministic policy.
    pol = load_policy(str(out), "final")
    obs = np.stack([c[0] for c in spy.calls[:50]])
    np.testing.assert_array_equal(pol.act_batch(obs), rec.agent.act_batch(obs))
    assert pol.act(obs[0]) == rec.agent.act(obs[0])


# -- GAE and bootstrapping ----------------------------------------------------------------
def test_finish_path_gae_by_hand():
    from gymnasium import spaces

    from spinup_poison.algos.onpolicy import GAEBuffer

    buf = GAEBuffer(obs_dim=1, act_space=spaces.Discrete(2), size=6, gamma=0.9, lam=0.8)
    for r, v in zip((1.0, 2.0, 3.0), (0.5, 1.0, 1.5)):
        buf.store([0.0], 0, r, v, 0.0)
    buf.finish_path(0.0)  # terminated: no bootstrap
    for r, v in zip((1.0, 2.0, 3.0), (0.5, 1.0, 1.5)):
        buf.store([0.0], 0, r, v, 0.0)
    buf.finish_path(2.0)  # truncated: bootstrap with V(s_T) = 2
    # By hand, gamma*lam = 0.72. Deltas: 1 + .9*1 - .5 = 1.4, 2 + .9*1.5 - 1 = 2.35, then
    # terminated 3 - 1.5 = 1.5, truncated 3 + .9*2 - 1.5 = 3.3.
    # Advantages: terminated 1.5, 2.35 + .72*1.5 = 3.43, 1.4 + .72*3.43 = 3.8696;
    #             truncated 3.3, 2.35 + .72*3.3 = 4.726, 1.4 + .72*4.726 = 4.80272.
    # Returns: terminated 3, 2 + .9*3 = 4.7, 1 + .9*4.7 = 5.23;
    #          truncated 3 + .9*2 = 4.8, 2 + .9*4.8 = 6.32, 1 + .9*6.32 = 6.688.
    np.testing.assert_allclose(buf.adv, [3.8696, 3.43, 1.5, 4.80272, 4.726, 3.3], rtol=1e-6)
    np.testing.assert_allclose(buf.ret, [5.23, 4.7, 3.0, 6.688, 6.32, 4.8], rtol=1e-6)
    adv = np.array([3.8696, 3.43, 1.5, 4.80272, 4.726, 3.3])
    data = buf.get()
    np.testing.assert_allclose(data["adv"].numpy(), (adv - adv.mean()) / adv.std(), rtol=1e-5)
    np.testing.assert_allclose(data["ret"].numpy(), buf.ret)
    assert buf.ptr == 0


def test_path_advantages_of_several_rows_equal_each_row_alone():
    """The batch seam scores many candidate reward rows at once: each row's advantages and returns
    are bit for bit the one-row computation a GAEBuffer makes."""
    from spinup_poison.algos.onpolicy import path_advantages

    val = np.array([0.5, 1.0, 1.5])
    adv, ret = path_advantages(np.array([1.0, 2.0, 3.0]), val, 2.0, 0.9, 0.8)
    np.testing.assert_allclose(adv, [4.80272, 4.726, 3.3], rtol=1e-12)  # by hand, as above
    np.testing.assert_allclose(ret, [6.688, 6.32, 4.8], rtol=1e-12)
    rows = np.random.default_rng(0).normal(size=(5, 50))
    values = np.random.default_rng(1).normal(size=50)
    many_adv, many_ret = path_advantages(rows, values, 0.3, 0.99, 0.97)
    for row, a, r in zip(rows, many_adv, many_ret):
        one_adv, one_ret = path_advantages(row, values, 0.3, 0.99, 0.97)
        assert np.array_equal(a, one_adv) and np.array_equal(r, one_ret)


def test_loop_bootstraps_truncation_and_cutoff_not_termination(tmp_path, monkeypatch):
    import spinup_poison.algos.common as common
    import spinup_poison.algos.onpolicy as onpolicy

    envs = []

    class Recording(gym.Wrapper):
        last = None

        def step(self, a):
            o2, r, term, trunc, info = self.env.step(a)
            self.last = (np.array(o2, copy=True), term, trunc)
            return o2, r, term, trunc, info

    def make_env(env_id):  # a short time limit so that truncations happen
        envs.append(Recording(gym.make(env_id, max_episode_steps=25)))
        return envs[-1]

    kinds = {"terminated": 0, "truncated": 0, "cutoff": 0}

    class CheckingBuffer(onpolicy.GAEBuffer):
        def finish_path(self, last_val=0.0):
            o2, term, trunc = envs[0].last  # envs[0] is the training env
            if term:
                kinds["terminated"] += 1
                assert last_val == 0.0
            else:
                kinds["truncated" if trunc else "cutoff"] += 1
                expected = agents[0].value(o2)
                assert last_val == pytest.approx(expected) and expected != 0.0
            super().finish_path(last_val)

    monkeypatch.setattr(common, "make_env", make_env)
    monkeypatch.setattr(onpolicy, "GAEBuffer", CheckingBuffer)
    agents = _capture_agents(monkeypatch)
    train(
        "ppo",
        env="CartPole-v1",
        seed=1,
        epochs=3,
        steps_per_epoch=250,
        output_dir=str(tmp_path / "run"),
        verbose=False,
    )
    assert kinds["terminated"] > 0 and kinds["truncated"] > 0 and kinds["cutoff"] > 0, kinds


def test_steps_per_epoch_must_split_over_ranks():
    from spinup_poison.algos.onpolicy import local_steps_per_epoch
    from spinup_poison.utils.config import ConfigError

    assert local_steps_per_epoch(4000, 2) == 2000
    with pytest.raises(ConfigError, match="does not split evenly"):
        local_steps_per_epoch(4001, 2)
    with pytest.raises(ConfigError, match="too small"):
        local_steps_per_epoch(3, 4)


@pytest.mark.parametrize(
    "env, options",
    [
        ("Hopper-v5", {}),
        ("Hopper-v5", {"activation": "relu"}),
        ("Hopper-v5", {"ppo_variant": "poison_rl"}),
        ("CartPole-v1", {}),
        ("Acrobot-v1", {}),
    ],
    ids=["tanh", "relu", "poison_rl", "categorical", "categorical_acrobot"],
)
def test_stacked_acting_is_the_modules_and_each_member_alone(env, options):
    """The rollout's numpy acting (``StackedActing``) gives what the policy and value modules give,
    up to float32 rounding, from the same noise; and a member of a pack of 5 draws, bit for bit,
    what its network acting alone draws from the same generator state."""
    from spinup_poison.algos.ppo import StackedActing, make_pack
    from spinup_poison.algos.registry import make_config
    from spinup_poison.utils.envs import env_spaces

    cfg = make_config("ppo", env=env, **options)
    spaces_ = env_spaces(env)
    agents, pack = make_pack(cfg, *spaces_, [3, 1, 4, 1, 5])
    alone = [StackedActing([a.network], [a.generator], spaces_[1]) for a in agents]
    obs = np.random.default_rng(0).normal(size=(20, 5, spaces_[0].shape[0])).astype(np.float32)
    for o in obs:
        states = [a.generator.get_state() for a in agents]
        a_env, a, v, logp = pack.explore(o)
        for k, agent in enumerate(agents):
            after = agent.generator.get_state()
            agent.generator.set_state(states[k])
            one = alone[k].explore(o[k : k + 1])
            assert torch.equal(agent.generator.get_state(), after)  # the same draws consumed
            for got, want in zip((a_env, a, v, logp), one):
                assert np.array_equal(got[k], want[0])
            with torch.no_grad():  # the modules, from the same noise
                agent.generator.set_state(states[k])
                x = torch.as_tensor(o[k])
                pi = agent.network.pi
                if agent.discrete:
                    probs = torch.softmax(pi.logits_net(x), -1)
                    u = torch.rand((), generator=agent.generator)
                    a_ref = int(min(int((torch.cumsum(probs, 0) < u).sum()), len(probs) - 1))
                    logp_ref = float(torch.log_softmax(pi.logits_net(x), -1)[a_ref])
                    assert a[k] == a_ref
                else:
                    mu = pi.mu_net(x)
                    eps = torch.randn(mu.shape, generator=agent.generator)
                    a_ref = mu + torch.exp(pi.log_std) * eps
                    logp_ref = float(pi._log_prob(mu, a_ref))
                    np.testing.assert_allclose(a[k], a_ref.numpy(), rtol=1e-5, atol=1e-6)
                agent.generator.set_state(after)
                np.testing.assert_allclose(v[k], float(agent.network.value(x)), rtol=1e-5, atol=1e-5)
                np.testing.assert_allclose(logp[k], logp_ref, rtol=1e-5, atol=1e-5)
    for agent in agents:  # an update changes the networks; refresh reads them again
        with torch.no_grad():
            for p in agent.network.parameters():
                p.add_(0.1)
    stale = pack.explore(obs[0])[2]
    pack.refresh()
    fresh = pack.explore(obs[0])[2]
    assert not np.array_equal(stale, fresh)
    assert np.array_equal(fresh, np.array([alone[k].explore(obs[0][k : k + 1])[2][0] for k in range(5)]))
