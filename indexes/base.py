"""The one contract every codeword search back-end keeps: the motion-level one.

All codewords of all motions live in one index, held by the base class in a
:class:`~indexes.table.CodewordTable` (float32, the database's storage type), so every
back-end can hand out a motion's codebook (:meth:`CodewordIndex.codewords`) and be rebuilt
from it. A back-end answers, for a query codebook:

* which motions may lie within a radius of it, each with a valid lower bound of its distance
  (:meth:`CodewordIndex.candidates`), and a few motions likely to be near, to start a top-k
  search with a finite threshold (:meth:`CodewordIndex.seeds`);
* from those, the exact answers: the k nearest motions (:meth:`CodewordIndex.top_k`) and every
  motion within a radius (:meth:`CodewordIndex.within`), by the algorithm of
  :mod:`indexes.search`. This is the one seam the engine searches through: a back-end that
  answers otherwise (a composite of shards) overrides these two and stays exact without
  handing out its codewords.

Codeword-level queries (the k nearest codewords of each query vector, every codeword within a
radius) are an optional part, :class:`CodewordQueries`. Their results come as ``(distances,
ids)``: float64 true Euclidean distances, ascending, ties broken by lower id, a missing
neighbour as ``id = -1, distance = inf``; ids as :func:`~indexes.table.codeword_ids`. Input
is validated here, once; back-ends implement the underscored hooks. Every distance is computed
in float64 from the stored float32 values, so an exact back-end agrees with a float64 brute
force over the stored codebooks. The file format is :mod:`indexes.persist`'s.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable, ClassVar, Iterable, Literal

import numpy as np

from indexes import search
from indexes.errors import CodebookError, IndexFileError, UnknownMotionIdError
from indexes.persist import check_header, read_index_file, write_index_file
from indexes.search import Match, SearchStats, SetDistance
from indexes.table import MAX_CODEWORDS_PER_MOTION, MAX_MOTION_ID, CodewordTable, split_codeword_ids

Aggregate = Literal["max", "mean"]
"""How a directed set distance combines point-to-set distances: ``"max"`` gives the
Hausdorff distance, ``"mean"`` the modified (mean) Hausdorff distance."""

CodebookSource = Callable[[], Iterable[tuple[int, np.ndarray]]]
"""Reads every stored ``(motion id, codewords)`` anew (a database's codebooks, in id order)."""

BOUND_SLACK = 1e-9
"""Relative deflation applied to computed lower bounds so rounding never makes one invalid."""

REFIT_FLOOR = 64
"""Items added beyond twice the fitted ones before a refit (see :func:`refit_due`)."""


def deflate(bounds: np.ndarray) -> np.ndarray:
    """Lower bounds made slightly smaller (and never negative) so rounding cannot break them."""
    return np.maximum(bounds - BOUND_SLACK * (1.0 + np.abs(bounds)), 0.0)


def refit_due(size: int, fitted: int, floor: int = REFIT_FLOOR) -> bool:
    """Whether what was fitted to ``fitted`` items (extent directions, principal axes, a
    centre) is to be refitted now that there are ``size``: once the data has doubled, past
    ``floor`` more (so a small collection is not refitted at every add)."""
    return size > 2 * fitted + floor


@dataclass(frozen=True)
class Capabilities:
    """What a back-end promises: whether its answers are exact."""

    exact: bool


@dataclass(frozen=True)
class Neighbours:
    """Codeword search result, both arrays shaped (n_queries, k)."""

    distances: np.ndarray
    ids: np.ndarray

    @classmethod
    def missing(cls, n_queries: int, k: int) -> Neighbours:
        """A result of nothing found yet (``inf`` and ``-1`` everywhere), to be filled in."""
        return cls(np.full((n_queries, k), np.inf), np.full((n_queries, k), -1, dtype=np.int64))


class CodewordIndex(ABC):
    """Abstract codeword search back-end; see the module docstring for the contract."""

    name: ClassVar[str]
    capabilities: ClassVar[Capabilities]

    def __init__(self, dim: int, **options) -> None:
        if not isinstance(dim, (int, np.integer)) or dim < 1:
            raise CodebookError(f"index dimension must be a positive integer, got {dim!r}")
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
            raise UnknownMotionIdError(f"motion {motion_id} is not in the index")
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
                raise CodebookError(f"motion {motion_id} is already in the index")
            seen.add(motion_id)
            motion_ids.append(motion_id)
            books.append(vectors)
        rows = self.table.append_many(motion_ids, books)
        del books
        vectors = self.table.arrays()[0]
        for start in range(rows.start, rows.stop, 1 << 20):
            if not np.isfinite(vectors[start: min(start + (1 << 20), rows.stop)]).all():
                self.table.truncate(rows)
                raise CodebookError("codewords holds NaN or infinite values (or values beyond float32 range)")
        self._rebuild()

    def build_arrays(self, motion_ids: np.ndarray, vectors: np.ndarray, offsets: np.ndarray) -> None:
        """:meth:`build` from one table of codewords: motion ``motion_ids[i]``'s are rows
        ``offsets[i]:offsets[i + 1]`` of ``vectors``. An empty index keeps a C-contiguous
        float32 ``vectors`` as its own table instead of copying it (the caller hands it over),
        so a collection as large as memory allows is held once, not twice, while it is built."""
        motion_ids = np.asarray(motion_ids, dtype=np.int64)
        offsets = np.asarray(offsets, dtype=np.int64)
        vectors = np.asarray(vectors)
        counts = np.diff(offsets)
        if (offsets.shape != (len(motion_ids) + 1,) or offsets[0] != 0 or offsets[-1] != len(vectors)
                or np.any(counts < 1)):
            raise CodebookError("offsets must start at 0, rise by at least one codeword a motion and end at the"
                                " number of codewords")
        if len(vectors) == 0 or vectors.dtype != np.float32 or not vectors.flags.c_contiguous or len(self.table):
            self.build([(m, vectors[a:b]) for m, a, b in zip(motion_ids.tolist(), offsets[:-1], offsets[1:])])
            return
        if vectors.ndim != 2 or vectors.shape[1] != self.dim:
            raise CodebookError(f"codewords must have shape (n, {self.dim}), got {vectors.shape}")
        if motion_ids.min() < 0 or motion_ids.max() > MAX_MOTION_ID or len(np.unique(motion_ids)) != len(motion_ids):
            raise CodebookError(f"motion ids must be distinct and in 0..{MAX_MOTION_ID}")
        if counts.max() > MAX_CODEWORDS_PER_MOTION:
            raise CodebookError(f"a codebook may hold at most {MAX_CODEWORDS_PER_MOTION} codewords, got {counts.max()}")
        for start in range(0, len(vectors), 1 << 20):
            if not np.isfinite(vectors[start: start + (1 << 20)]).all():
                raise CodebookError("codewords holds NaN or infinite values (or values beyond float32 range)")
        self.table.adopt(motion_ids, vectors, offsets)
        self._rebuild()

    def set_codebook_source(self, source: CodebookSource) -> None:
        """Where this index can read every stored codebook again. A composite back-end (shards
        that live in other processes) rebuilds a lost part from it; others keep their codewords
        themselves and need nothing."""

    @classmethod
    def saved_codewords(cls, path: str | os.PathLike, header: dict, arrays: dict[str, np.ndarray]
                        ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(vectors, ids)`` of the codeword table a file of this back-end holds, from its
        checked header and arrays (``biped check`` compares them with the database); a back-end
        that keeps its table in other files reads them here."""
        return arrays.get("vectors"), arrays.get("ids")

    # -- motion queries -----------------------------------------------------------------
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
            raise CodebookError(f"aggregate must be 'max' or 'mean', got {aggregate!r}")
        if self.table.n_motions == 0:
            return np.empty(0, dtype=np.int64), np.empty(0)
        return self._candidates(query, radius, aggregate)

    def top_k(self, query: np.ndarray, k: int, distance: SetDistance, exclude: frozenset[int] = frozenset(),
              stats: SearchStats | None = None) -> list[Match]:
        """The ``k`` motions nearest to the query codebook by ``distance`` (fewer if the index
        holds fewer), nearest first, ties by lower id; ``exclude``: motion ids left out."""
        return search.top_k(self, query, k, distance, exclude, stats)

    def within(self, query: np.ndarray, radius: float, distance: SetDistance, exclude: frozenset[int] = frozenset(),
               stats: SearchStats | None = None) -> list[Match]:
        """Every motion whose distance to the query codebook is at most ``radius``, nearest first."""
        return search.within(self, query, radius, distance, exclude, stats)

    # -- what the index holds -----------------------------------------------------------
    def codewords(self, motion_id: int) -> np.ndarray:
        """The stored codebook of one motion (float32, read-only view)."""
        try:
            view = self.table.codewords(int(motion_id))
        except KeyError:
            raise UnknownMotionIdError(f"motion {motion_id} is not in the index") from None
        view = view.view()
        view.setflags(write=False)
        return view

    def motion_ids(self) -> np.ndarray:
        return self.table.motion_ids()

    def __contains__(self, motion_id: int) -> bool:
        """Whether the index holds a codebook of ``motion_id``."""
        return motion_id in self.table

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
                  "options": self.options}
        write_index_file(path, header, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike, *, token: str | None = None, content: str | None = None) -> CodewordIndex:
        """Read an index written by :meth:`save`, checking magic, version, checksum, back-end
        and (when given) ``token`` and ``content``; any mismatch raises :class:`IndexFileError`."""
        header, arrays = read_index_file(path)
        check_header(path, header, cls.name, token, content)
        try:
            index = cls(int(header["dim"]), **header.get("options", {}))
            vectors, ids = arrays.pop("vectors"), arrays.pop("ids")
        except (KeyError, TypeError, ValueError, OverflowError) as exc:  # option errors are ValueErrors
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
    def _seeds(self, query: np.ndarray, count: int) -> np.ndarray:
        """:meth:`seeds` of a valid float64 query, ``count >= 1``, in a non-empty index."""

    @abstractmethod
    def _candidates(self, query: np.ndarray, radius: float, aggregate: Aggregate
                    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`candidates` of a valid float64 query and radius, in an index with motions."""

    def _structure_bytes(self) -> int:
        """Bytes of the back-end's search structures beyond the codeword table."""
        return 0

    def _state(self) -> dict[str, np.ndarray]:
        """Arrays worth saving beside the codewords (a serialized structure); default none."""
        return {}

    def _restore(self, state: dict[str, np.ndarray]) -> bool:
        """Take back what :meth:`_state` saved; return False to have the index rebuilt."""
        return False

    # -- validation ---------------------------------------------------------------------
    def _check_codebook(self, motion_id: int, codewords: np.ndarray, finite: bool = True) -> tuple[int, np.ndarray]:
        """A valid new motion id and its codewords as float32, or CodebookError
        (``finite=False``: the caller checks for NaN and infinity itself, in bulk)."""
        motion_id = int(motion_id)
        if not 0 <= motion_id <= MAX_MOTION_ID:
            raise CodebookError(f"motion id must be in 0..{MAX_MOTION_ID}, got {motion_id}")
        if motion_id in self.table:
            raise CodebookError(f"motion {motion_id} is already in the index")
        vectors = self._check_vectors(codewords, "codewords", finite)
        if len(vectors) > MAX_CODEWORDS_PER_MOTION:
            raise CodebookError(f"a codebook may hold at most {MAX_CODEWORDS_PER_MOTION} codewords, got {len(vectors)}")
        return motion_id, vectors

    def _check_vectors(self, vectors: np.ndarray, what: str, finite: bool = True) -> np.ndarray:
        array = np.asarray(vectors)
        if array.ndim == 1:
            array = array[None, :]
        if array.ndim != 2 or array.shape[1] != self.dim:
            raise CodebookError(f"{what} must have shape (n, {self.dim}), got {np.shape(vectors)}")
        if array.shape[0] == 0:
            raise CodebookError(f"{what} is empty")
        if not np.issubdtype(array.dtype, np.number):
            raise CodebookError(f"{what} must be numeric, got dtype {array.dtype}")
        if not finite:  # the caller converts (and checks) in bulk
            return array
        array = array.astype(np.float32)
        if not np.isfinite(array).all():
            raise CodebookError(f"{what} holds NaN or infinite values (or values beyond float32 range)")
        return array


class CodewordQueries(ABC):
    """The optional codeword-level part of the contract, for a :class:`CodewordIndex`: the
    ``k`` nearest codewords of each query vector and every codeword within a radius of each.
    The engine's search does not use it; every built-in back-end offers it."""

    def nearest_codewords(self, queries: np.ndarray, k: int) -> Neighbours:
        """The ``k`` nearest codewords of each query vector."""
        queries = self._check_vectors(queries, "queries").astype(np.float64)
        if not isinstance(k, (int, np.integer)) or k < 1:
            raise CodebookError(f"k must be a positive integer, got {k!r}")
        return self._knn(queries, int(k))

    def codewords_within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        """Every codeword within ``radius`` (inclusive) of each query vector; one
        :class:`Neighbours` of 1-D arrays per query, ascending."""
        queries = self._check_vectors(queries, "queries").astype(np.float64)
        radius = _check_radius(radius)
        return self._within(queries, radius)

    @abstractmethod
    def _knn(self, queries: np.ndarray, k: int) -> Neighbours:
        ...

    @abstractmethod
    def _within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        ...


def _check_radius(radius: float) -> float:
    try:
        value = float(radius)
    except (TypeError, ValueError):
        raise CodebookError(f"radius must be a number, got {radius!r}") from None
    if not value >= 0:  # also rejects NaN
        raise CodebookError(f"radius must be >= 0, got {radius!r}")
    return value
