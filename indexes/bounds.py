"""Exact distance kernels and the helpers that make shortlisting back-ends exact.

A structure (a tree, a FAISS index, a scan) proposes rows or motions; these functions measure
them exactly in float64 and bound what they cannot measure, with rigorous allowances for the
rounding of matrix products, so every back-end returns exactly what a float64 brute force
over the stored codewords returns. Per-motion summary bounds live in
:mod:`indexes.summaries`.
"""

from __future__ import annotations

import numpy as np

from typing import Callable, Iterable

from indexes.base import Aggregate, Neighbours, deflate
from indexes.table import split_codeword_ids

GEMM_ERROR = 1e-12
"""Bound on the relative error of a squared distance computed as |a|^2 + |b|^2 - 2 a.b, as a
fraction of |a|^2 + |b|^2 (float64; generous for dimensions up to a few thousand)."""


UNIT32 = 2.0 ** -24
"""Unit roundoff of float32."""


def product_error(dim: int) -> float:
    """Bound, relative to |a|^2 + |b|^2, on the error of |a|^2 + |b|^2 - 2 a.b when a.b is a
    float32 product of length ``dim`` (twice the worst-case accumulation error)."""
    return 2.0 * (dim + 2) * UNIT32


def lower_distances32(a: np.ndarray, b: np.ndarray, a_sq: np.ndarray, b_sq: np.ndarray) -> np.ndarray:
    """Lower bounds of the distances between rows of float32 ``a`` and ``b`` (float64 out),
    given their squared norms in float64: one float32 matrix product, lowered by its error."""
    scale = a_sq[:, None] + b_sq[None, :]
    squared = scale - 2.0 * (a @ b.T).astype(np.float64)
    return np.sqrt(np.maximum(squared - product_error(a.shape[1]) * scale, 0.0))


def lower_distances32_fast(a: np.ndarray, b: np.ndarray, a_sq_lowered: np.ndarray, b_sq: np.ndarray) -> np.ndarray:
    """Float32 lower bounds of the distances between rows of float32 ``a`` and ``b``, shape
    (len(a), len(b)), in a few in-place passes: ``a_sq_lowered`` is |a|^2 already lowered by
    at least ``(product_error(dim) + 16 u) (|a|^2 + max |b|^2)``, which covers the float32
    product and every later rounding (sums, square root: the result is lowered by 4 u)."""
    squared = a @ (-2.0 * b).T   # -2 a.b: scaling by 2 is exact
    squared += a_sq_lowered.astype(np.float32)[:, None]
    squared += b_sq.astype(np.float32)[None, :]
    np.maximum(squared, 0.0, out=squared)
    distances = np.sqrt(squared, out=squared)
    distances *= np.float32(1.0 - 4 * UNIT32)
    return distances


def exact_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances between rows of ``a`` and ``b`` by direct differences, float64."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    diff = a[:, None, :] - b[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))


def squared_norms(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return np.einsum("ij,ij->i", a, a)


def lower_distances(a: np.ndarray, b: np.ndarray, a_sq: np.ndarray | None = None,
                    b_sq: np.ndarray | None = None) -> np.ndarray:
    """Lower bounds of the distances between rows of ``a`` and ``b``, by one matrix product."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a_sq = squared_norms(a) if a_sq is None else a_sq
    b_sq = squared_norms(b) if b_sq is None else b_sq
    scale = a_sq[:, None] + b_sq[None, :]
    squared = scale - 2.0 * (a @ b.T)
    return np.sqrt(np.maximum(squared - GEMM_ERROR * scale, 0.0))


def approximate_squared(a: np.ndarray, b: np.ndarray, b_sq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared distances by one matrix product, with the per-entry error bound."""
    a = np.asarray(a, dtype=np.float64)
    a_sq = squared_norms(a)
    scale = a_sq[:, None] + b_sq[None, :]
    return scale - 2.0 * (a @ np.asarray(b, dtype=np.float64).T), GEMM_ERROR * scale


def exact_knn(queries: np.ndarray, vectors: np.ndarray, ids: np.ndarray, k: int,
              vectors_sq: np.ndarray | None = None):
    """Exact k nearest rows of ``vectors`` for each query: ``(distances, ids)`` shaped
    (n_queries, k), ties by lower id, padded with inf / -1.

    A matrix product shortlists every row that can be among the k nearest (error bound
    included); the shortlist is then measured by direct differences.
    """
    n = len(queries)
    distances = np.full((n, k), np.inf)
    found = np.full((n, k), -1, dtype=np.int64)
    if len(vectors) == 0:
        return distances, found
    vectors_sq = squared_norms(vectors) if vectors_sq is None else vectors_sq
    squared, error = approximate_squared(queries, vectors, vectors_sq)
    take = min(k, len(vectors))
    for q in range(n):
        kth = np.partition(squared[q], take - 1)[take - 1]
        limit = kth + error[q].max() * 2
        shortlist = np.flatnonzero(squared[q] - error[q] <= limit)
        exact = exact_distances(queries[q: q + 1], vectors[shortlist])[0]
        order = np.lexsort((ids[shortlist], exact))[:take]
        distances[q, :take] = exact[order]
        found[q, :take] = ids[shortlist][order]
    return distances, found


def exact_within(queries: np.ndarray, vectors: np.ndarray, ids: np.ndarray, radius: float,
                 vectors_sq: np.ndarray | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Exact ``(distances, ids)`` of every row within ``radius`` of each query, ascending."""
    if len(vectors) == 0:
        return [(np.empty(0), np.empty(0, dtype=np.int64)) for _ in range(len(queries))]
    vectors_sq = squared_norms(vectors) if vectors_sq is None else vectors_sq
    squared, error = approximate_squared(queries, vectors, vectors_sq)
    results = []
    for q in range(len(queries)):
        shortlist = np.flatnonzero(squared[q] - error[q] <= radius * radius)
        exact = exact_distances(queries[q: q + 1], vectors[shortlist])[0]
        inside = exact <= radius
        chosen, distance = shortlist[inside], exact[inside]
        order = np.lexsort((ids[chosen], distance))
        results.append((distance[order], ids[chosen][order]))
    return results


# -- helpers for back-ends that shortlist codewords by a lower bound ---------------------
# (kdtree, rtree, faiss: a structure proposes rows, these functions make the answer exact)

PROJECTION_SLACK = 1e-9
"""Absolute error allowed for a projected distance, as a fraction of |q - centre| + the
largest |x - centre| of the stored rows (the rounding is below 1e-12 of that up to D ~ 1000)."""


PCA_SAMPLE = 200_000
"""Rows a PCA projection is fitted on, at most."""


def pca_basis(vectors: np.ndarray, dims: int) -> tuple[np.ndarray, np.ndarray]:
    """``(centre, basis)``: mean and ``dims`` orthonormal principal axes (columns) of
    ``vectors``, so ``|(x - centre) @ basis - (y - centre) @ basis| <= |x - y|``. With
    ``dims >= dim`` the basis is the identity and the centre is zero; with fewer than two
    rows it is the first ``dims`` coordinate axes. Rows that span fewer than ``dims``
    directions get their principal axes first, then orthonormal completions.
    The axes are fitted on at most ``PCA_SAMPLE`` rows (a fixed, evenly spaced subset): any
    orthonormal basis keeps the bound, and a float64 copy of millions of rows would not fit.
    Memory is the sample plus ``min(rows, dim) x dim`` (the covariance when rows outnumber
    dimensions, else a thin SVD of the rows), never ``dim x dim`` for a few rows of a wide
    state vector, and the basis is ``dim x dims``."""
    vectors = np.asarray(vectors)
    if len(vectors) > PCA_SAMPLE:
        vectors = vectors[:: -(-len(vectors) // PCA_SAMPLE)]
    dim = vectors.shape[1]
    dims = min(int(dims), dim)
    if dims >= dim or len(vectors) < 2:
        basis = np.zeros((dim, dims))
        basis[np.arange(dims), np.arange(dims)] = 1.0
        return np.zeros(dim), basis
    vectors = vectors.astype(np.float64)
    centre = vectors.mean(axis=0)
    centred = vectors - centre
    if len(centred) >= dim:
        _, axes = np.linalg.eigh(centred.T @ centred)  # ascending eigenvalues
        return centre, np.ascontiguousarray(axes[:, ::-1][:, :dims])
    _, _, vt = np.linalg.svd(centred, full_matrices=False)  # rows: axes, descending
    axes = vt[:dims].T
    if axes.shape[1] < dims:  # fewer rows than axes: complete with coordinate axes
        completion = np.zeros((dim, dims))
        completion[np.arange(dims), np.arange(dims)] = 1.0
        q, _ = np.linalg.qr(np.c_[axes, completion])  # orthonormal; its first columns span ``axes``
        q[:, : axes.shape[1]] = axes
        axes = q[:, :dims]
    return centre, np.ascontiguousarray(axes)


def project_rows(vectors: np.ndarray, centre: np.ndarray, basis: np.ndarray, block: int = 1 << 16
                 ) -> tuple[np.ndarray, float]:
    """``((vectors - centre) @ basis, largest |vector - centre|)`` in float64, a block of rows
    at a time (no full-size float64 copy); an identity basis is applied exactly."""
    identity = basis.shape[0] == basis.shape[1]
    projected = np.empty((len(vectors), basis.shape[1]))
    spread = 0.0
    for start in range(0, len(vectors), block):
        part = np.asarray(vectors[start: start + block], dtype=np.float64) - centre
        spread = max(spread, float(np.sqrt(np.einsum("ij,ij->i", part, part).max())))
        projected[start: start + block] = part if identity else part @ basis
    return projected, spread


def contiguous_codebooks(table) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(vectors, motion_ids, offsets)`` of a :class:`~indexes.table.CodewordTable`, codebook i
    at rows ``offsets[i]:offsets[i+1]``. A table with dead rows is compacted first, so call
    this only when rebuilding every structure that records row positions."""
    if len(table) != len(table.arrays()[1]):
        table.compact()
    vectors, ids = table.live()
    motions, numbers = split_codeword_ids(ids)
    starts = np.flatnonzero(numbers == 0)
    return vectors, motions[starts], np.r_[starts, len(ids)].astype(np.int64)


class CodebookRows:
    """Which codebook each row of a :class:`~indexes.table.CodewordTable` belongs to (dead rows
    included), kept beside a back-end's structure: codebooks are numbered in row order."""

    def __init__(self, ids: np.ndarray | None = None) -> None:
        self.reset(np.empty(0, dtype=np.int64) if ids is None else ids)

    def reset(self, ids: np.ndarray) -> None:
        """Recompute from the table's row ids (a codebook starts at codeword number 0)."""
        _, numbers = split_codeword_ids(ids)
        self._starts = np.flatnonzero(numbers == 0)
        self._groups = np.cumsum(numbers == 0) - 1
        self._added: list[tuple[int, int]] = []

    def append(self, rows: slice) -> None:
        self._added.append((rows.start, rows.stop))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(starts, groups)``: first row of each codebook, and each row's codebook number."""
        if self._added:
            first = len(self._starts)
            self._starts = np.r_[self._starts, [start for start, _ in self._added]]
            self._groups = np.r_[self._groups, np.repeat(np.arange(first, len(self._starts)),
                                                         [stop - start for start, stop in self._added])]
            self._added = []
        return self._starts, self._groups


def rank_rows(query: np.ndarray, vectors: np.ndarray, ids: np.ndarray, rows: np.ndarray,
              k: int | None = None, radius: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``(distances, ids)`` of ``vectors[rows]`` from one query vector, ascending, ties
    by lower id; only rows within ``radius`` (when given), at most ``k`` of them."""
    rows = np.asarray(rows, dtype=np.int64)
    distances = exact_distances(query[None, :], vectors[rows])[0]
    if radius is not None:
        inside = distances <= radius
        rows, distances = rows[inside], distances[inside]
    found = ids[rows]
    order = np.lexsort((found, distances))[:k]
    return distances[order], found[order]


def rows_within(queries: np.ndarray, table, radius: float,
                hits: Callable[[], tuple[np.ndarray, np.ndarray]]) -> list[Neighbours]:
    """Codeword radius answers, measured exactly: every live row of the
    :class:`~indexes.table.CodewordTable` for an infinite radius or an empty table, else the
    rows ``hits()`` proposes as ``(query index, row)`` pairs, grouped by query in order."""
    vectors, ids, alive = table.arrays()
    if not np.isfinite(radius) or len(table) == 0:
        found = [np.flatnonzero(alive)] * len(queries)
    else:
        which, rows = hits()
        found = np.split(rows, np.searchsorted(which, np.arange(1, len(queries))))
    return [Neighbours(*rank_rows(query, vectors, ids, rows, radius=radius)) for query, rows in zip(queries, found)]


def rows_knn(queries: np.ndarray, table, k: int,
             proposals: Callable[[], Iterable[np.ndarray]]) -> Neighbours:
    """Codeword ``k``-nearest answers, measured exactly: for each query, the ``k`` nearest of
    the live rows that ``proposals()`` yields for it (rows among which its true ``k`` nearest
    lie), in order; every neighbour missing in an empty table (``proposals`` is not called)."""
    vectors, ids, _ = table.arrays()
    result = Neighbours.missing(len(queries), k)
    if len(table) == 0:
        return result
    for q, (query, rows) in enumerate(zip(queries, proposals())):
        distances, found = rank_rows(query, vectors, ids, rows, k)
        result.distances[q, : len(distances)], result.ids[q, : len(distances)] = distances, found
    return result


def seed_motions(query: np.ndarray, rows: np.ndarray, vectors: np.ndarray, ids: np.ndarray,
                 codebooks: CodebookRows, count: int) -> np.ndarray:
    """Up to ``count`` motions likely nearest to ``query``, from table rows found near some of
    its codewords (any shape; negative entries ignored): the owners found most often are
    measured (Hausdorff, one matrix product) and returned nearest first."""
    rows = np.asarray(rows, dtype=np.int64).ravel()
    rows = rows[rows >= 0]
    if len(rows) == 0:
        return np.empty(0, dtype=np.int64)
    _, groups = codebooks.arrays()
    numbers, votes = np.unique(groups[rows], return_counts=True)
    shortlist = numbers[np.argsort(-votes, kind="stable")][: 4 * count]
    motions, bounds = codebook_bounds(query, np.inf, "max", shortlist, vectors, ids, codebooks)
    return motions[np.lexsort((motions, bounds))][:count]


def candidate_probes(query: np.ndarray, aggregate: Aggregate, count: int) -> np.ndarray:
    """Query codewords whose radius hits decide the candidates. Max aggregate: a motion
    within r has a codeword within r of *every* query codeword, so a few spread-out ones
    (farthest-point order) filter well. Mean aggregate: a motion within r has *some*
    codeword within r of some query codeword, so all of them are needed. (Seeds use the
    max rule: a few spread-out codewords find the owners near all of the query.)"""
    if aggregate != "max" or len(query) <= count:
        return np.arange(len(query))
    chosen = [0]
    nearest = np.sqrt(((query - query[0]) ** 2).sum(axis=1))
    while len(chosen) < count and nearest.max() > 0:
        pick = int(np.argmax(nearest))
        chosen.append(pick)
        nearest = np.minimum(nearest, np.sqrt(((query - query[pick]) ** 2).sum(axis=1)))
    return np.array(chosen)


def motions_hit(codebooks: CodebookRows, rows: np.ndarray, probe: np.ndarray, n_probes: int,
                aggregate: Aggregate) -> np.ndarray:
    """Codebook numbers with a row hit by every probe (max aggregate) or by any (mean), from
    the rows each probe's radius search returned (``probe[i]`` made hit ``rows[i]``)."""
    starts, groups = codebooks.arrays()
    hit = groups[np.asarray(rows, dtype=np.int64)]
    if aggregate != "max" or n_probes == 1:
        return np.flatnonzero(np.bincount(hit, minlength=len(starts)))
    pairs = np.bincount(hit * n_probes + probe, minlength=len(starts) * n_probes)
    return np.flatnonzero((pairs.reshape(len(starts), n_probes) > 0).all(axis=1))


def live_codebooks(codebooks: CodebookRows, alive: np.ndarray) -> np.ndarray:
    """Numbers of the codebooks whose rows are alive."""
    starts, _ = codebooks.arrays()
    return np.flatnonzero(alive[starts])


def codebook_bounds(query: np.ndarray, radius: float, aggregate: Aggregate, numbers: np.ndarray,
                    vectors: np.ndarray, ids: np.ndarray, codebooks: CodebookRows,
                    batch_rows: int = 1 << 16) -> tuple[np.ndarray, np.ndarray]:
    """``(motion_ids, lower_bounds)`` of codebooks ``numbers`` whose set distance to ``query``
    may be at most ``radius``: every pair measured by one matrix product (about centred data,
    with its rounding bound), so the bounds are the exact distances up to rounding."""
    starts, _ = codebooks.arrays()
    numbers = np.asarray(numbers, dtype=np.int64)
    first = starts[numbers]
    count = np.r_[starts, len(vectors)][numbers + 1] - first
    kept, bounds = measured_bounds(query, radius, aggregate, first, count, vectors, batch_rows)
    motions, _ = split_codeword_ids(ids[first[kept]])
    return motions, bounds


def measured_bounds(query: np.ndarray, radius: float, aggregate: Aggregate, first: np.ndarray,
                    count: np.ndarray, vectors: np.ndarray, batch_rows: int = 1 << 16, precision: str = "float64"
                    ) -> tuple[np.ndarray, np.ndarray]:
    """``(positions, lower_bounds)``: which of the codebooks ``vectors[first[i]:first[i] +
    count[i]]`` may be within ``radius`` of ``query``, and their set distances measured by
    one matrix product, lowered by its rounding bound. ``"float64"``: about the query's centre,
    so the bounds are the exact distances up to about 1e-12 of the codewords' spread;
    ``"float32"`` (float32 ``vectors``): twice as fast, the bounds up to about 1e-5 of the
    codewords' squared norms below the distances."""
    first = np.asarray(first, dtype=np.int64)
    count = np.asarray(count, dtype=np.int64)
    if precision == "float32":
        left = np.asarray(query, dtype=np.float32)
        left_sq = squared_norms(left)
    else:
        query = np.asarray(query, dtype=np.float64)
        centre = query.mean(axis=0)
        left = query - centre
        left_sq = squared_norms(left)
    found, bounds = [], []
    ends = np.cumsum(count)
    begin = 0
    while begin < len(first):
        stop = max(int(np.searchsorted(ends, ends[begin] - count[begin] + batch_rows, side="right")), begin + 1)
        part_count = count[begin:stop]
        offsets = np.r_[0, np.cumsum(part_count)[:-1]]
        rows = np.repeat(first[begin:stop] - offsets, part_count) + np.arange(int(part_count.sum()))
        if precision == "float32":
            contiguous = len(rows) > 0 and bool(np.all(np.diff(rows) == 1))  # e.g. a whole small table
            right = vectors[rows[0]: rows[-1] + 1] if contiguous else np.take(vectors, rows, axis=0)
            forward, backward = _measured32(left, left_sq, right, offsets)
        else:
            d = lower_distances(left, vectors[rows].astype(np.float64) - centre, left_sq)
            forward = np.minimum.reduceat(d, offsets, axis=1)   # d(q, M) per query codeword, motion
            backward = d.min(axis=0)                              # d(m, Q) per stored codeword
        if aggregate == "max":
            bound = np.maximum(forward.max(axis=0), np.maximum.reduceat(backward, offsets))
        else:
            bound = np.maximum(forward.mean(axis=0), np.add.reduceat(backward, offsets) / part_count)
        bound = deflate(bound)
        inside = np.flatnonzero(bound <= radius)
        found.append(begin + inside)
        bounds.append(bound[inside])
        begin = stop
    if not found:
        return np.empty(0, dtype=np.int64), np.empty(0)
    return np.concatenate(found), np.concatenate(bounds)


def _measured32(left: np.ndarray, left_sq: np.ndarray, right: np.ndarray, offsets: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """``(forward (n, motions), backward (rows,))`` lower bounds of d(q, M) for each query
    codeword and codebook ``right[offsets[i]:...]``, and of d(m, Q) for each row: squared
    distances by one float32 product, reduced before the square root; the error allowance
    is ``product_error + 16 u`` (plus the float32 norms' ``(D + 2) u``) times the larger
    norms involved (per codebook for the forward side, per row for the backward side)."""
    dim = left.shape[1]
    right_sq = np.einsum("ij,ij->i", right, right).astype(np.float64)  # float32 sum: relative (D + 2) u
    coefficient = product_error(dim) + (dim + 18) * UNIT32
    squared = (-2.0 * left) @ right.T   # (n, rows); -2 q.m exactly twice the product (scale the small side)
    squared += right_sq.astype(np.float32)[None, :]
    squared += left_sq.astype(np.float32)[:, None]
    forward = np.minimum.reduceat(squared, offsets, axis=1).astype(np.float64)
    backward = squared.min(axis=0).astype(np.float64)
    largest = np.maximum.reduceat(right_sq, offsets)
    forward -= coefficient * (left_sq[:, None] + largest[None, :] * (1 + 4 * (dim + 2) * UNIT32))
    backward -= coefficient * (left_sq.max() + right_sq * (1 + 4 * (dim + 2) * UNIT32))
    return np.sqrt(np.maximum(forward, 0.0)), np.sqrt(np.maximum(backward, 0.0))
