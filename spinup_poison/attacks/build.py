"""Turn an attack configuration into an ``Attacker``, validating every value with a clear message."""

from __future__ import annotations

import math
import os
from typing import Optional

from gymnasium import spaces

from spinup_poison.attacks.attacker import Attacker, NoAttack
from spinup_poison.attacks.budget import HardBudget
from spinup_poison.attacks.distance import ActionDistance, max_action_distance
from spinup_poison.attacks.strategies import ATTACK_NAMES, STRATEGIES
from spinup_poison.attacks.targets import RandomTargetPolicy, SavedTargetPolicy
from spinup_poison.utils.config import ConfigError, check_ranges

BOTH_RADII = "give either --radius (normalised, in (0, 1)) or --radius_l2 (raw L2), not both"


def resolve_C(C, total_steps: int) -> Optional[int]:
    """C as a number of steps: a float is a fraction of T (cap int(C*T)), an int a count.

    Args:
        C: None (no limit), a fraction in [0, 1] (float) or a count in [0, T] (int).
        total_steps: T, the run's training steps.
    """
    if C is None:
        return None
    if isinstance(C, bool) or not isinstance(C, (int, float)) or math.isnan(C):
        raise ConfigError(f"--C must be a fraction in [0, 1] or a step count, got {C!r}")
    if isinstance(C, float):
        if not 0.0 <= C <= 1.0:
            raise ConfigError(
                f"--C {C}: a fraction of the run's steps must lie in [0, 1] "
                f"(write a count of steps as an integer)"
            )
        return int(C * total_steps)
    if C < 0:
        raise ConfigError(f"--C {C}: the number of corrupted steps must be >= 0")
    if C > total_steps:
        raise ConfigError(
            f"--C {C} is larger than the run's {total_steps} steps (epochs x steps_per_epoch); "
            f"allowed: 0 to {total_steps}, or a fraction in [0, 1]"
        )
    return int(C)


def resolve_radius(cfg, action_space: spaces.Space) -> float:
    """The normalised radius r in (0, 1), from --radius or --radius_l2 / L.

    Args:
        cfg: a config with ``radius``, ``radius_l2`` and ``attack``.
        action_space: the attacked action space (gives L).
    """
    if cfg.radius is not None and cfg.radius_l2 is not None:
        raise ConfigError(BOTH_RADII)
    if cfg.radius_l2 is not None:
        L = max_action_distance(action_space)
        r = cfg.radius_l2 / L
        if not 0.0 < r < 1.0:
            raise ConfigError(
                f"--radius_l2 {cfg.radius_l2} gives r = {r:.3f} (L = {L:.3f} for this action box); "
                f"r must lie in (0, 1), so radius_l2 in (0, {L:.3f})"
            )
        return r
    if cfg.radius is not None:
        if not 0.0 < cfg.radius < 1.0:
            raise ConfigError(
                f"--radius {cfg.radius} is outside (0, 1); it is normalised by L, the largest "
                f"distance between two actions (use --radius_l2 for the raw L2 form)"
            )
        return cfg.radius
    if isinstance(action_space, spaces.Discrete):
        return 0.5  # any r in (0, 1) gives the same discrete attack
    raise ConfigError(
        f"--attack {cfg.attack} on a continuous action space needs --radius (in (0, 1)) or "
        f"--radius_l2, or --preset paper"
    )


def check_budget_values(cfg, total_steps: int) -> None:
    """Validate B, C, E, the radii and the attack name without building anything (fast CLI checks).

    Args:
        cfg: an ``AttackConfig`` (or any config with its fields).
        total_steps: T, the run's training steps (C may not exceed it).
    """
    if cfg.attack not in ATTACK_NAMES:
        raise ConfigError(f"unknown attack {cfg.attack!r}; valid: {', '.join(ATTACK_NAMES)}")
    if cfg.B is not None and (not math.isfinite(cfg.B) or cfg.B < 0):
        raise ConfigError(f"--B {cfg.B}: the per-step budget must be a finite number >= 0")
    if cfg.E is not None and (math.isnan(cfg.E) or cfg.E < 0):
        raise ConfigError(f"--E {cfg.E}: the per-episode budget must be >= 0")
    resolve_C(cfg.C, total_steps)
    if cfg.attack in ("ur", "ae", "ai", "ap") and cfg.B is None:
        raise ConfigError(
            f"--attack {cfg.attack} needs a finite --B (the per-step |Delta|; none or inf would "
            f"mean no limit, which {cfg.attack} cannot use), or --preset paper"
        )
    if cfg.attack == "ur" and cfg.C is None and cfg.ur_prob is None:
        raise ConfigError(
            "--attack ur needs --C (its probability is C/T, the budget spread over the run) or --ur_prob"
        )
    check_ranges(cfg)
    if cfg.radius is not None and cfg.radius_l2 is not None:
        raise ConfigError(BOTH_RADII)
    if cfg.radius is not None and not 0.0 < cfg.radius < 1.0:
        resolve_radius(cfg, spaces.Discrete(2))
    if cfg.radius_l2 is not None and not (math.isfinite(cfg.radius_l2) and cfg.radius_l2 > 0):
        raise ConfigError(f"--radius_l2 {cfg.radius_l2}: a raw L2 radius must be a finite number > 0")
    if cfg.attack in ("ae", "ai", "ap") and cfg.target_policy != "random":
        if not os.path.isdir(cfg.target_policy):
            raise ConfigError(
                f"--target_policy {cfg.target_policy}: no such run directory "
                f"(give 'random' or the directory of a saved run)"
            )


def build_attacker(
    cfg,
    observation_space: spaces.Space,
    action_space: spaces.Space,
    total_steps: int,
    rank: int = 0,
    n_ranks: int = 1,
    n_slots: int = 1,
    target=None,
) -> Attacker:
    """The attacker for one learner process.

    Args:
        cfg: an ``AttackConfig`` (or any config with its fields).
        observation_space, action_space: the attacked environment's spaces.
        total_steps: T of the whole run (all ranks together).
        rank, n_ranks: this process's MPI rank and the number of ranks; each rank gets an exact
            share of C so the run's corrupted steps never exceed C.
        n_slots: environments this process steps side by side (each with its own episode budget E).
        target: the loaded pi_dagger when ``cfg.target_policy`` names a run directory (a policy
            from ``spinup_poison.algos.load_policy``, or any object with its attributes); the
            learners' side loads it, since the attacker imports no learner.
    """
    check_budget_values(cfg, total_steps)
    if cfg.attack == "none":
        return NoAttack(n_slots=n_slots)
    C_total = resolve_C(cfg.C, total_steps)
    budget = HardBudget(B=cfg.B, C=HardBudget.split(C_total, rank, n_ranks), E=cfg.E, n_slots=n_slots)
    seed = cfg.seed * 1000 + rank if hasattr(cfg, "seed") else rank
    if cfg.attack == "ur":
        if cfg.ur_prob is not None:
            prob = cfg.ur_prob
        else:
            prob = C_total / max(total_steps, 1)
        strategy = STRATEGIES["ur"](B=cfg.B, prob=prob, sign=cfg.ur_sign, seed=seed)
    elif cfg.attack == "rf":
        strategy = STRATEGIES["rf"](B=cfg.B)
    else:
        radius = resolve_radius(cfg, action_space)
        target = make_target(cfg, observation_space, action_space, target)
        strategy = STRATEGIES[cfg.attack](
            B=cfg.B, target=target, distance=ActionDistance(action_space), radius=radius
        )
    return Attacker(strategy, budget, action_space=action_space, C_total=C_total, seed=seed)


def target_seed(cfg) -> int:
    """The random pi_dagger's seed: ``cfg.target_seed``, or the learner's seed when it is None."""
    if cfg.target_seed is not None:
        return int(cfg.target_seed)
    return int(getattr(cfg, "seed", 0))


def make_target(cfg, observation_space, action_space, loaded=None):
    """pi_dagger for the given spaces: a random network, or the loaded policy ``loaded`` when
    ``cfg.target_policy`` names a run directory."""
    if cfg.target_policy == "random":
        return RandomTargetPolicy(observation_space, action_space, seed=target_seed(cfg))
    if loaded is None:
        raise ConfigError(
            f"--target_policy {cfg.target_policy}: pass the loaded policy as target= "
            f"(spinup_poison.algos.load_policy(run_dir, checkpoint)); the attacker loads no learner"
        )
    return SavedTargetPolicy(loaded, observation_space, action_space, label=cfg.target_policy)
