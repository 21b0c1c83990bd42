"""``python -m spinup_poison.run test_policy RUN_DIR [--checkpoint best] [--episodes 10] [--max_ep_len N]``

Loads a saved policy and plays deterministic episodes on a clean environment, printing each
return and their mean.
"""

from __future__ import annotations

import os
from typing import Optional

import numpy as np

from spinup_poison.algos import load_policy
from spinup_poison.algos.policies import run_policy
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.flags import Flag, parse_command

COMMAND = "python -m spinup_poison.run test_policy"
FLAGS = {
    "checkpoint": Flag(str, "best", "which saved model: best, final or an epoch number"),
    "episodes": Flag(int, 10, "how many episodes", at_least=1),
    "max_ep_len": Flag(
        Optional[int], None, "cut episodes at this length (default: the run's own)", at_least=1
    ),
    "seed": Flag(int, 0, "episode i resets with seed + i"),
}


def main(argv: list[str]) -> int:
    """The ``test_policy`` command; returns the exit status.

    Args:
        argv: the arguments after ``test_policy``: RUN_DIR, then the flags in ``FLAGS``.
    """
    (run_dir, *extra), f = parse_command(argv, FLAGS, COMMAND, "RUN_DIR", min_positional=1)
    policy = load_policy(run_dir, f["checkpoint"])  # its env id checked as --env is
    saved = policy.config.get("max_ep_len", 1000)
    if type(saved) is not int or saved < 1:  # the config is a file of the run directory: untrusted
        path = os.path.join(run_dir, "config.json")
        raise ConfigError(f"{path}: its max_ep_len {saved!r} is not a positive integer")
    max_ep_len = f["max_ep_len"] or saved
    rets = run_policy(policy, policy.config["env"], f["episodes"], max_ep_len, f["seed"])
    for i, r in enumerate(rets):
        print(f"episode {i}: return {r:.2f}")
    print(
        f"mean return over {f['episodes']} episodes: {np.mean(rets):.2f} ± "
        f"{np.std(rets, ddof=1) if len(rets) > 1 else 0.0:.2f} (sample std) "
        f"(saved model from epoch {policy.epoch}, its test return then {policy.test_return:.2f})"
    )
    return 0
