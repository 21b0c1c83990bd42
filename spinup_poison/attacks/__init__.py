"""Reward-poisoning attacks: strategies, hard and K-batch budgets, target policies, VA2C-P, wrappers."""

from spinup_poison.attacks.attacker import Attacker, NoAttack
from spinup_poison.attacks.budget import HardBudget, KBatchBudget
from spinup_poison.attacks.build import AttackContext, build_attacker, resolve_C, resolve_radius
from spinup_poison.attacks.config import AttackConfig
from spinup_poison.attacks.distance import ActionDistance, max_action_distance
from spinup_poison.attacks.strategies import ATTACK_NAMES, STRATEGIES, Strategy
from spinup_poison.attacks.targets import (
    RandomTargetPolicy,
    SavedTargetPolicy,
    TargetPolicy,
)
from spinup_poison.attacks.va2cp import BatchView, VA2CPAttacker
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
    "KBatchBudget",
    "BatchView",
    "VA2CPAttacker",
    "AttackContext",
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
