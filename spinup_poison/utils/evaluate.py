"""Episodes of any ``act`` callable on a clean environment: the loops' test episodes and ``test_policy``."""

from __future__ import annotations

from typing import Callable, Optional

import gymnasium as gym

# A run's test episodes reset from seed + TEST_SEED_OFFSET on, num_test_episodes per tested epoch
# (the seeds run on across epochs), so a test episode never repeats a training episode's reset.
TEST_SEED_OFFSET = 20000


def is_test_epoch(epoch: int, epochs: int, test_every: int) -> bool:
    """Whether ``epoch`` plays test episodes: the first, the last and every ``test_every``-th.

    The first one is always tested, so that the best model saved is always a tested one.

    Args:
        epoch: the epoch (1-based).
        epochs: the run's epochs.
        test_every: test every this many epochs (``--test_every``).
    """
    return epoch == 1 or epoch == epochs or epoch % test_every == 0


def first_test_seed(seed: int, epoch: int, epochs: int, test_every: int, episodes: int) -> int:
    """The reset seed of the first test episode that a one-rank run of ``seed`` played at the end
    of ``epoch`` (a tested one): its V of that epoch is the mean of ``episodes`` episodes reset
    from there (``run_episodes``).

    Args:
        seed: the run's seed.
        epoch: the tested epoch (1-based).
        epochs: the run's epochs.
        test_every: the run's ``test_every``.
        episodes: its ``num_test_episodes``.
    """
    tested = sum(is_test_epoch(k, epochs, test_every) for k in range(1, epoch))
    return seed + TEST_SEED_OFFSET + tested * episodes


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
