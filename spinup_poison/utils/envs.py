"""Environments: making them, checking ids, and the space checks every learner declares."""

from __future__ import annotations

import difflib
import functools

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from spinup_poison.utils.config import ConfigError


def make_env(env_id: str) -> gym.Env:
    """A Gymnasium env; its own TimeLimit gives ``truncated``, never ``terminated``.

    Args:
        env_id: a registered Gymnasium id (checked: ``check_env_id``).
    """
    # Never an unregistered id: gymnasium imports the module that "module:Env-v0" names, and an id
    # can come from a file in a run directory.
    check_env_id(env_id)
    return gym.make(env_id)


def check_env_id(env_id: str) -> None:
    """A ConfigError naming the closest registered ids unless ``env_id`` is registered.

    Args:
        env_id: the id to check.
    """
    if isinstance(env_id, str) and env_id in gym.registry:
        return
    if not isinstance(env_id, str):
        raise ConfigError(f"env id {env_id!r} is not a string")
    close = difflib.get_close_matches(env_id, list(gym.registry.keys()), n=4, cutoff=0.5)
    hint = f"; closest valid ids: {', '.join(close)}" if close else ""
    raise ConfigError(f"unknown env id {env_id!r}{hint}")


def check_saved_env_id(env_id, path: str) -> str:
    """``env_id`` as read from the file ``path`` (a run's config.json), checked as ``--env`` is
    (``check_env_id``), so that a saved id imports no module; returns it. One ConfigError line naming
    the file.

    Args:
        env_id: the saved value.
        path: the file it was read from.
    """
    try:
        check_env_id(env_id)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    return env_id


@functools.lru_cache(maxsize=None)
def env_spaces(env_id: str) -> tuple[spaces.Space, spaces.Space]:
    """(observation_space, action_space) of an env, made and closed again (once per id and process).

    Args:
        env_id: a registered Gymnasium id.
    """
    env = make_env(env_id)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def require_flat_box_observations(who: str, env_id: str, observation_space: spaces.Space) -> None:
    """A ConfigError unless observations are a Box (flattened to a vector by every learner).

    Args:
        who: the learner's name, for the message.
        env_id: the env's id, for the message.
        observation_space: the env's observation space.
    """
    if not isinstance(observation_space, spaces.Box):
        raise ConfigError(f"{who} needs a Box observation space; {env_id} has {observation_space}")


def require_discrete_actions(who: str, env_id: str, action_space: spaces.Space) -> None:
    """A ConfigError unless actions are Discrete.

    Args:
        who: the learner's name, for the message.
        env_id: the env's id, for the message.
        action_space: the env's action space.
    """
    if not isinstance(action_space, spaces.Discrete):
        raise ConfigError(f"{who} needs a discrete action space; {env_id} has {action_space}")


def require_symmetric_box_actions(who: str, env_id: str, action_space: spaces.Space) -> np.ndarray:
    """The bound ``act_limit`` (= high) of a finite flat box symmetric about 0; a ConfigError otherwise.

    Args:
        who: the learner's name, for the message.
        env_id: the env's id, for the message.
        action_space: the env's action space.
    """
    if not isinstance(action_space, spaces.Box):
        raise ConfigError(f"{who} needs a continuous (Box) action space; {env_id} has {action_space}")
    if len(action_space.shape) != 1:
        raise ConfigError(f"{who} needs a flat (1-D) action box; {env_id} has shape {action_space.shape}")
    low, high = np.asarray(action_space.low, np.float64), np.asarray(action_space.high, np.float64)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ConfigError(f"{who} needs a bounded action box; {env_id} has {action_space}")
    if not np.allclose(low, -high) or np.any(high <= 0):
        raise ConfigError(
            f"{who} scales tanh outputs by the box bound, so it needs a box symmetric about 0 "
            f"(low = -high); {env_id} has low={low.tolist()} high={high.tolist()} "
            f"(wrap the env with gymnasium.wrappers.RescaleAction)"
        )
    return high.astype(np.float32)
