"""Turn a defence configuration into a ``RewardFilter``, validating it with one-line messages.

Generic over the defences: the config is checked against the defence's registry entry
(``defences.registry``: what it is, its own ``check``), then the entry's ``build`` is called. No
defence is named here.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

from gymnasium import spaces

from spinup_poison.defences.base import DefenceStats, RewardFilter
from spinup_poison.defences.config import DefenceConfig
from spinup_poison.defences.registry import DefenceContext, DefenceParts, defence_entry, unknown_defence
from spinup_poison.utils.config import ConfigError, check_ranges


def check_defence_values(cfg, context: DefenceContext) -> None:
    """Validate the defence's name and options for this run without building anything (one
    ConfigError line on failure).

    Args:
        cfg: a config with the ``DefenceConfig`` fields.
        context: the run (``DefenceContext``).
    """
    entry = defence_entry(cfg.defence)
    if entry is None:
        raise ConfigError(unknown_defence(cfg.defence))
    check_ranges(cfg)
    active = entry.filters_rewards or entry.trims_td
    if active and context.impl == "sb3":
        raise ConfigError(
            f"--defence {cfg.defence} with --impl sb3: SB3's loops store what the RewardPoisoning wrapper "
            f"returns, with no seam for a defence (and no way to drop a transition); use --impl ours"
        )
    if entry.filters_rewards and context.on_policy and not context.on_batches:
        raise ConfigError(
            f"--defence {cfg.defence}: the on-policy loop does not apply reward defences to its batches "
            f"yet; use an off-policy learner"
        )
    if entry.check is not None:
        entry.check(cfg, context)


def build_defence(cfg, observation_space: spaces.Space, action_space: spaces.Space, context: DefenceContext):
    """The run's reward filter (one per training env): the config checked, then the entry built.

    Args:
        cfg: a config with the ``DefenceConfig`` fields.
        observation_space, action_space: the defended environment's spaces.
        context: the run (``DefenceContext``).
    """
    check_defence_values(cfg, context)
    entry = defence_entry(cfg.defence)
    built = entry.build(cfg, DefenceParts(observation_space, action_space, context))
    if not isinstance(built, RewardFilter):
        raise TypeError(
            f"defence {entry.name!r}: its build returned {type(built).__name__}, not a RewardFilter"
        )
    return built


def defence_stats(cfg) -> Optional[DefenceStats]:
    """The statistics the loop keeps of the run's defence, or None for a defence that does nothing
    (``none``: no columns, no summary keys).

    Args:
        cfg: a checked config with the ``DefenceConfig`` fields.
    """
    entry = defence_entry(cfg.defence)
    if entry is None or not (entry.filters_rewards or entry.trims_td):
        return None
    return DefenceStats(filters_rewards=entry.filters_rewards, trims_td=entry.trims_td)


def filters_rewards(cfg) -> bool:
    """Whether the run's defence changes rewards (its filter is called at every step or batch).

    Args:
        cfg: a checked config with the ``DefenceConfig`` fields.
    """
    entry = defence_entry(cfg.defence)
    return entry is not None and entry.filters_rewards


def ignored_options(defence: str) -> tuple[str, ...]:
    """The defence options (``DefenceConfig``'s, ``--defence`` aside) that defence ``defence`` does
    not read: a run's results do not depend on them. Empty for a defence that does not declare
    what it reads (its entry's ``options``) and for an unknown one (``check_defence_values`` names it).

    Args:
        defence: a ``--defence`` value.
    """
    entry = defence_entry(defence)
    if entry is None or entry.options is None:
        return ()
    names = [f.name for f in dataclasses.fields(DefenceConfig) if f.name != "defence"]
    return tuple(n for n in names if n not in entry.options)


def td_trim_q(cfg) -> float:
    """The fraction of absolute TD errors the learner's critic loss leaves out of each minibatch: the
    defence's ``--trim_q`` when it trims TD errors, else 0 (the learners' default loss, unchanged).

    Args:
        cfg: a config with the ``DefenceConfig`` fields (a config without them trims nothing).
    """
    entry = defence_entry(getattr(cfg, "defence", "none"))
    return float(cfg.trim_q) if entry is not None and entry.trims_td else 0.0
