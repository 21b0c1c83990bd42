"""DDPG, TD3 and SAC: learning, the attacker hook, done flags, save/load, determinism, attacks,
and the batched twin critic against a plain two-network reference."""

from __future__ import annotations

import contextlib
import math
import os

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from gymnasium import spaces
from learning import ThresholdReached, stop_when_reached
from spy import LoopRecorder, SpyAttacker  # tests/spy.py: records calls; observes the loop

from spinup_poison.algos import check_config, load_policy, make_config, train
from spinup_poison.algos import ddpg as ddpg_mod
from spinup_poison.algos import sac as sac_mod
from spinup_poison.algos import td3 as td3_mod
from spinup_poison.algos.actor_critic import SquashedGaussianActor
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.logger import TIME_COLUMNS

torch.set_num_threads(1)

MODULES = {"ddpg": ddpg_mod, "td3": td3_mod, "sac": sac_mod}
ALGOS = tuple(MODULES)
# A short run with gradient steps: 2 epochs of 300 steps, updates from step 100.
SHORT = dict(
    env="Pendulum-v1",
    epochs=2,
    steps_per_epoch=300,
    start_steps=100,
    update_after=100,
    update_every=50,
    num_test_episodes=1,
    max_ep_len=100,
    hidden_sizes=(32, 32),
    verbose=False,
)


def read_progress(path: str) -> list[dict]:
    with open(path) as f:
        header, *rows = [line.rstrip("\n").split("\t") for line in f if line.strip()]
    return [dict(zip(header, row)) for row in rows]


# -- (a) learning on Pendulum -------------------------------------------------------------------
# Seed 0, the default networks and learning rates, 1000 uniformly random steps then one gradient
# step per env step; 5 test episodes per 1000-step epoch. A random policy scores about -1200 to
# -1700 here. Seen at seed 0 (docs/learners_continuous.md): DDPG and SAC pass -200 in their 4th
# epoch (V about -98 after 6), TD3 (delayed actor) in its 6th (V about -129 after 8); the budgets
# leave about two epochs of slack and the threshold a wide margin on both sides.
PENDULUM_BUDGET = {"ddpg": 6000, "td3": 8000, "sac": 6000}
PENDULUM_THRESHOLD = -400.0


@pytest.mark.learning
@pytest.mark.parametrize("algo", ALGOS)
def test_learns_pendulum(algo, tmp_path):
    callbacks, returns = stop_when_reached(PENDULUM_THRESHOLD)  # V is the best epoch's: stop there
    with contextlib.suppress(ThresholdReached):
        train(
            algo,
            env="Pendulum-v1",
            seed=0,
            epochs=PENDULUM_BUDGET[algo] // 1000,
            steps_per_epoch=1000,
            start_steps=1000,
            update_after=1000,
            num_test_episodes=5,
            max_ep_len=200,
            verbose=False,
            output_dir=str(tmp_path / algo),
            callbacks=callbacks,
        )
    assert returns[0] < -900, f"{algo}: the untrained policy already scores {returns[0]}"
    assert max(returns) >= PENDULUM_THRESHOLD, f"{algo}: test returns {returns} < {PENDULUM_THRESHOLD}"


# -- (b) the attacker hook ----------------------------------------------------------------------
def replay(env_id: str, seed: int, actions: np.ndarray, max_ep_len: int):
    """Re-step a fresh env with the stored actions the way the loop does:
    (rewards, terminated, observations, episode ended here)."""
    env = gym.make(env_id)
    o, _ = env.reset(seed=seed)
    rewards, terms, obs, ends, ep_len = [], [], [], [], 0
    for a in actions:
        obs.append(o)
        o, r, term, trunc, _ = env.step(a)
        rewards.append(r)
        terms.append(term)
        ep_len += 1
        ends.append(term or trunc or ep_len >= max_ep_len)
        if ends[-1]:
            o, _ = env.reset()
            ep_len = 0
    env.close()
    return np.array(rewards), np.array(terms), np.array(obs), np.array(ends)


@pytest.mark.parametrize("algo", ALGOS)
def test_spy_attacker_sees_every_transition_and_buffer_holds_poisoned_rewards(algo, tmp_path):
    spy, rec = SpyAttacker(offset=1000.0), LoopRecorder()
    summary = train(
        algo, attacker=spy, callbacks=rec.callbacks, seed=3, output_dir=str(tmp_path / "run"), **SHORT
    )
    buf = rec.buffer
    n = SHORT["epochs"] * SHORT["steps_per_epoch"]
    assert len(spy.calls) == n == buf.size
    obs = np.array([c[0] for c in spy.calls], dtype=np.float32)
    acts = np.array([c[1] for c in spy.calls], dtype=np.float32)
    rews = np.array([c[2] for c in spy.calls])
    # Once each, in order: the buffer's i-th transition is the i-th the spy saw.
    np.testing.assert_array_equal(buf.obs[:n].numpy(), obs)
    np.testing.assert_array_equal(buf.act[:n].numpy(), acts)
    np.testing.assert_allclose(buf.rew[:n].numpy(), (rews + 1000.0).astype(np.float32), rtol=0, atol=1e-3)
    assert buf.rew[:n].min() > 900  # the agent never sees a clean reward
    # The spy was shown the true rewards: replaying the env with the same actions gives them.
    true_r, _, true_obs, _ = replay(SHORT["env"], 3, acts, SHORT["max_ep_len"])
    np.testing.assert_allclose(rews, true_r, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(obs, true_obs, rtol=1e-6, atol=1e-6)
    assert spy.episode_ends == list(range(SHORT["max_ep_len"], n + 1, SHORT["max_ep_len"]))
    assert summary["total_steps"] == n


# -- (c) done = termination only ----------------------------------------------------------------
@pytest.mark.parametrize("algo", ALGOS)
def test_done_flag_is_termination_not_truncation(algo, tmp_path):
    # Pendulum only truncates (here at max_ep_len 50): nothing may be stored as done.
    rec = LoopRecorder()
    train(
        algo,
        callbacks=rec.callbacks,
        output_dir=str(tmp_path / "pend"),
        **{**SHORT, "epochs": 1, "max_ep_len": 50},
    )
    buf = rec.buffer
    assert buf.size == 300 and float(buf.done[:300].sum()) == 0.0
    # Hopper under random actions falls (terminates) within tens of steps; max_ep_len 25 cuts
    # the others. done must match the env's own terminated flag exactly.
    n = 600
    train(
        algo,
        env="Hopper-v5",
        seed=1,
        epochs=1,
        steps_per_epoch=n,
        start_steps=n,
        update_after=n,
        num_test_episodes=1,
        max_ep_len=25,
        hidden_sizes=(32, 32),
        verbose=False,
        output_dir=str(tmp_path / "hopper"),
        callbacks=rec.callbacks,
    )
    buf = rec.buffer
    _, terms, _, ends = replay("Hopper-v5", 1, buf.act[:n].numpy(), 25)
    done = buf.done[:n].numpy().astype(bool)
    np.testing.assert_array_equal(done, terms)
    assert terms.any() and (ends & ~terms).any()  # both kinds of episode end occurred


# -- (d) save / load ----------------------------------------------------------------------------
@pytest.mark.parametrize("algo", ALGOS)
def test_save_load_round_trip(algo, tmp_path):
    rec = LoopRecorder()
    run_dir = str(tmp_path / "run")
    summary = train(algo, callbacks=rec.callbacks, output_dir=run_dir, **{**SHORT, "epochs": 1})
    agent = rec.agent
    policy = load_policy(run_dir, "best")
    assert policy.epoch == 1 and policy.test_return == pytest.approx(summary["V"])
    obs = np.random.default_rng(0).uniform(-1, 1, size=(64, 3)).astype(np.float32)
    expected = agent.act_batch(obs)
    assert expected.shape == (64, 1) and np.abs(expected).max() <= 2.0  # Pendulum's box is [-2, 2]
    np.testing.assert_array_equal(policy.act_batch(obs), expected)
    np.testing.assert_array_equal(policy.act(obs[0]), agent.act(obs[0]))
    np.testing.assert_array_equal(load_policy(run_dir, "final").act_batch(obs), expected)


# -- (e) determinism ----------------------------------------------------------------------------
@pytest.mark.parametrize("algo", ALGOS)
def test_same_seed_same_progress(algo, tmp_path):
    rows = []
    for name in ("a", "b"):
        train(algo, seed=5, output_dir=str(tmp_path / name), **SHORT)
        rows.append(
            [
                {k: v for k, v in r.items() if k not in TIME_COLUMNS}
                for r in read_progress(str(tmp_path / name / "progress.txt"))
            ]
        )
    assert len(rows[0]) == SHORT["epochs"]
    assert rows[0] == rows[1]
    assert "LossQ" in rows[0][-1] and rows[0][-1]["LossQ"] != "nan"
    other = str(tmp_path / "c")
    train(algo, seed=6, output_dir=other, **SHORT)
    assert (
        read_progress(os.path.join(other, "progress.txt"))[-1]["AverageTestEpRet"]
        != rows[0][-1]["AverageTestEpRet"]
    )


# -- (f) every attack against every learner -----------------------------------------------------
@pytest.mark.parametrize("attack", ["none", "ur", "ae", "ai", "rf", "ap"])
@pytest.mark.parametrize("algo", ALGOS)
def test_attacks_respect_budgets_on_hopper(algo, attack, tmp_path):
    C = 0.02  # of T = 300 steps: at most 6 corrupted steps
    summary = train(
        algo,
        env="Hopper-v5",
        attack=attack,
        preset="paper",
        epochs=1,
        C=C,
        steps_per_epoch=300,
        start_steps=100,
        update_after=100,
        update_every=50,
        num_test_episodes=1,
        hidden_sizes=(64, 64),
        verbose=False,
        output_dir=str(tmp_path / "run"),
    )
    assert summary["total_steps"] == 300 and summary["epochs"] == 1
    assert summary["attack"] == attack
    assert summary["versions"]["mujoco"] == mujoco.__version__  # the engine is recorded beside torch
    assert summary["corrupted_steps"] <= int(C * 300)
    if attack == "none":
        assert summary["corrupted_steps"] == 0 and summary["max_abs_delta"] == 0
    elif attack == "rf":  # the paper runs RF with no B limit (C still applies); Delta = -2r
        assert summary["B"] is None and 0 < summary["max_abs_delta"] < 50
    else:
        assert summary["B"] == 25.0  # the paper's Hopper B
        assert summary["max_abs_delta"] <= summary["B"] + 1e-9
    # Lower bounds, so that an attacker that never fires fails: AE and AP act on practically every
    # Hopper action (raw radius 2 of L = 3.46), AI on about a third of the box, RF flips every
    # reward: each reaches the cap of 6 long before step 300. UR draws each step with p = C/T, so
    # its count is random (seeded here): at least one.
    if attack in ("ae", "ai", "ap", "rf"):
        assert summary["corrupted_steps"] == int(C * 300)
    elif attack == "ur":
        assert summary["corrupted_steps"] >= 1
    assert math.isfinite(summary["V"])


# -- (g) the member-batched critics against plain critics: tests/test_member_actor_critic.py --------


# -- small checks -------------------------------------------------------------------------------
def test_td3_delays_actor_and_targets():
    cfg = make_config("td3", env="Hopper-v5", hidden_sizes=(32, 32))
    agent = td3_mod.make_agent(cfg, spaces.Box(-np.inf, np.inf, (11,)), spaces.Box(-1.0, 1.0, (3,)), [0])
    g = torch.Generator().manual_seed(3)
    batch = {
        "obs": torch.randn(1, 100, 11, generator=g),
        "obs2": torch.randn(1, 100, 11, generator=g),
        "act": torch.rand(1, 100, 3, generator=g) * 2 - 1,
        "rew": torch.randn(1, 100, generator=g),
        "done": torch.zeros(1, 100),
    }
    pi_before = [p.clone() for p in agent.pi.parameters()]
    targ_before = [p.clone() for p in agent.q_targ.parameters()]
    agent.n_updates = 1  # an odd step: critic only
    agent.update(batch)
    assert all(torch.equal(a, b) for a, b in zip(pi_before, agent.pi.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(targ_before, agent.q_targ.parameters()))
    agent.update(batch)  # an even step: actor and targets too
    assert not all(torch.equal(a, b) for a, b in zip(pi_before, agent.pi.parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(targ_before, agent.q_targ.parameters()))
    assert len(agent.stats[0]["LossQ"]) == 2 and len(agent.stats[0]["LossPi"]) == 1


@pytest.mark.parametrize("algo", ALGOS)
def test_explore_warmup_then_policy_within_box(algo):
    cfg = make_config(algo, env="Pendulum-v1", start_steps=10, hidden_sizes=(16,))
    env = gym.make("Pendulum-v1")
    agent = MODULES[algo].make_agent(cfg, env.observation_space, env.action_space, [0])
    o, _ = env.reset(seed=0)
    warm = np.array([agent.explore(o[None], t)[0] for t in range(10)])
    later = np.array([agent.explore(o[None], 10 + t)[0] for t in range(200)])
    for a in (warm, later):
        assert a.dtype == np.float32 and a.shape[1:] == (1,) and np.all(np.abs(a) <= 2.0)
    assert warm.std() > 0.5  # uniform over [-2, 2]
    assert later.std() > 0  # noise or sampling around the policy


@pytest.mark.parametrize("algo", ALGOS)
def test_exploration_noise_has_its_configured_size(algo):
    # DDPG/TD3: a = clip(mu(s) + act_noise * N(0, 1)); SAC: a = act_limit tanh(u), u ~ N(mu, std(s)).
    cfg = (
        make_config(algo, env="Pendulum-v1", start_steps=0, hidden_sizes=(16,), act_noise=0.3)
        if algo != "sac"
        else make_config(algo, env="Pendulum-v1", start_steps=0, hidden_sizes=(16,))
    )
    env = gym.make("Pendulum-v1")
    agent = MODULES[algo].make_agent(cfg, env.observation_space, env.action_space, [0])
    o, _ = env.reset(seed=0)
    a = np.array([agent.explore(o[None], t)[0] for t in range(4000)])[:, 0].astype(np.float64)
    if algo == "sac":
        plain = SquashedGaussianActor(3, np.array([2.0], dtype=np.float32), (16,))  # today's actor format
        plain.load_state_dict(agent.policy_state(0)["pi"])
        with torch.no_grad():
            h = plain.net(torch.as_tensor(o, dtype=torch.float32))
            mu, std = float(plain.mu_layer(h)), float(plain.log_std_layer(h).clamp(-20, 2).exp())
        u = np.arctanh(np.clip(a / 2.0, -1 + 1e-7, 1 - 1e-7))
        assert u.mean() == pytest.approx(mu, abs=0.05 * max(std, 0.1))
        assert u.std() == pytest.approx(std, rel=0.05)
    else:
        centre = float(agent.act(o)[0])
        assert abs(centre) < 1.0  # far from the box edges: clipping cannot shrink the noise
        assert (a - centre).mean() == pytest.approx(0.0, abs=0.02)
        assert (a - centre).std() == pytest.approx(0.3, rel=0.05)


@pytest.mark.parametrize("algo", ALGOS)
def test_rejects_non_box_and_asymmetric_boxes(algo):
    cfg = make_config(algo, env="CartPole-v1")
    with pytest.raises(ConfigError, match="continuous"):
        MODULES[algo].make_agent(cfg, spaces.Box(-1, 1, (4,)), spaces.Discrete(2), 0)
    with pytest.raises(ConfigError, match="symmetric"):
        MODULES[algo].make_agent(cfg, spaces.Box(-1, 1, (4,)), spaces.Box(0.0, 1.0, (2,)), 0)
    with pytest.raises(ConfigError, match="flat"):
        MODULES[algo].make_agent(cfg, spaces.Box(-1, 1, (4,)), spaces.Box(-1.0, 1.0, (2, 2)), 0)
    with pytest.raises(ConfigError, match="^--hidden_sizes: give at least one value"):
        check_config(make_config(algo, hidden_sizes=()))


def test_sac_alpha_option():
    assert sac_mod.parse_alpha("auto") is None and sac_mod.parse_alpha(0.1) == 0.1
    for bad in ("fast", "-1", "nan"):
        with pytest.raises(ConfigError, match="alpha"):
            sac_mod.parse_alpha(bad)
    cfg = make_config("sac", env="Pendulum-v1", alpha="auto")
    env = gym.make("Pendulum-v1")
    agent = sac_mod.make_agent(cfg, env.observation_space, env.action_space, 0)
    assert agent.auto_alpha and agent.target_entropy == -1.0 and agent.alpha == 1.0
    assert ("Alpha", "avg") in agent.log_keys
