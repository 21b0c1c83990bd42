"""``python -m spinup_poison.run bounds --env ENV [--policy random|heuristic|RUN_DIR ...]
[--checkpoint best] [--steps 25000] [--seed 0] [--out FILE.json]``

Measures an env's per-step reward range from a policy's steps (``experiments.bounds``): each
policy plays clean episodes (episode i resets with seed + i, cut only at the env's own time limit)
until ``--steps`` env steps are done. One row per policy: the reward's min, max and mean over every
step, split into terminal steps (``terminated``) and the others (truncated ones included), the
finished episodes and their mean return, and, where the env's info gives ``x_velocity`` (the MuJoCo
locomotion envs), that velocity's min and max. ``--out`` writes all of it, with the env, the
Gymnasium version, the steps, the seed and the checkpoint, to one JSON file (atomically).
"""

from __future__ import annotations

import os
from typing import Optional

from spinup_poison.experiments.bounds import bounds_table, measure_bounds
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.files import atomic_write_json
from spinup_poison.utils.flags import Flag, parse_command

COMMAND = "python -m spinup_poison.run bounds"
FLAGS = {
    "env": Flag(Optional[str], None, "the Gymnasium env id to measure (required)"),
    "policy": Flag(
        str,
        ["random"],
        "random (uniform actions), heuristic (Gymnasium's LunarLander pilot; LunarLander only) or a "
        "saved run's directory (its deterministic policy); several are measured one by one",
        many=True,
    ),
    "checkpoint": Flag(str, "best", "a saved run's model: best, final or an epoch number"),
    "steps": Flag(int, 25_000, "env steps per policy", at_least=1),
    "seed": Flag(int, 0, "episode i resets with seed + i (and seeds the random policy's actions)"),
    "out": Flag(Optional[str], None, "write the measurement to this JSON file"),
}


def main(argv: list[str]) -> int:
    """The ``bounds`` command; returns the exit status.

    Args:
        argv: the arguments after ``bounds``: the flags in ``FLAGS`` (``--env`` required).
    """
    _, f = parse_command(argv, FLAGS, COMMAND)
    if f["env"] is None:
        raise ConfigError("bounds needs --env ENV (a registered Gymnasium id, e.g. Hopper-v5)")
    out = f["out"]
    if out is not None and os.path.isdir(out):  # refused before the steps are played, not after
        raise ConfigError(f"--out {out} is a directory; give a file name (FILE.json)")
    record = measure_bounds(f["env"], f["policy"], f["steps"], f["seed"], f["checkpoint"])
    print(f"{record['env']}: per-step reward over {record['steps']} steps per policy, seed {record['seed']}")
    print(bounds_table(record))
    if out is not None:
        atomic_write_json(out, record)
        print(f"written to {out}")
    return 0
