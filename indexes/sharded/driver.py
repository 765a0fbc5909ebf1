"""Exact search over shards (:class:`ShardedIndex`): the driver that the engine sees, and that
sends each call to the shard actors (:mod:`indexes.sharded.worker`), each holding an exact
index of its part of the motions.

Good at: collections larger than one process's memory or one core's scan. Motion ``m`` lives
on shard ``m mod shards`` (:func:`~indexes.sharded.worker.shard_of`). Each shard is a Ray actor
(one process, ``shard_cpus`` CPUs reserved, one BLAS thread per reserved CPU) holding an index
of back-end ``inner`` (any exact one) built from its own part; the driver keeps only the motion
ids and their codeword counts, never the codewords. A query goes to every shard at once, each
answers exactly from its part, and the driver merges:

* top-k: the union of the shards' top-k, ranked by (distance, id), cut at k. Exact by
  construction: each motion is on one shard, so the k nearest overall are among the k
  nearest of their shards, and ties fall to the lower id as in the brute force;
* radius: the union of the shards' answers, ranked the same way;
* add and remove go to the owning shard; codeword-level queries merge the same way.

A search's request and answer (:mod:`indexes.sharded.wire`) go over each shard's line
(:mod:`indexes.sharded.line`, one TCP connection a shard, a shorter round trip than a Ray
call); everything else, and a search whose line broke, goes by Ray.

Bad at: small collections (a query still costs a round trip to every shard and a wake-up of
each); a shard count above the cores (shards then take turns). Saved as a manifest
(``DB.sharded.index``: the token, content digest and options, and each part's counts) and one
file per shard beside it (``DB.sharded.index.part-S-of-N``, the inner back-end's own format,
written by the shard itself: on a cluster the folder must be shared), each checked for
staleness and corruption like any index file. A shard that dies is noticed at the next call,
started again and rebuilt from the database (:meth:`ShardedIndex.set_codebook_source`), with a
one-line warning, and the call is retried. Ray is imported only when shards are started
(:mod:`indexes.sharded.cluster`): ``address`` names a running cluster (``ray start --head``
prints it), empty means Ray's own default (``$RAY_ADDRESS`` if set, else a new local instance
with this machine's CPUs).
"""

from __future__ import annotations

import logging
import os
import threading
import weakref
from pathlib import Path
from typing import Iterable

import numpy as np

from indexes.base import (Aggregate, Capabilities, CodebookSource, CodewordIndex, CodewordQueries, Neighbours,
                          _check_radius)
from indexes.errors import (CodebookError, IndexFileError, IndexLayerError, IndexOptionError, ShardUnavailableError,
                            UnknownMotionIdError)
from indexes.options import SHARD_CPUS, check_options, check_share
from indexes.persist import check_header, read_index_file, write_index_file
from indexes.registry import available_backends, backend_class, create_index
from indexes.search import Match, SearchStats, SetDistance, as_stored
from indexes.sharded.cluster import CONNECT_TIMEOUT_S, connect, ray_module
from indexes.sharded.line import Line, LineBroken, LineFailed, close_lines
from indexes.sharded.pool import retire, start_actors
from indexes.sharded.wire import decode_answer, encode_request
from indexes.sharded.worker import PartMaker, shard_of
from indexes.table import MAX_CODEWORDS_PER_MOTION, MAX_MOTION_ID

log = logging.getLogger(__name__)

STAGE_BYTES = 64 << 20
"""Codeword bytes sent to a shard in one message while building: large enough that a message's
fixed cost is nothing, small enough that the driver's transient copy (one message a shard)
stays far below a part."""


def part_path(path: str | os.PathLike, shard: int, shards: int) -> Path:
    """Where shard ``shard`` of ``shards`` saves its part, beside the manifest at ``path``."""
    return Path(f"{path}.part-{shard}-of-{shards}")


def _part_token(token: str, shard: int, shards: int) -> str:
    return f"{token}#part {shard} of {shards}"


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
        self.actors: list = start_actors(count, cpus)
        """The shard actors, shard ``s`` at position ``s`` (a dead one is replaced in place)."""
        self._lines: list[Line | None] = [None] * count
        """Each shard's line for searches (:mod:`indexes.sharded.line`), opened at the first search."""
        self._line_lock = threading.Lock()  # one search at a time on the lines; others go by Ray
        self._unreachable: set[int] = set()  # shards whose line could not be opened: searches go by Ray
        self.close = weakref.finalize(self, retire, self.actors, self._lines, cpus)
        """Give the shards back now (they are emptied and reused by the next sharded index);
        dropping the index does the same."""
        self._call_all("reset", inner, self.dim, self.options["inner_options"])

    @property
    def shards(self) -> int:
        return self.options["shards"]

    # -- calling the shards, and reviving a dead one --
    def _call_all(self, method: str, *args, shards: Iterable[int] | None = None) -> list:
        """``method(*args)`` on every shard (or on ``shards``) at once; their answers, in order."""
        ray = ray_module()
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
        """A motion query on every shard, asked and answered as bytes
        (:func:`~indexes.sharded.wire.encode_request`) over the shards' lines, or by Ray when a
        line cannot carry it; the distance travels once to each shard (by Ray), then by its key."""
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
            close_lines(self._lines)
            return None
        except BaseException:
            close_lines(self._lines)
            raise
        finally:
            self._line_lock.release()

    def _open_lines(self) -> list[Line]:
        """Every shard's line, opening those not open (:class:`LineBroken` if one cannot be)."""
        closed = [s for s, line in enumerate(self._lines) if line is None]
        if closed:
            try:
                addresses = ray_module().get([self.actors[s].open_line.remote() for s in closed])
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
        close_lines(self._lines)  # the dead shard's among them; the next search opens them again
        self._unreachable.discard(shard)  # the new shard may be elsewhere
        self.actors[shard] = start_actors(1, self.options["shard_cpus"])[0]
        ray = ray_module()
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
        ray = ray_module()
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
        ray = ray_module()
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
        ray = ray_module()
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
        ray = ray_module()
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
