"""The one contract every codeword search back-end keeps.

All codewords of all motions live in one index. A back-end answers two kinds of question:

* codeword level: the k nearest codewords of each query vector (:meth:`CodewordIndex.knn`)
  and every codeword within a radius (:meth:`CodewordIndex.within`);
* motion level, for the exact codebook search in :mod:`engine.search`: which motions may lie
  within a radius of a query codebook, each with a valid lower bound of its distance
  (:meth:`CodewordIndex.candidates`), and a few motions likely to be near, to start a top-k
  search with a finite threshold (:meth:`CodewordIndex.seeds`).

Results always come as ``(distances, ids)``: float64 true Euclidean distances, ascending,
ties broken by lower id, a missing neighbour as ``id = -1, distance = inf``. A codeword id
packs the motion id and the codeword's number in that motion's codebook
(:func:`codeword_ids`). Input is validated here, once; back-ends implement the underscored
hooks. Codewords are held as float32 (the database's storage type); every distance is
computed in float64 from those values, so an exact back-end agrees with a float64 brute force
over the stored codebooks.

The base class keeps the codewords themselves in a :class:`CodewordTable`, so every back-end
can hand out a motion's codebook for exact refinement and can be rebuilt from it.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import tempfile
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np

from engine.errors import ConfigError, IndexFileError, InvalidMotionError, UnknownMotionError
from engine.limits import check_options

CODEWORD_BITS = 20
"""Low bits of a codeword id that hold the codeword's number within its motion."""
MAX_CODEWORDS_PER_MOTION = 1 << CODEWORD_BITS
MAX_MOTION_ID = (1 << (63 - CODEWORD_BITS)) - 1

Aggregate = Literal["max", "mean"]
"""How a directed set distance combines point-to-set distances: ``"max"`` gives the
Hausdorff distance, ``"mean"`` the modified (mean) Hausdorff distance."""

BOUND_SLACK = 1e-9
"""Relative deflation applied to computed lower bounds so rounding never makes one invalid."""


def codeword_ids(motion_id: int, count: int) -> np.ndarray:
    """Ids of the ``count`` codewords of motion ``motion_id``, in codebook order."""
    return (np.int64(motion_id) << CODEWORD_BITS) + np.arange(count, dtype=np.int64)


def split_codeword_ids(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(motion_ids, codeword_numbers)`` of codeword ids; -1 stays -1 in both."""
    ids = np.asarray(ids, dtype=np.int64)
    missing = ids < 0
    motions = np.where(missing, -1, ids >> CODEWORD_BITS)
    numbers = np.where(missing, -1, ids & (MAX_CODEWORDS_PER_MOTION - 1))
    return motions, numbers


def check_positive_ints(backend: str, **options) -> dict[str, int]:
    """Integer back-end options within their bounds (:data:`engine.limits.BACKEND_OPTIONS`), as
    ints; ConfigError naming the first bad one, its value and its range."""
    return check_options(backend, **options)


def deflate(bounds: np.ndarray) -> np.ndarray:
    """Lower bounds made slightly smaller (and never negative) so rounding cannot break them."""
    return np.maximum(bounds - BOUND_SLACK * (1.0 + np.abs(bounds)), 0.0)


@dataclass(frozen=True)
class Capabilities:
    """What a back-end promises: exactness, incremental updates, and where it shines."""

    exact: bool
    incremental_add: bool
    incremental_remove: bool
    good_at: str
    bad_at: str


@dataclass(frozen=True)
class Neighbours:
    """Codeword search result, both arrays shaped (n_queries, k)."""

    distances: np.ndarray
    ids: np.ndarray


class CodewordTable:
    """All codewords, contiguous (float32), grouped by motion; cheap append and remove.

    Removal marks rows dead and compacts once half the rows are dead, so row positions change
    only in :meth:`compact`; back-ends that cache row positions rebuild after it.
    """

    def __init__(self, dim: int) -> None:
        self.dim = dim
        self._vectors = np.empty((0, dim), dtype=np.float32)
        self._ids = np.empty(0, dtype=np.int64)
        self._alive = np.empty(0, dtype=bool)
        self._used = 0
        self._dead = 0
        self._rows: dict[int, tuple[int, int]] = {}  # motion id -> (first row, count)

    def __len__(self) -> int:
        return self._used - self._dead

    def __contains__(self, motion_id: int) -> bool:
        return motion_id in self._rows

    @property
    def n_motions(self) -> int:
        return len(self._rows)

    def motion_ids(self) -> np.ndarray:
        return np.fromiter(self._rows, dtype=np.int64, count=len(self._rows))

    def rows_of(self, motion_id: int) -> slice:
        start, count = self._rows[motion_id]
        return slice(start, start + count)

    def codewords(self, motion_id: int) -> np.ndarray:
        return self._vectors[self.rows_of(motion_id)]

    def reserve(self, rows: int) -> None:
        """Make room for ``rows`` more codewords at once (a bulk build allocates once)."""
        needed = self._used + rows
        if needed > len(self._vectors):
            self._vectors = _grown(self._vectors, needed)
            self._ids = _grown(self._ids, needed)
            self._alive = _grown(self._alive, needed)

    @property
    def nbytes(self) -> int:
        return self._vectors.nbytes + self._ids.nbytes + self._alive.nbytes

    def append_many(self, motion_ids: list[int], codebooks: list[np.ndarray]) -> slice:
        """Append many codebooks at once (one copy into place); returns the rows they took."""
        counts = np.array([len(c) for c in codebooks], dtype=np.int64)
        total = int(counts.sum())
        self.reserve(total)
        first = self._used
        rows = slice(first, first + total)
        if total:
            with np.errstate(over="ignore", invalid="ignore"):  # the caller checks finiteness after
                np.concatenate(codebooks, axis=0, out=self._vectors[rows], casting="unsafe")
        starts = first + np.cumsum(counts) - counts
        motions = np.asarray(motion_ids, dtype=np.int64)
        self._ids[rows] = np.repeat(motions << CODEWORD_BITS, counts) + np.arange(total) - np.repeat(starts - first, counts)
        self._alive[rows] = True
        self._rows.update(zip(motions.tolist(), zip(starts.tolist(), counts.tolist())))
        self._used = first + total
        return rows

    def truncate(self, rows: slice) -> None:
        """Undo the :meth:`append_many` that returned ``rows`` (the last one)."""
        motions, _ = split_codeword_ids(self._ids[rows][self._ids[rows] & (MAX_CODEWORDS_PER_MOTION - 1) == 0])
        for motion in motions.tolist():
            self._rows.pop(motion, None)
        self._alive[rows] = False
        self._used = rows.start

    def append(self, motion_id: int, codewords: np.ndarray) -> slice:
        count = len(codewords)
        needed = self._used + count
        if needed > len(self._vectors):
            self.reserve(max(needed, 2 * len(self._vectors), 64) - self._used)
        rows = slice(self._used, needed)
        self._vectors[rows] = codewords
        self._ids[rows] = codeword_ids(motion_id, count)
        self._alive[rows] = True
        self._rows[motion_id] = (self._used, count)
        self._used = needed
        return rows

    def discard(self, motion_id: int) -> slice:
        rows = self.rows_of(motion_id)
        self._alive[rows] = False
        self._dead += rows.stop - rows.start
        del self._rows[motion_id]
        return rows

    @property
    def needs_compaction(self) -> bool:
        return self._dead > 0 and self._dead * 2 >= self._used

    def compact(self) -> None:
        keep = self._alive[: self._used]
        self._vectors = np.ascontiguousarray(self._vectors[: self._used][keep])
        self._ids = self._ids[: self._used][keep]
        self._alive = np.ones(len(self._ids), dtype=bool)
        self._used, self._dead = len(self._ids), 0
        motions, _ = split_codeword_ids(self._ids)
        starts = np.flatnonzero(np.r_[True, motions[1:] != motions[:-1]]) if len(motions) else np.empty(0, int)
        counts = np.diff(np.r_[starts, len(motions)])
        self._rows = {int(motions[s]): (int(s), int(c)) for s, c in zip(starts, counts)}

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(vectors, ids, alive)`` of the used rows (views; dead rows included)."""
        return self._vectors[: self._used], self._ids[: self._used], self._alive[: self._used]

    def live(self) -> tuple[np.ndarray, np.ndarray]:
        """``(vectors, ids)`` of live rows only, in row order (a copy when rows are dead)."""
        vectors, ids, alive = self.arrays()
        if self._dead:
            return vectors[alive], ids[alive]
        return vectors, ids


def _grown(array: np.ndarray, capacity: int) -> np.ndarray:
    grown = np.zeros((capacity,) + array.shape[1:], dtype=array.dtype)
    grown[: len(array)] = array
    return grown


class CodewordIndex(ABC):
    """Abstract codeword search back-end; see the module docstring for the contract."""

    name: ClassVar[str]
    capabilities: ClassVar[Capabilities]

    def __init__(self, dim: int, **options) -> None:
        if not isinstance(dim, (int, np.integer)) or dim < 1:
            raise InvalidMotionError(f"index dimension must be a positive integer, got {dim!r}")
        self.dim = int(dim)
        self.options = dict(options)
        self.table = CodewordTable(self.dim)

    # -- maintenance --------------------------------------------------------------------
    def add(self, motion_id: int, codewords: np.ndarray) -> None:
        """Store the codebook of one motion."""
        motion_id, vectors = self._check_codebook(motion_id, codewords)
        rows = self.table.append(motion_id, vectors)
        self._added(motion_id, rows)

    def remove(self, motion_id: int) -> None:
        """Forget one motion's codebook."""
        motion_id = int(motion_id)
        if motion_id not in self.table:
            raise UnknownMotionError(f"motion {motion_id} is not in the index")
        rows = self.table.discard(motion_id)
        self._removed(motion_id, rows)
        if self.table.needs_compaction:
            self.table.compact()
            self._rebuild()

    def build(self, codebooks: dict[int, np.ndarray] | list[tuple[int, np.ndarray]]) -> None:
        """Add many codebooks at once (much faster than repeated :meth:`add`: validated and
        copied in bulk, then the back-end's structures are built once)."""
        items = list(codebooks.items() if isinstance(codebooks, dict) else codebooks)
        motion_ids, books, seen = [], [], set()
        for motion_id, codewords in items:
            motion_id, vectors = self._check_codebook(motion_id, codewords, finite=False)
            if motion_id in seen:
                raise InvalidMotionError(f"motion {motion_id} is already in the index")
            seen.add(motion_id)
            motion_ids.append(motion_id)
            books.append(vectors)
        rows = self.table.append_many(motion_ids, books)
        del books
        vectors = self.table.arrays()[0]
        for start in range(rows.start, rows.stop, 1 << 20):
            if not np.isfinite(vectors[start: min(start + (1 << 20), rows.stop)]).all():
                self.table.truncate(rows)
                raise InvalidMotionError("codewords holds NaN or infinite values (or values beyond float32 range)")
        self._rebuild()

    # -- queries ------------------------------------------------------------------------
    def knn(self, queries: np.ndarray, k: int) -> Neighbours:
        """The ``k`` nearest codewords of each query vector."""
        queries = self._check_vectors(queries, "queries").astype(np.float64)
        if not isinstance(k, (int, np.integer)) or k < 1:
            raise InvalidMotionError(f"k must be a positive integer, got {k!r}")
        return self._knn(queries, int(k))

    def within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        """Every codeword within ``radius`` (inclusive) of each query vector; one
        :class:`Neighbours` of 1-D arrays per query, ascending."""
        queries = self._check_vectors(queries, "queries").astype(np.float64)
        radius = _check_radius(radius)
        return self._within(queries, radius)

    def seeds(self, query: np.ndarray, count: int) -> np.ndarray:
        """Up to ``count`` motion ids likely to be near the query codebook, nearest first."""
        query = self._check_vectors(query, "query").astype(np.float64)
        if count < 1 or len(self.table) == 0:
            return np.empty(0, dtype=np.int64)
        return self._seeds(query, int(count))

    def candidates(self, query: np.ndarray, radius: float, aggregate: Aggregate = "max"
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Motions whose symmetric set distance to ``query`` may be at most ``radius``.

        Returns ``(motion_ids, lower_bounds)``. Every motion left out is certainly farther
        than ``radius``; each bound is at most the true distance. ``radius`` may be inf.
        """
        query = self._check_vectors(query, "query").astype(np.float64)
        radius = _check_radius(radius)
        if aggregate not in ("max", "mean"):
            raise InvalidMotionError(f"aggregate must be 'max' or 'mean', got {aggregate!r}")
        if self.table.n_motions == 0:
            return np.empty(0, dtype=np.int64), np.empty(0)
        return self._candidates(query, radius, aggregate)

    def codewords(self, motion_id: int) -> np.ndarray:
        """The stored codebook of one motion (float32, read-only view)."""
        try:
            view = self.table.codewords(int(motion_id))
        except KeyError:
            raise UnknownMotionError(f"motion {motion_id} is not in the index") from None
        view = view.view()
        view.setflags(write=False)
        return view

    def motion_ids(self) -> np.ndarray:
        return self.table.motion_ids()

    @property
    def n_motions(self) -> int:
        return self.table.n_motions

    def __len__(self) -> int:
        """Number of codewords held."""
        return len(self.table)

    def memory_bytes(self) -> int:
        """Bytes held by the index: the codeword table plus the back-end's own structures."""
        return self.table.nbytes + self._structure_bytes()

    def describe(self) -> str:
        """One line: what this back-end is, whether it is exact, and its size."""
        kind = "exact" if self.capabilities.exact else "approximate"
        return (f"{self.name}: {self.summary()} ({kind}); {self.n_motions} motions,"
                f" {len(self)} codewords of {self.dim} dims")

    @classmethod
    def summary(cls) -> str:
        """A few words saying what the back-end is."""
        return (cls.__doc__ or cls.__name__).strip().splitlines()[0].rstrip(".")

    # -- persistence --------------------------------------------------------------------
    def save(self, path: str | os.PathLike, *, token: str = "", content: str = "") -> None:
        """Write the index to ``path`` atomically, tagged with ``token`` (the database it
        belongs to and its generation) and ``content`` (the digest of the codebooks it was
        built from), so a later :meth:`load` can refuse a stale file, or one saved for a copy
        of the database that has the same id and generation but other motions."""
        vectors, ids = self.table.live()
        arrays = {"vectors": np.ascontiguousarray(vectors), "ids": np.ascontiguousarray(ids)}
        for key, value in self._state().items():
            arrays[f"state.{key}"] = np.ascontiguousarray(value)
        header = {"backend": self.name, "dim": self.dim, "token": token, "content": content,
                  "options": self.options, "arrays": []}
        offset = 0
        for key, value in arrays.items():
            header["arrays"].append({"name": key, "dtype": value.dtype.str, "shape": list(value.shape),
                                     "offset": offset, "nbytes": value.nbytes})
            offset += value.nbytes
        blob = json.dumps(header).encode()
        path = Path(path)
        # A temporary file of this process's own (two processes saving at once must not write
        # into one file), moved into place when complete; removed if anything fails.
        handle, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
        try:
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; keep the usual permissions
            digest = hashlib.sha256()
            with open(handle, "wb") as out:
                for chunk in (_MAGIC, struct.pack("<II", _FORMAT_VERSION, len(blob)), blob,
                              *(_raw_bytes(a) for a in arrays.values())):
                    digest.update(chunk)
                    out.write(chunk)
                out.write(digest.digest())
                out.flush()
                os.fsync(out.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path: str | os.PathLike, *, token: str | None = None, content: str | None = None) -> CodewordIndex:
        """Read an index written by :meth:`save`, checking magic, version, checksum, back-end
        and (when given) ``token`` and ``content``; any mismatch raises :class:`IndexFileError`."""
        path = Path(path)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise IndexFileError(f"index file {path} cannot be read: {exc.strerror or exc}") from None
        header, arrays = _parse_index_file(path, data)
        if header.get("backend") != cls.name:
            raise IndexFileError(f"index file {path} belongs to back-end {header.get('backend')!r}, not {cls.name!r}")
        if token is not None and header.get("token") != token:
            raise IndexFileError(f"index file {path} is stale or from another database")
        if content is not None and header.get("content", "") != content:
            raise IndexFileError(f"index file {path} is stale or from another database (it was saved for"
                                 " other codebooks: a copy of this database?)")
        try:
            index = cls(int(header["dim"]), **header.get("options", {}))
            vectors, ids = arrays.pop("vectors"), arrays.pop("ids")
        except (KeyError, TypeError, ValueError, OverflowError) as exc:  # ConfigError is a ValueError
            raise IndexFileError(f"index file {path} is corrupt (bad header: {exc})") from None
        if vectors.shape != (len(ids), index.dim) or vectors.dtype != np.float32 or ids.dtype != np.int64:
            raise IndexFileError(f"index file {path} is corrupt: codeword table has the wrong shape or type")
        motions, numbers = split_codeword_ids(ids)
        starts = np.flatnonzero(np.r_[True, motions[1:] != motions[:-1]]) if len(ids) else np.empty(0, int)
        for start, stop in zip(starts, np.r_[starts[1:], len(ids)]):
            if np.any(numbers[start:stop] != np.arange(stop - start)) or int(motions[start]) in index.table:
                raise IndexFileError(f"index file {path} is corrupt: codeword ids are out of order")
            index.table.append(int(motions[start]), vectors[start:stop])
        state = {key.removeprefix("state."): value for key, value in arrays.items()}
        if not state or not index._restore(state):
            index._rebuild()
        return index

    # -- hooks for back-ends ------------------------------------------------------------
    def _added(self, motion_id: int, rows: slice) -> None:
        """Rows ``rows`` of the table now hold ``motion_id``'s codewords. Default: rebuild."""
        self._rebuild()

    def _removed(self, motion_id: int, rows: slice) -> None:
        """Rows ``rows`` of the table are now dead. Default: rebuild."""
        self._rebuild()

    @abstractmethod
    def _rebuild(self) -> None:
        """Rebuild every search structure from ``self.table``."""

    @abstractmethod
    def _knn(self, queries: np.ndarray, k: int) -> Neighbours:
        ...

    @abstractmethod
    def _within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        ...

    def _structure_bytes(self) -> int:
        """Bytes of the back-end's search structures beyond the codeword table."""
        return 0

    def _state(self) -> dict[str, np.ndarray]:
        """Arrays worth saving beside the codewords (a serialized structure); default none."""
        return {}

    def _restore(self, state: dict[str, np.ndarray]) -> bool:
        """Take back what :meth:`_state` saved; return False to have the index rebuilt."""
        return False

    def _seeds(self, query: np.ndarray, count: int) -> np.ndarray:
        """Default: the motions owning the nearest codewords of the query's codewords."""
        found = self._knn(query, min(count, len(self.table)))
        order = np.argsort(found.distances, axis=None, kind="stable")
        motions, _ = split_codeword_ids(found.ids.ravel()[order])
        motions = motions[motions >= 0]
        _, first = np.unique(motions, return_index=True)
        return motions[np.sort(first)][:count]

    def _candidates(self, query: np.ndarray, radius: float, aggregate: Aggregate
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Default, built on radius search. With the max aggregate a motion within ``radius``
        has a codeword within ``radius`` of every query codeword; with the mean aggregate each
        query codeword's distance to it is at most ``len(query) * radius``."""
        if not np.isfinite(radius):
            ids = self.table.motion_ids()
            return ids, np.zeros(len(ids))
        reach = radius if aggregate == "max" else radius * len(query)
        per_query = self._within(query, reach)
        nearest = {}  # motion id -> list of its nearest distance per query codeword
        for q, found in enumerate(per_query):
            motions, _ = split_codeword_ids(found.ids)
            # distances come ascending: the first hit of each motion is its nearest codeword
            unique, first = np.unique(motions, return_index=True)
            for motion, distance in zip(unique.tolist(), found.distances[first].tolist()):
                nearest.setdefault(motion, {})[q] = distance
        n = len(query)
        ids, bounds = [], []
        for motion, hits in nearest.items():
            if aggregate == "max":
                if len(hits) < n:
                    continue
                bound = max(hits.values())
            else:
                bound = (sum(hits.values()) + reach * (n - len(hits))) / n
            ids.append(motion)
            bounds.append(bound)
        return np.array(ids, dtype=np.int64), deflate(np.array(bounds, dtype=np.float64))

    # -- validation ---------------------------------------------------------------------
    def _check_codebook(self, motion_id: int, codewords: np.ndarray, finite: bool = True) -> tuple[int, np.ndarray]:
        """A valid new motion id and its codewords as float32, or InvalidMotionError
        (``finite=False``: the caller checks for NaN and infinity itself, in bulk)."""
        motion_id = int(motion_id)
        if not 0 <= motion_id <= MAX_MOTION_ID:
            raise InvalidMotionError(f"motion id must be in 0..{MAX_MOTION_ID}, got {motion_id}")
        if motion_id in self.table:
            raise InvalidMotionError(f"motion {motion_id} is already in the index")
        vectors = self._check_vectors(codewords, "codewords", finite)
        if len(vectors) > MAX_CODEWORDS_PER_MOTION:
            raise InvalidMotionError(f"a codebook may hold at most {MAX_CODEWORDS_PER_MOTION} codewords, got {len(vectors)}")
        return motion_id, vectors

    def _check_vectors(self, vectors: np.ndarray, what: str, finite: bool = True) -> np.ndarray:
        array = np.asarray(vectors)
        if array.ndim == 1:
            array = array[None, :]
        if array.ndim != 2 or array.shape[1] != self.dim:
            raise InvalidMotionError(f"{what} must have shape (n, {self.dim}), got {np.shape(vectors)}")
        if array.shape[0] == 0:
            raise InvalidMotionError(f"{what} is empty")
        if not np.issubdtype(array.dtype, np.number):
            raise InvalidMotionError(f"{what} must be numeric, got dtype {array.dtype}")
        if not finite:  # the caller converts (and checks) in bulk
            return array
        array = array.astype(np.float32)
        if not np.isfinite(array).all():
            raise InvalidMotionError(f"{what} holds NaN or infinite values (or values beyond float32 range)")
        return array


_MAGIC = b"BIPEDIDX"
_FORMAT_VERSION = 1


def _raw_bytes(array: np.ndarray) -> memoryview | bytes:
    """The bytes of a contiguous array without a copy; an empty array (an empty database's
    index: shape (0, dim)) is no bytes (memoryview cannot cast a view with a zero in its shape)."""
    return memoryview(array).cast("B") if array.nbytes else b""


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def read_index_file(path: str | os.PathLike) -> tuple[dict, dict[str, np.ndarray]]:
    """The header (back-end, dim, token, options) and the arrays (``vectors``, ``ids``,
    ``state.*``) of an index file, after checking its magic, version and checksum, without
    building any search structure; :class:`IndexFileError` otherwise. ``biped check`` uses
    it to say why a file is not current and to compare its codewords with the database."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise IndexFileError(f"index file {path} cannot be read: {exc.strerror or exc}") from None
    return _parse_index_file(path, data)


def _parse_index_file(path: Path, data: bytes) -> tuple[dict, dict[str, np.ndarray]]:
    def corrupt(why: str) -> IndexFileError:
        return IndexFileError(f"index file {path} is corrupt ({why})")

    fixed = len(_MAGIC) + 8
    if len(data) < fixed + 32 or not data.startswith(_MAGIC):
        raise corrupt("not an index file")
    if hashlib.sha256(data[:-32]).digest() != data[-32:]:
        raise corrupt("checksum mismatch")
    version, header_len = struct.unpack_from("<II", data, len(_MAGIC))
    if version != _FORMAT_VERSION:
        raise IndexFileError(f"index file {path} has format version {version}; this program reads {_FORMAT_VERSION}")
    try:
        header = json.loads(data[fixed: fixed + header_len])
        if not isinstance(header, dict):
            raise corrupt("the header is not a JSON object")
        base = fixed + header_len
        payload_end = len(data) - 32
        arrays = {}
        for entry in header["arrays"]:
            start = base + int(entry["offset"])
            stop = start + int(entry["nbytes"])
            if start < base or stop > payload_end:
                raise corrupt(f"array {entry['name']} lies outside the payload")
            arrays[entry["name"]] = np.frombuffer(data, dtype=np.dtype(entry["dtype"]), offset=start,
                                                  count=int(np.prod(entry["shape"], dtype=np.int64))
                                                  ).reshape(entry["shape"]).copy()
        return header, arrays
    except (ValueError, KeyError, TypeError) as exc:
        raise corrupt(f"bad header: {exc}") from None


def _check_radius(radius: float) -> float:
    try:
        value = float(radius)
    except (TypeError, ValueError):
        raise InvalidMotionError(f"radius must be a number, got {radius!r}") from None
    if not value >= 0:  # also rejects NaN
        raise InvalidMotionError(f"radius must be >= 0, got {radius!r}")
    return value
