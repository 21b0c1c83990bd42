"""``--backend ray``: a grid's packs as Ray tasks, on this machine or on a Ray cluster.

Every pack (a run alone is a pack of one) is one Ray task asking for one CPU (a PPO run with
``--cpu N`` asks for N). Ray retries a task whose worker process dies (``max_retries``); the
retried task trains its runs again in the same run directories. The driver prints the runs'
progress lines (sent through a Ray queue), the same progress bar and the same final table as
the local backend.

Ray is an optional dependency (``pip install -e '.[ray]'``), imported here only when this backend
is used. On this machine Ray starts with usage statistics off, no dashboard, and bound to the
loopback address; ``--ray_address auto`` or ``HOST:PORT`` joins a running cluster instead, whose
nodes must all see ``--data_dir`` (shared storage; see docs/cluster.md).
"""

from __future__ import annotations

import os
import signal
import threading
from typing import Callable, Optional

from spinup_poison.utils.config import ConfigError

RETRIES = 3  # attempts after a worker process dies


def start_ray(address: Optional[str], num_cpus: Optional[int] = None):
    """Connect to Ray: start a local instance (``address`` None) or join ``address`` (``auto``,
    ``HOST:PORT``). Returns the ray module.

    Args:
        address: where the cluster is; None starts one here with this machine's cores.
        num_cpus: CPUs of a local instance (default: all cores).
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # this machine sends nothing anywhere
    try:
        import ray  # optional dependency: the ray extra
    except ImportError:
        raise ConfigError("--backend ray needs Ray: pip install -e '.[ray]'") from None
    if ray.is_initialized():
        return ray
    kwargs = dict(include_dashboard=False, configure_logging=False, log_to_driver=True)
    main = threading.current_thread() is threading.main_thread()
    ours = signal.getsignal(signal.SIGTERM) if main else None
    if address:
        ray.init(address=address, **kwargs)
    else:
        ray.init(num_cpus=num_cpus or os.cpu_count(), _node_ip_address="127.0.0.1", **kwargs)
    if callable(ours):  # run.main's clean stop, not Ray's stack dump; Ray ends its tasks at exit
        signal.signal(signal.SIGTERM, ours)
    return ray


def run_packs_on_ray(
    run_pack: Callable,
    algo: str,
    packs: list[list[dict]],
    cpus: list[int],
    on_line: Callable[[str], None],
    on_done: Callable[[int, list], None],
    address: Optional[str] = None,
) -> None:
    """Run every pack as a Ray task; call ``on_done(pack_index, outcomes)`` as each finishes.

    Args:
        run_pack: ``run_pack(algo, options, lines)`` (``cli.grid.run_pack``), run inside the task.
        algo: the learner.
        packs: each pack's members' explicit options.
        cpus: CPUs each pack's task asks for.
        on_line: receives every progress line the runs print.
        on_done: receives each pack's outcomes (a summary or a one-line error per member).
        address: the cluster's address (None: a local Ray).
    """
    ray = start_ray(address)
    from ray.util.queue import Queue  # optional dependency (Ray)

    lines = Queue()
    stop = threading.Event()

    def drain():
        while not stop.is_set() or not lines.empty():
            try:
                on_line(lines.get(timeout=0.2))
            except Exception:  # the queue's timeout: nothing to print yet
                continue

    printer = threading.Thread(target=drain, daemon=True)
    printer.start()
    task = ray.remote(max_retries=RETRIES)(run_pack)
    pending = {
        task.options(num_cpus=n).remote(algo, options, _QueueWriter(lines)): i
        for i, (options, n) in enumerate(zip(packs, cpus))
    }
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            i = pending.pop(done[0])
            try:
                outcomes = ray.get(done[0])
            except Exception as e:  # the task failed for good (retries spent)
                message = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
                outcomes = [f"Ray task failed: {message}"] * len(packs[i])
            on_done(i, outcomes)
    finally:
        stop.set()
        printer.join(timeout=5)


class _QueueWriter:
    """A picklable ``write(line)`` that puts lines on a Ray queue (what ``run_pack`` calls ``put``)."""

    def __init__(self, queue):
        self.queue = queue

    def put(self, line: str) -> None:
        self.queue.put(line)
