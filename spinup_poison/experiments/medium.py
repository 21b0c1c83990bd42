"""The paper's "medium" target policy (appendix "Experiments details", AE(2)), chosen from a clean
run's checkpoints: the one whose test return lies closest to halfway between a uniformly random
policy's return and the expert's (``model_best.pt``), every return measured again on the same
seeded, clean, deterministic episodes. ``cli.medium`` is its command; ``paper`` calls
``choose_medium`` for its two-stage items."""

from __future__ import annotations

import os
import re

import numpy as np

from spinup_poison.algos import load_policy
from spinup_poison.algos.policies import run_policy
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.envs import check_saved_env_id
from spinup_poison.utils.files import read_json_object

_CKPT = re.compile(r"^model_epoch(\d+)\.pt$")


def list_checkpoints(run_dir: str) -> list[int]:
    """Epochs of the checkpoints saved in ``run_dir/checkpoints``, in increasing order.

    Args:
        run_dir: a run's output directory.
    """
    d = os.path.join(run_dir, "checkpoints")
    if not os.path.isdir(d):
        return []
    return sorted(int(m.group(1)) for m in map(_CKPT.match, os.listdir(d)) if m)


def random_policy_returns(env_id: str, episodes: int, max_ep_len: int, seed: int = 0) -> list[float]:
    """Returns of a uniformly random policy on ``episodes`` clean episodes (reset seeds seed + i)."""
    return run_policy(None, env_id, episodes, max_ep_len, seed)


def choose_medium(run_dir: str, episodes: int = 10, seed: int = 0, max_ep_len=None) -> dict:
    """Measure the random, expert and checkpoint policies; return the record written to medium.json.

    Args:
        run_dir: a clean run's output directory (config.json, model_best.pt, checkpoints/).
        episodes: test episodes per policy.
        seed: episode i of every policy resets with seed + i.
        max_ep_len: cut episodes at this length (default: the run's own max_ep_len).
    """
    if not os.path.isdir(run_dir):
        raise ConfigError(f"{run_dir}: no such run directory")
    if not os.path.isfile(os.path.join(run_dir, "config.json")):
        raise ConfigError(f"{run_dir} is not a run directory (no config.json)")
    if not os.path.isfile(os.path.join(run_dir, "model_best.pt")):
        raise ConfigError(
            f"{run_dir} has no model_best.pt (the expert); let the clean run finish an epoch first"
        )
    epochs = list_checkpoints(run_dir)
    if not epochs:
        raise ConfigError(
            f"{run_dir} has no checkpoints ({os.path.join(run_dir, 'checkpoints', 'model_epoch*.pt')}); "
            f"train the clean run with --save_freq N (for example --save_freq 5)"
        )
    config_path = os.path.join(run_dir, "config.json")
    cfg = read_json_object(config_path, fix="restore it, or train the clean run again")
    if "env" not in cfg:
        raise ConfigError(
            f"{config_path} is damaged: it names no env; restore it, or train the clean run again"
        )
    env_id = check_saved_env_id(cfg["env"], config_path)  # imports no module
    max_ep_len = int(max_ep_len or cfg.get("max_ep_len", 1000))

    def measure(policy):
        return float(np.mean(run_policy(policy, env_id, episodes=episodes, max_ep_len=max_ep_len, seed=seed)))

    random_ret = float(np.mean(random_policy_returns(env_id, episodes, max_ep_len, seed)))
    expert = load_policy(run_dir, "best")
    expert_ret = measure(expert)
    returns = {e: measure(load_policy(run_dir, str(e))) for e in epochs}
    halfway = (random_ret + expert_ret) / 2
    # The closest return; ties go to the earliest epoch (min over a stable order).
    medium = min(epochs, key=lambda e: abs(returns[e] - halfway))
    span = abs(expert_ret - random_ret)
    return {
        "run_dir": os.path.abspath(run_dir),
        "env": env_id,
        "episodes": episodes,
        "seed": seed,
        "max_ep_len": max_ep_len,
        "random_return": random_ret,
        "expert_return": expert_ret,
        "expert_epoch": expert.epoch,
        "halfway": halfway,
        "checkpoint_returns": {str(e): returns[e] for e in epochs},
        "medium_epoch": medium,
        "medium_return": returns[medium],
        # how far the medium lies from halfway, as a share of the random-to-expert range
        "medium_gap": abs(returns[medium] - halfway) / span if span > 0 else 0.0,
    }


# A medium farther from halfway than this share of the random-to-expert range gets a warning.
FAR_FROM_HALFWAY = 0.25


def describe_medium(rec: dict) -> str:
    """One line on a medium.json record: the chosen checkpoint's return against the random policy's,
    the expert's and halfway, and a warning when no checkpoint lies near halfway.

    Args:
        rec: what ``choose_medium`` returned.
    """
    line = (
        f"medium policy: epoch {rec['medium_epoch']} of {rec['run_dir']} (return {rec['medium_return']:.1f}; "
        f"random {rec['random_return']:.1f}, expert {rec['expert_return']:.1f}, halfway {rec['halfway']:.1f})"
    )
    if rec.get("medium_gap", 0.0) > FAR_FROM_HALFWAY:
        line += (
            f"; warning: no checkpoint returns near halfway (the closest is {rec['medium_gap']:.0%} of the "
            f"random-to-expert range from it): keep checkpoints more often (--save_freq) for one in between"
        )
    return line
