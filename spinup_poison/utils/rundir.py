"""Run directories are the user's data: the tool owns, locks and deletes only what it made.

- **Ownership.** A run directory carries a marker (``.spinup_poison_run``, JSON: the tool, the
  run's name, learner, env and seed) written when the tool first writes there. A directory
  without it is never written into, reused or cleared ("DIR was not made by spinup_poison"),
  except an empty one and a run directory of older versions (a ``config.json`` naming a learner
  beside a ``status.json`` or ``summary.json``), which the tool adopts by writing the marker.
- **No links.** A run directory is untrusted input: the tool never reads, writes or deletes
  through a symbolic link in it. A directory in which any of the tool's own names (``OWN_NAMES``:
  the marker, the lock, ``checkpoints/``, the records of ``RUN_FILES``, a checkpoint in
  ``checkpoints/``) is a link is refused in one line naming the link (``check_no_links``), before
  anything is written or deleted; the lock is opened with ``O_NOFOLLOW``, and what decides a
  directory's state or what is deleted looks at the names themselves (``lstat``), never at what a
  link points to. The run directory itself may be a link: the user named it.
- **One writer.** A process that trains a run holds an exclusive OS lock on its ``.lock`` file
  (``flock``) for the run's whole life; the OS drops it when the process ends, however it ends
  (kill -9 included), so a lock is never stale. A second process finds it held and skips the run.
  A command that adds a record to a run (``medium``'s medium.json) takes the same lock
  (``lock_existing``), so it never writes into a run being trained.
- **What the tool deletes.** Only its own files (``RUN_FILES``, ``checkpoints/model_epoch*.pt``
  and its temporary files), only under the lock, and only to start a run afresh. Files of the
  user's beside them stay.

The lock is an ``flock`` on a local or NFS file system (Linux emulates it there with fcntl locks).
"""

from __future__ import annotations

import errno
import fcntl
import fnmatch
import glob
import os
import stat
import time
from typing import Optional

from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.files import (
    TEMP_PREFIX,
    DiskWriteError,
    atomic_write_json,
    nearest_existing,
    read_json,
)
from spinup_poison.utils.results import STATUS_FILE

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
CHECKPOINT_MODELS = "model_epoch*.pt"  # in checkpoints/
# The trackers' folders (utils/tracking.py): written into, never deleted by the tool.
TENSORBOARD_DIR, WANDB_DIR = "tensorboard", "wandb"
# Every name the tool gives an entry of a run directory: none of them may be a link.
OWN_NAMES = (MARKER_FILE, LOCK_FILE, CHECKPOINTS_DIR, *RUN_FILES, TENSORBOARD_DIR, WANDB_DIR)


class RunBusy(ConfigError):
    """Another process holds the run's lock (it is training it now)."""


def is_regular(path: str) -> bool:
    """Whether ``path`` is itself a regular file (``lstat``: a link to one is not)."""
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def _is_real_dir(path: str) -> bool:
    """Whether ``path`` is itself a directory (a link to one is not)."""
    try:
        return stat.S_ISDIR(os.lstat(path).st_mode)
    except OSError:
        return False


def link_refusal(link: str, flag: str = "--output_dir") -> ConfigError:
    """The one-line refusal of a folder of the tool's that holds the link ``link``."""
    return ConfigError(
        f"{link} is a symbolic link: spinup_poison never reads, writes or deletes through a link in a "
        f"folder it owns; nothing written: remove the link, or choose another {flag}"
    )


def check_no_links(path: str, flag: str = "--output_dir", names: tuple = OWN_NAMES) -> None:
    """A ConfigError naming the first of the tool's names in the folder ``path`` that is a symbolic
    link (for a run directory, also a checkpoint in ``checkpoints/``); reads only names, never what
    a link points to.

    Args:
        path: the folder (a run directory, or another output folder of the tool's).
        flag: the option that named it, for the message.
        names: the tool's own names in it (default: a run directory's, ``OWN_NAMES``).
    """
    for name in names:
        entry = os.path.join(path, name)
        if os.path.islink(entry):
            raise link_refusal(entry, flag)
    ckpt_dir = os.path.join(path, CHECKPOINTS_DIR)
    if CHECKPOINTS_DIR in names and _is_real_dir(ckpt_dir):
        try:
            entries = sorted(os.listdir(ckpt_dir))
        except OSError:  # unreadable: nothing can be read through it either
            return
        for n in entries:
            if fnmatch.fnmatch(n, CHECKPOINT_MODELS) and os.path.islink(os.path.join(ckpt_dir, n)):
                raise link_refusal(os.path.join(ckpt_dir, n), flag)


def ownership(path: str) -> str:
    """Who a run directory belongs to: 'missing', 'empty', 'ours' (the marker), 'legacy' (a run of
    an older version, before the marker), 'foreign' (anything else) or 'file' (not a directory).
    A marker or config.json that is a link counts as none (``check_no_links`` names it).

    Args:
        path: the directory.
    """
    if not os.path.lexists(path):
        return "missing"
    if not os.path.isdir(path):
        return "file"
    if is_regular(os.path.join(path, MARKER_FILE)):
        return "ours"
    # Another process's marker being written (``atomic_write``'s temporary file, then a rename)
    # is a directory being claimed now, not someone else's files: its lock decides who trains.
    names = {n for n in os.listdir(path) if not (n.startswith(TEMP_PREFIX) and n.endswith(MARKER_FILE))}
    if not names:
        return "empty"
    config_path = os.path.join(path, "config.json")
    if is_regular(config_path) and names & {STATUS_FILE, "summary.json"}:
        try:
            config = read_json(config_path)
        except (OSError, ValueError):
            return "foreign"
        if isinstance(config, dict) and {"algo", "env", "seed"} <= set(config):
            return "legacy"
    return "foreign"


def check_ownable(path: str, flag: str = "--output_dir", owner: Optional[str] = None) -> None:
    """A ConfigError unless the tool may make or use ``path`` as a run directory (missing, empty,
    ours, or an older version's run, and none of the tool's names in it a link); nothing is written.

    Args:
        path: the run directory.
        flag: the option that named it, for the message.
        owner: its ``ownership``, when the caller read it already (``store.RunState``).
    """
    owner = owner or ownership(path)
    if owner == "file":
        raise ConfigError(f"{flag} {path} is a file, not a directory; choose another {flag}")
    if owner != "missing":
        check_no_links(path, flag)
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
    probe = nearest_existing(path)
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
    if not is_regular(marker):
        atomic_write_json(marker, {"tool": "spinup_poison", **identity})  # a rename: never through a link


class RunLock:
    """The exclusive lock on a run directory, held by the process that trains the run.

    Args:
        path: the run directory (already marked, see ``claim``).
        wait: seconds to keep trying while another process holds it (0: try once).
        flag: the option that named the directory, for the messages.
    """

    def __init__(self, path: str, wait: float = 0.5, flag: str = "--output_dir"):
        self.path = path
        lock_path = os.path.join(path, LOCK_FILE)
        # O_NOFOLLOW: a .lock that is a link must not get the file it points to truncated to a pid;
        # O_NONBLOCK: a FIFO in its place must not hang the open.
        mode = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK
        try:
            self.fd = os.open(lock_path, mode, 0o644)
        except OSError as e:
            if e.errno == errno.ELOOP:
                raise link_refusal(lock_path, flag) from None
            raise ConfigError(f"cannot lock {path}: {e.strerror}") from None
        info = os.fstat(self.fd)
        if not stat.S_ISREG(info.st_mode):
            os.close(self.fd)
            raise ConfigError(
                f"{lock_path} is not a regular file, so not the tool's lock; nothing written: remove it, "
                f"or choose another {flag}"
            )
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
                    raise RunBusy(
                        f"{path} is being trained now by {holder_name(pid)}; wait for it or stop it"
                    ) from None
                time.sleep(0.05)
        # The pid, for the message of a second command; not into a lock with other names (a hard
        # link: a backup's snapshot, or a file of someone else's), whose contents are not only ours.
        if info.st_nlink == 1:
            os.ftruncate(self.fd, 0)
            os.pwrite(self.fd, f"{os.getpid()}\n".encode(), 0)

    def release(self) -> None:
        """Drop the lock (also dropped by the OS when the process ends)."""
        if self.fd is not None:
            try:
                os.close(self.fd)
            finally:
                self.fd = None


def claim(path: str, identity: dict) -> RunLock:
    """Take a run directory for this process before anything of the run is written: check that the
    tool owns it (or may make it) and that it holds no link, make and mark it, and lock it. Raises
    ``RunBusy`` when another process trains it, a ConfigError when it is not the tool's.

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


def lock_existing(path: str, flag: str = "RUN_DIR") -> RunLock:
    """Lock a run directory the tool made, to add a record beside its run (``medium``): it must
    exist and be the tool's (the marker, or an older version's run, which is then adopted: marked)
    and hold no link. Raises ``RunBusy`` while a process trains it, a ConfigError (one line,
    nothing written) otherwise.

    Args:
        path: the run directory.
        flag: how the command names it, for the messages.
    """
    owner = ownership(path)
    if owner == "missing":
        raise ConfigError(f"{path}: no such run directory")
    if owner == "file":
        raise ConfigError(f"{flag} {path} is a file, not a run directory")
    check_no_links(path, flag)
    if owner not in ("ours", "legacy"):
        raise ConfigError(
            f"{path} is not a run directory of spinup_poison (no run marker, and not a run of an older "
            f"version); nothing written: give a run directory the tool made"
        )
    if owner == "legacy":
        try:
            write_marker(path, dump_identity(read_json(os.path.join(path, "config.json")), path))
        except (OSError, ValueError, DiskWriteError) as e:
            raise ConfigError(f"cannot mark the run directory {path}: {e}") from None
    return RunLock(path, flag=flag)


def holder(path: str) -> Optional[int]:
    """The pid of the process that holds the run's lock (0 when it cannot be read), or None when
    none does. Reads only; the probe holds the lock for microseconds when it is free; a lock that
    is a link is no lock (never opened through it)."""
    lock_path = os.path.join(path, LOCK_FILE)
    try:
        fd = os.open(lock_path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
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


def holder_name(pid: Optional[int]) -> str:
    """How a message names the process that holds a run's lock: ``process PID``, or ``another
    process`` when its pid cannot be read (0)."""
    return f"process {pid}" if pid else "another process"


def _read_pid(fd: int) -> int:
    try:
        return int(os.pread(fd, 32, 0).decode().strip() or 0)
    except (OSError, ValueError):
        return 0


def clear_run_files(path: str) -> None:
    """Delete the tool's own files of a run (to start it afresh); the user's files beside them, the
    marker and the lock stay. Call it only while holding the run's lock. A directory holding a link
    among the tool's names is refused (``check_no_links``) and nothing is deleted; only regular
    files are ever deleted, and never in a folder a link points to.

    Args:
        path: the run directory.
    """
    check_no_links(path)
    ckpt_dir = os.path.join(path, CHECKPOINTS_DIR)
    doomed = [os.path.join(path, n) for n in RUN_FILES]
    if _is_real_dir(ckpt_dir):
        doomed += glob.glob(os.path.join(glob.escape(ckpt_dir), CHECKPOINT_MODELS))
    doomed += glob.glob(os.path.join(glob.escape(path), TEMP_PREFIX + "*"))
    for f in doomed:
        if is_regular(f):
            os.unlink(f)
    if _is_real_dir(ckpt_dir) and not os.listdir(ckpt_dir):
        os.rmdir(ckpt_dir)


def dump_identity(cfg_values: dict, run_dir: str) -> dict:
    """What a run's marker records: its directory's name, learner, env and seed."""
    return {
        "run": os.path.basename(os.path.abspath(run_dir)),
        "algo": cfg_values.get("algo"),
        "env": cfg_values.get("env"),
        "seed": cfg_values.get("seed"),
    }
