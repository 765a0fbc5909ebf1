"""Exact search over shards: Ray actors, each holding an exact index of its part of the motions.

Good at: collections larger than one process's memory or one core's scan. Motion ``m`` lives
on shard ``m mod shards`` (a rule that needs no table, never moves a motion while the shard
count stays, and spreads consecutive ids, so every shard gets an even share of any range of
ids). Each shard is a Ray actor (one process, ``shard_cpus`` CPUs reserved, one BLAS thread per
reserved CPU) holding an index of back-end ``inner`` (any exact one) built from its own part;
the driver keeps only the motion ids and their codeword counts, never the codewords. A query
goes to every shard at once, each answers exactly from its part, and the driver merges:

* top-k: the union of the shards' top-k, ranked by (distance, id), cut at k. Exact by
  construction: each motion is on one shard, so the k nearest overall are among the k
  nearest of their shards, and ties fall to the lower id as in the brute force;
* radius: the union of the shards' answers, ranked the same way;
* add and remove go to the owning shard; codeword-level queries merge the same way.

A search's request and answer go over each shard's line (:mod:`indexes.shard_line`, one TCP
connection a shard: a round trip to two shards took 0.16-0.18 ms here, against 1.5-1.8 ms for
a Ray call, side by side, 300 calls, medians); everything else, and a search whose line
broke, goes by Ray.

Bad at: small collections (a query still costs a round trip to every shard and a wake-up of
each); a shard count above the cores (shards then take turns). Saved as a manifest
(``DB.sharded.index``: the token, content digest and options, and each part's counts) and one
file per shard beside it (``DB.sharded.index.part-S-of-N``, the inner back-end's own format,
written by the shard itself: on a cluster the folder must be shared), each checked for
staleness and corruption like any index file. A shard that dies is noticed at the next call,
started again and rebuilt from the database (:meth:`ShardedIndex.set_codebook_source`), with a
one-line warning, and the call is retried. Ray is imported only when shards are started:
``address`` names a running cluster (``ray start --head`` prints it), empty means Ray's own
default (``$RAY_ADDRESS`` if set, else a new local instance with this machine's CPUs).
"""

from __future__ import annotations

import functools
import gc
import logging
import math
import os
import struct
import threading
import time
import weakref
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from indexes.base import (Aggregate, Capabilities, CodebookSource, CodewordIndex, CodewordQueries, Neighbours,
                          _check_radius)
from indexes.errors import (BackendUnavailableError, CodebookError, IndexFileError, IndexLayerError,
                            IndexOptionError, ShardUnavailableError, UnknownMotionIdError)
from indexes.options import SHARD_CPUS, check_options, check_share
from indexes.persist import check_header, read_index_file, write_index_file
from indexes.registry import available_backends, backend_class, create_index
from indexes.search import Match, SearchStats, SetDistance, as_stored
from indexes.shard_line import Line, LineBroken, LineFailed, LineServer
from indexes.table import MAX_CODEWORDS_PER_MOTION, MAX_MOTION_ID

log = logging.getLogger(__name__)

SHARD_START_S = 120.0
"""Seconds to wait for shard actors to start: a local worker starts in under a second, a
cluster node may first have to start Python and import numpy; beyond two minutes it is not coming."""
CONNECT_TIMEOUT_S = 5.0
"""Seconds a Ray cluster's address has to accept a connection: a head node on a network
answers in milliseconds; one that does not in five seconds is not there."""
RELEASE_WAIT_S = 5.0
"""Seconds to wait for the CPUs of shards just given back: Ray frees a stopped actor's in well
under a second. Shards start only on CPUs free now (no waiting for a cluster to grow)."""
STAGE_BYTES = 64 << 20
"""Codeword bytes sent to a shard in one message while building: large enough that a message's
fixed cost (about a millisecond) is nothing, small enough that the driver's transient copy
(one message a shard) stays far below a part."""

PartMaker = Callable[[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""``make_part(shard, shards) -> (motion_ids, vectors, offsets)``: a shard's part, made inside
its actor (:meth:`ShardedIndex.build_parts`)."""


def shard_of(motion_id: int, shards: int) -> int:
    """The shard that holds ``motion_id``: the partition rule."""
    return int(motion_id) % shards


def part_path(path: str | os.PathLike, shard: int, shards: int) -> Path:
    """Where shard ``shard`` of ``shards`` saves its part, beside the manifest at ``path``."""
    return Path(f"{path}.part-{shard}-of-{shards}")


def _part_token(token: str, shard: int, shards: int) -> str:
    return f"{token}#part {shard} of {shards}"


def at_normal_priority() -> None:
    """This process at normal priority (nice 0). Ray starts its workers at nice 15, below
    everything else on a machine, so a shard, or an ingest task (issue 18), would wait for any
    other program. Where that is not allowed, start the cluster with ``RAY_worker_niceness=0``
    (docs/scaling.md)."""
    try:
        if os.getpriority(os.PRIO_PROCESS, 0) > 0:
            os.setpriority(os.PRIO_PROCESS, 0, 0)
    except OSError:  # lowering one's niceness needs CAP_SYS_NICE: left as Ray started it
        pass


# -- the shard: one Ray actor ---------------------------------------------------------------
def _one_call_at_a_time(cls):
    """Every public method of ``cls`` holds its instance's lock: Ray calls a shard's methods on
    the actor's thread, and the shard's line (:mod:`indexes.shard_line`) searches on another."""
    def holding_the_lock(method):
        @functools.wraps(method)
        def locked(self, *args, **kwargs):
            with self._lock:
                return method(self, *args, **kwargs)
        return locked

    for name, method in list(vars(cls).items()):
        if callable(method) and not name.startswith("_"):
            setattr(cls, name, holding_the_lock(method))
    return cls


@_one_call_at_a_time
class ShardWorker:
    """What runs inside a shard's actor: an inner index of its part, and the calls on it."""

    def __init__(self, threads: int) -> None:
        at_normal_priority()  # a shard's scan is a query's critical path
        try:  # a shard's scan is one query at a time: as many BLAS threads as reserved CPUs
            from threadpoolctl import threadpool_limits

            self._limits = threadpool_limits(limits=threads)
        except ImportError:
            self._limits = None
        self.index: CodewordIndex | None = None
        self._staged: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._distances: dict[int, SetDistance] = {}  # the driver's key -> distance (remember_distance)
        self._lock = threading.RLock()
        self._line: LineServer | None = None

    def reset(self, inner: str | None, dim: int = 1, options: dict | None = None) -> int:
        """Drop what the shard holds; start an empty ``inner`` index (None: none). Returns the pid."""
        self.index, self._staged, self._distances = None, [], {}
        gc.collect()
        if inner is not None:
            self.index = create_index(inner, dim, **(options or {}))
        return os.getpid()

    def stage(self, motion_ids: np.ndarray, vectors: np.ndarray, offsets: np.ndarray) -> int:
        """Keep a batch of codebooks to build from at :meth:`commit` (copied: Ray's are read-only)."""
        self._staged.append((np.array(motion_ids, dtype=np.int64), np.array(vectors, dtype=np.float32),
                             np.array(offsets, dtype=np.int64)))
        return len(self._staged)

    def drop_staged(self) -> None:
        self._staged = []

    def commit(self) -> float:
        """Build the index from every staged batch, copied once into one table; returns seconds."""
        started = time.perf_counter()
        staged, self._staged = self._staged, []
        if not staged:
            return 0.0
        motion_ids = np.concatenate([ids for ids, _, _ in staged])
        sizes = np.concatenate([np.diff(offsets) for _, _, offsets in staged])
        offsets = np.zeros(len(sizes) + 1, dtype=np.int64)
        np.cumsum(sizes, out=offsets[1:])
        vectors = np.empty((int(offsets[-1]), self.index.dim), dtype=np.float32)
        row = 0
        while staged:  # free each batch once copied: one copy of the part at a time, plus a batch
            _, batch, _ = staged.pop(0)
            vectors[row: row + len(batch)] = batch
            row += len(batch)
            del batch
        self.index.build_arrays(motion_ids, vectors, offsets)
        return time.perf_counter() - started

    def build_part(self, make_part: PartMaker, shard: int, shards: int) -> dict:
        """Make this shard's part here (no copy passes through the driver) and build from it."""
        started = time.perf_counter()
        motion_ids, vectors, offsets = make_part(shard, shards)
        made = time.perf_counter()
        if any(shard_of(m, shards) != shard for m in np.asarray(motion_ids[:1000]).tolist()):
            raise CodebookError(f"the part made for shard {shard} of {shards} holds motions of other shards")
        self.index.build_arrays(motion_ids, vectors, offsets)
        del vectors
        return {"make_s": made - started, "build_s": time.perf_counter() - made, **self.held_counts()}

    def pid(self) -> int:
        return os.getpid()

    def held_counts(self) -> dict:
        return {"motions": self.index.n_motions, "codewords": len(self.index)}

    def held(self) -> tuple[np.ndarray, np.ndarray]:
        """``(motion_ids, codeword counts)`` of what the shard holds."""
        ids = self.index.motion_ids()
        return ids, np.array([len(self.index.codewords(m)) for m in ids.tolist()], dtype=np.int64)

    def add(self, motion_id: int, codewords: np.ndarray) -> None:
        self.index.add(motion_id, codewords)

    def remove(self, motion_id: int) -> None:
        self.index.remove(motion_id)

    def codewords(self, motion_id: int) -> np.ndarray:
        return np.array(self.index.codewords(motion_id))

    def top_k(self, query, k, distance, exclude) -> tuple[list[Match], SearchStats, float]:
        """The inner index's exact top ``k``, its work, and the seconds it took here."""
        stats, started = SearchStats(), time.perf_counter()
        return self.index.top_k(query, k, distance, exclude, stats), stats, time.perf_counter() - started

    def within(self, query, radius, distance, exclude) -> tuple[list[Match], SearchStats, float]:
        stats, started = SearchStats(), time.perf_counter()
        return self.index.within(query, radius, distance, exclude, stats), stats, time.perf_counter() - started

    def remember_distance(self, key: int, distance: SetDistance) -> None:
        """Keep ``distance`` under the driver's ``key``: a search names it (:meth:`search`)."""
        self._distances[int(key)] = distance

    def search(self, method: str, request: bytes) -> bytes:
        """:meth:`top_k` or :meth:`within` asked and answered as bytes (:func:`encode_request`,
        :func:`encode_answer`)."""
        if method not in ("top_k", "within"):
            raise CodebookError(f"a shard answers top_k or within, not {method!r}")
        key, query, value, exclude = decode_request(request)
        distance = self._distances[key]
        found = self.top_k(query, int(value), distance, exclude) if method == "top_k" else \
            self.within(query, value, distance, exclude)
        return encode_answer(*found)

    def open_line(self) -> tuple[str, int, bytes]:
        """Where the driver reaches this shard's line for searches, and the line's secret."""
        if self._line is None:
            import ray

            self._line = LineServer(ray.util.get_node_ip_address(), self.search)
        return (*self._line.address, self._line.secret)

    def seeds(self, query, count) -> np.ndarray:
        return self.index.seeds(query, count)

    def candidates(self, query, radius, aggregate) -> tuple[np.ndarray, np.ndarray]:
        return self.index.candidates(query, radius, aggregate)

    def nearest_codewords(self, queries, k) -> Neighbours:
        return self.index.nearest_codewords(queries, k)

    def codewords_within(self, queries, radius) -> list[Neighbours]:
        return self.index.codewords_within(queries, radius)

    def memory(self) -> dict:
        """What the shard's index declares and what its process holds (resident set)."""
        with open("/proc/self/statm") as f:
            rss = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
        return {"index_bytes": self.index.memory_bytes(), "rss_bytes": rss, "pid": os.getpid()}

    def save(self, path: str, token: str, content: str) -> dict:
        self.index.save(path, token=token, content=content)
        return self.held_counts()

    def load(self, path: str, inner: str, token: str, content: str | None) -> tuple[np.ndarray, np.ndarray]:
        self.index = backend_class(inner).load(path, token=token, content=content)
        return self.held()


# -- Ray: the connection and a pool of idle shards -------------------------------------------
_idle: dict[float, list] = {}  # shard_cpus -> idle actors of a dropped index, reused by the next
_actor_class = None


def _ray():
    try:
        import ray
    except ImportError as exc:
        raise BackendUnavailableError(f"back-end 'sharded' cannot be used: {exc}; install it with: pip install ray"
                                      ) from None
    return ray


def connect(address: str = ""):
    """The ``ray`` module, connected: to ``address`` (``ray start --head`` prints it), or with
    none given to ``$RAY_ADDRESS`` or else a new local instance with this machine's CPUs. A
    process already connected keeps its connection (an ``address`` naming another is refused)."""
    ray = _ray()
    if ray.is_initialized():
        current = ray.get_runtime_context().gcs_address
        if address and address not in ("auto", current) and not address.startswith("ray://"):
            raise IndexOptionError(f"sharded option address is {address!r}, but this process is already"
                                   f" connected to the Ray cluster at {current}")
        return ray
    _check_reachable(address)
    settings = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
    try:
        if address or os.environ.get("RAY_ADDRESS"):
            ray.init(address=address or None, **settings)
        else:
            ray.init(num_cpus=os.cpu_count(), **settings)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ShardUnavailableError(f"cannot connect to the Ray cluster at {address or '$RAY_ADDRESS'}: {exc}"
                                    ) from None
    return ray


def _take_idle(count: int, cpus: float) -> list:
    """Up to ``count`` idle shard actors of ``cpus`` CPUs, emptied and alive."""
    ray, taken, pool = _ray(), [], _idle.get(cpus, [])
    while pool and len(taken) < count:
        actor = pool.pop()
        try:
            ray.get(actor.reset.remote(None), timeout=SHARD_START_S)
            taken.append(actor)
        except Exception:  # an idle shard that died meanwhile: start another
            pass
    return taken


def _check_reachable(address: str) -> None:
    """ShardUnavailableError unless a ``HOST:PORT`` address accepts a connection within
    :data:`CONNECT_TIMEOUT_S` (Ray itself retries an unreachable one for minutes)."""
    host, _, port = address.rpartition(":")
    if not host or "://" in address or not port.isdigit():
        return  # "auto", ray://..., or Ray's own default: Ray resolves those
    import socket

    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise ShardUnavailableError(f"cannot reach the Ray cluster at {address} ({exc.strerror or exc}); start"
                                    " one with `ray start --head` or fix the sharded option address") from None


def _start_actors(count: int, cpus: float) -> list:
    """``count`` shard actors of ``cpus`` CPUs each: idle ones first, then new ones."""
    global _actor_class
    ray = connect()
    taken = _take_idle(count, cpus)
    if len(taken) < count:
        gc.collect()  # an index dropped inside a reference cycle (an exception's traceback) gives its shards back
        taken += _take_idle(count - len(taken), cpus)
    if len(taken) == count:
        return taken
    release_idle_shards()  # idle shards of other sizes hold CPUs the new ones may need
    needed = (count - len(taken)) * cpus
    total = ray.cluster_resources().get("CPU", 0.0)
    if needed > total + 1e-9:
        raise ShardUnavailableError(f"{count} shards of {cpus:g} CPU(s) need {count * cpus:g} CPUs; the Ray cluster"
                                    f" has {total:g} (lower shard_cpus or shards)")
    deadline = time.monotonic() + RELEASE_WAIT_S
    while ray.available_resources().get("CPU", 0.0) + 1e-9 < needed:
        if time.monotonic() > deadline:
            raise ShardUnavailableError(f"{count - len(taken)} more shard(s) of {cpus:g} CPU(s) need {needed:g} CPUs;"
                                        f" the Ray cluster has {ray.available_resources().get('CPU', 0.0):g} of"
                                        f" {total:g} free (other shards hold the rest: close indexes no longer used)")
        time.sleep(0.05)
    if _actor_class is None:
        _actor_class = ray.remote(max_restarts=0)(ShardWorker)
    fresh = [_actor_class.options(num_cpus=cpus).remote(max(1, math.floor(cpus))) for _ in range(count - len(taken))]
    ready, waiting = ray.wait([a.reset.remote(None) for a in fresh], num_returns=len(fresh), timeout=SHARD_START_S)
    if waiting:
        for actor in fresh + taken:
            ray.kill(actor)
        raise ShardUnavailableError(f"{len(waiting)} of {len(fresh)} shard actors did not start within"
                                    f" {SHARD_START_S:.0f} s ({cpus:g} CPUs each; the cluster has"
                                    f" {ray.available_resources().get('CPU', 0.0):g} free)")
    ray.get(ready)
    return taken + fresh


def release_idle_shards() -> None:
    """Stop the idle shards kept for reuse: they hold CPUs that Ray tasks of this process
    (a parallel ingest, issue 18) would otherwise wait for."""
    if not any(_idle.values()):
        return
    ray = _ray()
    for pool in _idle.values():
        for actor in pool:
            try:
                ray.kill(actor)
            except Exception:
                pass
        pool.clear()


def _retire(actors: list, lines: list, cpus: float) -> None:
    """A dropped index's shards: their lines closed, emptied and kept for the next index (a new
    actor costs a process)."""
    _close_lines(lines)
    try:
        ray = _ray()
        if not ray.is_initialized():
            return
        for actor in actors:
            actor.reset.remote(None)
        _idle.setdefault(cpus, []).extend(actors)
    except Exception:  # interpreter shutdown, Ray gone: nothing to keep
        pass
    actors.clear()


# -- the index the engine sees ---------------------------------------------------------------
class ShardedIndex(CodewordQueries, CodewordIndex):
    """Exact search sharded over Ray actors, each holding an exact inner index of its part."""

    name = "sharded"
    capabilities = Capabilities(exact=True)

    def __init__(self, dim: int, inner: str = "fastscan", shards: int = 2, address: str = "",
                 shard_cpus: float = 0.5, inner_options: dict | None = None) -> None:
        count = check_options("sharded", shards=shards)["shards"]
        cpus = check_share("sharded", "shard_cpus", shard_cpus, SHARD_CPUS)
        exact = [n for n in available_backends() if n != self.name and _is_exact(n)]
        if inner not in exact:
            raise IndexOptionError(f"sharded option inner must be an exact back-end ({', '.join(exact)}),"
                                   f" got {inner!r}")
        if not isinstance(address, str):
            raise IndexOptionError(f"sharded option address must be a Ray address (a string), got {address!r}")
        inner_options = {} if inner_options is None else inner_options
        if not isinstance(inner_options, dict):
            raise IndexOptionError(f"sharded option inner_options must be a table, got {inner_options!r}")
        try:
            create_index(inner, dim, **inner_options)  # the inner options are checked here, not in every shard
        except TypeError as exc:
            raise IndexOptionError(f"sharded option inner_options: {exc}") from None
        super().__init__(dim, inner=inner, shards=count, address=address, shard_cpus=cpus,
                         inner_options=dict(inner_options))
        self._sizes: dict[int, int] = {}  # motion id -> codewords held (its shard is the rule's)
        self.last_scan_s: list[float] = []
        """Seconds each shard spent in its inner search for the last top-k or radius query: the
        rest of the query's time is the round trip and the wait for a core (bench scale)."""
        self._codewords = 0
        self._source: CodebookSource | None = None
        self._distances: list[SetDistance] = []  # a distance's key is its place here
        self._told: list[set[int]] = [set() for _ in range(count)]  # keys each shard has been sent
        connect(address)
        self.actors: list = _start_actors(count, cpus)
        """The shard actors, shard ``s`` at position ``s`` (a dead one is replaced in place)."""
        self._lines: list[Line | None] = [None] * count
        """Each shard's line for searches (:mod:`indexes.shard_line`), opened at the first search."""
        self._line_lock = threading.Lock()  # one search at a time on the lines; others go by Ray
        self._unreachable: set[int] = set()  # shards whose line could not be opened: searches go by Ray
        self.close = weakref.finalize(self, _retire, self.actors, self._lines, cpus)
        """Give the shards back now (they are emptied and reused by the next sharded index);
        dropping the index does the same."""
        self._call_all("reset", inner, self.dim, self.options["inner_options"])

    @property
    def shards(self) -> int:
        return self.options["shards"]

    # -- calling the shards, and reviving a dead one --
    def _call_all(self, method: str, *args, shards: Iterable[int] | None = None) -> list:
        """``method(*args)`` on every shard (or on ``shards``) at once; their answers, in order."""
        ray = _ray()
        self._check_open()
        chosen = list(range(self.shards)) if shards is None else list(shards)
        pending = [getattr(self.actors[s], method).remote(*args) for s in chosen]
        try:
            return ray.get(pending)  # one wait for all: the shards answer together
        except (ray.exceptions.RayTaskError, ray.exceptions.RayActorError):
            return [self._result(ray, s, ref, method, args) for s, ref in zip(chosen, pending)]

    def _check_open(self) -> None:
        if not self.actors:
            raise ShardUnavailableError("this sharded index is closed: its shards were given back")

    def _search_all(self, method: str, query: np.ndarray, value: float, distance: SetDistance,
                    exclude: frozenset[int]) -> list[tuple[list[Match], SearchStats, float]]:
        """A motion query on every shard, asked and answered as bytes (:func:`encode_request`)
        over the shards' lines, or by Ray when a line cannot carry it; the distance travels once
        to each shard (by Ray), then by its key."""
        self._check_open()
        key = self._distance_key(distance)
        untold = [s for s in range(self.shards) if key not in self._told[s]]
        if untold:
            self._call_all("remember_distance", key, distance, shards=untold)
            for shard in untold:
                self._told[shard].add(key)
        request = encode_request(key, query, value, exclude)
        answers = self._by_lines(method, request)
        if answers is None:
            answers = self._call_all("search", method, request)
        return [decode_answer(answer) for answer in answers]

    def _by_lines(self, method: str, request: bytes) -> list[bytes] | None:
        """Every shard's answer over its line, or None: a line broke or was never opened (its
        shard died: Ray notices and rebuilds it), a shard failed (Ray raises its exception), or
        another thread holds the lines. A search interrupted halfway closes them, so that no
        line is left with an answer nobody read."""
        if self._unreachable or not self._line_lock.acquire(blocking=False):
            return None
        try:
            lines = self._open_lines()
            for line in lines:
                line.ask(method, request)
            answers, failed = [], False
            for line in lines:
                try:
                    answers.append(line.answer())
                except LineFailed:
                    failed = True
            return None if failed else answers
        except LineBroken:
            _close_lines(self._lines)
            return None
        except BaseException:
            _close_lines(self._lines)
            raise
        finally:
            self._line_lock.release()

    def _open_lines(self) -> list[Line]:
        """Every shard's line, opening those not open (:class:`LineBroken` if one cannot be)."""
        closed = [s for s, line in enumerate(self._lines) if line is None]
        if closed:
            try:
                addresses = _ray().get([self.actors[s].open_line.remote() for s in closed])
            except Exception as exc:  # a dead shard: the search goes by Ray, which rebuilds it
                raise LineBroken(f"cannot ask a shard for its line: {type(exc).__name__}") from None
            for shard, (host, port, secret) in zip(closed, addresses):
                try:
                    self._lines[shard] = Line((host, port), secret, timeout=CONNECT_TIMEOUT_S)
                except LineBroken as exc:  # a firewall, say: not asked again until the shard is restarted
                    self._unreachable.add(shard)
                    log.warning("%s; searches of this sharded index go by Ray calls (about 1 ms more a query)",
                                exc)
                    raise
        return list(self._lines)

    def _distance_key(self, distance: SetDistance) -> int:
        """The key of ``distance`` (the same object, or one equal to it), new ones appended."""
        for key, known in enumerate(self._distances):
            if known is distance or _equal(known, distance):
                return key
        self._distances.append(distance)
        return len(self._distances) - 1

    def ping(self) -> None:
        """A call to every shard at once that does nothing, the way a search goes (its line,
        else by Ray): a query's round trip without its scan (``bench scale --backends sharded``)."""
        self._check_open()
        if self._by_lines("ping", b"") is None:
            self._call_all("pid")

    def _result(self, ray, shard: int, ref, method: str, args: tuple):
        for attempt in (1, 2):
            try:
                return ray.get(ref)
            except ray.exceptions.RayTaskError as exc:
                if isinstance(exc.cause, IndexLayerError):
                    raise exc.cause from None
                raise
            except ray.exceptions.RayActorError as exc:
                if attempt == 2:
                    raise ShardUnavailableError(f"shard {shard} of the sharded index died again after being rebuilt:"
                                                f" {type(exc).__name__}") from None
                self._revive(shard)
                ref = getattr(self.actors[shard], method).remote(*args)

    def _revive(self, shard: int) -> None:
        """Start shard ``shard`` again and rebuild its part from the codebook source."""
        held = [m for m in self._sizes if shard_of(m, self.shards) == shard]
        if self._source is None:
            raise ShardUnavailableError(f"shard {shard} of {self.shards} of the sharded index died, and the index"
                                        " has no database to rebuild it from")
        log.warning("shard %d of %d of the sharded index died; rebuilding its %d motions from the database",
                    shard, self.shards, len(held))
        _close_lines(self._lines)  # the dead shard's among them; the next search opens them again
        self._unreachable.discard(shard)  # the new shard may be elsewhere
        self.actors[shard] = _start_actors(1, self.options["shard_cpus"])[0]
        ray = _ray()
        ray.get(self.actors[shard].reset.remote(self.options["inner"], self.dim, self.options["inner_options"]))
        for key, distance in enumerate(self._distances):  # the retried search names them
            ray.get(self.actors[shard].remember_distance.remote(key, distance))
        self._told[shard] = set(range(len(self._distances)))
        for motion in held:
            self._forget(motion)
        wanted = (pair for pair in self._source() if shard_of(pair[0], self.shards) == shard)
        self._stream(wanted, shards=[shard])

    def set_codebook_source(self, source: CodebookSource) -> None:
        """Where a dead shard's part is read again: every stored ``(motion id, codewords)``."""
        self._source = source

    # -- bulk building --
    def build(self, codebooks: dict[int, np.ndarray] | list[tuple[int, np.ndarray]]) -> None:
        """Add many codebooks: checked here, sent to their shards in batches, built there once."""
        items = codebooks.items() if isinstance(codebooks, dict) else codebooks
        self._stream(items)

    def _stream(self, items: Iterable[tuple[int, np.ndarray]], shards: list[int] | None = None) -> None:
        ray = _ray()
        targets = list(range(self.shards)) if shards is None else shards
        batches: dict[int, list] = {s: [] for s in targets}
        sizes = {s: 0 for s in targets}
        in_flight: dict[int, object] = {}
        added: list[int] = []

        def send(shard: int) -> None:
            if shard in in_flight:
                self._result(ray, shard, in_flight.pop(shard), "stage", ())
            batch = batches[shard]
            ids = np.array([m for m, _ in batch], dtype=np.int64)
            offsets = np.zeros(len(batch) + 1, dtype=np.int64)
            np.cumsum([len(c) for _, c in batch], out=offsets[1:])
            in_flight[shard] = self.actors[shard].stage.remote(ids, np.concatenate([c for _, c in batch]), offsets)
            batches[shard], sizes[shard] = [], 0

        try:
            for motion_id, codewords in items:
                motion_id, vectors = self._checked(motion_id, codewords)
                shard = shard_of(motion_id, self.shards)
                if shard not in batches:
                    raise CodebookError(f"motion {motion_id} belongs to shard {shard}, which is not being built")
                self._sizes[motion_id] = len(vectors)
                self._codewords += len(vectors)
                added.append(motion_id)
                batches[shard].append((motion_id, vectors))
                sizes[shard] += vectors.nbytes
                if sizes[shard] >= STAGE_BYTES:
                    send(shard)
            for shard in targets:
                if batches[shard]:
                    send(shard)
            for shard, ref in list(in_flight.items()):
                self._result(ray, shard, in_flight.pop(shard), "stage", ())
            self._call_all("commit", shards=targets)
        except BaseException:
            for motion in added:
                self._forget(motion)
            for shard in targets:
                self.actors[shard].drop_staged.remote()
            raise

    def build_parts(self, make_part: PartMaker) -> list[dict]:
        """Build an empty index by having each shard make its own part (``make_part(shard,
        shards)``, run inside the shard's actor): the codewords never pass through the driver.
        Returns per shard the seconds spent making and building and what it holds."""
        if self._sizes:
            raise CodebookError("build_parts builds an empty sharded index; this one holds motions")
        reports = self._build_each(make_part)
        for shard, (ids, counts) in enumerate(self._call_all("held")):
            self._take(ids, counts)
        return reports

    def _build_each(self, make_part: PartMaker) -> list[dict]:
        ray = _ray()
        pending = [a.build_part.remote(make_part, s, self.shards) for s, a in enumerate(self.actors)]
        return [self._result(ray, s, ref, "build_part", (make_part, s, self.shards)) for s, ref in enumerate(pending)]

    def _take(self, ids: np.ndarray, counts: np.ndarray) -> None:
        for motion, count in zip(ids.tolist(), counts.tolist()):
            self._sizes[motion] = count
            self._codewords += count

    def _forget(self, motion_id: int) -> None:
        self._codewords -= self._sizes.pop(motion_id)

    def _checked(self, motion_id: int, codewords: np.ndarray) -> tuple[int, np.ndarray]:
        """A valid new motion id and its codewords as float32, or CodebookError."""
        motion_id = int(motion_id)
        if not 0 <= motion_id <= MAX_MOTION_ID:
            raise CodebookError(f"motion id must be in 0..{MAX_MOTION_ID}, got {motion_id}")
        if motion_id in self._sizes:
            raise CodebookError(f"motion {motion_id} is already in the index")
        vectors = self._check_vectors(codewords, "codewords")
        if len(vectors) > MAX_CODEWORDS_PER_MOTION:
            raise CodebookError(f"a codebook may hold at most {MAX_CODEWORDS_PER_MOTION} codewords, got {len(vectors)}")
        return motion_id, vectors

    # -- maintenance --
    def add(self, motion_id: int, codewords: np.ndarray) -> None:
        """Store one motion's codebook on its shard."""
        motion_id, vectors = self._checked(motion_id, codewords)
        shard = shard_of(motion_id, self.shards)
        self._call_all("add", motion_id, vectors, shards=[shard])
        self._sizes[motion_id] = len(vectors)
        self._codewords += len(vectors)

    def remove(self, motion_id: int) -> None:
        """Forget one motion's codebook, on its shard."""
        motion_id = int(motion_id)
        if motion_id not in self._sizes:
            raise UnknownMotionIdError(f"motion {motion_id} is not in the index")
        self._call_all("remove", motion_id, shards=[shard_of(motion_id, self.shards)])
        self._forget(motion_id)

    def _rebuild(self) -> None:
        """Nothing to rebuild here: each shard keeps its own structures."""

    # -- what the index holds --
    def codewords(self, motion_id: int) -> np.ndarray:
        """The stored codebook of one motion, read from its shard (a read-only copy)."""
        motion_id = int(motion_id)
        if motion_id not in self._sizes:
            raise UnknownMotionIdError(f"motion {motion_id} is not in the index")
        view = self._call_all("codewords", motion_id, shards=[shard_of(motion_id, self.shards)])[0]
        view.setflags(write=False)
        return view

    def motion_ids(self) -> np.ndarray:
        return np.fromiter(self._sizes, dtype=np.int64, count=len(self._sizes))

    def __contains__(self, motion_id: int) -> bool:
        return int(motion_id) in self._sizes

    @property
    def n_motions(self) -> int:
        return len(self._sizes)

    def __len__(self) -> int:
        return self._codewords

    def shard_memory(self) -> list[dict]:
        """Per shard: ``index_bytes`` (what its index declares), ``rss_bytes`` (its process), ``pid``."""
        return self._call_all("memory")

    def memory_bytes(self) -> int:
        """Bytes the shards' indexes hold, together (:meth:`shard_memory` has each one's)."""
        return sum(m["index_bytes"] for m in self.shard_memory())

    def describe(self) -> str:
        return (f"{self.name}: exact search over {self.shards} Ray actor(s), each an exact {self.options['inner']}"
                f" index of its part; {self.n_motions} motions, {len(self)} codewords of {self.dim} dims")

    # -- motion queries --
    def seeds(self, query: np.ndarray, count: int) -> np.ndarray:
        """Up to ``count`` motions likely to be near: each shard's nearest first, in turn."""
        query = self._check_vectors(query, "query").astype(np.float64)
        if count < 1 or not self._sizes:
            return np.empty(0, dtype=np.int64)
        return self._seeds(query, int(count))

    def _seeds(self, query: np.ndarray, count: int) -> np.ndarray:
        lists = [s.tolist() for s in self._call_all("seeds", query, count)]
        turns = [m for rank in range(count) for found in lists if rank < len(found) for m in [found[rank]]]
        return np.array(turns[:count], dtype=np.int64)

    def candidates(self, query: np.ndarray, radius: float, aggregate: Aggregate = "max"
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Every shard's candidates within ``radius``, with their lower bounds, together."""
        query = self._check_vectors(query, "query").astype(np.float64)
        radius = _check_radius(radius)
        if aggregate not in ("max", "mean"):
            raise CodebookError(f"aggregate must be 'max' or 'mean', got {aggregate!r}")
        if not self._sizes:
            return np.empty(0, dtype=np.int64), np.empty(0)
        return self._candidates(query, radius, aggregate)

    def _candidates(self, query: np.ndarray, radius: float, aggregate: Aggregate):
        found = self._call_all("candidates", query, radius, aggregate)
        return (np.concatenate([ids for ids, _ in found]).astype(np.int64),
                np.concatenate([bounds for _, bounds in found]).astype(np.float64))

    def top_k(self, query: np.ndarray, k: int, distance: SetDistance, exclude: frozenset[int] = frozenset(),
              stats: SearchStats | None = None) -> list[Match]:
        """The ``k`` nearest motions: every shard's exact top ``k``, merged by (distance, id)."""
        if not isinstance(k, (int, np.integer)) or k < 1:
            raise CodebookError(f"k must be a positive integer, got {k!r}")
        query = as_stored(self._check_vectors(query, "query"))
        if not self._sizes:
            return []
        answers = self._search_all("top_k", query, int(k), distance, frozenset(exclude))
        self.last_scan_s = [seconds for _, _, seconds in answers]
        return _merged(answers, stats)[: int(k)]

    def within(self, query: np.ndarray, radius: float, distance: SetDistance, exclude: frozenset[int] = frozenset(),
               stats: SearchStats | None = None) -> list[Match]:
        """Every motion within ``radius``: the union of the shards' answers, nearest first."""
        query = as_stored(self._check_vectors(query, "query"))
        radius = _check_radius(radius)
        if not self._sizes:
            return []
        answers = self._search_all("within", query, radius, distance, frozenset(exclude))
        self.last_scan_s = [seconds for _, _, seconds in answers]
        return _merged(answers, stats)

    # -- codeword queries --
    def _knn(self, queries: np.ndarray, k: int) -> Neighbours:
        found = self._call_all("nearest_codewords", queries, k)
        distances = np.hstack([n.distances for n in found])
        ids = np.hstack([n.ids for n in found])
        order = np.lexsort((ids, distances))[:, :k]
        return Neighbours(np.take_along_axis(distances, order, 1), np.take_along_axis(ids, order, 1))

    def _within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        per_shard = self._call_all("codewords_within", queries, radius)
        merged = []
        for q in range(len(queries)):
            distances = np.concatenate([found[q].distances for found in per_shard])
            ids = np.concatenate([found[q].ids for found in per_shard])
            order = np.lexsort((ids, distances))
            merged.append(Neighbours(distances[order], ids[order]))
        return merged

    # -- persistence --
    def save(self, path: str | os.PathLike, *, token: str = "", content: str = "") -> None:
        """Each shard writes its part (``path.part-S-of-N``, the inner back-end's format, tagged
        with the token and its place); then the manifest at ``path`` names them. Parts of another
        shard count left beside it are removed."""
        path = Path(path)
        parts = [part_path(path, s, self.shards) for s in range(self.shards)]
        held = self._save_parts(parts, token, content)
        header = {"backend": self.name, "dim": self.dim, "token": token, "content": content, "options": self.options,
                  "parts": [{"file": p.name, **h} for p, h in zip(parts, held)]}
        write_index_file(path, header, {})
        for old in path.parent.glob(f"{path.name}.part-*-of-*"):
            if old not in parts and not old.name.endswith(".tmp"):
                old.unlink(missing_ok=True)

    def _save_parts(self, parts: list[Path], token: str, content: str) -> list[dict]:
        ray = _ray()
        pending = [a.save.remote(str(p), _part_token(token, s, self.shards), content)
                   for s, (a, p) in enumerate(zip(self.actors, parts))]
        return [self._result(ray, s, ref, "save", (str(parts[s]), _part_token(token, s, self.shards), content))
                for s, ref in enumerate(pending)]

    @classmethod
    def load(cls, path: str | os.PathLike, *, token: str | None = None, content: str | None = None) -> ShardedIndex:
        """The manifest at ``path`` (checked like any index file), then every part loaded by its
        own shard; a part that is missing, corrupt, stale or not the manifest's is an IndexFileError."""
        path = Path(path)
        header, _ = read_index_file(path)
        check_header(path, header, cls.name, token, content)
        try:
            options, parts = dict(header["options"]), list(header["parts"])
            index = cls(int(header["dim"]), **options)
        except (KeyError, TypeError, ValueError) as exc:
            raise IndexFileError(f"index file {path} is corrupt (bad header: {exc})") from None
        try:
            index._load_parts(path, header, parts)
        except BaseException:
            index.close()  # a half-loaded index gives its shards back at once
            raise
        return index

    def _load_parts(self, path: Path, header: dict, parts: list[dict]) -> None:
        """Each shard loads its part (token and content checked), and the driver takes its ids."""
        if len(parts) != self.shards:
            raise IndexFileError(f"index file {path} is corrupt: it names {len(parts)} parts for {self.shards} shards")
        ray = _ray()
        saved_token = header.get("token", "")
        pending = [a.load.remote(str(part_path(path, s, self.shards)), self.options["inner"],
                                 _part_token(saved_token, s, self.shards), header.get("content", ""))
                   for s, a in enumerate(self.actors)]
        for shard, ref in enumerate(pending):
            try:
                ids, counts = ray.get(ref)
            except ray.exceptions.RayTaskError as exc:
                raise (exc.cause if isinstance(exc.cause, IndexLayerError) else exc) from None
            except ray.exceptions.RayActorError:
                raise IndexFileError(f"shard {shard} died while loading {part_path(path, shard, self.shards)}") from None
            if len(ids) != parts[shard].get("motions") or any(shard_of(m, self.shards) != shard for m in ids.tolist()):
                raise IndexFileError(f"index file {part_path(path, shard, self.shards)} does not match its manifest")
            self._take(ids, counts)

    @classmethod
    def saved_codewords(cls, path, header, arrays):
        """The codeword tables of every part the manifest names, together (checked like a load)."""
        path = Path(path)
        try:
            shards = int(header["options"]["shards"])
            inner = header["options"]["inner"]
        except (KeyError, TypeError, ValueError) as exc:
            raise IndexFileError(f"index file {path} is corrupt (bad header: {exc})") from None
        vectors, ids = [], []
        for shard in range(shards):
            part = part_path(path, shard, shards)
            part_header, part_arrays = read_index_file(part)
            check_header(part, part_header, inner, _part_token(header.get("token", ""), shard, shards),
                         header.get("content", ""))
            vectors.append(part_arrays.get("vectors"))
            ids.append(part_arrays.get("ids"))
        if any(v is None for v in vectors) or any(i is None for i in ids):
            return None, None
        return np.concatenate(vectors), np.concatenate(ids)


# -- a shard search's messages: plain numbers as bytes, both ways -----------------------------
# Ray passes a bytes object as it is, while its own serializer costs about 0.7 ms a call for a
# search's four arguments and its list of matches (two shards: 3.2 ms a no-op call, against
# 1.8 ms with bytes, 300 calls, medians). Nothing here is unpickled.
_REQUEST = struct.Struct("<qqqqd")  # distance key, query rows, query columns, excluded ids, k or radius
_ANSWER = struct.Struct("<qqqd")  # hits, candidates, refined, seconds of the shard's search


def encode_request(key: int, query: np.ndarray, value: float, exclude: frozenset[int]) -> bytes:
    """A search's arguments: the distance's key, the float32 query, k or the radius, the ids excluded."""
    query = np.ascontiguousarray(query, dtype=np.float32)
    excluded = np.fromiter(exclude, dtype=np.int64, count=len(exclude))
    return _REQUEST.pack(key, *query.shape, len(excluded), float(value)) + query.tobytes() + excluded.tobytes()


def decode_request(data: bytes) -> tuple[int, np.ndarray, float, frozenset[int]]:
    key, rows, columns, excluded, value = _REQUEST.unpack_from(data)
    query = np.frombuffer(data, dtype=np.float32, count=rows * columns, offset=_REQUEST.size).reshape(rows, columns)
    ids = np.frombuffer(data, dtype=np.int64, count=excluded, offset=_REQUEST.size + query.nbytes)
    return key, query, value, frozenset(ids.tolist())


def encode_answer(found: list[Match], stats: SearchStats, seconds: float) -> bytes:
    """A shard's hits (ids and float64 distances, exactly), its work and its search's seconds."""
    ids = np.array([m.motion_id for m in found], dtype=np.int64)
    distances = np.array([m.distance for m in found], dtype=np.float64)
    return _ANSWER.pack(len(found), stats.candidates, stats.refined, seconds) + ids.tobytes() + distances.tobytes()


def decode_answer(data: bytes) -> tuple[list[Match], SearchStats, float]:
    hits, candidates, refined, seconds = _ANSWER.unpack_from(data)
    ids = np.frombuffer(data, dtype=np.int64, count=hits, offset=_ANSWER.size)
    distances = np.frombuffer(data, dtype=np.float64, count=hits, offset=_ANSWER.size + ids.nbytes)
    return [Match(m, d) for m, d in zip(ids.tolist(), distances.tolist())], SearchStats(candidates, refined), seconds


def _close_lines(lines: list) -> None:
    """Close every open line of ``lines`` and forget it: the next search opens them again."""
    for shard, line in enumerate(lines):
        if line is not None:
            line.close()
            lines[shard] = None


def _equal(a: object, b: object) -> bool:
    """``a == b`` as one truth value; False where the comparison has none (arrays inside)."""
    try:
        return bool(a == b)
    except (TypeError, ValueError):
        return False


def _is_exact(name: str) -> bool:
    try:
        return backend_class(name).capabilities.exact
    except IndexLayerError:
        return False


def _merged(answers: list[tuple[list[Match], SearchStats, float]], stats: SearchStats | None) -> list[Match]:
    """The shards' hits ranked by (distance, id), their work added to ``stats``."""
    if stats is not None:
        for _, shard_stats, _ in answers:
            stats.candidates += shard_stats.candidates
            stats.refined += shard_stats.refined
    return sorted((m for found, _, _ in answers for m in found), key=lambda m: (m.distance, m.motion_id))
