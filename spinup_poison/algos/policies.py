"""Saved policies: loading a run's deterministic policy, and handing it to the attacker as pi_dagger."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
import torch

from spinup_poison.algos.names import ALGOS, algo_module, config_class
from spinup_poison.attacks.registry import attack_entry
from spinup_poison.utils.config import ConfigError, from_dict
from spinup_poison.utils.envs import check_saved_env_id, env_spaces, make_env, record_video
from spinup_poison.utils.evaluate import run_episodes
from spinup_poison.utils.files import read_json, read_torch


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
    Both are untrusted input: the model is read as tensors only, the saved env id is checked as
    ``--env`` is, and the config's network must be the saved one's before it is built. Every failure
    is one ConfigError line naming the file.

    Args:
        run_dir: the run's output directory (config.json and the saved models).
        checkpoint: best, final, an epoch number of a checkpoint, or a .pt file.
    """
    cfg, values, path, payload = read_saved_policy(run_dir, checkpoint)
    name, cfg_path, policy = values["algo"], os.path.join(run_dir, "config.json"), payload["policy"]
    env = make_env(cfg.env)
    try:
        agent = algo_module(name).make_agent(cfg, env.observation_space, env.action_space, [0])
        agent.load_policy_state(policy)
    except Exception as e:  # a tensor of another shape, a missing one, a config it cannot build
        first = str(e).splitlines()[0] if str(e) else ""
        raise ConfigError(
            f"{path} does not fit the {name} policy that {cfg_path} describes ({type(e).__name__}: "
            f"{first[:200]})"
        ) from None
    finally:
        env.close()
    return LoadedPolicy(
        agent,
        env.observation_space,
        env.action_space,
        int(payload["epoch"]),
        float(payload["test_return"]),
        values,
    )


def read_saved_policy(run_dir: str, checkpoint: str = "best") -> tuple:
    """What ``load_policy`` reads of a saved run before it builds the network: (the run's config,
    its config.json's values, the model file's path, the model file's contents), every file checked
    (the env id, the model's parts, its hidden layers against the config); one ConfigError line
    naming the file on failure.

    Args:
        run_dir: the run's output directory.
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
    try:
        cfg = from_dict(config_class(name), values, strict=False)  # n_ranks, pack, and retired options
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{cfg_path} is not a {name} run's config: {e}") from None
    check_saved_env_id(cfg.env, cfg_path)
    path = checkpoint_path(run_dir, checkpoint)
    try:
        payload = read_torch(path)
    except Exception as e:  # a truncated or foreign file, or one that pickles objects
        # torch's own message spans many lines; the CLI promises one.
        raise ConfigError(
            f"cannot read the saved model {path}: {type(e).__name__} (not a model saved by "
            f"spinup_poison, or a damaged file)"
        ) from None
    policy = payload.get("policy") if isinstance(payload, dict) else None
    numbers = isinstance(payload, dict) and all(
        isinstance(payload.get(k), (int, float)) for k in ("epoch", "test_return")
    )
    if not (isinstance(policy, dict) and numbers):
        raise ConfigError(
            f"{path} is not a model saved by spinup_poison (it needs a policy, an epoch and a test return)"
        )
    check_network_sizes(cfg, policy, cfg_path, path)
    return cfg, values, path, payload


def check_network_sizes(cfg, policy: dict, cfg_path: str, path: str) -> None:
    """A ConfigError unless the config's ``hidden_sizes`` are the widths of the saved network's
    hidden layers: checked before the network is built, so that a config that does not belong to
    the model (or asks for a network of many GB) is refused in one line, not allocated. Every
    learner's saved policy lists its hidden layers' weights first, in order (the output layers
    follow), so the first weights are (width, inputs) of each: the widths must be the config's, and
    each layer's inputs the previous one's width.

    Args:
        cfg: the run's config (from ``cfg_path``).
        policy: the model file's policy state (one state dict per network).
        cfg_path: the config's file, for the message.
        path: the model's file, for the message.
    """
    hidden = cfg.hidden_sizes
    if not (isinstance(hidden, tuple) and all(type(h) is int and h >= 1 for h in hidden)):
        raise ConfigError(f"{cfg_path}: its hidden_sizes {hidden!r} are not a list of positive integers")
    weights = [
        v
        for state in policy.values()
        if isinstance(state, dict)
        for k, v in state.items()
        if str(k).endswith("weight") and isinstance(v, torch.Tensor) and v.dim() == 2
    ]
    shapes = [tuple(int(n) for n in w.shape) for w in weights[: len(hidden)]]
    # (width, inputs) of each hidden layer: the saved tensors hold as many numbers as those built
    want = list(zip(hidden, (shapes[0][1] if shapes else 0, *hidden[:-1])))
    if len(weights) <= len(hidden) or shapes != want:
        first = ", ".join(f"{o}x{i}" for o, i in shapes) or "none"
        raise ConfigError(
            f"{cfg_path} asks for hidden layers {list(hidden)}, which the network in {path} does not "
            f"have (its first weights: {first}): the config and the model do not belong together"
        )


def load_target(cfg) -> Optional[LoadedPolicy]:
    """The saved pi_dagger that ``cfg.target_policy`` names, loaded; None for a random one or an
    attack that needs none. Every failure is one ConfigError line.

    Args:
        cfg: a run config (its attack, target_policy and target_checkpoint).
    """
    return _saved_target(cfg, load_policy)


def target_spaces(cfg) -> Optional[tuple]:
    """The (observation, action) spaces of the saved pi_dagger that ``cfg.target_policy`` names,
    its files checked as ``load_target`` checks them but its network not built (a config's check,
    ``registry.check_config``); None for a random one or an attack that needs none.

    Args:
        cfg: a run config (its attack, target_policy and target_checkpoint).
    """
    return _saved_target(cfg, saved_spaces)


def saved_spaces(run_dir: str, checkpoint: str = "best") -> tuple:
    """The (observation, action) spaces of a saved run's env, its files checked (``read_saved_policy``).

    Args:
        run_dir: the run's output directory.
        checkpoint: best, final, an epoch number of a checkpoint, or a .pt file.
    """
    return env_spaces(read_saved_policy(run_dir, checkpoint)[0].env)


def _saved_target(cfg, read: Callable):
    """``read(run_dir, checkpoint)`` of the saved pi_dagger that ``cfg`` names (None when it names
    none), every failure one ConfigError line.

    Args:
        cfg: a run config.
        read: what to read of the saved run (``load_policy``, or its spaces).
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
        return read(run_dir, checkpoint)
    except ConfigError:
        raise
    except (KeyError, RuntimeError, TypeError, ValueError, AttributeError) as e:
        # A readable file that is not one of our saved policies (or of another architecture).
        raise ConfigError(
            f"cannot use the saved model {checkpoint!r} of {run_dir} as a target policy: "
            f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
        ) from None


def run_policy(
    policy,
    env_id: str,
    episodes: int = 10,
    max_ep_len: int = 1000,
    seed: int = 0,
    render_mode: Optional[str] = None,
    video_dir: Optional[str] = None,
    video_prefix: str = "video",
) -> list[float]:
    """Returns of ``episodes`` clean episodes; rendering or recording them changes none of them.

    Args:
        policy: a ``LoadedPolicy`` (deterministic), or None for a uniformly random policy.
        env_id: the Gymnasium id.
        episodes: how many episodes; episode i resets with ``seed + i``.
        max_ep_len: cut each episode at this length.
        seed: seed of the resets (and of the random policy's actions).
        render_mode: None, ``"human"`` (a window) or ``"rgb_array"`` (``utils.envs.make_env``).
        video_dir: write one video per episode here, ``<video_prefix>-episode-<i>.mp4``
            (``utils.envs.record_video``; renders ``"rgb_array"``, so ``render_mode`` must be None).
        video_prefix: the start of the videos' names.
    """
    if video_dir is not None and render_mode not in (None, "rgb_array"):
        raise ConfigError(f"a video is recorded from rgb_array frames, not render mode {render_mode!r}")
    env = make_env(env_id, render_mode="rgb_array" if video_dir is not None else render_mode)
    try:
        if video_dir is not None:
            env = record_video(env, video_dir, video_prefix)
        env.action_space.seed(seed)
        return run_episodes(env, None if policy is None else policy.act, episodes, max_ep_len, seed)[0]
    finally:
        env.close()
