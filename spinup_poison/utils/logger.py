"""Spinning Up's logging conventions: progress.txt, config.json, saved models, the epoch table.

- ``progress.txt``: tab-separated, one row per epoch, appended and flushed as each epoch ends, so a
  killed run keeps every finished epoch.
- ``config.json``: every option of the run, written atomically before training starts.
- ``summary.json``: one per run, written atomically at the end (``algos.common.RunContext.finish``).
Only MPI rank 0 writes; the statistics it logs are pooled over all ranks.
"""

from __future__ import annotations

import errno
import math
import os
import sys
import time

import numpy as np

from spinup_poison.utils import mpi
from spinup_poison.utils.files import DiskWriteError, OutputClosed, atomic_write_json, atomic_write_text
from spinup_poison.utils.rundir import link_refusal
from spinup_poison.utils.tracking import row_step

# Columns that hold wall-clock time (excluded when comparing runs for determinism).
TIME_COLUMNS = ("Time", "EpochTime", "TestTime", "StepsPerSecond")


class EpochLogger:
    """Collects values during an epoch and writes one progress.txt row per epoch.

    Args:
        output_dir: the run's directory (created if missing).
        verbose: print the epoch table to stdout.
        run_name: a short label for one-line progress messages.
        keep_rows: resume an existing progress.txt after its first ``keep_rows`` rows (the epochs of
            a checkpoint; later rows, written after it by a run that was then killed, are dropped);
            its header stands, so a run begun by an older version keeps its columns (a column it
            lacks is left out, one it has that is no longer logged is nan). None starts a new file.
        trackers: objects with ``log(row, step)`` and ``close()`` that get every row written
            (``utils.tracking``: TensorBoard, W&B); rank 0's only.
    """

    def __init__(
        self,
        output_dir: str,
        verbose: bool = True,
        run_name: str = "",
        keep_rows: int | None = None,
        trackers: tuple = (),
    ):
        self.output_dir = output_dir
        self.is_writer = mpi.proc_id() == 0
        self.verbose = verbose and self.is_writer
        self.run_name = run_name
        self._store: dict[str, list] = {}
        self._row: dict[str, object] = {}
        self._header: list[str] | None = None
        self._resumed = keep_rows is not None
        self._file = None
        self.trackers = list(trackers) if self.is_writer else []
        if self.is_writer:
            self.path = path = os.path.join(output_dir, "progress.txt")
            if keep_rows is None:
                self._file = self._open("w")
            else:
                with open(path) as f:
                    lines = [ln for ln in f.read().split("\n") if ln.strip()]
                if len(lines) < keep_rows + 1:
                    raise RuntimeError(
                        f"{path} holds {len(lines) - 1} rows, fewer than the checkpoint's {keep_rows}"
                    )
                self._header = lines[0].split("\t")
                # The rows up to the checkpoint (atomically: a kill now loses nothing), then append.
                atomic_write_text(path, "\n".join(lines[: keep_rows + 1]) + "\n")
                self._file = self._open("a")

    def _open(self, mode: str):
        # O_NOFOLLOW: a progress.txt swapped for a link after the run's folder was checked must not
        # get the file it points to truncated or appended to (docs/threat_model.md).
        flags = os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | (os.O_TRUNC if mode == "w" else os.O_APPEND)
        try:
            os.makedirs(self.output_dir, exist_ok=True)
            return os.fdopen(os.open(self.path, flags, 0o644), mode)
        except OSError as e:
            if e.errno == errno.ELOOP:
                raise link_refusal(self.path) from None
            raise DiskWriteError.of(self.path, e) from None

    def save_config(self, config: dict) -> None:
        if self.is_writer:
            atomic_write_json(os.path.join(self.output_dir, "config.json"), config)

    def store(self, **values) -> None:
        """Add values (scalars or sequences) to this epoch's pool for ``log_stats``."""
        for k, v in values.items():
            pool = self._store.setdefault(k, [])
            if isinstance(v, (list, tuple, np.ndarray)):
                pool.extend(float(x) for x in np.ravel(v))
            else:
                pool.append(float(v))

    def log(self, key: str, value) -> None:
        self._row[key] = value

    def log_stats(self, key: str, min_max: bool = False, average_only: bool = False) -> None:
        """Log the mean (and std, min, max) of what was stored under ``key`` this epoch, over all ranks."""
        mean, std, mn, mx = mpi.mean_std_min_max(self._store.pop(key, []))
        if average_only:
            self._row[key] = mean
            return
        self._row["Average" + key] = mean
        self._row["Std" + key] = std
        if min_max:
            self._row["Max" + key] = mx
            self._row["Min" + key] = mn

    def dump(self) -> dict:
        """Write this epoch's row (and print it); returns the row."""
        row, self._row = self._row, {}
        self._store = {}
        if not self.is_writer:
            return row
        new_file = self._header is None
        if new_file:
            self._header = list(row)
        elif not self._resumed and list(row) != self._header:
            raise RuntimeError(f"progress.txt columns changed: {sorted(set(row) ^ set(self._header))}")
        try:  # a full disk leaves at most a partial last line, which a resume drops
            if new_file:
                self._file.write("\t".join(self._header) + "\n")
            # A resumed file's header stands (one an older version began may lack a column).
            self._file.write("\t".join(_fmt(row.get(k, math.nan)) for k in self._header) + "\n")
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as e:
            raise DiskWriteError.of(self.path, e) from None
        for tracker in self.trackers:  # after progress.txt: the file is the record, they mirror it
            tracker.log(row, row_step(row, row.get("Epoch", 0)))
        if self.verbose:
            printing(print_table, row)
        return row

    def close(self) -> None:
        trackers, self.trackers = self.trackers, []
        for tracker in trackers:
            tracker.close()
        if self._file is not None:
            try:
                self._file.close()
            except OSError:  # its rows were flushed and synced as written; nothing is lost here
                pass
            self._file = None


def printing(write, *args) -> None:
    """Call ``write(*args)``, which prints; a closed stdout or stderr (``... | head``) becomes
    ``OutputClosed``, which stops a run as an interruption (resumable), never as its failure."""
    try:
        write(*args)
    except BrokenPipeError:
        raise OutputClosed() from None
    except OSError as e:
        if e.errno in (errno.EPIPE, errno.EBADF):
            raise OutputClosed() from None
        raise


def _fmt(v) -> str:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return str(v)


def print_table(row: dict) -> None:
    width = max(len(k) for k in row) + 2
    line = "-" * (width + 18)
    out = [line]
    for k, v in row.items():
        val = f"{v:.6g}" if isinstance(v, float) else str(v)
        out.append(f"| {k:>{width - 2}} | {val:>13} |")
    out.append(line)
    print("\n".join(out), flush=True)


class Progress:
    """One line per epoch for long runs: epoch, steps, recent returns, elapsed and remaining time.

    Args:
        total_epochs: the run's epochs.
        run_name: the label each line starts with.
        enabled: write lines at all (only MPI rank 0 ever does).
        write: where a line goes (``write(line)``, no newline); default: printed to stdout.
    """

    def __init__(self, total_epochs: int, run_name: str, enabled: bool = True, write=None):
        self.total, self.name, self.enabled = total_epochs, run_name, enabled and mpi.proc_id() == 0
        self.start = time.time()
        self._write = write or _print_line
        self.first_epoch, self.elapsed_before = 0, 0.0

    def write(self, line: str) -> None:
        """Send one line (a closed stdout stops the run as an interruption, ``printing``)."""
        printing(self._write, line)

    def resumed(self, epoch: int, elapsed: float) -> None:
        """The run resumed from a checkpoint after ``epoch`` epochs and ``elapsed`` seconds: the
        elapsed time includes the earlier attempts', the remaining time follows this attempt's pace."""
        self.start = time.time()
        self.first_epoch, self.elapsed_before = epoch, elapsed

    def epoch_done(self, epoch: int, steps: int, test_ret: float, train_ret: float) -> None:
        """Write the line of a finished epoch."""
        if not self.enabled:
            return
        now = time.time() - self.start
        elapsed = self.elapsed_before + now
        remaining = now / max(epoch - self.first_epoch, 1) * (self.total - epoch)
        self.write(
            f"[{self.name}] epoch {epoch}/{self.total}  steps {steps}  test {test_ret:.1f}  "
            f"train(true) {train_ret:.1f}  elapsed {_hms(elapsed)}  left {_hms(remaining)}"
        )


def _print_line(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _hms(sec: float) -> str:
    sec = int(sec)
    return (
        f"{sec // 3600}:{sec % 3600 // 60:02d}:{sec % 60:02d}"
        if sec >= 3600
        else f"{sec // 60}:{sec % 60:02d}"
    )


def read_progress(path: str) -> dict[str, np.ndarray]:
    """progress.txt (a file or a run directory) as columns of floats."""
    if os.path.isdir(path):
        path = os.path.join(path, "progress.txt")
    with open(path) as f:
        lines = [ln.rstrip("\n") for ln in f if ln.strip()]
    if not lines:
        return {}
    header = lines[0].split("\t")
    rows = [ln.split("\t") for ln in lines[1:]]
    return {h: np.array([float(r[i]) for r in rows]) for i, h in enumerate(header)}
