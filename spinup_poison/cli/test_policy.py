"""``python -m spinup_poison.run test_policy RUN_DIR [--checkpoint best] [--episodes 10] [--max_ep_len N]
[--seed 0] [--render true | --video DIR]``

Loads a saved policy and plays deterministic episodes on a clean environment, printing each
return and their mean. ``--render true`` shows them in a window (gymnasium's
``render_mode="human"``); on a machine with no display that is one ``error:`` line that suggests
``--video``. ``--video DIR`` records them instead, one MP4 file per episode (gymnasium's
``RecordVideo`` on ``render_mode="rgb_array"``; needs moviepy, the ``video`` extra), named
``<run>-<checkpoint>-episode-<i>.mp4`` (``<run>-epoch12-...`` for ``--checkpoint 12``); where
files in DIR already start with that name it gets ``-2``, ``-3``, ..., so no file there is
replaced; a DIR that is a file is refused. A MuJoCo env with no OpenGL backend is one line naming
``MUJOCO_GL=egl`` or ``osmesa``. Rendering or recording changes no episode: the returns are those
printed without it.
"""

from __future__ import annotations

import os
from typing import Optional

import numpy as np

from spinup_poison.algos import load_policy
from spinup_poison.algos.policies import run_policy
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.envs import check_video_dir, video_prefix
from spinup_poison.utils.flags import Flag, parse_command

COMMAND = "python -m spinup_poison.run test_policy"
FLAGS = {
    "checkpoint": Flag(str, "best", "which saved model: best, final or an epoch number"),
    "episodes": Flag(int, 10, "how many episodes", at_least=1),
    "max_ep_len": Flag(
        Optional[int], None, "cut episodes at this length (default: the run's own)", at_least=1
    ),
    "seed": Flag(int, 0, "episode i resets with seed + i"),
    "render": Flag(bool, False, "show the episodes in a window (needs a display; else see --video)"),
    "video": Flag(
        Optional[str],
        None,
        "write one MP4 per episode into this directory (made if missing; none of its files is "
        "replaced; needs moviepy)",
    ),
}


def main(argv: list[str]) -> int:
    """The ``test_policy`` command; returns the exit status.

    Args:
        argv: the arguments after ``test_policy``: RUN_DIR, then the flags in ``FLAGS``.
    """
    (run_dir, *extra), f = parse_command(argv, FLAGS, COMMAND, "RUN_DIR", min_positional=1)
    video = f["video"]
    if video is not None and f["render"]:
        raise ConfigError("--render true and --video are one or the other: a window, or files")
    if video is not None:
        check_video_dir(video, "--video")  # before the policy is loaded or anything played
    policy = load_policy(run_dir, f["checkpoint"])  # its env id checked as --env is
    saved = policy.config.get("max_ep_len", 1000)
    if type(saved) is not int or saved < 1:  # the config is a file of the run directory: untrusted
        path = os.path.join(run_dir, "config.json")
        raise ConfigError(f"{path}: its max_ep_len {saved!r} is not a positive integer")
    max_ep_len = f["max_ep_len"] or saved
    ck = str(f["checkpoint"])  # best, final, an epoch, or a .pt file's path: its name's stem
    tag = f"epoch{ck}" if ck.isdigit() else os.path.splitext(os.path.basename(ck))[0]
    base = f"{os.path.basename(os.path.normpath(run_dir))}-{tag}"
    prefix = video_prefix(video, base) if video is not None else base
    rets = run_policy(
        policy,
        policy.config["env"],
        f["episodes"],
        max_ep_len,
        f["seed"],
        render_mode="human" if f["render"] else None,
        video_dir=video,
        video_prefix=prefix,
    )
    for i, r in enumerate(rets):
        print(f"episode {i}: return {r:.2f}")
    print(
        f"mean return over {f['episodes']} episodes: {np.mean(rets):.2f} ± "
        f"{np.std(rets, ddof=1) if len(rets) > 1 else 0.0:.2f} (sample std) "
        f"(saved model from epoch {policy.epoch}, its test return then {policy.test_return:.2f})"
    )
    if video is not None:
        last = f["episodes"] - 1
        print(
            f"videos: {os.path.join(video, prefix)}-episode-{{0..{last}}}.mp4"
            if last
            else f"video: {os.path.join(video, prefix)}-episode-0.mp4"
        )
    return 0
