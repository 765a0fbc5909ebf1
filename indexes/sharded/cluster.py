"""Starting or joining Ray: the one place of the project that calls ``ray.init``.

Ray is imported here only when a caller asks for it (:func:`ray_module`), never by importing
this module: an engine without Ray installed still imports the index layer.
"""

from __future__ import annotations

import logging
import os
import select
import signal
import socket
import subprocess
import sys
from pathlib import Path

from indexes.errors import BackendUnavailableError, IndexOptionError, ShardUnavailableError

CONNECT_TIMEOUT_S = 5.0
"""Seconds a Ray cluster's address has to accept a connection: a head node on a network
answers in milliseconds; one that does not in five seconds is not there."""

REAP_POLL_S = 1.0
"""How often the watcher of a local Ray (:func:`reap_ray`) notes that Ray's processes: a worker
Ray starts in the second before a kill may be missed, and ends by itself with its raylet."""

_watchers: list = []
"""The watchers of the local Rays this process started (their pipes stay open while it lives)."""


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
    ``$RAY_ADDRESS``); ``options`` are Ray's own (``num_cpus``, ``runtime_env``, logging). An
    address that accepts no connection is refused first (:func:`check_reachable`), as Ray
    would log its retries for minutes; a local Ray started here goes with this process
    (:func:`reap_ray`). Ray's other errors are the caller's to word. Returns the ``ray``
    module, connected."""
    ray = ray_module()
    if address:
        check_reachable(address)
    before = _processes()
    ray.init(address=address or None, **options)
    started = [pid for pid, (parent, start) in _processes().items()
               if parent == os.getpid() and before.get(pid, (None, None))[1] != start]
    if started:
        _watch(started)
    return ray


def _watch(pids: list[int]) -> None:
    """Start the watcher (:func:`reap_ray`) of the Ray processes ``pids`` this process started;
    its stdin is a pipe from here, which only this process's end closes."""
    _watchers[:] = [watcher for watcher in _watchers if watcher.poll() is None]  # Rays shut down
    here = str(Path(__file__).resolve().parents[2])
    path = os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH", "")) if p)
    try:
        watcher = subprocess.Popen([sys.executable, "-c", "from indexes.sharded.cluster import reap_ray; reap_ray()",
                                    *map(str, pids)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                   env={**os.environ, "PYTHONPATH": path})
    except OSError:  # no watcher: Ray's own checks end its processes, later
        return
    with watcher.stdout:
        watcher.stdout.readline()  # it has noted the processes (or failed): from now on a kill is seen
    _watchers.append(watcher)


def reap_ray() -> None:
    """The watcher of a local Ray, a process of its own (``sys.argv[1:]``: the Ray processes
    its parent started). Ray kills its head processes with the process that started them, but
    its agents and workers notice that late (an agent first tries to report to the dead head);
    so the watcher notes the processes of that Ray (those and their descendants) every
    :data:`REAP_POLL_S`, and when its parent is gone (its stdin reads end of file) kills every
    one still running. It ends by itself once that Ray is shut down (none left)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    known = _family(_processes(), {int(pid): "" for pid in sys.argv[1:]})
    try:
        with sys.stdout:
            print("watching", flush=True)  # start_ray goes on: from now on a kill is seen
    except OSError:  # the parent is gone already: the pipe on stdin says so below
        pass
    while known:
        readable, _, _ = select.select([sys.stdin], [], [], REAP_POLL_S)
        known = _family(_processes(), known)
        if readable and not os.read(sys.stdin.fileno(), 1):
            for pid in known:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:  # gone meanwhile
                    pass
            return


def _family(table: dict[int, tuple[int, str]], known: dict[int, str]) -> dict[int, str]:
    """The processes of ``known`` still running (the same process: its start time, or any when
    it is not noted yet) and all their descendants, by pid with their start times."""
    family = {pid: table[pid][1] for pid, start in known.items() if pid in table and start in ("", table[pid][1])}
    grown = True
    while grown:
        children = {pid: start for pid, (parent, start) in table.items() if parent in family and pid not in family}
        family.update(children)
        grown = bool(children)
    return family


def _processes() -> dict[int, tuple[int, str]]:
    """The running processes (not the exited ones a parent has yet to reap): pid -> (parent
    pid, start time), from /proc; empty where there is none."""
    table = {}
    try:
        names = os.listdir("/proc")
    except OSError:
        return table
    for name in names:
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat", "rb") as stat:
                    fields = stat.read().rpartition(b")")[2].split()
            except OSError:  # ended meanwhile
                continue
            if fields and fields[0] != b"Z":  # fields 3 (state), 4 (parent) and 22 (start time) of proc(5)
                table[int(name)] = (int(fields[1]), fields[19].decode())
    return table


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
                                    " one with `ray start --head` or give the address of a running one") from None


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
