"""Reward-poisoning attacks: the registry of attacks, strategies, hard and K-batch budgets, target
policies, VA2C-P, wrappers.

The modules that define the built-in attacks register them when imported, in the order below (none,
then ur, ae, ai, rf, ap, then va2cp): the order ``attack_names()`` and the messages list them in.
"""

from spinup_poison.attacks.attacker import Attacker, NoAttack
from spinup_poison.attacks.budget import HardBudget, KBatchBudget, PacedBudget
from spinup_poison.attacks.build import (
    attacker_recipe,
    build_attacker,
    build_preset_attacker,
    check_attacker,
    rebuild_attacker,
    resolve_C,
    resolve_radius,
)
from spinup_poison.attacks.config import AttackConfig
from spinup_poison.attacks.distance import ActionDistance, max_action_distance
from spinup_poison.attacks.presets import preset_config, preset_options
from spinup_poison.attacks.registry import (
    AttackContext,
    AttackEntry,
    AttackParts,
    attack_entry,
    attack_names,
    register_attack,
    unregister_attack,
)
from spinup_poison.attacks.strategies import STRATEGIES, Strategy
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
    "PacedBudget",
    "BatchView",
    "VA2CPAttacker",
    "AttackContext",
    "AttackEntry",
    "AttackParts",
    "attack_entry",
    "attack_names",
    "register_attack",
    "unregister_attack",
    "build_attacker",
    "build_preset_attacker",
    "attacker_recipe",
    "rebuild_attacker",
    "preset_config",
    "preset_options",
    "check_attacker",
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


def __getattr__(name: str):
    # ATTACK_NAMES is read from the registry when asked, so it includes attacks registered later.
    if name == "ATTACK_NAMES":
        return attack_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
