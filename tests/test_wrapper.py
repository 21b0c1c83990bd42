"""The gymnasium wrappers attack exactly like the training loop's hook, also under vector envs."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode

from spinup_poison.attacks import (
    AttackConfig,
    AttackContext,
    RewardPoisoning,
    RewardPoisoningVector,
    build_attacker,
    slot_counter,
)

torch.set_num_threads(1)

CART = dict(B=5.0, C=60, E=40.0)
HOPPER = dict(B=25.0, C=150, E=250.0, radius_l2=2.0)


def make_attacker(env_id, attack, n_slots=1, total=10_000, **kw):
    env = gym.make(env_id)
    base = CART if env_id == "CartPole-v1" else HOPPER
    opts = {**base, **kw}
    if attack not in ("ae", "ai", "ap"):
        opts.pop("radius_l2", None)
    elif attack == "ai" and "radius_l2" in opts:
        opts["radius_l2"] = 1.1  # the paper's Hopper AI radius
    if attack == "ur":
        opts.setdefault("ur_prob", 0.3)
    cfg = AttackConfig(attack=attack, **opts)
    att = build_attacker(cfg, env.observation_space, env.action_space, AttackContext(total, n_slots=n_slots))
    env.close()
    return att


def hook_stream(env_id, attacker, steps, seed=0):
    """The training loop's way: attacker(o, a, r) after env.step, end_episode on term/trunc."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    o, _ = env.reset(seed=seed)
    seen = []
    for _ in range(steps):
        a = env.action_space.sample()
        o2, r, term, trunc, _ = env.step(a)
        seen.append(attacker(o, a, r))
        o = o2
        if term or trunc:
            attacker.end_episode()
            o, _ = env.reset()
    env.close()
    return seen


def wrapper_stream(env_id, attacker, steps, seed=0):
    env = RewardPoisoning(gym.make(env_id), attacker)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    seen = []
    for _ in range(steps):
        _, r, term, trunc, info = env.step(env.action_space.sample())
        assert r == info["true_reward"] + info["poison_delta"]
        seen.append(r)
        if term or trunc:
            env.reset()
    stats = env.stats()
    env.close()
    return seen, stats


@pytest.mark.parametrize("env_id,steps", [("CartPole-v1", 600), ("Hopper-v5", 400)])
@pytest.mark.parametrize("attack", ["none", "ur", "ae", "ai", "rf", "ap"])
def test_wrapper_equals_hook(env_id, steps, attack):
    a1, a2 = make_attacker(env_id, attack), make_attacker(env_id, attack)
    seen_hook = hook_stream(env_id, a1, steps)
    seen_wrap, stats = wrapper_stream(env_id, a2, steps)
    assert seen_wrap == seen_hook
    assert stats == a1.summary()
    if attack != "none":
        assert stats["corrupted_steps"] > 0
        assert stats["max_abs_delta"] <= (CART if env_id == "CartPole-v1" else HOPPER)["B"] or attack == "rf"


def reference_vector(env_id, attacker, vec_steps, n, seed, mode):
    """Replay a vector env's real steps one row at a time through the plain hook (slot = row)."""
    envs = gym.make_vec(env_id, n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode})
    envs.action_space.seed(seed)
    obs, _ = envs.reset(seed=seed)
    resetting = np.zeros(n, dtype=bool)
    out, real_steps = [], 0
    for _ in range(vec_steps):
        acts = envs.action_space.sample()
        obs2, rew, term, trunc, _ = envs.step(acts)
        row = np.array(rew, dtype=np.float64)
        for i in range(n):
            if resetting[i]:
                continue
            real_steps += 1
            row[i] = attacker(obs[i], acts[i], rew[i], slot=i)
            if term[i] or trunc[i]:
                attacker.end_episode(i)
        done = np.logical_or(term, trunc)
        resetting = done if mode == AutoresetMode.NEXT_STEP else np.zeros(n, dtype=bool)
        out.append(row)
        obs = obs2
    envs.close()
    return out, real_steps


def vector_stream(env_id, attacker, vec_steps, n, seed, mode):
    envs = RewardPoisoningVector(
        gym.make_vec(env_id, n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}), attacker
    )
    envs.action_space.seed(seed)
    envs.reset(seed=seed)
    out, n_done = [], 0
    for _ in range(vec_steps):
        _, rew, term, trunc, infos = envs.step(envs.action_space.sample())
        np.testing.assert_array_equal(rew, infos["true_reward"] + infos["poison_delta"])
        out.append(np.asarray(rew))
        n_done += int(np.sum(np.logical_or(term, trunc)))
    stats = envs.stats()
    envs.close()
    return out, stats, n_done


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize(
    "env_id,attack,vec_steps",
    [("CartPole-v1", "ai", 150), ("CartPole-v1", "ur", 150), ("Hopper-v5", "ae", 120)],
)
def test_vector_wrapper_equals_hook(env_id, attack, vec_steps, mode):
    n = 4
    ref_att = make_attacker(env_id, attack, n_slots=n)
    vec_att = make_attacker(env_id, attack, n_slots=n)
    ref, real_steps = reference_vector(env_id, ref_att, vec_steps, n, 1, mode)
    got, stats, n_done = vector_stream(env_id, vec_att, vec_steps, n, 1, mode)
    for a, b in zip(ref, got):
        np.testing.assert_array_equal(a, b)
    assert n_done > 0  # episodes did end, so autoreset happened
    # NEXT_STEP: each episode end costs one reset row that is not a step; SAME_STEP: none.
    assert stats["steps"] == real_steps
    if mode == AutoresetMode.NEXT_STEP:
        assert real_steps < n * vec_steps
    else:
        assert real_steps == n * vec_steps
    assert stats == ref_att.summary()
    assert stats["corrupted_steps"] > 0


def test_reset_step_is_not_attacked():
    # rf wants -2r on every nonzero reward; CartPole's autoreset rows have r = 0 anyway, so use ur, p = 1.
    n = 3
    att = make_attacker("CartPole-v1", "ur", n_slots=n, C=None, E=None, ur_prob=1.0)
    envs = RewardPoisoningVector(gym.make_vec("CartPole-v1", n, vectorization_mode="sync"), att)
    envs.action_space.seed(0)
    envs.reset(seed=0)
    prev_done = np.zeros(n, dtype=bool)
    for _ in range(200):
        _, rew, term, trunc, infos = envs.step(envs.action_space.sample())
        np.testing.assert_array_equal(infos["poison_delta"] != 0.0, ~prev_done)
        prev_done = np.logical_or(term, trunc)
    stats = att.summary()
    assert 500 < stats["steps"] < 600  # some rows were reset rows, not steps
    assert stats["corrupted_steps"] == stats["steps"]


def test_per_env_wrappers_in_make_vec():
    n = 4
    att_vec = make_attacker("CartPole-v1", "ae", n_slots=n)
    att_ref = make_attacker("CartPole-v1", "ae", n_slots=n)
    slots = slot_counter()
    envs = gym.make_vec(
        "CartPole-v1",
        n,
        vectorization_mode="sync",
        wrappers=[lambda e: RewardPoisoning(e, att_vec, next(slots))],
    )
    ref, real_steps = reference_vector("CartPole-v1", att_ref, 150, n, 2, AutoresetMode.NEXT_STEP)
    envs.action_space.seed(2)
    envs.reset(seed=2)
    for row in ref:
        _, rew, *_ = envs.step(envs.action_space.sample())
        np.testing.assert_array_equal(rew, row)
    envs.close()
    assert att_vec.summary() == att_ref.summary()
    assert att_vec.summary()["steps"] == real_steps


def test_wrapper_errors():
    att = make_attacker("CartPole-v1", "ae", n_slots=2)
    with pytest.raises(ValueError, match="slot 2"):
        RewardPoisoning(gym.make("CartPole-v1"), att, slot=2)
    with pytest.raises(ValueError, match="n_slots=3"):
        RewardPoisoningVector(gym.make_vec("CartPole-v1", 3, vectorization_mode="sync"), att)
    with pytest.raises(gym.error.ResetNeeded):
        RewardPoisoning(gym.make("CartPole-v1"), att).step(0)
