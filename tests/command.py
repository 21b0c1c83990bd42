"""The command line for tests, two ways: in this process through ``spinup_poison.run.main`` (the
command's own path from its arguments to its exit status, without a new interpreter's 3 s of
imports), or in a real process (what a shell sees, including anything an import prints to stderr).
Each test file about errors keeps a few real-process cases; the rest run in-process."""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys
from dataclasses import dataclass


@dataclass
class Finished:
    """What a command left: its exit status and what it printed."""

    returncode: int
    stdout: str
    stderr: str


def run_command(args, real_process: bool = False, cwd=None, env=None, timeout: float = 120) -> Finished:
    """``python -m spinup_poison.run ARGS``, in this process unless ``real_process``.

    Args:
        args: the command's arguments (``str`` of each is passed).
        real_process: run it in a fresh interpreter (``env`` asks for one too).
        cwd: the working folder it runs in.
        env: the process's environment.
        timeout: seconds before a real process is killed.
    """
    argv = [str(a) for a in args]
    if real_process or env is not None:
        proc = subprocess.run(
            [sys.executable, "-m", "spinup_poison.run", *argv],
            capture_output=True,
            text=True,
            cwd=cwd,
            env=env,
            timeout=timeout,
        )
        return Finished(proc.returncode, proc.stdout, proc.stderr)
    from spinup_poison.run import main

    out, err = io.StringIO(), io.StringIO()
    here = contextlib.chdir(cwd) if cwd is not None else contextlib.nullcontext()
    with here, contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return Finished(status, out.getvalue(), err.getvalue())
