"""What runs inside a shard's Ray actor: an exact inner index of the shard's part of the
motions, and the calls the driver (:mod:`indexes.sharded.driver`) makes on it, by Ray or, for
a search, over the shard's line (:mod:`indexes.sharded.line`).

Motion ``m`` lives on shard ``m mod shards`` (:func:`shard_of`): a rule that needs no table,
never moves a motion while the shard count stays, and spreads consecutive ids, so every shard
gets an even share of any range of ids.
"""

from __future__ import annotations

import functools
import gc
import os
import threading
import time
from typing import Callable

import numpy as np

from indexes.base import CodewordIndex, Neighbours
from indexes.errors import CodebookError
from indexes.registry import backend_class, create_index
from indexes.search import Match, SearchStats, SetDistance
from indexes.sharded.cluster import at_normal_priority
from indexes.sharded.line import LineServer
from indexes.sharded.wire import decode_request, encode_answer

PartMaker = Callable[[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""``make_part(shard, shards) -> (motion_ids, vectors, offsets)``: a shard's part, made inside
its actor (:meth:`~indexes.sharded.driver.ShardedIndex.build_parts`)."""


def shard_of(motion_id: int, shards: int) -> int:
    """The shard that holds ``motion_id``: the partition rule."""
    return int(motion_id) % shards


def _one_call_at_a_time(cls):
    """Every public method of ``cls`` holds its instance's lock: Ray calls a shard's methods on
    the actor's thread, and the shard's line (:mod:`indexes.sharded.line`) searches on another."""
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
        """:meth:`top_k` or :meth:`within` asked and answered as bytes
        (:func:`~indexes.sharded.wire.encode_request`, :func:`~indexes.sharded.wire.encode_answer`)."""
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
