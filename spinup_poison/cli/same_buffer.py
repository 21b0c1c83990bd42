"""``python -m spinup_poison.run same_buffer [--algo td3] [--env Hopper-v5] [--attack ae] [--C 0.01] ...``:
our TD3 (or DDPG) and Stable-Baselines3's trained on the same recorded attacked warm-up buffer with
the same minibatches, compared as they learn (``experiments.same_buffer`` says how, and its rules)."""

from __future__ import annotations

from typing import Optional

from spinup_poison.experiments.same_buffer import ALGOS, run_same_buffer
from spinup_poison.utils.flags import Flag, parse_command

FLAGS = {
    "algo": Flag(str, "td3", "The learner (its SB3 counterpart is compared).", choices=ALGOS),
    "env": Flag(str, "Hopper-v5", "Environment id (a box whose bounds are +-1, as the MuJoCo tasks')."),
    "attack": Flag(str, "ae", "The attack that poisons the recorded warm-up (none, ur, ae, ai, ...)."),
    "preset": Flag(str, "paper", "Attack preset (B, E, T and the radii of the paper's tables), or none."),
    "C": Flag(float, 0.01, "The attack's C budget, as a share of T (the run's `--C`).", at_least=0.0),
    "seed": Flag(
        int, 0, "Seed of the run (our initial weights, pi_dagger, the env, the minibatches).", at_least=0
    ),
    "buffer_steps": Flag(int, 10000, "Warm-up steps recorded (uniform random actions).", at_least=2),
    "updates": Flag(
        int,
        9000,
        "Gradient steps per learner, noisy mode (9000: what ours takes before step 10000).",
        at_least=1,
    ),
    "exact_updates": Flag(int, 50, "Gradient steps per learner, exact mode (compared every 10).", at_least=1),
    "every": Flag(
        int,
        1000,
        "Noisy mode: compare the learners every this many updates (and after the last).",
        at_least=1,
    ),
    "modes": Flag(str, ["exact", "noisy"], "Which modes to run.", many=True, choices=("exact", "noisy")),
    "out": Flag(
        Optional[str],
        None,
        "Also write same_buffer.json and same_buffer.md into this directory (new, empty, or made by it).",
    ),
}


def main(argv: list[str]) -> int:
    """The ``same_buffer`` command; returns the exit status. The options: ``FLAGS`` (``--help``).

    Args:
        argv: the command's arguments.
    """
    _, o = parse_command(argv, FLAGS, "same_buffer")
    return run_same_buffer(o, argv)
