"""Atomic file writes: a reader (or a killed run) never sees half a file.

Every write goes to a temporary file beside its target, is flushed and fsynced, then renamed over
it, so the previous version survives any failure while writing. A failure of the disk itself (full,
read-only, gone) is a ``DiskWriteError``: an ``Interruption``, which stops a run as Ctrl-C does
(unfinished and resumable from its last good checkpoint, never marked failed).
"""

from __future__ import annotations

import io
import json
import math
import os
import tempfile

import torch


class Interruption(BaseException):
    """Stops a run as Ctrl-C does: it stays unfinished and resumes from its last checkpoint when
    the same command runs again; it is never marked failed. A ``BaseException``, like
    ``KeyboardInterrupt``, so that no handler of a run's own errors (``except Exception``) takes it
    for a failure of the run."""


class DiskWriteError(Interruption):
    """A file could not be written (disk full, read-only, removed): ``disk full or unwritable: PATH``.

    Args:
        path: the file being written.
        reason: what the system said (``No space left on device``).
    """

    def __init__(self, path: str, reason: str):
        super().__init__(path, reason)  # both in args, so the error pickles (a worker returns it)
        self.path, self.reason = path, reason

    def __str__(self) -> str:
        return f"disk full or unwritable: {self.path} ({self.reason})"

    @classmethod
    def of(cls, path: str, error: BaseException) -> "DiskWriteError":
        """The error for ``path`` from the OSError (or other error) that writing it raised."""
        first = (str(error).splitlines() or [type(error).__name__])[0]
        return cls(path, getattr(error, "strerror", None) or first)


class OutputClosed(Interruption):
    """The terminal or pipe the run prints to was closed (``... | head``)."""

    def __init__(self, stream: str = "stdout"):
        super().__init__(stream)
        self.stream = stream

    def __str__(self) -> str:
        return f"{self.stream} was closed"


# The name prefix of atomic_write's temporary files (run directories know them as the tool's own).
TEMP_PREFIX = ".tmp_"


def atomic_write(path: str, write) -> None:
    """Call ``write(f)`` on a binary temporary file beside ``path``, then rename it to ``path``.

    An OSError while creating, writing, syncing or renaming is raised as a ``DiskWriteError``; the
    file at ``path`` is then unchanged and no temporary file is left behind.

    Args:
        path: the file to write.
        write: ``write(f)`` writes the whole content to the binary file object ``f``.
    """
    d = os.path.dirname(os.path.abspath(path))
    tmp = None
    try:
        os.makedirs(d, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=d, prefix=TEMP_PREFIX, suffix=os.path.basename(path))
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; results are meant to be shared
        os.replace(tmp, path)
    except OSError as e:
        _remove(tmp)
        raise DiskWriteError.of(path, e) from None
    except BaseException:
        _remove(tmp)
        raise


def _remove(tmp) -> None:
    if tmp is not None and os.path.exists(tmp):
        try:
            os.unlink(tmp)
        except OSError:
            pass


def atomic_write_json(path: str, obj) -> None:
    """Write ``obj`` as JSON atomically; non-finite floats (nan, inf) are written as ``null``, so
    the file is valid JSON for every reader (``results.load_summary`` reads them back as nan)."""
    text = json.dumps(finite_or_null(obj), indent=2, sort_keys=False, default=_json_default, allow_nan=False)
    atomic_write(path, lambda f: f.write((text + "\n").encode()))


def finite_or_null(obj):
    """``obj`` with every non-finite float (nan, inf, numpy's too) replaced by None, recursively."""
    if isinstance(obj, dict):
        return {k: finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_null(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):  # numpy and torch values
        return finite_or_null(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def atomic_write_text(path: str, text: str) -> None:
    """Write ``text`` to ``path`` atomically (a temporary file, flushed and fsynced, then renamed)."""
    atomic_write(path, lambda f: f.write(text.encode()))


def atomic_torch_save(path: str, obj) -> None:
    """``torch.save(obj)`` to ``path`` atomically. The object is serialised in memory first, so an
    object that cannot be saved raises its own error (a pickling error), and only the disk's own
    errors become a ``DiskWriteError`` (torch's file writer reports a full disk as a RuntimeError)."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    atomic_write(path, lambda f: f.write(buffer.getbuffer()))


def _json_default(o):
    if hasattr(o, "item"):
        return o.item()
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)


def read_json(path: str):
    with open(path) as f:
        return json.load(f)
