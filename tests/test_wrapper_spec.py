"""Gymnasium's conventions: gymnasium's and SB3's env checkers pass on ``RewardPoisoning`` on every env
of the paper, and a wrapped env's spec rebuilds the wrapper stack (``gym.make(env.spec)``) with a fresh
attacker of the same recipe (docs/attacks.md, "Specs")."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import check_env as gym_check_env
from spy import SpyAttacker
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from spinup_poison.algos import make_config
from spinup_poison.algos.config import attack_context
from spinup_poison.attacks import (
    RewardPoisoning,
    RewardPoisoningVector,
    attacker_recipe,
    build_attacker,
    build_preset_attacker,
    slot_counter,
)
from spinup_poison.attacks.presets import PAPER_PARAMETERS
from spinup_poison.utils.config import ConfigError

torch.set_num_threads(1)
PAPER_ENVS = sorted(PAPER_PARAMETERS)


def wrapped(env_id, attack="ae", **kw):
    env = gym.make(env_id)
    return RewardPoisoning(env, build_preset_attacker(env, attack, **kw))


def rewards(env, steps=120, seed=0):
    """The rewards of one seeded random action stream, from the env's first reset."""
    env.action_space.seed(seed)
    env.reset(seed=seed)
    out = []
    for _ in range(steps):
        _, r, term, trunc, _ = env.step(env.action_space.sample())
        out.append(r)
        if term or trunc:
            env.reset()
    return out


@pytest.mark.parametrize("env_id", PAPER_ENVS)
def test_gymnasium_and_sb3_env_checkers_pass(env_id):
    # The render check needs a display (MuJoCo's human mode opens a window); the close check, which
    # rebuilds the env from its spec, runs.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checkers' advice (unbounded boxes, a wrapped env)
        gym_check_env(wrapped(env_id), skip_render_check=True)
        sb3_check_env(wrapped(env_id), warn=True, skip_render_check=True)


@pytest.mark.parametrize("env_id,attack", [("CartPole-v1", "ae"), ("Hopper-v5", "ai"), ("Acrobot-v1", "ur")])
def test_the_spec_rebuilds_the_wrapper_with_a_fresh_attacker_of_the_same_recipe(env_id, attack):
    options = {"ur_prob": 0.3} if attack == "ur" else {}
    env = wrapped(env_id, attack, seed=4, **options)
    spec = env.spec
    assert spec.additional_wrappers[-1].entry_point == "spinup_poison.attacks.wrapper:RewardPoisoning"
    first = rewards(env)  # the original's counters move on
    for rebuilt in (gym.make(spec), gym.make(EnvSpec.from_json(spec.to_json()))):  # also through JSON
        assert isinstance(rebuilt, RewardPoisoning) and rebuilt.attacker is not env.attacker
        assert attacker_recipe(rebuilt.attacker) == attacker_recipe(env.attacker)
        assert rebuilt.attacker.summary()["steps"] == 0  # a fresh attacker: counters at zero
        assert rebuilt.spec.to_json() == spec.to_json()
        assert rewards(rebuilt) == first  # the same attack, budgets, pi_dagger and random streams
    assert env.attacker.summary()["corrupted_steps"] > 0
    assert env.attacker.summary()["steps"] == len(first)  # the rebuilt envs spent none of its budget


def test_a_shared_attackers_slot_is_kept_and_the_rebuilt_env_gets_its_own():
    att = build_preset_attacker(gym.make("CartPole-v1"), n_slots=3)
    slots = slot_counter()
    envs = gym.make_vec(
        "CartPole-v1", 3, vectorization_mode="sync", wrappers=[lambda e: RewardPoisoning(e, att, next(slots))]
    )
    sub = envs.envs[2]
    rebuilt = gym.make(sub.spec)
    assert rebuilt.slot == 2 and rebuilt.attacker.n_slots == 3 and rebuilt.attacker is not att
    rebuilt.reset(seed=0)
    rebuilt.step(0)
    assert att.summary()["steps"] == 0 and rebuilt.attacker.summary()["steps"] == 1
    frames = gym.make(sub.spec, render_mode="rgb_array")  # a spec's kwargs reach the base env
    frames.reset(seed=0)
    assert frames.render().ndim == 3
    envs.close()


def test_an_attacker_without_a_recipe_is_recorded_as_none_and_not_rebuilt():
    env = RewardPoisoning(gym.make("CartPole-v1"), SpyAttacker())  # built by hand
    assert env.spec.additional_wrappers[-1].kwargs == {"attacker": None, "slot": 0}
    rewards(env, steps=5)  # it attacks as before
    with pytest.raises(ConfigError) as e:
        gym.make(env.spec)
    assert "RewardPoisoning: no attacker to rebuild" in str(e.value) and "\n" not in str(e.value)
    # Built for other spaces (CartPole's), a recipe would rebuild another attacker on Acrobot: none.
    other = RewardPoisoning(gym.make("Acrobot-v1"), build_preset_attacker(gym.make("CartPole-v1")))
    assert other.spec.additional_wrappers[-1].kwargs["attacker"] is None


def test_a_learners_config_gives_a_recipe_too():
    cfg = make_config("duel", env="CartPole-v1", attack="ae", preset="paper", seed=2)
    env = gym.make("CartPole-v1")
    att = build_attacker(cfg, env.observation_space, env.action_space, attack_context(cfg))
    env = RewardPoisoning(env, att)
    assert rewards(gym.make(env.spec)) == rewards(env)


def test_the_vector_wrapper_records_its_recipe_and_rebuilds_from_it():
    def make():
        return gym.make_vec("CartPole-v1", 3, vectorization_mode="sync")

    envs = RewardPoisoningVector(make(), build_preset_attacker(make(), env_id="CartPole-v1"))
    recipe = envs._saved_kwargs["attacker"]  # as gymnasium's vector wrappers record their arguments
    assert recipe == attacker_recipe(envs.attacker)
    again = RewardPoisoningVector(make(), recipe)
    for e in (envs, again):
        e.action_space.seed(0)
        e.reset(seed=0)
    for _ in range(60):
        acts = envs.action_space.sample()
        np.testing.assert_array_equal(envs.step(acts)[1], again.step(acts)[1])
    assert envs.stats() == again.stats() and envs.stats()["corrupted_steps"] > 0
    with pytest.raises(ConfigError, match="RewardPoisoningVector: no attacker to rebuild"):
        RewardPoisoningVector(make(), None)
