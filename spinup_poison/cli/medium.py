"""``python -m spinup_poison.run medium RUN_DIR [--episodes 10] [--seed 0] [--max_ep_len N]``

Picks the paper's "medium" target policy (appendix "Experiments details", AE(2)): from a clean
run's checkpoints (``RUN_DIR/checkpoints/model_epoch*.pt``, written with ``--save_freq``), the one
whose test return lies closest to halfway between a uniformly random policy's return and the
expert's (``RUN_DIR/model_best.pt``, AE(3)). Every return is measured again here on the same
seeded, clean, deterministic episodes, so the comparison is fair. The choice and every measured
return go to ``RUN_DIR/medium.json``, written only into a run directory the tool made (its run
marker, or an older version's run, which is adopted) that holds no link, under the run's lock: a
run being trained now is refused as busy (``utils.rundir.lock_existing``).
"""

from __future__ import annotations

import os
from typing import Optional

from spinup_poison.experiments.medium import choose_medium, describe_medium
from spinup_poison.utils.files import atomic_write_json
from spinup_poison.utils.flags import Flag, parse_command
from spinup_poison.utils.rundir import lock_existing

COMMAND = "python -m spinup_poison.run medium"


FLAGS = {
    "episodes": Flag(int, 10, "test episodes per policy", at_least=1),
    "seed": Flag(int, 0, "episode i of every policy resets with seed + i"),
    "max_ep_len": Flag(
        Optional[int], None, "cut episodes at this length (default: the run's own)", at_least=1
    ),
}


def main(argv: list[str]) -> int:
    """CLI entry point (``python -m spinup_poison.run medium ...``); returns the exit status.

    Args:
        argv: the arguments after ``medium``: RUN_DIR (a run directory the tool made, not being
            trained now) then --episodes, --seed, --max_ep_len.
    """
    (run_dir, *_), f = parse_command(argv, FLAGS, COMMAND, "RUN_DIR", min_positional=1)
    # Only into a run the tool made, holding no link, and under its lock: never into another
    # program's folder, nor into a run that a process trains now (``RunBusy``).
    lock = lock_existing(run_dir)
    try:
        rec = choose_medium(run_dir, episodes=f["episodes"], seed=f["seed"], max_ep_len=f["max_ep_len"])
        atomic_write_json(os.path.join(run_dir, "medium.json"), rec)
    finally:
        lock.release()
    print(
        f"{describe_medium(rec)}; pass --target_policy {run_dir} --target_checkpoint {rec['medium_epoch']} "
        f"(written to {os.path.join(run_dir, 'medium.json')})"
    )
    return 0
