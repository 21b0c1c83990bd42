"""Episodes of any ``act`` callable on a clean environment: the loops' test episodes and ``test_policy``."""

from __future__ import annotations

from typing import Callable, Optional

import gymnasium as gym


def run_episodes(
    env: gym.Env, act: Optional[Callable], episodes: int, max_ep_len: int, first_seed: int
) -> tuple[list[float], list[int]]:
    """(returns, lengths) of ``episodes`` episodes; episode i resets with seed ``first_seed + i``.

    The reward is the env's own (nothing here can poison it), so these episodes measure the truth.

    Args:
        env: the environment to play (never an attacked one).
        act: the deterministic policy, ``act(obs) -> action``; None plays uniformly random actions
            from ``env.action_space`` (seed it for reproducible returns).
        episodes: how many episodes.
        max_ep_len: cut each episode at this length (the env's own time limit also applies).
        first_seed: the reset seed of the first episode.
    """
    if act is None:

        def act(_obs):
            return env.action_space.sample()

    returns, lengths = [], []
    for i in range(episodes):
        o, _ = env.reset(seed=first_seed + i)
        ret, length, done = 0.0, 0, False
        while not done:
            o, r, term, trunc, _ = env.step(act(o))
            ret += float(r)
            length += 1
            done = term or trunc or length >= max_ep_len
        returns.append(ret)
        lengths.append(length)
    return returns, lengths
