"""Atomic file writes: a reader (or a killed run) never sees half a file.

Every write goes to a temporary file beside its target, is flushed and fsynced, then renamed over
it, so the previous version survives any failure while writing. A failure of the disk itself (full,
read-only, gone) is a ``DiskWriteError``: an ``Interruption``, which stops a run as Ctrl-C does
(unfinished and resumable from its last good checkpoint, never marked failed).

The ``.pt`` files the tool writes (checkpoints, models) hold tensors and plain data only, and are
read back as such (``read_torch``): a file in a run directory is untrusted input, and unpickling
anything else could run code.
"""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
import warnings

import numpy as np
import torch

from spinup_poison.utils.config import ConfigError

# What ``read_torch`` allows beyond torch's own tensors and plain Python data: numpy's arrays and
# scalars of numbers and booleans (observations, actions, a defence's window, a buffer's flags), by
# the functions and classes their pickles name. None of them runs code of the file's choosing.
NUMPY_GLOBALS = [
    np.ndarray,
    np.dtype,
    np.zeros(0).__reduce__()[0],  # numpy's array reconstructor (its module moved in numpy 2)
    np.float64(0).__reduce__()[0],  # numpy's scalar constructor
    *(type(np.dtype(c)) for c in "?bhilqBHILQefd"),  # the dtype classes of bool, ints and floats
]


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


def nearest_existing(path: str) -> str:
    """The nearest of ``path`` and its ancestors that exists (a link counts as existing): where a
    directory that is not made yet would be made, for the checks that it can be.

    Args:
        path: a path that may not exist yet.
    """
    probe = os.path.abspath(path)
    while not os.path.lexists(probe):
        probe = os.path.dirname(probe)
    return probe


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
    object that cannot be saved raises its own error (a pickling error, or a TypeError for one that
    ``read_torch`` could not read back), and only the disk's own errors become a ``DiskWriteError``
    (torch's file writer reports a full disk as a RuntimeError)."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    buffer.seek(0)  # the check reads data.pkl alone, not the tensors' bytes
    with torch.serialization.safe_globals(NUMPY_GLOBALS):
        others = torch.serialization.get_unsafe_globals_in_checkpoint(buffer)
    if others:  # e.g. a user's attacker object without ``state()``: such a file would be refused
        raise TypeError(f"it holds objects, not only tensors and plain data: {', '.join(sorted(others))}")
    atomic_write(path, lambda f: f.write(buffer.getbuffer()))


def read_torch(path: str, mmap: bool = False):
    """A ``.pt`` file as tensors and plain data only (``torch.load(weights_only=True)``, with
    ``NUMPY_GLOBALS``), on the CPU: a crafted file cannot run code through it. A file that pickles
    anything else is a ``pickle.UnpicklingError``; torch's warnings on the way (a foreign pickle
    protocol) are not shown, since the caller reports the failure in one line.

    Args:
        path: the file.
        mmap: map the tensors' bytes instead of reading them (a check of the file's contents).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with torch.serialization.safe_globals(NUMPY_GLOBALS):
            return torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)


def _json_default(o):
    if hasattr(o, "item"):
        return o.item()
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)


class DamagedFile(ConfigError):
    """A record of the tool's (a run's config, status or summary) that does not read back as the
    tool writes it; the message is one line naming the file, what is wrong and what to do."""


class _TooDeep(json.JSONDecodeError):
    """JSON nested too deeply for Python's parser (``json`` itself raises RecursionError)."""


def read_json(path: str):
    """The JSON value in ``path``. A file that is not JSON raises ``json.JSONDecodeError`` (a
    ValueError), and so does one nested too deeply to parse (``[[[...`` 100,000 deep, where
    ``json`` raises RecursionError), so a reader that handles a damaged file handles that one too."""
    with open(path) as f:
        text = f.read()
    try:
        return json.loads(text)
    except RecursionError:
        raise _TooDeep("nested too deeply to read", text, 0) from None


_JSON_KINDS = {list: "an array", str: "a string", int: "a number", float: "a number", bool: "true or false"}


def read_json_object(path: str, fix: str = "") -> dict:
    """The JSON object in ``path``, as every record of a run holds (config, status, summary). A file
    that is not JSON, is nested too deeply to read, or holds another value (an array, a number) is
    a ``DamagedFile``: one line naming the file and what is wrong, then ``fix``. A missing or
    unreadable file raises its OSError.

    Args:
        path: the file.
        fix: what the user can do about a damaged one (appended after ``; ``).
    """
    try:
        value = read_json(path)
    except _TooDeep:
        raise damaged_file(path, "JSON nested too deeply to read", fix) from None
    except json.JSONDecodeError as e:
        where = f"{e.msg} at line {e.lineno} column {e.colno}"
        raise damaged_file(path, f"not valid JSON: {where}", fix) from None
    except UnicodeDecodeError:
        raise damaged_file(path, "not text (not UTF-8)", fix) from None
    if not isinstance(value, dict):
        kind = "null" if value is None else _JSON_KINDS.get(type(value), type(value).__name__)
        raise damaged_file(path, f"it holds {kind}, not a JSON object", fix)
    return value


def damaged_file(path: str, problem: str, fix: str = "") -> DamagedFile:
    """The one-line error for a damaged record: ``PATH is damaged: PROBLEM; FIX``.

    Args:
        path: the file.
        problem: what is wrong with it, in a few words.
        fix: what the user can do ('' for nothing to add).
    """
    return DamagedFile(f"{path} is damaged: {problem}" + (f"; {fix}" if fix else ""))
