"""``--defence none``: no defence (the default); the learner stores what the attacker left."""

from __future__ import annotations

from spinup_poison.defences.base import RewardFilter
from spinup_poison.defences.registry import DefenceEntry, register_defence

register_defence(
    DefenceEntry(
        name="none",
        summary="no defence: the learner stores the rewards the attacker left",
        build=lambda cfg, parts: RewardFilter(),
        filters_rewards=False,
        options=(),
    )
)
