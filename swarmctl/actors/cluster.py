"""Starting a local Ray or joining a cluster (`swarmctl train --address`), failing fast.

    seconds = start_ray(None, n_workers=2, cpus_per_worker=1.0)         # a local Ray
    seconds = start_ray("10.0.0.5:6379", n_workers=8, cpus_per_worker=1.0)  # join a cluster
"""

from __future__ import annotations

import os
import socket
import time

from swarmctl.errors import SwarmctlError


def _check_listening(address: str, timeout: float = 5.0) -> None:
    """Fail fast (SwarmctlError) if nobody accepts TCP connections at host:port."""
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise SwarmctlError(f"--address must be auto, host:port or ray://host:port, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as err:
        raise SwarmctlError(f"--address {address}: nobody listens there ({err.strerror or err})") from None


def start_ray(address: str | None, n_workers: int, cpus_per_worker: float) -> float:
    """Start a local Ray (address None) or join `address`; returns the seconds it took.

    A local Ray gets enough logical CPUs for every worker (at least the machine's cores).
    """
    import ray

    t0 = time.perf_counter()
    if ray.is_initialized():
        return 0.0
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    # Ray runs workers at nice 15 by default: next to a busy learner they would starve (the
    # rollouts stall and the learner waits). A local Ray runs them at the learner's priority.
    os.environ.setdefault("RAY_worker_niceness", "0")
    quiet = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR", "configure_logging": True}
    if address is None:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        ray.init(num_cpus=max(cores, int(-(-n_workers * cpus_per_worker // 1))), **quiet)
    else:
        if address != "auto":
            _check_listening(address)
        try:
            ray.init(address=address, **{k: v for k, v in quiet.items() if k != "include_dashboard"})
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise SwarmctlError(f"--address {address}: cannot join a Ray cluster ({str(err).splitlines()[0]})") from None
    return time.perf_counter() - t0
