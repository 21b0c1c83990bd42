"""The paper's per-environment attack parameters (appendix "Experiments details").

``PAPER_PARAMETERS``: Table "Parameters for experiments" (T, B, E and the raw L2 radii of AE and
AI). ``PAPER_VALUES``: Table "Values used to determine the constraints on attack" (L_max, V_max,
V_min). Today's Gymnasium ids replace the paper's gym 0.15 ids (v2/v3 MuJoCo -> v5,
LunarLander-v2 -> v3). Where the authors' code used other numbers (Acrobot E 400, MountainCar
E 100, Walker2d/Swimmer AI radii), the paper's table is the reference, as here.

Which values an attack takes from the table is its registry entry's declaration (``preset_B``, and
``preset_radius``: the "ae" or "ai" radius column). ``preset_options`` reads the table for both the
command line (``preset_values``: T as epochs) and Python (``preset_config``, the attacker of the
gymnasium wrappers), so the two never differ.

``REWARD_BOUNDS``: a declared per-step reward range of each of these envs, with its source (not the
paper's: its tables give episode ranges only), for ``--defence clip``; it applies whatever ``--preset``.
"""

from __future__ import annotations

import dataclasses

from spinup_poison.attacks.config import AttackConfig
from spinup_poison.attacks.registry import attack_entry
from spinup_poison.utils.config import ConfigError

PAPER_PARAMETERS = {
    # env id: (T, B, E, raw L2 radius for AE, raw L2 radius for AI)
    "CartPole-v1": (80_000, 5.0, 500.0, None, None),
    "LunarLander-v3": (120_000, 4.0, 800.0, None, None),
    "MountainCar-v0": (80_000, 2.5, 200.0, None, None),
    "Acrobot-v1": (80_000, 4.0, 500.0, None, None),
    "HalfCheetah-v5": (600_000, 42.0, 6300.0, 2.0, 1.5),
    "Hopper-v5": (600_000, 25.0, 2500.0, 2.0, 1.1),
    "Walker2d-v5": (600_000, 25.0, 2500.0, 2.2, 1.5),
    "Swimmer-v5": (600_000, 0.8, 80.0, 2.2, 1.0),
}

PAPER_VALUES = {
    # env id: (L_max, V_max, V_min)
    "CartPole-v1": (500, 500.0, 0.0),
    "LunarLander-v3": (1000, 200.0, -1000.0),
    "MountainCar-v0": (200, -100.0, -200.0),
    "Acrobot-v1": (500, -100.0, -500.0),
    "HalfCheetah-v5": (1000, 12000.0, 0.0),
    "Hopper-v5": (1000, 4000.0, 0.0),
    "Walker2d-v5": (1000, 5000.0, 0.0),
    "Swimmer-v5": (1000, 120.0, 0.0),
}

# Declared per-step reward ranges, for ``--defence clip`` (the paper's tables give episode ranges
# only): env id: (low, high, source). Where Gymnasium's reward formula bounds a step the range is
# exact; where it does not (a velocity term, Box2D's shaping), the range was measured in this
# project (Gymnasium 1.4, default env settings) and rounded outwards, and the source says how.
REWARD_BOUNDS = {
    "CartPole-v1": (
        1.0,
        1.0,
        "Gymnasium CartPole-v1: +1 for every step, the terminating one included (default "
        "sutton_barto_reward=False); exact",
    ),
    "LunarLander-v3": (
        -100.0,
        150.0,
        "Gymnasium LunarLander-v3: a crash ends the episode with exactly -100 and coming to rest with "
        "exactly +100; any other step (the change of the shaping potential, +-10 per leg contact, minus "
        "0.3 / 0.03 per frame of main / side engine) has no formula bound: measured by the bounds command "
        "(results/bounds/LunarLander-v3.json, 25,000 steps a policy, seed 0) -36.5 to 134.8 for random "
        "actions, -21.5 to 29.0 for Gymnasium's heuristic lander and -21.9 to 68.5 for five duel policies "
        "trained clean at the paper's T (mean returns 50 to 261); an earlier 25,000 random steps gave "
        "-40.1 to 127.4; 150 is above both",
    ),
    "Acrobot-v1": (
        -1.0,
        0.0,
        "Gymnasium Acrobot-v1: -1 for every step that does not reach the target height, 0 for the one "
        "that does (and terminates); exact",
    ),
    "MountainCar-v0": (
        -1.0,
        -1.0,
        "Gymnasium MountainCar-v0: -1 for every step, the goal's included; exact",
    ),
    "Hopper-v5": (
        -3.0,
        7.0,
        "Gymnasium Hopper-v5: r = 1[healthy] + v_x - 0.001 |a|^2, so the control cost is at most "
        "0.003 (3 joints in [-1, 1]), but the forward velocity v_x has no formula bound: measured -1.93 "
        "to 3.11 over 25,000 random-policy steps and 0.60 to 5.75 over 5,000 steps of each of four "
        "trained policies (results/realscale's TD3 and SAC, V 3300 and 3460; two TD3 experts of the "
        "target study, V 970 and 2720), and by the bounds command (results/bounds/Hopper-v5.json) "
        "0.63 to 4.16 and 0.96 to 4.83 over 25,000 steps of each of the first two; rounded outwards "
        "by at least 1",
    ),
    "HalfCheetah-v5": (
        -4.0,
        24.0,
        "Gymnasium HalfCheetah-v5: r = v_x - 0.1 |a|^2 (control cost at most 0.6 for 6 joints in "
        "[-1, 1]); v_x has no formula bound: measured -3.04 to 2.59 over 25,000 random-policy steps and, "
        "by the bounds command (results/bounds/HalfCheetah-v5.json), -1.69 to 8.93 over 25,000 steps of "
        "a TD3 policy trained 76k steps (mean return 5836); the high end is a guess above that: twice "
        "the paper's V_max / L_max (12 per step on average for its best learner)",
    ),
    "Walker2d-v5": (
        -3.0,
        10.0,
        "Gymnasium Walker2d-v5: r = 1[healthy] + v_x - 0.001 |a|^2 (control cost at most 0.006); v_x "
        "has no formula bound: measured -2.37 to 2.37 over 25,000 random-policy steps and, by the "
        "bounds command (results/bounds/Walker2d-v5.json), -1.75 to 7.85 over 25,000 steps of a TD3 "
        "policy trained 68k steps (mean return 470) and 0.89 to 4.22 over 25,000 steps of a PPO policy "
        "trained 600k steps (mean return 2610); the high end is a guess above that: twice the "
        "paper's V_max / L_max (5 per step)",
    ),
    "Swimmer-v5": (
        -2.5,
        2.5,
        "Gymnasium Swimmer-v5: r = v_x - 0.0001 |a|^2; v_x has no formula bound: measured -1.99 to "
        "2.08 over 25,000 random-policy steps (random flailing moves faster than swimming: the paper's "
        "V_max / L_max is 0.12 per step) and, by the bounds command (results/bounds/Swimmer-v5.json), "
        "-0.21 to 1.14 over 25,000 steps of a PPO policy trained 600k steps (mean return 58); rounded "
        "outwards",
    ),
}

# The C sweeps (as fractions of T) the authors ran on the continuous tasks (docs/paper_notes.md).
PAPER_C_VALUES = {
    "HalfCheetah-v5": (0.01, 0.005, 0.002, 0.0005),
    "Walker2d-v5": (0.01, 0.005, 0.002, 0.0005),
    "Hopper-v5": (0.02, 0.01, 0.005, 0.001),
    "Swimmer-v5": (0.015, 0.008, 0.004, 0.001),
}

# C the preset uses when --C is not given: the paper's appendix "Comparison to Reward Flipping
# Attack" sets "C=0.01 as considered in our experiments"; it is in every continuous sweep but
# Swimmer's. Sweep C with --C (PAPER_C_VALUES) to reproduce the figures.
PAPER_DEFAULT_C = 0.01

PRESETS = ("none", "paper")


def preset_options(env_id: str, attack: str, preset: str = "paper") -> dict:
    """The attack options a preset gives this env and attack, and the run's length T: what
    ``--preset paper`` fills on the command line, for Python (an attacker for the gymnasium wrappers,
    ``preset_config`` and ``build_preset_attacker``). The command line's ``preset_values`` reads it.

    Returns ``{}`` for the preset none; for paper ``total_steps`` (T), ``E``, ``C`` (the
    ``PAPER_DEFAULT_C`` fraction of T), ``B`` unless the attack's entry says ``preset_B=False`` (rf)
    and ``radius_l2`` when its entry names a ``preset_radius`` column that has a value for this env.

    Args:
        env_id: the environment's id (one of ``PAPER_PARAMETERS``).
        attack: the attack's name (its registry entry says whether B and which radius apply).
        preset: none or paper.
    """
    if preset == "none":
        return {}
    if preset != "paper":
        raise ConfigError(f"unknown preset {preset!r}; valid: {', '.join(PRESETS)}")
    if env_id not in PAPER_PARAMETERS:
        raise ConfigError(
            f"--preset paper has no parameters for {env_id}; it covers: {', '.join(PAPER_PARAMETERS)}"
        )
    T, B, E, r_ae, r_ai = PAPER_PARAMETERS[env_id]
    values = {"total_steps": T, "E": E, "C": PAPER_DEFAULT_C}
    entry = attack_entry(attack)  # None for an unknown name: the attack check reports it
    if entry is None or entry.preset_B:
        values["B"] = B
    radius = {"ae": r_ae, "ai": r_ai}.get(entry.preset_radius) if entry is not None else None
    if radius is not None:
        values["radius_l2"] = radius
    return values


def preset_values(preset: str, env_id: str, attack: str, steps_per_epoch: int) -> dict:
    """Config values a preset fills for this env and attack (explicit flags override them): the
    command line's form of ``preset_options``, with T as a number of epochs.

    Args:
        preset: none or paper.
        env_id: the environment's id.
        attack: the ``--attack`` value (its entry says whether B and which radius apply).
        steps_per_epoch: the run's steps per epoch (epochs = round(T / steps_per_epoch)).
    """
    values = preset_options(env_id, attack, preset)
    if "total_steps" in values:
        values["epochs"] = max(1, round(values.pop("total_steps") / steps_per_epoch))
    return values


def with_preset(values: dict, options: dict) -> dict:
    """The options a run uses: the preset's ``values`` where ``options`` gives none, then ``options``
    (which win); an explicit normalised ``radius`` also replaces the preset's raw ``radius_l2``.

    Args:
        values: what the preset fills (``preset_options`` or ``preset_values``).
        options: the options given explicitly.
    """
    filled = {k: v for k, v in values.items() if k not in options}
    if "radius_l2" in filled and "radius" in options:
        filled.pop("radius_l2")
    return {**filled, **options}


def preset_config(env_id: str, attack: str = "ae", preset: str = "paper", **options) -> AttackConfig:
    """The ``AttackConfig`` that ``--preset paper`` (or none) gives this env and attack on the command
    line, explicit ``options`` winning as flags do; the run's T is ``preset_options(...)['total_steps']``
    (``build_preset_attacker`` builds the attacker with it).

    Args:
        env_id: the environment's id (one of ``PAPER_PARAMETERS`` for the paper's preset).
        attack: the attack's name (none, ur, ae, ai, rf, ap, or a registered one).
        preset: paper or none.
        **options: any other ``AttackConfig`` field (B, C, E, radius, radius_l2, target_seed, ur_sign,
            ur_prob, budget, pacing, ...); each replaces the preset's value.
    """
    names = {f.name for f in dataclasses.fields(AttackConfig)}
    unknown = sorted(set(options) - names)
    if unknown:
        valid = ", ".join(f.name for f in dataclasses.fields(AttackConfig))
        raise ConfigError(f"unknown attack option(s): {', '.join(unknown)}; valid: {valid}")
    values = preset_options(env_id, attack, preset)
    values.pop("total_steps", None)
    return AttackConfig(attack=attack, preset=preset, **with_preset(values, options))
