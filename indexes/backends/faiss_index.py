"""FAISS search (``faiss-cpu``): exact brute force in float32 (``"faiss"``), or HNSW graphs,
approximate (``"faiss-hnsw"``, also reached as ``mode="hnsw"``).

Good at: raw float32 throughput (SIMD and BLAS, one matrix product per batch of queries),
cheap incremental add. No FAISS blob is saved or read (``faiss.deserialize_index`` would run
FAISS's C++ reader on whatever a hand-made index file holds): the flat index is rebuilt from
the saved codewords on load, the HNSW graph is saved as plain integer arrays that are checked
before FAISS walks them. The exact mode
shortlists with float32 squared distances widened by a rigorous rounding margin (vectors are
centred first, which keeps the margin small) and re-measures the shortlist in float64, so it
returns exactly what brute force returns, ties by lower id. Motion search range-searches a
few spread-out query codewords (``query_probes``, default 2; with the Hausdorff distance a
motion within r has a codeword within r of each) and measures the motions hit by all of them
with one matrix product. Bad at: pruning: the flat index compares every query vector with
every stored codeword, so each probe costs a full scan, and the mean aggregate needs every
query codeword. HNSW answers k-NN in far less time but misses neighbours (its recall falls
as the collection grows, and radius and motion queries built on it miss more); its class
declares ``exact=False``. Removed codewords are masked with an id selector until the table
compacts. FAISS's thread count is process-wide: it is set (default 1) before every search.
"""

from __future__ import annotations

import faiss
import numpy as np

from indexes.base import Aggregate, Capabilities, CodewordIndex, CodewordQueries, Neighbours, refit_due
from indexes.bounds import (CodebookRows, candidate_probes, codebook_bounds, live_codebooks, motions_hit,
                            rank_rows, rows_knn, rows_within, seed_motions)
from indexes.errors import IndexOptionError
from indexes.options import check_options

_UNIT = 2.0 ** -24  # float32 unit roundoff
MAX_CODEWORDS = 2 ** 62  # a saved fit count beyond this is corrupt
_SEED_PROBES = 4     # query codewords whose nearest rows propose seed motions (each is a full scan)


class FaissIndex(CodewordQueries, CodewordIndex):
    """Exact FAISS flat (float32 brute force) search, re-measured in float64."""

    name = "faiss"
    capabilities = Capabilities(exact=True)
    mode = "flat"

    def __new__(cls, dim: int, mode: str = "flat", **options):
        if cls is FaissIndex and mode == "hnsw":
            cls = FaissHNSWIndex  # its class declares the approximate capabilities
        return super().__new__(cls)

    def __init__(self, dim: int, mode: str = "flat", threads: int = 1, query_probes: int = 2) -> None:
        self._setup(dim, mode=mode, threads=threads, query_probes=query_probes)

    def _setup(self, dim: int, mode: str, threads: int, query_probes: int, **extra) -> None:
        if mode not in ("flat", "hnsw"):
            raise IndexOptionError(f"faiss option mode must be 'flat' or 'hnsw', got {mode!r}")
        if mode != self.mode:
            raise IndexOptionError(f"back-end {self.name!r} has mode {self.mode!r}, not {mode!r}")
        super().__init__(dim, mode=mode, **check_options("faiss", threads=threads, query_probes=query_probes),
                         **extra)
        faiss.omp_set_num_threads(self.options["threads"])
        self._rebuild()

    # -- maintenance --------------------------------------------------------------------
    def _new_faiss(self):
        return faiss.IndexFlatL2(self.dim)

    def _rebuild(self) -> None:
        vectors, ids, alive = self.table.arrays()
        self._fitted = len(self.table)
        self._centre = vectors[alive].mean(axis=0, dtype=np.float64) if alive.any() else np.zeros(self.dim)
        self._spread = 0.0
        self._faiss = self._new_faiss()
        self._reset_derived()
        self._append(vectors)

    def _reset_derived(self) -> None:
        self._codebooks = CodebookRows(self.table.arrays()[1])
        self._selector = None

    def _append(self, vectors: np.ndarray) -> None:
        """Add rows to the FAISS index (centred, float32); FAISS ids are table rows."""
        for start in range(0, len(vectors), 1 << 16):
            centred = np.asarray(vectors[start: start + (1 << 16)], dtype=np.float64) - self._centre
            self._spread = max(self._spread, float(np.sqrt(np.einsum("ij,ij->i", centred, centred).max())))
            self._faiss.add(np.ascontiguousarray(centred, dtype=np.float32))

    def _added(self, motion_id: int, rows: slice) -> None:
        if refit_due(len(self.table), self._fitted, floor=0) or self._faiss.ntotal != rows.start:
            self._rebuild()  # re-centre once the data has doubled
            return
        self._append(self.table.arrays()[0][rows])
        self._codebooks.append(rows)
        self._selector = None

    def _removed(self, motion_id: int, rows: slice) -> None:
        self._selector = None  # rows stay in FAISS, masked until the table compacts (then: rebuild)

    def _state(self) -> dict[str, np.ndarray]:
        """Nothing: the flat index is rebuilt from the saved codewords on load (as fast as
        reading it back). No FAISS blob is ever saved or read: a checksum is no proof of
        origin, and ``faiss.deserialize_index`` would hand a hand-made file's bytes to C++."""
        return {}

    def _restore(self, state: dict[str, np.ndarray]) -> bool:
        return False

    def _configure(self) -> None:
        """Settings not kept by serialization (none for the flat index)."""

    # -- searching FAISS ----------------------------------------------------------------
    def _params(self):
        """Search parameters masking dead rows (None when every row is alive)."""
        _, _, alive = self.table.arrays()
        if alive.all():
            return self._search_params(None)
        if self._selector is None:
            bitmap = np.packbits(alive, bitorder="little")
            self._selector = (bitmap, faiss.IDSelectorBitmap(len(alive), faiss.swig_ptr(bitmap)))
        return self._search_params(self._selector[1])

    def _search_params(self, selector):
        return None if selector is None else faiss.SearchParameters(sel=selector)

    def _margins(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per query ``(e1, e2)``: a row's true distance d and FAISS's squared float32 one s
        satisfy |d - sqrt(s +- e2)| <= e1 (rounding of the centred vectors, and of the
        float32 |x|^2 + |y|^2 - 2 x.y FAISS may compute)."""
        scale = np.sqrt(((queries - self._centre) ** 2).sum(axis=1)) + self._spread
        return 4 * _UNIT * scale + 1e-30, 8 * (self.dim + 4) * _UNIT * scale ** 2 + 1e-30

    def _search(self, queries: np.ndarray, k: int):
        faiss.omp_set_num_threads(self.options["threads"])
        centred = np.ascontiguousarray(queries - self._centre, dtype=np.float32)
        return self._faiss.search(centred, k, params=self._params())

    def _range(self, queries: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(query index, row, lower bound)`` of every live row within ``reach`` (and more)."""
        faiss.omp_set_num_threads(self.options["threads"])
        e1, e2 = self._margins(queries)
        limit = (reach + e1) ** 2 + e2
        centred = np.ascontiguousarray(queries - self._centre, dtype=np.float32)
        lims, squared, rows = self._faiss.range_search(centred, float(limit.max()) * (1 + 1e-6),
                                                       params=self._params())
        which = np.repeat(np.arange(len(queries)), np.diff(lims).astype(np.int64))
        keep = squared <= limit[which]
        which, rows, squared = which[keep], rows[keep], squared[keep].astype(np.float64)
        lower = np.maximum(np.sqrt(np.maximum(squared - e2[which], 0.0)) - e1[which], 0.0)
        return which, rows.astype(np.int64), lower

    # -- codeword queries ---------------------------------------------------------------
    def _knn(self, queries: np.ndarray, k: int) -> Neighbours:
        vectors, ids, alive = self.table.arrays()
        result = Neighbours.missing(len(queries), k)
        distances, found = result.distances, result.ids
        total = self._faiss.ntotal
        if len(self.table) == 0:
            return result
        e1, e2 = self._margins(queries)
        want = min(k + 8, total)
        batch_squared, batch_rows = self._search(queries, want)
        for q, query in enumerate(queries):
            size, squared, rows = want, batch_squared[q], batch_rows[q]
            while True:
                returned = rows[rows >= 0]
                d, i = rank_rows(query, vectors, ids, returned, k)
                if len(returned) < size or size >= total:
                    break  # every live row was returned
                kth = d[k - 1] if len(d) >= k else np.inf
                unseen = np.sqrt(max(float(squared[-1]) - e2[q], 0.0)) - e1[q]  # every row not returned
                if unseen > kth:
                    break
                size = min(2 * size, total)
                squared, rows = (a[0] for a in self._search(query[None], size))
            distances[q, : len(d)], found[q, : len(d)] = d, i
        return result

    def _within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        return rows_within(queries, self.table, radius, lambda: self._range(queries, radius)[:2])

    # -- motion queries -----------------------------------------------------------------
    def _seeds(self, query: np.ndarray, count: int) -> np.ndarray:
        vectors, ids, _ = self.table.arrays()
        probes = query[candidate_probes(query, "max", _SEED_PROBES)]
        _, rows = self._search(probes, min(2 * count + 4, self._faiss.ntotal))
        return seed_motions(query, rows, vectors, ids, self._codebooks, count)

    def _candidates(self, query: np.ndarray, radius: float, aggregate: Aggregate
                    ) -> tuple[np.ndarray, np.ndarray]:
        vectors, ids, alive = self.table.arrays()
        if not np.isfinite(radius):
            numbers = live_codebooks(self._codebooks, alive)
        else:  # radius hits of a few query codewords (max) or of all (mean); see bounds.py
            rule = aggregate if self.capabilities.exact else "mean"  # HNSW misses: take the union
            probes = query[candidate_probes(query, rule, self.options["query_probes"])]
            which, rows, _ = self._range(probes, radius)
            numbers = motions_hit(self._codebooks, rows, which, len(probes), rule)
        return codebook_bounds(query, radius, aggregate, numbers, vectors, ids, self._codebooks)


class FaissHNSWIndex(FaissIndex):
    """Approximate FAISS HNSW graph search, re-measured in float64 (recall below 1).

    Motion candidates take the union of every query codeword's (approximate) radius hits,
    since an intersection of a few would compound the misses; their bounds are exact.
    """

    name = "faiss-hnsw"
    capabilities = Capabilities(exact=False)
    mode = "hnsw"

    def __init__(self, dim: int, mode: str = "hnsw", threads: int = 1, query_probes: int = 2, M: int = 32,
                 ef_search: int = 64, ef_construction: int = 80) -> None:
        self._setup(dim, mode=mode, threads=threads, query_probes=query_probes,
                    **check_options("faiss", M=M, ef_search=ef_search, ef_construction=ef_construction))

    def _new_faiss(self):
        index = faiss.IndexHNSWFlat(self.dim, self.options["M"])
        index.hnsw.efConstruction = self.options["ef_construction"]
        index.hnsw.efSearch = self.options["ef_search"]
        return index

    def _configure(self) -> None:
        self._faiss.hnsw.efSearch = self.options["ef_search"]

    # -- persistence: the graph as plain integer arrays, checked before FAISS sees them ------
    def _state(self) -> dict[str, np.ndarray]:
        """The HNSW graph (slow to rebuild on a large table, so saved) as the arrays
        FAISS keeps it in; the vectors are the saved codewords. Never a FAISS blob."""
        if len(self.table) != self._faiss.ntotal:
            return {}  # masked rows are not saved: the loaded table is compacted, so rebuild
        hnsw = self._faiss.hnsw
        return {"levels": faiss.vector_to_array(hnsw.levels), "offsets": faiss.vector_to_array(hnsw.offsets),
                "neighbors": faiss.vector_to_array(hnsw.neighbors),
                "entry": np.array([hnsw.entry_point, hnsw.max_level], dtype=np.int64),
                "geometry": np.r_[self._centre, self._spread, self._fitted]}

    def _restore(self, state: dict[str, np.ndarray]) -> bool:
        """Take back a graph saved by :meth:`_state` if every array is consistent (node levels
        within FAISS's level table, offsets matching them, neighbours among the codewords, a
        top-level entry point), so FAISS only ever walks a valid graph; else rebuild."""
        try:
            levels, offsets, neighbors, entry, geometry = (
                state[k] for k in ("levels", "offsets", "neighbors", "entry", "geometry"))
        except KeyError:
            return False
        n = len(self.table)
        fresh = self._new_faiss()
        cum = faiss.vector_to_array(fresh.hnsw.cum_nneighbor_per_level).astype(np.int64)
        if (levels.dtype != np.int32 or offsets.dtype != np.uint64 or neighbors.dtype != np.int32
                or entry.dtype != np.int64 or geometry.dtype != np.float64 or levels.shape != (n,)
                or offsets.shape != (n + 1,) or neighbors.ndim != 1 or entry.shape != (2,)
                or geometry.shape != (self.dim + 2,) or not np.isfinite(geometry).all()
                or not 0 <= geometry[-1] <= MAX_CODEWORDS):
            return False
        levels64 = levels.astype(np.int64)
        if n == 0 or levels64.min() < 1 or levels64.max() >= len(cum):
            return False
        if offsets[0] != 0 or int(offsets[-1]) != len(neighbors):
            return False
        if not np.array_equal(np.diff(offsets.astype(np.int64)), cum[levels64]):
            return False
        if len(neighbors) and (neighbors.min() < -1 or neighbors.max() >= n):
            return False
        entry_point, max_level = int(entry[0]), int(entry[1])
        if not (0 <= entry_point < n and max_level == int(levels64.max()) - 1 == int(levels64[entry_point]) - 1):
            return False
        self._centre, self._fitted = geometry[: self.dim], int(geometry[-1])
        self._spread = 0.0
        self._faiss = fresh.storage  # _append adds the centred vectors to the flat storage...
        try:
            self._append(self.table.arrays()[0][: n])
        finally:
            self._faiss = fresh
        fresh.ntotal = n
        hnsw = fresh.hnsw
        faiss.copy_array_to_vector(levels, hnsw.levels)
        faiss.copy_array_to_vector(offsets, hnsw.offsets)
        faiss.copy_array_to_vector(neighbors, hnsw.neighbors)
        hnsw.entry_point, hnsw.max_level = entry_point, max_level
        self._configure()
        self._reset_derived()
        return True

    def _search_params(self, selector):
        if selector is None:
            return faiss.SearchParametersHNSW(efSearch=self.options["ef_search"])
        return faiss.SearchParametersHNSW(efSearch=self.options["ef_search"], sel=selector)

    def _knn(self, queries: np.ndarray, k: int) -> Neighbours:
        def proposals():
            _, batch_rows = self._search(queries, min(k, self._faiss.ntotal))
            return (rows[rows >= 0] for rows in batch_rows)

        return rows_knn(queries, self.table, k, proposals)
