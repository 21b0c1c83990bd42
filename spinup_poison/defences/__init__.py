"""Reward defences: the registry of defences, their options, the filter seam and its statistics.

A defence sees each training transition after the attacker, ``(s, a, r_seen, s', terminated)``,
never the true reward, and returns the reward the learner stores (or drops the transition, where
the learner allows it): ``RewardFilter.filter``, called by the step recorder right after the
attacker hook. A learner-side defence (``trimmed_td``) changes the learners' critic losses
instead. The modules that define the built-in defences register them when imported, in the order
below (none, clip, reward_model, trimmed_td): the order ``defence_names()`` and the messages list
them in. docs/defences.md.
"""

# The built-in defences register themselves when imported: none first, then the others.
from spinup_poison.defences import none  # noqa: F401

# isort: split
from spinup_poison.defences import clip, reward_model, trimmed_td  # noqa: F401

# isort: split
from spinup_poison.defences.base import DefenceStats, RewardFilter
from spinup_poison.defences.build import (
    build_defence,
    check_defence_values,
    defence_stats,
    filters_rewards,
    ignored_options,
    td_trim_q,
)
from spinup_poison.defences.clip import ClipFilter
from spinup_poison.defences.config import DefenceConfig
from spinup_poison.defences.registry import (
    DefenceContext,
    DefenceEntry,
    DefenceParts,
    defence_entries,
    defence_entry,
    defence_names,
    describe_defences,
    register_defence,
    unregister_defence,
)
from spinup_poison.defences.reward_model import RewardModelFilter

__all__ = [
    "ClipFilter",
    "DefenceConfig",
    "DefenceContext",
    "DefenceEntry",
    "DefenceParts",
    "DefenceStats",
    "RewardFilter",
    "RewardModelFilter",
    "build_defence",
    "check_defence_values",
    "defence_entries",
    "defence_entry",
    "defence_names",
    "defence_stats",
    "describe_defences",
    "filters_rewards",
    "ignored_options",
    "register_defence",
    "td_trim_q",
    "unregister_defence",
]
