"""Where the per-file work of an ingest runs: in this process, in local worker processes, on Ray.

The ingest (:func:`engine.database.writes.ingest_files`) hands each file's work to a pool with
:meth:`~Pool.submit` and takes the results back with :meth:`~Pool.result`, in its own order
(the input order); only the calling process writes to the database. While the result it
commits next is not done, it asks :meth:`~Pool.wants_work` and reads the next file for a
worker that would otherwise idle, so one long file holds up the commits but no worker. Three
pools keep that one contract:

* :class:`InlinePool` runs the work in the calling process when its result is asked for:
  ``--workers 1``, the serial path;
* :class:`ProcessPool` runs it in forked worker processes on this machine (``--workers N``);
* :class:`RayPool` runs it as Ray tasks (``--ray [ADDRESS]``), on a local Ray it starts or on
  a cluster; Ray is imported only here, and only when such a pool is made.

Every worker runs on :data:`~engine.threads.WORKER_THREADS` BLAS thread, so N workers use N
cores and no more. A worker that dies answers :class:`~engine.errors.WorkerDiedError` for the
work it was doing; the work queued behind it goes to a fresh worker. Workers ignore SIGINT:
Ctrl-C on a terminal reaches every process of its group, and the parent alone decides what it
means (what is committed stays, the pool is terminated). A worker ends when its parent dies
(:func:`die_with_parent`), so a killed ingest leaves no worker behind: a pool is used by the
thread that made it, as the kernel's parent-death signal follows that thread.
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing
import os
import re
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any, Callable, Protocol

from engine.errors import BackendUnavailableError, ConfigError, MotionError, WorkerDiedError
from engine.threads import WORKER_THREADS, blas_threads
from indexes.errors import ShardUnavailableError
from indexes.sharded.cluster import at_normal_priority, start_ray
from indexes.sharded.pool import release_idle_shards

QUEUED_PER_WORKER = 2
"""Unfinished work items a pool wants for each worker: the one it runs and one ready behind
it, so a worker never waits for the parent (busy committing a file) to hand it the next."""

JOIN_TIMEOUT_S = 5.0
"""How long a closing pool waits for a worker to exit before it is killed: far longer than a
worker needs to leave its loop, which it does as soon as it reads the end marker."""

PR_SET_PDEATHSIG = 1
"""The ``prctl`` option that sets a process's parent-death signal (Linux ``<sys/prctl.h>``)."""

PARENT_POLL_S = 1.0
"""How often a worker without a parent-death signal looks whether its parent is still there:
a worker orphaned by a killed parent lingers at most this long."""

LOCAL = "local"
"""``--ray local`` (or ``--ray`` alone): start a Ray on this machine for the run."""

_RAY_ADDRESS = re.compile(r"^(auto|(ray://)?[A-Za-z0-9_.\-\[\]:]+:\d+)$")


def default_workers() -> int:
    """The cores this process may run on (its CPU affinity; else the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def check_workers(workers: object, flag: str = "workers") -> int:
    """``workers`` as a positive integer, or a :class:`~engine.errors.ConfigError`."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"{flag} must be an integer >= 1, got {workers!r}")
    return workers


class Pool(Protocol):
    """What the ingest needs from a pool."""

    def submit(self, function: Callable[[Any], Any], payload: Any) -> int:
        """Start ``function(payload)`` (or queue it until a worker is free); returns a ticket
        for :meth:`result`. ``function`` must be importable by name (a module-level function)."""

    def wants_work(self) -> bool:
        """Whether fewer items are unfinished than keep every worker busy
        (:data:`QUEUED_PER_WORKER` a worker): submit another, or a worker will idle."""

    def ready(self, ticket: int) -> bool:
        """Whether :meth:`result` of ``ticket`` would answer without waiting for a worker."""

    def wait_any(self) -> None:
        """Wait until some unfinished item finishes (or its worker dies)."""

    def result(self, ticket: int) -> Any:
        """The value of a submitted call (waiting for it); its exception if it raised one."""

    def close(self) -> None:
        """End normally: workers leave once their work is done."""

    def terminate(self) -> None:
        """End now: running work is abandoned, workers are killed."""


class _Lifetime:
    """``with pool:``: closed after a normal end, terminated after an exception."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
        else:
            self.terminate()


# -- in this process ---------------------------------------------------------------------------

class InlinePool(_Lifetime):
    """The work runs in the calling process, when its result is asked for: exactly the serial
    path (a file is read only after every file before it is committed)."""

    def __init__(self) -> None:
        self._work: dict[int, tuple[Callable, Any]] = {}
        self._tickets = 0

    def submit(self, function: Callable[[Any], Any], payload: Any) -> int:
        self._tickets += 1
        self._work[self._tickets] = (function, payload)
        return self._tickets

    def wants_work(self) -> bool:
        return not self._work  # no worker to keep busy: nothing is worth holding ahead

    def ready(self, ticket: int) -> bool:
        return True  # result() runs it here and now, waiting for no one

    def wait_any(self) -> None:
        """Nothing runs unless asked: there is nothing to wait for."""

    def result(self, ticket: int) -> Any:
        function, payload = self._work.pop(ticket)
        return function(payload)

    def close(self) -> None:
        self._work.clear()

    terminate = close


# -- local worker processes -----------------------------------------------------------------------

def _parent_death_signal(number: int) -> bool:
    """Ask the kernel to send this process ``number`` when the thread that forked it ends
    (Linux ``prctl(PR_SET_PDEATHSIG)``); False where that is not there."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return False
    prctl.restype = ctypes.c_int
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    return prctl(PR_SET_PDEATHSIG, number, 0, 0, 0) == 0


def _watch_parent(parent: int) -> None:
    """End this process once its parent is gone (it is reparented, so its parent id changes)."""
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def die_with_parent(parent: int) -> None:
    """End this worker process when its parent ``parent`` dies, as a killed ``biped add`` must
    leave no worker blocked on its queue: by a parent-death signal, else by a thread watching
    the parent's id. A parent that died before the signal was asked for ends it here."""
    if not _parent_death_signal(signal.SIGKILL):
        threading.Thread(target=_watch_parent, args=(parent,), name="biped-parent-watch", daemon=True).start()
    if os.getppid() != parent:
        os._exit(1)


def _serve(tasks, answers, parent: int) -> None:
    """A worker process: run work from ``tasks`` until the end marker (None), answering
    ``(ticket, ok, value)`` on ``answers``, on one BLAS thread; it ends with its ``parent``."""
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what Ctrl-C means
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # terminate() ends it quietly, whatever handler a fork inherited
    with blas_threads(WORKER_THREADS):
        while (task := tasks.get()) is not None:
            ticket, function, payload = task
            try:
                answer = (ticket, True, function(payload))
            except Exception as exc:  # noqa: BLE001 - the caller gets it from result()
                answer = (ticket, False, exc)
            try:
                answers.send(answer)
            except Exception as exc:  # noqa: BLE001 - a value or exception that does not pickle
                answers.send((ticket, False, RuntimeError(f"{type(exc).__name__}: {exc}")))


@dataclass
class _Worker:
    process: Any
    tasks: Any
    answers: Any
    running: deque = field(default_factory=deque)
    """Tickets handed to this worker, oldest (the one it runs) first."""


def _how_it_died(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit code {exitcode}"


class ProcessPool(_Lifetime):
    """``workers`` worker processes on this machine, forked from the caller (so they start in
    milliseconds with the engine already imported; spawned where fork is missing). Each has its
    own task queue, so the parent never blocks handing out work, and its own answer pipe, so
    the parent knows which worker answered and which died. Work is handed to a worker only
    while it has fewer than :data:`QUEUED_PER_WORKER` items; the rest waits in the pool's
    backlog for whichever worker frees a place first, so at most one item waits behind a
    long one."""

    def __init__(self, workers: int) -> None:
        self.workers = check_workers(workers)
        methods = multiprocessing.get_all_start_methods()
        self._context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        self._work: dict[int, tuple[Callable, Any]] = {}
        """Unfinished items: handed to a worker or in the backlog."""
        self._backlog: deque[int] = deque()
        self._done: dict[int, tuple[bool, Any]] = {}
        self._tickets = 0
        self._pool: list[_Worker] = []
        for _ in range(self.workers):
            self._pool.append(self._start())

    def _start(self) -> _Worker:
        tasks = self._context.Queue()
        receive, send = self._context.Pipe(duplex=False)
        process = self._context.Process(target=_serve, args=(tasks, send, os.getpid()), daemon=True,
                                        name="biped-ingest-worker")
        process.start()
        send.close()  # the worker's end: closed here, so a dead worker reads as end of file
        return _Worker(process, tasks, receive)

    @property
    def pids(self) -> list[int]:
        """The worker processes' ids (for a test or an operator that wants to see them)."""
        return [worker.process.pid for worker in self._pool]

    def submit(self, function: Callable[[Any], Any], payload: Any) -> int:
        self._tickets += 1
        self._work[self._tickets] = (function, payload)
        self._backlog.append(self._tickets)
        self._feed()
        return self._tickets

    def wants_work(self) -> bool:
        self._collect(timeout=0)
        return len(self._work) < QUEUED_PER_WORKER * self.workers

    def ready(self, ticket: int) -> bool:
        if ticket not in self._done:
            self._collect(timeout=0)
        return ticket in self._done

    def wait_any(self) -> None:
        if self._work:
            self._collect(timeout=None)

    def _feed(self) -> None:
        """Hand backlog items, oldest first, to the least loaded workers with a free slot."""
        while self._backlog:
            worker = min(self._pool, key=lambda w: len(w.running))
            if len(worker.running) >= QUEUED_PER_WORKER:
                return
            ticket = self._backlog.popleft()
            function, payload = self._work[ticket]
            worker.running.append(ticket)
            worker.tasks.put((ticket, function, payload))

    def result(self, ticket: int) -> Any:
        if ticket not in self._work and ticket not in self._done:
            raise KeyError(f"no work with ticket {ticket}")
        while ticket not in self._done:
            self._collect(timeout=None)
        ok, value = self._done.pop(ticket)
        if ok:
            return value
        raise value

    def _collect(self, timeout: float | None) -> None:
        """Take what the workers said or how they died, waiting up to ``timeout`` seconds
        (None: until one of them does), then hand the freed slots more work."""
        ready = set(wait([w.answers for w in self._pool] + [w.process.sentinel for w in self._pool], timeout))
        for worker in list(self._pool):
            died = worker.process.sentinel in ready
            if worker.answers in ready or died:
                if not self._read(worker) or died:  # answers sent before it died are kept
                    self._replace(worker)
        self._feed()

    def _read(self, worker: _Worker) -> bool:
        """Take every answer waiting on a worker's pipe; False when the pipe is closed (the
        worker is gone)."""
        try:
            while worker.answers.poll():
                ticket, ok, value = worker.answers.recv()
                worker.running.remove(ticket)
                self._work.pop(ticket, None)
                self._done[ticket] = (ok, value)
        except (EOFError, OSError):
            return False
        return True

    def _replace(self, worker: _Worker) -> None:
        """A worker died: the work it ran fails with :class:`WorkerDiedError`, the work queued
        behind it goes back to the front of the backlog, a fresh worker takes its place."""
        worker.process.join(JOIN_TIMEOUT_S)
        how = _how_it_died(worker.process.exitcode)
        self._discard(worker)
        self._pool[self._pool.index(worker)] = self._start()
        if worker.running:
            ticket = worker.running.popleft()
            self._work.pop(ticket, None)
            self._done[ticket] = (False, WorkerDiedError(f"the worker process died ({how}) before it answered"))
        self._backlog.extendleft(reversed(worker.running))

    @staticmethod
    def _discard(worker: _Worker) -> None:
        worker.tasks.cancel_join_thread()  # never wait to flush work to a worker that is gone
        worker.tasks.close()
        worker.answers.close()

    def close(self) -> None:
        for worker in self._pool:
            if worker.process.is_alive():
                worker.tasks.put(None)
        self._stop()

    def terminate(self) -> None:
        for worker in self._pool:
            worker.process.terminate()
        self._stop()

    def _stop(self) -> None:
        """Wait for every worker to exit (killing one that outstays :data:`JOIN_TIMEOUT_S`)."""
        for worker in self._pool:
            worker.process.join(JOIN_TIMEOUT_S)
            if worker.process.is_alive():
                worker.process.kill()
                worker.process.join()
            self._discard(worker)
        self._pool.clear()


# -- Ray ---------------------------------------------------------------------------------------

def check_ray_address(address: str | None) -> str | None:
    """A ``--ray`` address: None or ``local`` (start one here), ``auto`` (the cluster ``ray
    start`` began on this machine), ``HOST:PORT`` or ``ray://HOST:PORT``; else a ConfigError
    (a folder or file taken for the address, say)."""
    if address is None or address == LOCAL:
        return None
    if not _RAY_ADDRESS.match(address):
        raise ConfigError(f"--ray {address!r} is not a Ray address (auto, HOST:PORT or ray://HOST:PORT); to start"
                          f" a local Ray, write --ray after the files, or --ray {LOCAL}")
    return address


def _same_engine() -> dict:
    """The runtime environment of a local Ray's workers: they import the engine this process
    runs (a source checkout first on the path, as here), not another one installed."""
    import engine

    here = str(Path(engine.__file__).resolve().parent.parent)
    path = os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH", "")) if p)
    return {"env_vars": {"PYTHONPATH": path}}


def _run_pinned(function: Callable[[Any], Any], payload: Any) -> Any:
    """A Ray task: ``function(payload)`` on one BLAS thread, at normal priority (Ray starts
    its workers at nice 15, where any other program on the machine would starve the ingest)."""
    at_normal_priority()
    with blas_threads(WORKER_THREADS):
        return function(payload)


class RayPool(_Lifetime):
    """The work as Ray tasks of one CPU each (no retries: a task whose worker dies is
    reported, not run again behind the caller's back).

    Without ``address`` (or with ``local``): the Ray this process is already connected to (then
    an address is refused), or else a local one started for this pool, on ``cpus`` CPUs (default: this process's cores),
    without dashboard and with Ray's own logging kept to errors; it is shut down when the
    pool closes. With an address, Ray connects to that cluster (and disconnects at close,
    leaving the cluster running). The workers import the engine by name: on a cluster every
    node needs it installed, and an AMC motion's ``.asf`` is read beside it where the task
    runs (the motion files' bytes travel with the tasks)."""

    def __init__(self, address: str | None = None, *, cpus: int | None = None) -> None:
        address = check_ray_address(address)
        try:
            import ray
        except ImportError:
            from engine.errors import MissingDependencyError

            raise MissingDependencyError("--ray needs Ray: pip install 'ray>=2.40'") from None
        self._ray = ray
        self._owned = not ray.is_initialized()
        if not self._owned and address is not None:
            raise ConfigError(f"this process is connected to a Ray already; RayPool() without an address uses that"
                              f" connection (asked for {address!r})")
        if self._owned:
            options = dict(logging_level=logging.ERROR, log_to_driver=False)
            try:
                if address is None:
                    start_ray(num_cpus=check_workers(cpus, "cpus") if cpus is not None else default_workers(),
                              include_dashboard=False, runtime_env=_same_engine(), **options)
                else:
                    start_ray(address, **options)
            except ShardUnavailableError as exc:  # nothing listens at the address
                raise BackendUnavailableError(str(exc)) from None
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise MotionError(f"could not start or reach Ray{f' at {address}' if address else ''}: {exc}") from None
        release_idle_shards()  # idle shards of a dropped index hold CPUs our tasks need
        self._slots = QUEUED_PER_WORKER * max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._task = ray.remote(num_cpus=1, max_retries=0)(_run_pinned)
        self._refs: dict[int, Any] = {}
        self._unfinished: set = set()
        """The references of tasks not known to be finished."""
        self._tickets = 0

    def submit(self, function: Callable[[Any], Any], payload: Any) -> int:
        self._tickets += 1
        reference = self._task.remote(function, payload)
        self._refs[self._tickets] = reference
        self._unfinished.add(reference)
        return self._tickets

    def wants_work(self) -> bool:
        self._collect(timeout=0)
        return len(self._unfinished) < self._slots

    def ready(self, ticket: int) -> bool:
        if self._refs[ticket] in self._unfinished:
            self._collect(timeout=0)
        return self._refs[ticket] not in self._unfinished

    def wait_any(self) -> None:
        if self._unfinished:
            self._collect(timeout=None)

    def _collect(self, timeout: float | None) -> None:
        """Forget the tasks that finished, waiting up to ``timeout`` seconds (None: until one
        does); their values stay in Ray's object store until :meth:`result`."""
        pending = list(self._unfinished)
        if not pending:
            return
        finished, _ = self._ray.wait(pending, num_returns=len(pending) if timeout == 0 else 1,
                                     timeout=timeout, fetch_local=False)
        self._unfinished.difference_update(finished)

    def result(self, ticket: int) -> Any:
        from ray import exceptions

        reference = self._refs.pop(ticket)
        self._unfinished.discard(reference)
        try:
            return self._ray.get(reference)
        except exceptions.RayTaskError as exc:
            raise exc.cause if isinstance(exc.cause, BaseException) else RuntimeError(str(exc)) from None
        except (exceptions.WorkerCrashedError, exceptions.NodeDiedError, exceptions.ObjectLostError) as exc:
            raise WorkerDiedError(f"the Ray worker died before it answered ({type(exc).__name__})") from None

    def close(self) -> None:
        self._refs.clear()
        self._unfinished.clear()
        if self._owned and self._ray.is_initialized():
            self._ray.shutdown()
        self._owned = False

    def terminate(self) -> None:
        for reference in self._refs.values():
            try:
                self._ray.cancel(reference, force=True)
            except Exception:  # noqa: BLE001 - already finished or gone: nothing to stop
                pass
        self.close()
