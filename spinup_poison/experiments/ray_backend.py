"""``--backend ray``: a grid's packs as Ray tasks, on this machine or on a Ray cluster.

Every pack (a run alone is a pack of one) is one Ray task asking for one CPU (a PPO run with
``--cpu N`` asks for N). Ray retries a task whose worker process dies, or whose node goes away
(``max_retries``); the retried task trains its runs again in the same run directories, resuming
them from their checkpoints. The driver prints the runs' progress lines (sent through a Ray queue
that lives on the driver's own node, so that no lost worker node takes it along), the same
progress bar and the same final table as the local backend.

Ray is an optional dependency (``pip install -e '.[ray]'``), imported here only when this backend
is used. On this machine Ray starts with usage statistics off, no dashboard, and bound to the
loopback address; ``--ray_address auto``, ``HOST:PORT`` or ``ray://HOST:PORT`` joins a running
cluster instead, whose nodes must all see ``--data_dir`` (shared storage; see docs/cluster.md).
An address of another form, one where nothing answers (checked with a TCP connection of a few
seconds before Ray is asked, since Ray itself would retry for ever), ``auto`` with no cluster
running, and any other failure of ``ray.init`` are one ``error:`` line (a ConfigError).
"""

from __future__ import annotations

import os
import re
import signal
import socket
import threading
from typing import Callable, Optional

from spinup_poison.utils.config import ConfigError

RETRIES = 3  # attempts after a worker process dies
CONNECT_TIMEOUT = 5  # seconds the probe of a cluster's address waits for an answer
ADDRESS_FORMS = "auto, HOST:PORT or ray://HOST:PORT (a port 1-65535)"
_HOST_PORT = re.compile(r"(?:ray://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})", re.ASCII)


def check_ray_address(address: str) -> "tuple[str, int] | None":
    """The (host, port) that ``--ray_address`` names, None for ``auto``; a ConfigError for any
    other form (checked before Ray is imported).

    Args:
        address: ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``.
    """
    if address == "auto":
        return None
    m = _HOST_PORT.fullmatch(address)
    if not m or not 1 <= int(m.group(2)) <= 65535:
        raise ConfigError(f"--ray_address {address}: must be {ADDRESS_FORMS}")
    return m.group(1).strip("[]"), int(m.group(2))


def probe_ray_address(address: str, host: str, port: int) -> None:
    """Refuse, in one line, an address where no TCP connection opens within ``CONNECT_TIMEOUT``
    seconds (Ray would retry it for ever).

    Args:
        address: the address as given (for the message).
        host, port: where to connect.
    """
    try:
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT).close()
        return
    except socket.gaierror as e:
        reason = f"unknown host {host}: {e.strerror or e}"
    except socket.timeout:
        reason = f"no answer within {CONNECT_TIMEOUT} s"
    except OSError as e:
        reason = (e.strerror or str(e)).lower()
    raise ConfigError(
        f"--ray_address {address}: no Ray cluster answers there ({reason}); start one there "
        "(`ray start --head`; its port is 6379 by default) or give the head node's HOST:PORT, or auto"
    )


def _auto_address() -> "tuple[str, int] | None":
    """(host, port) of the cluster that ``auto`` finds (RAY_ADDRESS, then the cluster ``ray start``
    recorded last, then a Ray node running here), through Ray's own lookup; None when this Ray has
    no such lookup. A ConnectionError when there is no cluster to find."""
    try:
        from ray._private.services import canonicalize_bootstrap_address_or_die  # optional dependency (Ray)
    except ImportError:  # another Ray version: ray.init does the lookup itself
        return None
    found = canonicalize_bootstrap_address_or_die("auto")
    m = _HOST_PORT.fullmatch(found or "")
    return (m.group(1).strip("[]"), int(m.group(2))) if m else None


def start_ray(address: Optional[str], num_cpus: Optional[int] = None):
    """Connect to Ray: start a local instance (``address`` None) or join ``address`` (``auto``,
    ``HOST:PORT``, ``ray://HOST:PORT``). Returns the ray module. An address of another form, one
    where nothing answers, ``auto`` without a cluster, and any failure of ``ray.init`` are a
    ConfigError (one line).

    Args:
        address: where the cluster is; None starts one here with this machine's cores.
        num_cpus: CPUs of a local instance (default: all cores).
    """
    where = check_ray_address(address) if address else None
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
    try:
        if address == "auto":
            try:
                where = _auto_address()
            except ConnectionError as e:
                what = (
                    "no running Ray cluster found (none in RAY_ADDRESS, none recorded by `ray start`, "
                    "no Ray node on this machine)"
                    if str(e).startswith("Could not find")
                    else str(e).split(". ")[0]
                )
                raise ConfigError(
                    f"--ray_address auto: {what}; start one with `ray start --head`, or give the "
                    "head node's HOST:PORT"
                ) from None
        if where:
            shown = address if address != "auto" else f"auto (found {where[0]}:{where[1]})"
            probe_ray_address(shown, *where)
        if address:
            ray.init(address=address, **kwargs)
        else:
            # "local": a new instance of its own, never a cluster that `ray start` (or another
            # command's Cluster) recorded on this machine, which ray.init() would join otherwise
            ray.init(
                address="local", num_cpus=num_cpus or os.cpu_count(), _node_ip_address="127.0.0.1", **kwargs
            )
    except ConfigError:
        raise
    except Exception as e:  # ConnectionError, RuntimeError (no GCS), ValueError: one line, no traceback
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        if not address:
            raise ConfigError(f"--backend ray: Ray could not start here: {first}") from None
        raise ConfigError(
            f"--ray_address {address}: Ray could not connect: {first} (is it the head node's GCS port, "
            "6379 by default, of a running cluster?)"
        ) from None
    finally:
        if callable(ours):  # run.main's clean stop, not Ray's stack dump; Ray ends its tasks at exit
            signal.signal(signal.SIGTERM, ours)
    return ray


def run_packs_on_ray(
    run_pack: Callable,
    packs: list[list],
    cpus: list[int],
    on_line: Callable[[str], None],
    on_done: Callable[[int, list], None],
    address: Optional[str] = None,
    restart: bool = False,
) -> None:
    """Run every pack as a Ray task; call ``on_done(pack_index, outcomes)`` as each finishes.

    Args:
        run_pack: ``run_pack(cfgs, lines, restart)`` (``cli.grid.run_pack``), run inside the task.
        packs: each pack's members' resolved configs (``RunSpec.cfg``).
        cpus: CPUs each pack's task asks for.
        on_line: receives every progress line the runs print.
        on_done: receives each pack's outcomes (a summary or a one-line error per member).
        address: the cluster's address (None: a local Ray).
        restart: passed to ``run_pack``: start the runs afresh whatever their directories hold.
    """
    ray = start_ray(address)
    from ray.util.queue import Queue  # optional dependency (Ray)

    lines = Queue(actor_options=_on_driver_node(ray))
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
        task.options(num_cpus=n).remote(cfgs, _QueueWriter(lines), restart): i
        for i, (cfgs, n) in enumerate(zip(packs, cpus))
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


def _on_driver_node(ray) -> dict:
    """Actor options that keep the progress queue on the driver's own node, using no CPU: Ray puts
    an actor on any node with a free CPU (never on a head started with ``--num-cpus 0``), and a
    worker node that goes away would take the queue, and every later progress line, with it."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy  # optional dependency (Ray)

    try:
        here = ray.get_runtime_context().get_node_id()
    except Exception:  # a driver without a node of its own (Ray Client): Ray's own placement
        return {"num_cpus": 0}
    return {"num_cpus": 0, "scheduling_strategy": NodeAffinitySchedulingStrategy(here, soft=False)}


class _QueueWriter:
    """A picklable ``write(line)`` that puts lines on a Ray queue (what ``run_pack`` calls ``put``)."""

    def __init__(self, queue):
        self.queue = queue

    def put(self, line: str) -> None:
        """Send one line to the driver; when the queue is gone (the driver stopped, Ray ending its
        actors), drop it: a progress line lost must not fail a run that its own files record, and
        the run stays resumable (it stops when Ray ends its task)."""
        try:
            self.queue.put(line)
        except Exception:  # ActorDiedError and kin: the driver's side is gone
            pass
