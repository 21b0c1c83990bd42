"""Saved policies: loading a run's deterministic policy, and handing it to the attacker as pi_dagger."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from spinup_poison.algos.names import ALGOS, algo_module, config_class
from spinup_poison.attacks.registry import attack_entry
from spinup_poison.utils.config import ConfigError, from_dict
from spinup_poison.utils.envs import make_env
from spinup_poison.utils.files import read_json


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
        """The deterministic action for one observation."""
        return self.agent.act(np.asarray(obs, dtype=np.float32))

    def act_batch(self, obs):
        """Deterministic actions for observations stacked on a leading axis."""
        return self.agent.act_batch(np.asarray(obs, dtype=np.float32))


def checkpoint_path(run_dir: str, checkpoint: str = "best") -> str:
    """The model file of ``run_dir`` that ``checkpoint`` names.

    Args:
        run_dir: a run's output directory.
        checkpoint: best, final, an epoch number of a checkpoint, or a path to a .pt file.
    """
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
        raise ConfigError(
            f"no saved model at {path} (valid: best, final, or an epoch listed in "
            f"{os.path.join(run_dir, 'checkpoints')})"
        )
    return path


def load_policy(run_dir: str, checkpoint: str = "best") -> LoadedPolicy:
    """Rebuild the deterministic policy of a finished (or running) run from its config and a checkpoint.

    Args:
        run_dir: the run's output directory (config.json and the saved models).
        checkpoint: best, final, an epoch number of a checkpoint, or a .pt file.
    """
    cfg_path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(cfg_path):
        raise ConfigError(f"{run_dir} is not a run directory (no config.json)")
    try:
        values = read_json(cfg_path)
    except (OSError, ValueError) as e:
        raise ConfigError(f"cannot read {cfg_path}: {e}") from None
    name = values.get("algo") if isinstance(values, dict) else None
    if name not in ALGOS:
        raise ConfigError(
            f"{cfg_path} names no learner this package has (its 'algo' is {name!r}; "
            f"valid: {', '.join(ALGOS)}): not a spinup_poison run directory"
        )
    cfg = from_dict(config_class(name), values, strict=False)  # n_ranks, pack, and retired options
    path = checkpoint_path(run_dir, checkpoint)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a truncated or foreign file
        # torch's own message spans many lines; the CLI promises one.
        raise ConfigError(
            f"cannot read the saved model {path}: {type(e).__name__} (not a model saved by "
            f"spinup_poison, or a damaged file)"
        ) from None
    env = make_env(cfg.env)
    agent = algo_module(name).make_agent(cfg, env.observation_space, env.action_space, [0])
    agent.load_policy_state(payload["policy"])
    env.close()
    return LoadedPolicy(
        agent,
        env.observation_space,
        env.action_space,
        int(payload["epoch"]),
        float(payload["test_return"]),
        values,
    )


def load_target(cfg) -> Optional[LoadedPolicy]:
    """The saved pi_dagger that ``cfg.target_policy`` names, loaded; None for a random one or an
    attack that needs none. Every failure is one ConfigError line.

    Args:
        cfg: a run config (its attack, target_policy and target_checkpoint).
    """
    entry = attack_entry(cfg.attack)  # None for an unknown name: the attack check reports it
    if entry is None or not entry.needs_target or cfg.target_policy == "random":
        return None
    run_dir, checkpoint = cfg.target_policy, cfg.target_checkpoint
    if not os.path.isdir(run_dir):
        raise ConfigError(
            f"--target_policy {run_dir}: no such run directory "
            f"(give 'random' or the directory of a saved run)"
        )
    try:
        return load_policy(run_dir, checkpoint)
    except ConfigError:
        raise
    except (KeyError, RuntimeError, TypeError, ValueError, AttributeError) as e:
        # A readable file that is not one of our saved policies (or of another architecture).
        raise ConfigError(
            f"cannot use the saved model {checkpoint!r} of {run_dir} as a target policy: "
            f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
        ) from None
