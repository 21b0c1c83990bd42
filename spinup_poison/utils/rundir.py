"""Run directories are the user's data: the tool owns, locks and deletes only what it made.

- **Ownership.** A run directory carries a marker (``.spinup_poison_run``, JSON: the tool, the
  run's name, learner, env and seed) written when the tool first writes there. A directory
  without it is never written into, reused or cleared ("DIR was not made by spinup_poison"),
  except an empty one and a run directory of older versions (a ``config.json`` naming a learner
  beside a ``status.json`` or ``summary.json``), which the tool adopts by writing the marker.
- **One writer.** A process that trains a run holds an exclusive OS lock on its ``.lock`` file
  (``flock``) for the run's whole life; the OS drops it when the process ends, however it ends
  (kill -9 included), so a lock is never stale. A second process finds it held and skips the run.
- **What the tool deletes.** Only its own files (``RUN_FILES``, ``checkpoints/model_epoch*.pt``
  and its temporary files), only under the lock, and only to start a run afresh. Files of the
  user's beside them stay.

The lock is an ``flock`` on a local or NFS file system (Linux emulates it there with fcntl locks).
"""

from __future__ import annotations

import errno
import fcntl
import glob
import os
import time
from typing import Optional

from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.files import TEMP_PREFIX, DiskWriteError, atomic_write_json, read_json
from spinup_poison.utils.results import STATUS_FILE, read_status

MARKER_FILE = ".spinup_poison_run"
LOCK_FILE = ".lock"
CHECKPOINT_FILE = "resume.pt"
# Every file the tool writes in a run directory (besides the marker, the lock and checkpoints/).
RUN_FILES = (
    "config.json",
    "progress.txt",
    STATUS_FILE,
    "summary.json",
    CHECKPOINT_FILE,
    "model_best.pt",
    "model_final.pt",
    "medium.json",
)
CHECKPOINTS_DIR = "checkpoints"


class RunBusy(ConfigError):
    """Another process holds the run's lock (it is training it now)."""


def ownership(path: str) -> str:
    """Who a run directory belongs to: 'missing', 'empty', 'ours' (the marker), 'legacy' (a run of
    an older version, before the marker), 'foreign' (anything else) or 'file' (not a directory).

    Args:
        path: the directory.
    """
    if not os.path.lexists(path):
        return "missing"
    if not os.path.isdir(path):
        return "file"
    if os.path.isfile(os.path.join(path, MARKER_FILE)):
        return "ours"
    # Another process's marker being written (``atomic_write``'s temporary file, then a rename)
    # is a directory being claimed now, not someone else's files: its lock decides who trains.
    names = {n for n in os.listdir(path) if not (n.startswith(TEMP_PREFIX) and n.endswith(MARKER_FILE))}
    if not names:
        return "empty"
    if "config.json" in names and names & {STATUS_FILE, "summary.json"}:
        try:
            config = read_json(os.path.join(path, "config.json"))
        except (OSError, ValueError):
            return "foreign"
        if isinstance(config, dict) and {"algo", "env", "seed"} <= set(config):
            return "legacy"
    return "foreign"


def check_ownable(path: str, flag: str = "--output_dir") -> None:
    """A ConfigError unless the tool may make or use ``path`` as a run directory (missing, empty,
    ours, or an older version's run); nothing is written.

    Args:
        path: the run directory.
        flag: the option that named it, for the message.
    """
    owner = ownership(path)
    if owner == "file":
        raise ConfigError(f"{flag} {path} is a file, not a directory; choose another {flag}")
    if owner == "foreign":
        raise ConfigError(
            f"{path} was not made by spinup_poison (it holds other files and no run marker); "
            f"choose another {flag}, or an empty or new directory"
        )


def check_writable(path: str) -> None:
    """A ConfigError unless the run directory ``path`` can be made and written: its nearest existing
    ancestor is a directory this process may write into. Nothing is written.

    Args:
        path: a run directory, which may not exist yet.
    """
    probe = os.path.abspath(path)
    while not os.path.lexists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise ConfigError(f"cannot make the run directory {path}: {probe} is a file")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError(
            f"cannot write the run directory {path}: {probe} is not writable (permissions, read-only)"
        )


def write_marker(path: str, identity: dict) -> None:
    """Make ``path`` (if needed) and mark it as the tool's run directory (atomically; kept if it
    is there already).

    Args:
        path: the run directory.
        identity: what the marker records of the run (its name, learner, env, seed).
    """
    marker = os.path.join(path, MARKER_FILE)
    if not os.path.isfile(marker):
        atomic_write_json(marker, {"tool": "spinup_poison", **identity})


class RunLock:
    """The exclusive lock on a run directory, held by the process that trains the run.

    Args:
        path: the run directory (already marked, see ``claim``).
        wait: seconds to keep trying while another process holds it (0: try once).
    """

    def __init__(self, path: str, wait: float = 0.5):
        self.path = path
        lock_path = os.path.join(path, LOCK_FILE)
        try:
            self.fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise ConfigError(f"cannot lock {path}: {e.strerror}") from None
        deadline = time.monotonic() + wait
        while True:
            try:
                fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as e:
                if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    os.close(self.fd)
                    raise ConfigError(f"cannot lock {path}: {e.strerror}") from None
                if time.monotonic() >= deadline:  # a probe (``holder``) holds it for microseconds only
                    pid = _read_pid(self.fd)
                    os.close(self.fd)
                    who = f"process {pid}" if pid else "another process"
                    raise RunBusy(f"{path} is being trained now by {who}; wait for it or stop it") from None
                time.sleep(0.05)
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, f"{os.getpid()}\n".encode(), 0)  # for the message of a second command

    def release(self) -> None:
        """Drop the lock (also dropped by the OS when the process ends)."""
        if self.fd is not None:
            try:
                os.close(self.fd)
            finally:
                self.fd = None


def claim(path: str, identity: dict) -> RunLock:
    """Take a run directory for this process before anything of the run is written: check that the
    tool owns it (or may make it), make and mark it, and lock it. Raises ``RunBusy`` when another
    process trains it, a ConfigError when it is not the tool's.

    Args:
        path: the run directory.
        identity: what the marker records of the run.
    """
    check_ownable(path)
    try:
        write_marker(path, identity)
    except (OSError, DiskWriteError) as e:  # say where, in one line
        raise ConfigError(f"cannot make the run directory {path}: {e}") from None
    return RunLock(path)


def holder(path: str) -> Optional[int]:
    """The pid of the process that holds the run's lock (0 when it cannot be read), or None when
    none does. Reads only; the probe holds the lock for microseconds when it is free."""
    lock_path = os.path.join(path, LOCK_FILE)
    try:
        fd = os.open(lock_path, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return _read_pid(fd) or 0
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _read_pid(fd: int) -> int:
    try:
        return int(os.pread(fd, 32, 0).decode().strip() or 0)
    except (OSError, ValueError):
        return 0


def clear_run_files(path: str) -> None:
    """Delete the tool's own files of a run (to start it afresh); the user's files beside them, the
    marker and the lock stay. Call it only while holding the run's lock.

    Args:
        path: the run directory.
    """
    doomed = [os.path.join(path, n) for n in RUN_FILES]
    doomed += glob.glob(os.path.join(path, CHECKPOINTS_DIR, "model_epoch*.pt"))
    doomed += glob.glob(os.path.join(path, TEMP_PREFIX + "*"))
    for f in doomed:
        if os.path.isfile(f):
            os.unlink(f)
    ckpt_dir = os.path.join(path, CHECKPOINTS_DIR)
    if os.path.isdir(ckpt_dir) and not os.listdir(ckpt_dir):
        os.rmdir(ckpt_dir)


def run_state(run_dir: str) -> str:
    """What a run directory holds, from its files alone (``holder`` says whether it runs now):

    - 'finished': its summary.json;
    - 'damaged': its status says finished but summary.json is gone, or a checkpoint without the
      progress.txt it continues;
    - 'failed': its status says failed (the error and epoch are in status.json);
    - 'resumable': a checkpoint (resume.pt) of an unfinished run;
    - 'unfinished': stopped before its first checkpoint (nothing to resume from);
    - 'new': no run yet.

    Args:
        run_dir: the run directory.
    """
    has = lambda name: os.path.isfile(os.path.join(run_dir, name))  # noqa: E731
    if has("summary.json"):
        return "finished"
    state = (read_status(run_dir) or {}).get("state")
    if state == "finished":
        return "damaged"
    if state == "failed":
        return "failed"
    if has(CHECKPOINT_FILE):
        return "resumable" if has("progress.txt") else "damaged"
    if has("progress.txt") or has("config.json") or has(STATUS_FILE):
        return "unfinished"
    return "new"


def damage(run_dir: str) -> str:
    """Why a 'damaged' run cannot be reused or resumed, in a few words."""
    if (read_status(run_dir) or {}).get("state") == "finished":
        return "its status says finished but its summary.json is missing"
    return "its checkpoint has no progress.txt beside it"


def describe_failure(run_dir: str) -> str:
    """The one-line error and epoch a failed run's status.json records."""
    status = read_status(run_dir) or {}
    error = status.get("error") or "no error recorded"
    epoch = status.get("epoch")
    return f"{error}" + (f", in epoch {epoch}" if epoch else "")


def dump_identity(cfg_values: dict, run_dir: str) -> dict:
    """What a run's marker records: its directory's name, learner, env and seed."""
    return {
        "run": os.path.basename(os.path.abspath(run_dir)),
        "algo": cfg_values.get("algo"),
        "env": cfg_values.get("env"),
        "seed": cfg_values.get("seed"),
    }
