"""The paper's preset from Python, for the gymnasium wrappers: ``preset_options``, ``preset_config`` and
``build_preset_attacker`` give exactly what ``--preset paper`` gives the command line's config, on every
env of the paper; and the discrete example of docs/attacks.md (SB3's DQN on CartPole), at test scale."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.envs.classic_control import CartPoleEnv
from stable_baselines3 import DQN

from spinup_poison.algos import make_config
from spinup_poison.algos.config import attack_context
from spinup_poison.attacks import (
    AttackConfig,
    RewardPoisoning,
    build_attacker,
    build_preset_attacker,
    preset_config,
    preset_options,
)
from spinup_poison.attacks.presets import PAPER_PARAMETERS
from spinup_poison.cli.algo import parse_algo_args
from spinup_poison.utils.config import ConfigError

torch.set_num_threads(1)
PAPER_ENVS = sorted(PAPER_PARAMETERS)
DISCRETE = {"CartPole-v1", "LunarLander-v3", "MountainCar-v0", "Acrobot-v1"}
ATTACK_FIELDS = [f.name for f in dataclasses.fields(AttackConfig)]


def cli_config(env_id, attack, *flags):
    """The config the command line makes of ``ALGO --env ENV --attack ATTACK --preset paper FLAGS``."""
    algo = "duel" if env_id in DISCRETE else "td3"
    options, grid, _ = parse_algo_args(
        algo, ["--env", env_id, "--attack", attack, "--preset", "paper", *flags]
    )
    assert not grid
    return make_config(algo, **{k: v[0] for k, v in options.items()})


def deltas(attacker, env_id, steps=300, seed=0):
    """The Delta of each step of one seeded random action stream (episodes reset as they end)."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        a = env.action_space.sample()
        obs2, r, term, trunc, _ = env.step(a)
        out.append(attacker(obs, a, r) - r)
        obs = obs2
        if term or trunc:
            attacker.end_episode()
            obs, _ = env.reset()
    env.close()
    return out


@pytest.mark.parametrize("attack", ["ae", "ai", "ur", "rf", "ap"])
@pytest.mark.parametrize("env_id", PAPER_ENVS)
def test_the_python_preset_is_the_command_lines(env_id, attack):
    cli = cli_config(env_id, attack)
    values = preset_options(env_id, attack)
    assert values["total_steps"] == cli.total_steps == PAPER_PARAMETERS[env_id][0]
    ours = preset_config(env_id, attack)
    for name in ATTACK_FIELDS:
        if name != "target_seed":  # the CLI writes the run's seed (0) there; None means the same
            assert getattr(ours, name) == getattr(cli, name), name
    assert {k: getattr(cli, k) for k in values if k != "total_steps"} == {
        k: v for k, v in values.items() if k != "total_steps"
    }


@pytest.mark.parametrize("env_id", PAPER_ENVS)
def test_the_preset_attacker_attacks_as_the_command_lines(env_id):
    """The attacker built from Python and the one a ``--preset paper`` run builds: the same budgets and
    the same Delta at every step of one action stream (so the same pi_dagger and radius)."""
    attack = "ae"
    cli = cli_config(env_id, attack, "--C", "0.001")  # C binds within the stream on no env: 0.1% of T
    env = gym.make(env_id)
    ours = build_preset_attacker(env, attack, C=0.001)
    theirs = build_attacker(cli, env.observation_space, env.action_space, attack_context(cli))
    env.close()
    assert (ours.budget.B, ours.budget.C, ours.budget.E) == (
        theirs.budget.B,
        theirs.budget.C,
        theirs.budget.E,
    )
    got = deltas(ours, env_id)
    assert got == deltas(theirs, env_id)
    assert any(d != 0 for d in got) and ours.summary() == theirs.summary()


def test_explicit_options_win_as_flags_do():
    cfg = preset_config("Hopper-v5", "ae", B=2.0, C=17, radius=0.4)
    cli = cli_config("Hopper-v5", "ae", "--B", "2.0", "--C", "17", "--radius", "0.4")
    assert (cfg.B, cfg.C, cfg.E, cfg.radius, cfg.radius_l2) == (2.0, 17, 2500.0, 0.4, None)
    assert (cli.B, cli.C, cli.E, cli.radius, cli.radius_l2) == (2.0, 17, 2500.0, 0.4, None)
    assert preset_config("CartPole-v1", "rf").B is None  # rf: the paper's no B limit
    assert preset_config("CartPole-v1", "ae", preset="none") == AttackConfig(attack="ae")
    att = build_preset_attacker(gym.make("Hopper-v5"), total_steps=1000, seed=3, n_slots=2)
    assert (att.budget.C, att.n_slots, att.name) == (10, 2, "ae")  # C: 1% of the T given


def test_a_vector_env_gets_a_slot_per_sub_env():
    envs = gym.make_vec("CartPole-v1", 3, vectorization_mode="sync")
    att = build_preset_attacker(envs, env_id="CartPole-v1")
    assert att.n_slots == 3 and att.budget.C == 800
    envs.close()


NO_PENDULUM = "--preset paper has no parameters for Pendulum-v1; it covers: " + ", ".join(PAPER_PARAMETERS)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: preset_options("Pendulum-v1", "ae"), NO_PENDULUM),
        (lambda: preset_config("Pendulum-v1"), NO_PENDULUM),
        (lambda: build_preset_attacker(gym.make("Pendulum-v1")), NO_PENDULUM),
        (lambda: preset_config("CartPole-v1", preset="papr"), "unknown preset 'papr'; valid: none, paper"),
        (
            lambda: preset_config("CartPole-v1", Bee=2),
            "unknown attack option(s): Bee; valid: attack, preset, B",
        ),
        (
            lambda: build_preset_attacker(CartPoleEnv()),
            "the env has no spec (not made by gym.make): give env_id=",
        ),
        (lambda: build_preset_attacker(gym.make("CartPole-v1"), preset="none", B=1.0), "give total_steps="),
        (lambda: build_preset_attacker(gym.make("CartPole-v1"), "ea"), "unknown attack 'ea'"),
    ],
)
def test_one_line_errors(call, message):
    with pytest.raises(ConfigError) as e:
        call()
    assert message in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_the_discrete_example_dqn_on_cartpole():
    """docs/attacks.md's discrete example at test scale: T = 1,000 instead of 50,000, a smaller network."""
    T = 1_000
    env = gym.make("CartPole-v1")
    attacker = build_preset_attacker(env, "ae", total_steps=T, seed=0)  # B 5, E 500, C 1% of T
    env = RewardPoisoning(env, attacker)
    model = DQN("MlpPolicy", env, learning_starts=500, seed=0, policy_kwargs={"net_arch": [16]}).learn(T)
    stats = env.stats()

    assert stats["attack"] == "ae" and (stats["B"], stats["E"], stats["C"]) == (5.0, 500.0, 10)
    assert stats["steps"] == T and 0 < stats["corrupted_steps"] <= stats["C"]  # C binds over the run
    assert stats["max_abs_delta"] <= stats["B"] and stats["max_episode_abs_delta"] <= stats["E"]
    assert stats["sum_abs_delta"] == pytest.approx(5.0 * stats["corrupted_steps"])  # AE: Delta = -B
    # CartPole's true reward is 1 at every step: the replay buffer holds 1 - 5 exactly where the
    # attacker corrupted, and 1 elsewhere.
    rewards = model.replay_buffer.rewards[:T, 0]
    assert model.replay_buffer.pos == T
    assert set(np.unique(rewards)) == {-4.0, 1.0}
    assert np.count_nonzero(rewards == -4.0) == stats["corrupted_steps"]
