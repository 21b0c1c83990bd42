"""MPI helpers that degrade to single-process no-ops when mpi4py is absent or one rank runs.

``--cpu 1`` never imports mpi4py, so a plain install needs no MPI at all.
"""
from __future__ import annotations

import os

import numpy as np

_COMM = None


def comm():
    """The world communicator, or None when not launched under mpiexec with several ranks."""
    global _COMM
    if _COMM is None:
        if int(os.environ.get("PMI_SIZE", os.environ.get("OMPI_COMM_WORLD_SIZE", "1"))) <= 1:
            return None
        from mpi4py import MPI

        _COMM = MPI.COMM_WORLD
    return _COMM


def proc_id() -> int:
    c = comm()
    return 0 if c is None else c.Get_rank()


def num_procs() -> int:
    c = comm()
    return 1 if c is None else c.Get_size()


def allreduce_sum(x):
    """Sum of a scalar or array over ranks (identity on one rank)."""
    c = comm()
    arr = np.asarray(x, dtype=np.float64)
    if c is None:
        return arr if arr.ndim else float(arr)
    from mpi4py import MPI

    out = np.zeros_like(arr)
    c.Allreduce(np.ascontiguousarray(arr), out, op=MPI.SUM)
    return out if out.ndim else float(out)


def allreduce_max(x):
    c = comm()
    arr = np.asarray(x, dtype=np.float64)
    if c is None:
        return arr if arr.ndim else float(arr)
    from mpi4py import MPI

    out = np.zeros_like(arr)
    c.Allreduce(np.ascontiguousarray(arr), out, op=MPI.MAX)
    return out if out.ndim else float(out)


def gather_values(values) -> list:
    """Every rank's list of values, concatenated (in rank order) on every rank."""
    c = comm()
    if c is None:
        return list(values)
    return [v for part in c.allgather(list(values)) for v in part]


def mean_std_min_max(values) -> tuple[float, float, float, float]:
    """Statistics of values pooled across ranks."""
    vals = np.asarray(gather_values(values), dtype=np.float64)
    if vals.size == 0:
        return (float("nan"),) * 4
    return float(vals.mean()), float(vals.std()), float(vals.min()), float(vals.max())
