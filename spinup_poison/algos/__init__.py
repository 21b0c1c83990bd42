"""The learners, by name: their config classes, training functions and saved-policy loader.

``train(name, **options)`` is the one entry point the CLI, the grid and users share. Each learner
module provides a config dataclass, ``make_agent(cfg, observation_space, action_space, seed)``
and the loop of its family (``offpolicy.train_offpolicy`` or ``onpolicy.train_onpolicy``).
"""
from __future__ import annotations

import dataclasses
import importlib
import os
from dataclasses import dataclass

import numpy as np
import torch

from spinup_poison.utils.config import ConfigError, from_dict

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
    out = []
    for name, (mod, _, _) in ALGOS.items():
        if importlib.util.find_spec(mod) is not None:
            out.append(name)
    return out


def algo_module(name: str):
    if name not in ALGOS or name not in available_algos():
        raise ConfigError(f"unknown algorithm {name!r}; valid: {', '.join(available_algos())}")
    return importlib.import_module(ALGOS[name][0])


def config_class(name: str):
    return getattr(algo_module(name), ALGOS[name][1])


def make_config(name: str, **options):
    """The learner's config: defaults, then the preset's values, then ``options`` (which win)."""
    from spinup_poison.attacks.presets import preset_values

    cls = config_class(name)
    fixed = ALGOS[name][2]
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise ConfigError(f"unknown option(s) for {name}: {', '.join(unknown)}")
    base = cls(**{**options, **fixed})
    try:
        filled = preset_values(base.preset, base.env, base.attack, base.steps_per_epoch)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    filled = {k: v for k, v in filled.items() if k not in options}
    if "radius_l2" in filled and "radius" in options:
        filled.pop("radius_l2")  # an explicit normalised radius overrides the preset's raw one
    return dataclasses.replace(base, **filled)


def train(name: str, attacker=None, **options) -> dict:
    """Train learner ``name`` with ``options`` (see the learner's docstring); returns its summary.

    Args:
        name: duel, double, ddpg, td3, sac or ppo.
        attacker: an optional ``Attacker`` object to use instead of the configured attack.
        **options: any field of the learner's config class.
    """
    cfg = make_config(name, **options)
    return train_config(cfg, attacker=attacker)


def train_config(cfg, attacker=None) -> dict:
    mod = algo_module(cfg.algo)
    return mod.train(cfg, attacker=attacker)


@dataclass
class LoadedPolicy:
    """A saved deterministic policy: ``act(obs)`` and ``act_batch(obs)`` on numpy observations."""

    agent: object
    observation_space: object
    action_space: object
    epoch: int
    test_return: float
    config: dict

    def act(self, obs):
        return self.agent.act(np.asarray(obs, dtype=np.float32))

    def act_batch(self, obs):
        return self.agent.act_batch(np.asarray(obs, dtype=np.float32))


def checkpoint_path(run_dir: str, checkpoint: str = "best") -> str:
    checkpoint = str(checkpoint)
    if checkpoint in ("best", "final"):
        path = os.path.join(run_dir, f"model_{checkpoint}.pt")
    elif checkpoint.isdigit():
        path = os.path.join(run_dir, "checkpoints", f"model_epoch{int(checkpoint)}.pt")
    elif os.path.isfile(checkpoint):
        path = checkpoint
    else:
        raise ConfigError(f"checkpoint {checkpoint!r}: give best, final, an epoch number or a .pt file")
    if not os.path.isfile(path):
        raise ConfigError(f"no saved model at {path} (valid: best, final, or an epoch listed in "
                          f"{os.path.join(run_dir, 'checkpoints')})")
    return path


def load_policy(run_dir: str, checkpoint: str = "best") -> LoadedPolicy:
    """Rebuild the deterministic policy of a finished (or running) run from its config and a checkpoint."""
    from spinup_poison.algos.common import make_env
    from spinup_poison.utils.files import read_json

    cfg_path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(cfg_path):
        raise ConfigError(f"{run_dir} is not a run directory (no config.json)")
    try:
        values = read_json(cfg_path)
    except (OSError, ValueError) as e:
        raise ConfigError(f"cannot read {cfg_path}: {e}") from None
    values.pop("n_ranks", None)
    name = values.get("algo")
    cfg = from_dict(config_class(name), values)
    path = checkpoint_path(run_dir, checkpoint)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a truncated or foreign file
        # torch's own message spans many lines; the CLI promises one.
        raise ConfigError(f"cannot read the saved model {path}: {type(e).__name__} (not a model saved by "
                          f"spinup_poison, or a damaged file)") from None
    env = make_env(cfg.env)
    agent = algo_module(name).make_agent(cfg, env.observation_space, env.action_space, 0)
    agent.load_policy_state(payload["policy"])
    env.close()
    return LoadedPolicy(agent, env.observation_space, env.action_space, int(payload["epoch"]),
                        float(payload["test_return"]), values)
