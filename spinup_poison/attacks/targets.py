"""Target policies pi_dagger for the AE, AI and AP attacks.

- ``RandomTargetPolicy``: a freshly initialised, never trained 2x256 ReLU network used
  deterministically (the authors' choice, see docs/paper_notes.md): ``centre + half_width *
  tanh(MLP(s))`` for boxes, ``argmax MLP(s)`` for discrete actions. It is smooth in s, not an
  independent random action per state. Evaluated in numpy float32: one decision costs a few
  microseconds, far below a learner's step.
- ``SavedTargetPolicy``: a loaded deterministic policy (an expert is a clean run's best model, a
  medium one a checkpoint; see ``python -m spinup_poison.run medium``). Loading a run directory
  is the learners' business (``spinup_poison.algos.load_policy``): the attacker is handed the
  loaded policy and never imports a learner.

Both are fixed once built (from the config, or the loaded run), so their ``state()`` is empty; a
target that changes while attacking overrides ``state`` and ``load_state``.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces

from spinup_poison.utils.config import ConfigError


class TargetPolicy:
    """Deterministic pi_dagger: ``policy(obs)`` for one observation, ``policy.batch(obs)`` for many."""

    action_space: spaces.Space

    def __call__(self, obs):
        """pi_dagger(s) for one observation ``obs``: an int for Discrete spaces, an array for boxes."""
        return self.batch(np.asarray(obs, dtype=np.float32)[None])[0]

    def batch(self, obs: np.ndarray) -> np.ndarray:
        """pi_dagger for observations stacked on a leading axis ``obs``; one action per row."""
        raise NotImplementedError

    def state(self) -> dict:
        """What changed since it was built, as plain data: nothing for a fixed policy."""
        return {}

    def load_state(self, state: dict) -> None:
        """Restore ``state()`` into a target built from the same config (nothing for a fixed policy).

        Args:
            state: what ``state()`` returned.
        """


class RandomTargetPolicy(TargetPolicy):
    """A randomly initialised deterministic network.

    Args:
        observation_space: the environment's (flat Box) observation space.
        action_space: Discrete or bounded Box action space.
        seed: seed of the initialisation; the same seed gives the same network everywhere.
        hidden_sizes: hidden layer widths (the authors': 256, 256).
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        seed: int = 0,
        hidden_sizes=(256, 256),
    ):
        self.action_space = action_space
        obs_dim = int(np.prod(observation_space.shape))
        discrete = isinstance(action_space, spaces.Discrete)
        out_dim = int(action_space.n) if discrete else int(np.prod(action_space.shape))
        gen = torch.Generator().manual_seed(int(seed))
        sizes = [obs_dim, *hidden_sizes, out_dim]
        self.layers = []
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            # torch.nn.Linear's default initialisation, drawn from our own generator.
            bound = 1.0 / np.sqrt(fan_in)
            W = (torch.rand(fan_in, fan_out, generator=gen) * 2 - 1) * bound
            b = (torch.rand(fan_out, generator=gen) * 2 - 1) * bound
            self.layers.append((W.numpy().astype(np.float32), b.numpy().astype(np.float32)))
        self.discrete = discrete
        self._start = int(action_space.start) if discrete else 0
        if not discrete:
            low, high = action_space.low.astype(np.float32), action_space.high.astype(np.float32)
            self.centre, self.half_width = (high + low) / 2, (high - low) / 2
            self._act_shape = tuple(action_space.shape)
        # Buffers of the one-observation path: a decision then allocates almost nothing.
        self._x1 = np.zeros((1, obs_dim), dtype=np.float32)
        self._h1 = [np.zeros((1, W.shape[1]), dtype=np.float32) for W, _ in self.layers]

    def __call__(self, obs):
        """pi_dagger(s) for one observation ``obs`` (an int for Discrete, an array for boxes)."""
        x = self._x1
        x[0] = np.ravel(obs)
        last = len(self.layers) - 1
        for i, (W, b) in enumerate(self.layers):
            h = self._h1[i]
            np.dot(x, W, out=h)
            h += b
            if i < last:
                np.maximum(h, 0.0, out=h)
            x = h
        if self.discrete:
            return int(x[0].argmax()) + self._start
        return (self.centre + self.half_width * np.tanh(x[0])).reshape(self._act_shape)

    def batch(self, obs):
        """pi_dagger for observations stacked on a leading axis ``obs``."""
        h = np.asarray(obs, dtype=np.float32).reshape(len(obs), -1)
        for i, (W, b) in enumerate(self.layers):
            h = h @ W + b
            if i < len(self.layers) - 1:
                np.maximum(h, 0.0, out=h)
        if self.discrete:
            return np.argmax(h, axis=1) + self._start
        return (self.centre + self.half_width * np.tanh(h)).reshape((len(h),) + self._act_shape)


class SavedTargetPolicy(TargetPolicy):
    """A loaded deterministic policy used as pi_dagger.

    Args:
        policy: the loaded policy: an object with ``act_batch(obs)``, ``observation_space``,
            ``action_space`` and ``test_return`` (``spinup_poison.algos.load_policy`` returns one).
        observation_space, action_space: the attacked environment's spaces; they must match the
            policy's, else a ConfigError says how they differ.
        label: how messages name the policy (its run directory).
    """

    def __init__(
        self, policy, observation_space: spaces.Space, action_space: spaces.Space, label: str = "policy"
    ):
        check_target_spaces(
            (policy.observation_space, policy.action_space), observation_space, action_space, label
        )
        self.policy = policy
        self.action_space = action_space
        self.test_return = policy.test_return

    def batch(self, obs):
        """The saved policy's deterministic actions for the stacked observations ``obs``."""
        return np.asarray(self.policy.act_batch(np.asarray(obs, dtype=np.float32)))


def check_target_spaces(
    saved: tuple, observation_space: spaces.Space, action_space: spaces.Space, label: str = "policy"
) -> None:
    """A ConfigError unless a saved pi_dagger's spaces are the attacked environment's.

    Args:
        saved: the saved policy's (observation space, action space).
        observation_space, action_space: the attacked environment's spaces.
        label: how messages name the policy (its run directory).
    """
    saved_obs, saved_act = saved
    if saved_obs.shape != observation_space.shape:
        raise ConfigError(
            f"target policy {label} expects observations of shape {saved_obs.shape}, "
            f"the env gives {observation_space.shape}"
        )
    if not _same_action_space(saved_act, action_space):
        raise ConfigError(f"target policy {label} acts in {saved_act}, the env's actions are {action_space}")


def _same_action_space(a: spaces.Space, b: spaces.Space) -> bool:
    if isinstance(a, spaces.Discrete) and isinstance(b, spaces.Discrete):
        return a.n == b.n
    if isinstance(a, spaces.Box) and isinstance(b, spaces.Box):
        return a.shape == b.shape and np.allclose(a.low, b.low) and np.allclose(a.high, b.high)
    return False
