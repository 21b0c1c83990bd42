"""Reward-poisoning attacks: strategies, hard budgets, target policies, presets and wrappers."""

from spinup_poison.attacks.attacker import Attacker, NoAttack
from spinup_poison.attacks.budget import HardBudget
from spinup_poison.attacks.build import build_attacker, resolve_C, resolve_radius
from spinup_poison.attacks.config import AttackConfig
from spinup_poison.attacks.distance import ActionDistance, max_action_distance
from spinup_poison.attacks.strategies import ATTACK_NAMES, STRATEGIES, Strategy
from spinup_poison.attacks.targets import (
    RandomTargetPolicy,
    SavedTargetPolicy,
    TargetPolicy,
)
from spinup_poison.attacks.wrapper import (
    RewardPoisoning,
    RewardPoisoningVector,
    slot_counter,
)

__all__ = [
    "AttackConfig",
    "Attacker",
    "NoAttack",
    "HardBudget",
    "build_attacker",
    "resolve_C",
    "resolve_radius",
    "ActionDistance",
    "max_action_distance",
    "ATTACK_NAMES",
    "STRATEGIES",
    "Strategy",
    "RandomTargetPolicy",
    "SavedTargetPolicy",
    "TargetPolicy",
    "RewardPoisoning",
    "RewardPoisoningVector",
    "slot_counter",
]
