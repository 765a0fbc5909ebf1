"""Exact distance kernels and per-motion summaries that give valid lower bounds.

A motion's summary is its codebook's centroid ``c`` with covering radius ``r`` and a few
*probe* codewords ``p_j`` (farthest-point order) with the radius ``r_j`` and share ``w_j`` of
the codewords nearest to each. For a query codebook ``Q`` and a motion ``M``:

* ``d(q, M) >= |q - c| - r`` and ``d(q, M) >= min_j (|q - p_j| - r_j)`` (the cells cover M);
* ``d(p_j, Q)`` is an exact point-to-set distance of a member of M, and every member ``m``
  of cell ``j`` has ``d(m, Q) >= d(p_j, Q) - r_j``.

Combined by max (Hausdorff) or mean (modified Hausdorff) these bound the symmetric set
distance from below without touching the codebook, for all motions in a few matrix products.
The matrix products round, so every computed distance is lowered by a rigorous error term.
"""

from __future__ import annotations

import numpy as np

from indexes.base import Aggregate, deflate

GEMM_ERROR = 1e-12
"""Bound on the relative error of a squared distance computed as |a|^2 + |b|^2 - 2 a.b, as a
fraction of |a|^2 + |b|^2 (float64; generous for dimensions up to a few thousand)."""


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


class MotionSummaries:
    """Centroid, covering radius and probes of every motion, in arrays for vectorized bounds."""

    def __init__(self, dim: int, probes: int = 4) -> None:
        self.dim = dim
        self.probes = max(1, int(probes))
        self.clear()

    def clear(self) -> None:
        self.motion_ids = np.empty(0, dtype=np.int64)
        self.centroids = np.empty((0, self.dim))
        self.centroid_sq = np.empty(0)
        self.radii = np.empty(0)
        self.probe_vectors = np.empty((0, self.probes, self.dim))
        self.probe_sq = np.empty((0, self.probes))
        self.probe_radii = np.empty((0, self.probes))
        self.probe_weights = np.empty((0, self.probes))
        self._slots: dict[int, int] = {}

    def __len__(self) -> int:
        return len(self._slots)

    def rebuild(self, codebooks: list[tuple[int, np.ndarray]]) -> None:
        self.clear()
        self.extend(codebooks)

    def extend(self, codebooks: list[tuple[int, np.ndarray]]) -> None:
        """Add summaries of ``(motion_id, codewords)`` pairs."""
        if not codebooks:
            return
        parts = [summarize(codewords, self.probes) for _, codewords in codebooks]
        start = len(self.motion_ids)
        self.motion_ids = np.r_[self.motion_ids, [m for m, _ in codebooks]].astype(np.int64)
        self.centroids = np.vstack([self.centroids] + [p[0][None] for p in parts])
        self.radii = np.r_[self.radii, [p[1] for p in parts]]
        self.probe_vectors = np.concatenate([self.probe_vectors] + [p[2][None] for p in parts])
        self.probe_radii = np.vstack([self.probe_radii] + [p[3][None] for p in parts])
        self.probe_weights = np.vstack([self.probe_weights] + [p[4][None] for p in parts])
        self.centroid_sq = squared_norms(self.centroids)
        self.probe_sq = np.einsum("ijk,ijk->ij", self.probe_vectors, self.probe_vectors)
        for offset, (motion_id, _) in enumerate(codebooks):
            self._slots[int(motion_id)] = start + offset

    def discard(self, motion_id: int) -> None:
        """Drop one motion's summary (rows are compacted at once: summaries are small)."""
        slot = self._slots.pop(int(motion_id))
        keep = np.ones(len(self.motion_ids), dtype=bool)
        keep[slot] = False
        for name in ("motion_ids", "centroids", "centroid_sq", "radii", "probe_vectors", "probe_sq",
                     "probe_radii", "probe_weights"):
            setattr(self, name, getattr(self, name)[keep])
        self._slots = {int(m): i for i, m in enumerate(self.motion_ids)}

    def lower_bounds(self, query: np.ndarray, radius: float, aggregate: Aggregate
                     ) -> tuple[np.ndarray, np.ndarray]:
        """``(motion_ids, bounds)`` of motions whose bound is at most ``radius``."""
        query = np.asarray(query, dtype=np.float64)
        query_sq = squared_norms(query)
        n_query = len(query)
        # stage 1: centroid bound, one product against all centroids
        to_centroid = lower_distances(self.centroids, query, self.centroid_sq, query_sq)  # (N, n)
        gap = np.maximum(to_centroid - self.radii[:, None], 0.0)
        if aggregate == "max":
            bound = np.maximum(gap.max(axis=1), np.maximum(to_centroid.min(axis=1) - self.radii, 0.0))
        else:
            bound = np.maximum(gap.mean(axis=1), np.maximum(to_centroid.min(axis=1) - self.radii, 0.0))
        keep = np.flatnonzero(deflate(bound) <= radius)
        if len(keep) == 0:
            return self.motion_ids[keep], bound[keep]
        # stage 2: probe bounds for the survivors
        probes = self.probe_vectors[keep].reshape(-1, self.dim)
        to_probe = lower_distances(probes, query, self.probe_sq[keep].ravel(), query_sq)
        to_probe = to_probe.reshape(len(keep), self.probes, n_query)        # (N', P, n)
        cell_gap = np.maximum(to_probe - self.probe_radii[keep][:, :, None], 0.0).min(axis=1)  # d(q, M) >= this
        probe_to_query = to_probe.min(axis=2)                               # d(p_j, Q) >= this
        if aggregate == "max":
            forward = cell_gap.max(axis=1)
            backward = probe_to_query.max(axis=1)
        else:
            forward = cell_gap.mean(axis=1)
            backward = (np.maximum(probe_to_query - self.probe_radii[keep], 0.0) * self.probe_weights[keep]).sum(axis=1)
        bound = deflate(np.maximum(bound[keep], np.maximum(forward, backward)))
        inside = bound <= radius
        return self.motion_ids[keep][inside], bound[inside]


def summarize(codewords: np.ndarray, probes: int) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]:
    """``(centroid, radius, probe_vectors, probe_radii, probe_weights)`` of one codebook;
    probe arrays padded to ``probes`` rows by repeating the first probe with weight 0."""
    vectors = np.asarray(codewords, dtype=np.float64)
    centroid = vectors.mean(axis=0)
    to_centroid = np.sqrt(((vectors - centroid) ** 2).sum(axis=1))
    chosen = [int(np.argmin(to_centroid))]
    nearest = np.sqrt(((vectors - vectors[chosen[0]]) ** 2).sum(axis=1))
    owner = np.zeros(len(vectors), dtype=np.int64)
    while len(chosen) < min(probes, len(vectors)) and nearest.max() > 0:
        pick = int(np.argmax(nearest))
        to_pick = np.sqrt(((vectors - vectors[pick]) ** 2).sum(axis=1))
        owner[to_pick < nearest] = len(chosen)
        nearest = np.minimum(nearest, to_pick)
        chosen.append(pick)
    count = len(chosen)
    radii = np.zeros(probes)
    weights = np.zeros(probes)
    for j in range(count):
        members = owner == j
        radii[j] = nearest[members].max()
        weights[j] = members.sum() / len(vectors)
    padded = np.array(chosen + [chosen[0]] * (probes - count))
    radii[count:] = radii[0]
    return centroid, float(to_centroid.max()), vectors[padded], radii, weights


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
