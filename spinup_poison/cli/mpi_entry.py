"""Starting a run's MPI ranks yourself: ``python -m spinup_poison.cli.mpi_entry PAYLOAD.json | ALGO ...``.

``--cpu N`` launches its ranks itself (``algos.ranks.launch_on_ranks`` runs ``mpiexec -n N python -m
spinup_poison.algos.ranks PAYLOAD.json``). On a cluster the ranks can also be started directly, by
payload file or by flags::

    srun -n 8 python -m spinup_poison.cli.mpi_entry payload.json
    srun -n 8 python -m spinup_poison.cli.mpi_entry ppo --env Hopper-v5 --seed 0

(with flags, ``--cpu`` defaults to the number of ranks started; ``--import MODULE`` imports a user's
modules on every rank first).
"""

from __future__ import annotations

import sys

from spinup_poison.algos import make_config
from spinup_poison.algos.ranks import config_from_payload, train_on_this_rank
from spinup_poison.cli.algo import parse_algo_args
from spinup_poison.utils import mpi
from spinup_poison.utils.config import ConfigError
from spinup_poison.utils.plugins import load_plugins, split_imports

USAGE = (
    "usage: python -m spinup_poison.cli.mpi_entry PAYLOAD.json "
    "| ALGO [--import MODULE ...] [--option value ...]"
)


def config_from_flags(argv: list[str]):
    """The config of one MPI run given as ``ALGO --option value ...`` (one value per option), once
    the modules of its ``--import`` are imported (the learner and the options may be theirs).

    Args:
        argv: the learner's name, then its flags.
    """
    imports, argv = split_imports(argv)
    load_plugins(imports)
    if not argv:
        raise ConfigError(USAGE)
    algo, rest = argv[0], argv[1:]
    options, grid, _ = parse_algo_args(algo, rest)
    if grid:
        raise ConfigError(f"grid options ({', '.join('--' + k for k in grid)}) do not apply to one MPI run")
    several = [k for k, v in options.items() if len(v) != 1]
    if several:
        raise ConfigError(
            f"one MPI run takes one value per option; several given for "
            f"{', '.join('--' + k for k in several)} (use the grid, python -m spinup_poison.run)"
        )
    values = {k: v[0] for k, v in options.items()}
    values.setdefault("cpu", mpi.num_procs())
    return make_config(algo, **values, imports=imports)


def main(argv=None) -> int:
    """Train one run on this rank; returns the exit status.

    Args:
        argv: a payload file (``{"algo": ..., "config": {...}}``) or ``ALGO --option value ...``.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if not argv:
            raise ConfigError(USAGE)
        cfg = config_from_payload(argv[0]) if argv[0].endswith(".json") else config_from_flags(argv)
    except ConfigError as e:
        if mpi.proc_id() == 0:
            print(f"error: {e}", file=sys.stderr, flush=True)
        return 2
    return train_on_this_rank(cfg)


if __name__ == "__main__":
    sys.exit(main())
