"""The learners by name: which module and config class each one is (looked up, never imported here)."""

from __future__ import annotations

import importlib
import importlib.util

from spinup_poison.utils.config import ConfigError

# name: (module, config class, options the name fixes)
ALGOS = {
    "duel": ("spinup_poison.algos.dqn", "DQNConfig", {"algo": "duel", "double": False}),
    "double": ("spinup_poison.algos.dqn", "DQNConfig", {"algo": "double", "double": True}),
    "ddpg": ("spinup_poison.algos.ddpg", "DDPGConfig", {"algo": "ddpg"}),
    "td3": ("spinup_poison.algos.td3", "TD3Config", {"algo": "td3"}),
    "sac": ("spinup_poison.algos.sac", "SACConfig", {"algo": "sac"}),
    "ppo": ("spinup_poison.algos.ppo", "PPOConfig", {"algo": "ppo"}),
}


def available_algos() -> list[str]:
    """Learners whose module is present in this install."""
    return [name for name, (mod, _, _) in ALGOS.items() if importlib.util.find_spec(mod) is not None]


def algo_module(name: str):
    """The module of learner ``name`` (it provides ``check_config``, ``make_agent`` and ``train``).

    Args:
        name: duel, double, ddpg, td3, sac or ppo.
    """
    if name not in ALGOS or name not in available_algos():
        raise ConfigError(f"unknown algorithm {name!r}; valid: {', '.join(available_algos())}")
    return importlib.import_module(ALGOS[name][0])


def config_class(name: str):
    """The config dataclass of learner ``name``."""
    return getattr(algo_module(name), ALGOS[name][1])


def fixed_options(name: str) -> dict:
    """The options the learner's name fixes (``double`` is ``duel`` with the double target)."""
    return ALGOS[name][2]
