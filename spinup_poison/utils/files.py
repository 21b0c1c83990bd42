"""Atomic file writes: a reader (or a killed run) never sees half a file."""

from __future__ import annotations

import json
import os
import tempfile

import torch


def atomic_write(path: str, write) -> None:
    """Call ``write(f)`` on a binary temporary file beside ``path``, then rename it to ``path``."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp_", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; results are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_json(path: str, obj) -> None:
    atomic_write(
        path,
        lambda f: f.write(
            (json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n").encode()
        ),
    )


def atomic_write_text(path: str, text: str) -> None:
    """Write ``text`` to ``path`` atomically (a temporary file, flushed and fsynced, then renamed)."""
    atomic_write(path, lambda f: f.write(text.encode()))


def atomic_torch_save(path: str, obj) -> None:
    atomic_write(path, lambda f: torch.save(obj, f))


def _json_default(o):
    if hasattr(o, "item"):
        return o.item()
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)


def read_json(path: str):
    with open(path) as f:
        return json.load(f)
