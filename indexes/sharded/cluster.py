"""Starting or joining Ray: the one place of the project that calls ``ray.init``.

Ray is imported here only when a caller asks for it (:func:`ray_module`), never by importing
this module: an engine without Ray installed still imports the index layer.
"""

from __future__ import annotations

import logging
import os
import socket

from indexes.errors import BackendUnavailableError, IndexOptionError, ShardUnavailableError

CONNECT_TIMEOUT_S = 5.0
"""Seconds a Ray cluster's address has to accept a connection: a head node on a network
answers in milliseconds; one that does not in five seconds is not there."""


def ray_module():
    """The ``ray`` module, or BackendUnavailableError naming the package to install."""
    try:
        import ray
    except ImportError as exc:
        raise BackendUnavailableError(f"back-end 'sharded' cannot be used: {exc}; install it with: pip install ray"
                                      ) from None
    return ray


def start_ray(address: str | None = None, **options):
    """``ray.init``: join the cluster at ``address``, or with none start a local Ray (or join
    ``$RAY_ADDRESS``); ``options`` are Ray's own (``num_cpus``, ``runtime_env``, logging). Ray's
    errors are the caller's to word. Returns the ``ray`` module, connected."""
    ray = ray_module()
    ray.init(address=address or None, **options)
    return ray


def connect(address: str = ""):
    """The ``ray`` module, connected for shards: to ``address`` (``ray start --head`` prints
    it), or with none given to ``$RAY_ADDRESS`` or else a new local instance with this
    machine's CPUs. A process already connected keeps its connection (an ``address`` naming
    another is refused)."""
    ray = ray_module()
    if ray.is_initialized():
        current = ray.get_runtime_context().gcs_address
        if address and address not in ("auto", current) and not address.startswith("ray://"):
            raise IndexOptionError(f"sharded option address is {address!r}, but this process is already"
                                   f" connected to the Ray cluster at {current}")
        return ray
    check_reachable(address)
    settings = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
    try:
        if address or os.environ.get("RAY_ADDRESS"):
            start_ray(address, **settings)
        else:
            start_ray(num_cpus=os.cpu_count(), **settings)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ShardUnavailableError(f"cannot connect to the Ray cluster at {address or '$RAY_ADDRESS'}: {exc}"
                                    ) from None
    return ray


def check_reachable(address: str) -> None:
    """ShardUnavailableError unless a ``HOST:PORT`` address accepts a connection within
    :data:`CONNECT_TIMEOUT_S` (Ray itself retries an unreachable one for minutes)."""
    host, _, port = address.rpartition(":")
    if not host or "://" in address or not port.isdigit():
        return  # "auto", ray://..., or Ray's own default: Ray resolves those
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise ShardUnavailableError(f"cannot reach the Ray cluster at {address} ({exc.strerror or exc}); start"
                                    " one with `ray start --head` or fix the sharded option address") from None


def at_normal_priority() -> None:
    """This process at normal priority (nice 0). Ray starts its workers at nice 15, below
    everything else on a machine, so a shard, or an ingest task, would wait for any other
    program. Where that is not allowed, start the cluster with ``RAY_worker_niceness=0``
    (docs/scaling.md)."""
    try:
        if os.getpriority(os.PRIO_PROCESS, 0) > 0:
            os.setpriority(os.PRIO_PROCESS, 0, 0)
    except OSError:  # lowering one's niceness needs CAP_SYS_NICE: left as Ray started it
        pass
