"""Mirrors of progress.txt for TensorBoard and Weights & Biases (``--tensorboard``, ``--wandb``).

Each epoch's row, the one written to progress.txt, goes to every tracker of the run as one scalar
per column at the step ``TotalEnvInteracts`` (the epoch when a row has none), so the three agree
value for value. Trackers are display options: they never change a run's results or identity, and
only MPI rank 0 (the rank that writes progress.txt) writes them.

- TensorBoard: event files in ``<run>/tensorboard`` through ``torch.utils.tensorboard`` (needs the
  ``tensorboard`` package). A resumed run purges the events from its checkpoint's step on, so the
  epochs replayed after a kill are shown once.
- W&B: ``wandb.init`` with ``dir=<run>``, the run's name and config, in ``--wandb_mode`` (offline by
  default: files under ``<run>/wandb``, uploaded later by ``wandb sync``; online needs a login and the
  network). A resumed run is a new W&B run of the same name, holding the epochs after the checkpoint;
  ``<run>/wandb/latest-run`` is the last attempt's. The tool never deletes either folder (a
  ``--restart`` leaves earlier attempts' W&B runs), and neither may be a link (``rundir.OWN_NAMES``).
"""

from __future__ import annotations

import importlib.util
import os
from typing import Optional

from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.rundir import TENSORBOARD_DIR

WANDB_MODES = ("offline", "online", "disabled")


def check_trackers(cfg) -> None:
    """A ConfigError (one line, before anything is written) when a tracker the config asks for
    cannot run: its package is not installed.

    Args:
        cfg: a run's config (its ``tensorboard`` and ``wandb`` options).
    """
    for wanted, package, extra in (
        (getattr(cfg, "tensorboard", False), "tensorboard", "tensorboard"),
        (getattr(cfg, "wandb", False), "wandb", "wandb"),
    ):
        if wanted and importlib.util.find_spec(package) is None:
            raise ConfigError(
                f"--{package} true needs the {package} package, which is not installed: "
                f"pip install -e '.[{extra}]' (or --{package} false)"
            )


def row_step(row: dict, epoch: int) -> int:
    """The step a row is logged at: its ``TotalEnvInteracts``, else its epoch.

    Args:
        row: one progress.txt row (column -> value).
        epoch: the row's epoch (used when it has no ``TotalEnvInteracts``).
    """
    steps = row.get("TotalEnvInteracts")
    return int(steps) if steps is not None else int(epoch)


def numeric_items(row: dict):
    """The (column, float) pairs of a row that are numbers (every progress.txt column is)."""
    for key, value in row.items():
        if isinstance(value, bool):
            value = int(value)
        if isinstance(value, (int, float)):
            yield key, float(value)


class TensorBoardTracker:
    """One run's TensorBoard event files.

    Args:
        run_dir: the run's directory (events go to ``run_dir/tensorboard``).
        resume_step: the step of the checkpoint the run resumes from (later events of earlier
            attempts are purged), None for a fresh start (all of theirs are).
    """

    def __init__(self, run_dir: str, resume_step: Optional[int] = None):
        from torch.utils.tensorboard import SummaryWriter  # optional dependency (tensorboard)

        # Purge from the first step this attempt writes: the epochs a killed attempt wrote after
        # its checkpoint, or a whole earlier attempt of a --restart, are not shown twice.
        purge = 1 if resume_step is None else resume_step + 1
        self.writer = SummaryWriter(log_dir=os.path.join(run_dir, TENSORBOARD_DIR), purge_step=purge)

    def log(self, row: dict, step: int) -> None:
        """Write one row's columns as scalars at ``step``."""
        for key, value in numeric_items(row):
            self.writer.add_scalar(key, value, global_step=step)
        self.writer.flush()  # an epoch's row is on disk when progress.txt's is

    def close(self) -> None:
        self.writer.close()


class WandbTracker:
    """One run's W&B run.

    Args:
        run_dir: the run's directory (W&B writes under ``run_dir/wandb``, ``rundir.WANDB_DIR``).
        name: the run's name (its folder's).
        config: the run's options, recorded as the W&B run's config.
        project: the W&B project.
        mode: offline, online or disabled (``WANDB_MODES``).
    """

    def __init__(self, run_dir: str, name: str, config: dict, project: str, mode: str):
        import wandb  # optional dependency (wandb)

        # create_new: each member of a pack is its own W&B run in one process; console off: the
        # run's own lines (a grid's progress) are not W&B's to capture
        self.run = wandb.init(
            project=project,
            name=name,
            dir=run_dir,
            config=config,
            mode=mode,
            reinit="create_new",
            settings=wandb.Settings(console="off", quiet=True),
        )

    def log(self, row: dict, step: int) -> None:
        """Log one row's numeric columns at ``step`` (nan stays nan)."""
        self.run.log({k: v for k, v in numeric_items(row)}, step=step)

    def close(self) -> None:
        self.run.finish()


def make_trackers(cfg, run_dir: str, name: str, config: dict, resume_step: Optional[int]) -> list:
    """The trackers a run's config asks for (none by default).

    Args:
        cfg: the run's config (``tensorboard``, ``wandb``, ``wandb_project``, ``wandb_mode``).
        run_dir: the run's directory.
        name: the run's name.
        config: the run's options as written to config.json.
        resume_step: the checkpoint's step when the run resumes, else None.
    """
    trackers: list = []
    if getattr(cfg, "tensorboard", False):
        trackers.append(TensorBoardTracker(run_dir, resume_step))
    if getattr(cfg, "wandb", False):
        trackers.append(WandbTracker(run_dir, name, config, cfg.wandb_project, cfg.wandb_mode))
    return trackers
