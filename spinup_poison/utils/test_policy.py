"""``python -m spinup_poison.run test_policy RUN_DIR [--checkpoint best] [--episodes 10] [--max_ep_len N]``

Loads a saved policy and plays deterministic episodes on a clean environment, printing each
return and their mean.
"""
from __future__ import annotations

import numpy as np

from spinup_poison.utils.config import ConfigError


def run_policy(policy, env_id: str, episodes: int = 10, max_ep_len: int = 1000, seed: int = 0) -> list[float]:
    """Returns of ``episodes`` clean episodes.

    Args:
        policy: a ``LoadedPolicy`` (deterministic), or None for a uniformly random policy.
        env_id: the Gymnasium id.
        episodes: how many episodes; episode i resets with ``seed + i``.
        max_ep_len: cut each episode at this length.
        seed: seed of the resets (and of the random policy's actions).
    """
    from spinup_poison.algos.common import make_env

    env = make_env(env_id)
    env.action_space.seed(seed)
    act = (lambda o: env.action_space.sample()) if policy is None else policy.act
    returns = []
    for i in range(episodes):
        o, _ = env.reset(seed=seed + i)
        ret, length, done = 0.0, 0, False
        while not done:
            o, r, term, trunc, _ = env.step(act(o))
            ret += float(r)
            length += 1
            done = term or trunc or length >= max_ep_len
        returns.append(ret)
    env.close()
    return returns


def main(argv: list[str]) -> int:
    from spinup_poison.algos import load_policy
    from spinup_poison.run import split_flags

    if not argv or argv[0].startswith("--"):
        raise ConfigError("usage: python -m spinup_poison.run test_policy RUN_DIR [--checkpoint best|final|EPOCH] "
                          "[--episodes 10] [--max_ep_len N] [--seed 0]")
    run_dir, flags = argv[0], split_flags(argv[1:])
    unknown = set(flags) - {"checkpoint", "episodes", "max_ep_len", "seed"}
    if unknown:
        raise ConfigError(f"unknown option(s) {sorted(unknown)}; valid: --checkpoint, --episodes, --max_ep_len, --seed")
    policy = load_policy(run_dir, flags.get("checkpoint", ["best"])[0])
    episodes = int(flags.get("episodes", ["10"])[0])
    max_ep_len = int(flags.get("max_ep_len", [str(policy.config.get("max_ep_len", 1000))])[0])
    rets = run_policy(policy, policy.config["env"], episodes, max_ep_len, int(flags.get("seed", ["0"])[0]))
    for i, r in enumerate(rets):
        print(f"episode {i}: return {r:.2f}")
    print(f"mean return over {episodes} episodes: {np.mean(rets):.2f} ± {np.std(rets):.2f} "
          f"(saved model from epoch {policy.epoch}, its test return then {policy.test_return:.2f})")
    return 0
