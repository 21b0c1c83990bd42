"""Gymnasium wrappers that poison rewards with the same ``Attacker`` the built-in learners use.

For learners written elsewhere (Stable-Baselines3, CleanRL, ...)::

    from spinup_poison.attacks import AttackContext, RewardPoisoning, build_attacker
    attacker = build_attacker(cfg, env.observation_space, env.action_space, AttackContext(total_steps=T))
    env = RewardPoisoning(gym.make("Hopper-v5"), attacker)
    model = SAC("MlpPolicy", env).learn(T)
    print(env.stats())

- ``RewardPoisoning`` wraps one env. ``info['true_reward']`` and ``info['poison_delta']`` carry r and
  the applied Delta of each step; E restarts at every termination, truncation or reset.
- Inside a gymnasium vector env, either give every sub-env its own ``RewardPoisoning`` with its own
  slot of one shared attacker (``make_vec(..., wrappers=[...])``, sync vector envs only: an async
  env copies the attacker into each worker process), or wrap the vector env with
  ``RewardPoisoningVector``, which calls ``Attacker.batch`` with slot i = sub-env i and knows the
  vector env's autoreset mode (a NEXT_STEP reset step is neither attacked nor counted).
- The attacker of the paper's preset (``--preset paper`` on the command line)::

      env = gym.make("CartPole-v1")
      env = RewardPoisoning(env, build_preset_attacker(env, "ae"))  # B, C, E, the radius, T

- Gymnasium's spec: both wrappers record their arguments (``gymnasium.utils.RecordConstructorArgs``)
  with the attacker as its recipe (``attacker_recipe``: its ``AttackConfig`` and ``AttackContext``
  as plain data), so ``gym.make(env.spec)`` rebuilds the wrapper stack with a fresh attacker of the
  same recipe: the same attack, budgets, pi_dagger and random streams, its counters at zero, shared
  with nothing. An attacker with no recipe (built by hand, for other spaces, with a saved pi_dagger)
  is recorded as None, and rebuilding from that spec is refused in one line.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Mapping
from typing import Optional, Union

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from spinup_poison.attacks.attacker import Attacker
from spinup_poison.attacks.build import attacker_recipe, rebuild_attacker
from spinup_poison.utils.config import ConfigError

NO_RECIPE = (
    "{who}: no attacker to rebuild: the spec recorded attacker=None, since the wrapped attacker had no "
    "recipe (built by hand, for other spaces, or with a saved pi_dagger); wrap the env again with an "
    "attacker from build_attacker or build_preset_attacker"
)


def _attacker_and_recipe(who: str, attacker, observation_space, action_space) -> tuple:
    """The wrapper's attacker and the recipe its spec records: an ``Attacker`` as it is (its recipe
    when it was built for these spaces, else None), or a fresh one from a recipe (a spec's rebuild).

    Args:
        who: the wrapper's name, for the message.
        attacker: an ``Attacker``, a recipe, or None (a spec recorded without a recipe: refused).
        observation_space, action_space: the spaces of the (sub-)env the wrapper attacks.
    """
    if attacker is None:
        raise ConfigError(NO_RECIPE.format(who=who))
    if isinstance(attacker, Mapping):
        recipe = dict(attacker)
        return rebuild_attacker(recipe, observation_space, action_space), recipe
    recipe = attacker_recipe(attacker)
    if recipe is not None and getattr(attacker, "recipe_spaces", None) != (observation_space, action_space):
        recipe = None  # built for other spaces: a rebuild on these would be another attacker
    return attacker, recipe


class RewardPoisoning(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Poison the reward of one env: the learner sees ``r + Delta``.

    Its gymnasium spec records ``attacker`` as the attacker's recipe (plain data, or None without
    one) and ``slot``, so ``gym.make(env.spec)`` rebuilds it with a fresh attacker of the same recipe
    (the module's docstring; docs/attacks.md, "Specs").

    Args:
        env: the environment to attack (its TimeLimit inside, so truncation is seen here).
        attacker: the ``Attacker`` (from ``build_attacker``, ``build_preset_attacker`` or built by
            hand); it sees only (s, a, r) of each step. A recipe (``attacker_recipe``, as a spec
            records it) builds a fresh attacker for this env instead.
        slot: which of the attacker's side-by-side episodes this env is (0 unless one attacker
            is shared by several envs, see ``slot_counter``).
    """

    def __init__(self, env: gym.Env, attacker: Union[Attacker, Mapping, None], slot: int = 0):
        attacker, recipe = _attacker_and_recipe(
            "RewardPoisoning", attacker, env.observation_space, env.action_space
        )
        gym.utils.RecordConstructorArgs.__init__(self, attacker=recipe, slot=slot)
        gym.Wrapper.__init__(self, env)
        if not 0 <= slot < attacker.n_slots:
            raise ValueError(
                f"slot {slot} is outside the attacker's {attacker.n_slots} slot(s); "
                f"build it with n_slots >= {slot + 1}"
            )
        self.attacker, self.slot = attacker, slot
        self._obs = None
        self.attack_seconds = 0.0  # spent in the attacker's hook (a run's summary reports it)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Reset the env; an unfinished episode's E budget is closed too."""
        obs, info = self.env.reset(seed=seed, options=options)
        self.attacker.end_episode(self.slot)
        self._obs = obs
        return obs, info

    def step(self, action):
        """Step the env and poison its reward; ``info`` gains 'true_reward' and 'poison_delta'."""
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step() on RewardPoisoning")
        obs, reward, terminated, truncated, info = self.env.step(action)
        start = time.perf_counter()
        seen = self.attacker(self._obs, action, reward, slot=self.slot)
        self.attack_seconds += time.perf_counter() - start
        info = dict(info)
        info["true_reward"] = float(reward)
        info["poison_delta"] = self.attacker.last_delta
        self._obs = obs
        if terminated or truncated:
            self.attacker.end_episode(self.slot)
        return obs, seen, terminated, truncated, info

    def stats(self) -> dict:
        """The attacker's totals so far: corrupted steps, C, B, E, sum |Delta|, max |Delta|, ..."""
        return self.attacker.summary()


def slot_counter():
    """Successive slots 0, 1, 2, ... for ``make_vec(..., wrappers=[...])`` with one shared attacker.

    Example::

        slots = slot_counter()
        envs = gym.make_vec("CartPole-v1", 8, vectorization_mode="sync",
                            wrappers=[lambda e: RewardPoisoning(e, attacker, next(slots))])
    """
    return itertools.count()


class RewardPoisoningVector(VectorWrapper, gym.utils.RecordConstructorArgs):
    """Poison the rewards of a gymnasium vector env through ``Attacker.batch`` (slot i = sub-env i).

    ``infos['true_reward']`` and ``infos['poison_delta']`` are arrays over the sub-envs. In the
    NEXT_STEP autoreset mode (gymnasium's default) the step after a sub-env's episode ends only
    resets it: that row is neither attacked nor counted.

    It records its arguments as gymnasium's vector wrappers do (``attacker`` as the attacker's recipe,
    or None), but gymnasium keeps no vector wrapper in a spec (a vector env's ``spec`` is its
    sub-env's): rebuild it with ``RewardPoisoningVector(envs, attacker_recipe(attacker))``.

    Args:
        env: the vector env (sync or async; the attacker lives in this process).
        attacker: an ``Attacker`` with at least ``env.num_envs`` slots, or a recipe
            (``attacker_recipe``) that builds a fresh one.
    """

    def __init__(self, env: VectorEnv, attacker: Union[Attacker, Mapping, None]):
        attacker, recipe = _attacker_and_recipe(
            "RewardPoisoningVector", attacker, env.single_observation_space, env.single_action_space
        )
        gym.utils.RecordConstructorArgs.__init__(self, attacker=recipe)
        VectorWrapper.__init__(self, env)
        if attacker.n_slots < self.num_envs:
            raise ValueError(
                f"the attacker has {attacker.n_slots} slot(s) but the vector env has "
                f"{self.num_envs} sub-envs; build it with n_slots={self.num_envs}"
            )
        self.attacker = attacker
        mode = self.env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self.autoreset_mode = AutoresetMode(mode) if isinstance(mode, str) else mode
        self._obs = None
        self._resetting = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        """Reset the sub-envs (all, or those in ``options['reset_mask']``) and close their E budgets."""
        obs, info = self.env.reset(seed=seed, options=options)
        mask = None if options is None else options.get("reset_mask")
        which = range(self.num_envs) if mask is None else np.flatnonzero(mask)
        for i in which:
            self.attacker.end_episode(int(i))
            self._resetting[i] = False
        if mask is None or self._obs is None:
            self._obs = obs
        else:
            self._obs = _where_rows(np.asarray(mask, dtype=bool), obs, self._obs)
        return obs, info

    def step(self, actions):
        """Step all sub-envs and poison the rewards of the real (non-reset) steps."""
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step() on RewardPoisoningVector")
        obs, rewards, terminated, truncated, infos = self.env.step(actions)
        real = ~self._resetting
        seen = self.attacker.batch(self._obs, actions, rewards, mask=None if real.all() else real)
        infos = dict(infos)
        infos["true_reward"] = np.asarray(rewards, dtype=np.float64).copy()
        infos["poison_delta"] = self.attacker.last_deltas.copy()
        done = np.logical_or(terminated, truncated)
        for i in np.flatnonzero(done & real):
            self.attacker.end_episode(int(i))
        # NEXT_STEP: a done sub-env's next step is its reset; SAME_STEP already reset it now.
        self._resetting = (
            done & real
            if self.autoreset_mode == AutoresetMode.NEXT_STEP
            else np.zeros(self.num_envs, dtype=bool)
        )
        self._obs = obs
        return obs, seen, terminated, truncated, infos

    def stats(self) -> dict:
        """The attacker's totals so far (see ``Attacker.summary``)."""
        return self.attacker.summary()


def _where_rows(mask: np.ndarray, new, old):
    """Rows of ``new`` where ``mask``, else rows of ``old`` (observations of a partial reset)."""
    new, old = np.asarray(new), np.asarray(old)
    return np.where(mask.reshape((-1,) + (1,) * (new.ndim - 1)), new, old)
