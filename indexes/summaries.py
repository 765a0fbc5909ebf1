"""Per-motion summaries: valid lower bounds of codebook distances for many motions at once,
without touching their codebooks.

A motion's *summary* is its centroid ``c`` with covering radius ``r`` and a few *probe*
codewords ``p_j`` (farthest-point order) with the radius ``r_j`` and share ``w_j`` of the
codewords nearest to each. The query codebook ``Q`` gets the same summary. Then:

* ``d(q, M) >= |q - c| - r`` and ``d(q, M) >= min_j (|q - p_j| - r_j)`` (the cells cover M);
* ``d(p_j, Q)`` is the exact point-to-set distance of a member of M, and every member ``m`` of
  cell ``j`` has ``d(m, Q) >= d(p_j, Q) - r_j``;
* ``h(M, Q) >= |c - c_Q| - r_Q`` and ``h(Q, M) >= |c_Q - c| - r`` (by convexity), and the
  query's probes bound ``h(Q, M)`` as the motion's probes bound ``h(M, Q)``.

Combined by max (Hausdorff) or mean (modified Hausdorff) these bound the symmetric distance
from below. They are evaluated in stages of increasing cost (the query's summary against each
centroid; every query codeword against each centroid; every query codeword against each
probe), each stage only for the motions the previous one kept.

Vectors are float32 (codewords are stored so); products run in float32 and every computed
distance is lowered by a rigorous bound on their rounding error, so the bounds stay valid.
Radii and weights are float64.
"""

from __future__ import annotations

import numpy as np

from indexes.base import Aggregate, deflate

_UNIT32 = 2.0 ** -24


def product_error(dim: int) -> float:
    """Bound, relative to |a|^2 + |b|^2, on the error of |a|^2 + |b|^2 - 2 a.b when a.b is a
    float32 product of length ``dim`` (twice the worst-case accumulation error)."""
    return 2.0 * (dim + 2) * _UNIT32


def lower_distances32(a: np.ndarray, b: np.ndarray, a_sq: np.ndarray, b_sq: np.ndarray) -> np.ndarray:
    """Lower bounds of the distances between rows of float32 ``a`` and ``b`` (float64 out)."""
    scale = a_sq[:, None] + b_sq[None, :]
    squared = scale - 2.0 * (a @ b.T).astype(np.float64)
    return np.sqrt(np.maximum(squared - product_error(a.shape[1]) * scale, 0.0))


def _norms(vectors: np.ndarray) -> np.ndarray:
    v = vectors.astype(np.float64)
    return np.einsum("ij,ij->i", v, v)


def _segment_first(mask: np.ndarray, owner: np.ndarray, n_segments: int) -> np.ndarray:
    """Row index of the first True of ``mask`` in each segment (segments are contiguous)."""
    rows = np.flatnonzero(mask)
    segments, first = np.unique(owner[rows], return_index=True)
    result = np.full(n_segments, -1, dtype=np.int64)
    result[segments] = rows[first]
    return result


def _row_distances(vectors: np.ndarray, targets: np.ndarray, owner: np.ndarray, chunk: int = 1 << 20) -> np.ndarray:
    """|vectors[i] - targets[owner[i]]| in float64, in chunks to bound memory."""
    out = np.empty(len(vectors))
    for start in range(0, len(vectors), chunk):
        stop = min(start + chunk, len(vectors))
        diff = vectors[start:stop].astype(np.float64) - targets[owner[start:stop]]
        out[start:stop] = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    return out


def summarize(vectors: np.ndarray, offsets: np.ndarray, probes: int):
    """Summaries of many codebooks at once: ``vectors[offsets[i]:offsets[i+1]]`` is codebook i.

    Returns ``(centroids f32, radii, probe_vectors f32 (N, P, D), probe_radii, probe_weights)``;
    codebooks with fewer distinct codewords than ``probes`` repeat their first probe with
    weight 0.
    """
    n = len(offsets) - 1
    counts = np.diff(offsets)
    owner = np.repeat(np.arange(n), counts)
    starts = offsets[:-1]
    sums = np.add.reduceat(vectors.astype(np.float64), starts, axis=0) if n else np.empty((0, vectors.shape[1]))
    centroids = (sums / counts[:, None]).astype(np.float32)
    to_centroid = _row_distances(vectors, centroids.astype(np.float64), owner)
    radii = np.maximum.reduceat(to_centroid, starts) if n else np.empty(0)
    nearest_centre = np.minimum.reduceat(to_centroid, starts) if n else np.empty(0)
    chosen = np.empty((n, probes), dtype=np.int64)
    chosen[:, 0] = _segment_first(to_centroid == nearest_centre[owner], owner, n)
    nearest = _row_distances(vectors, vectors[chosen[:, 0]].astype(np.float64), owner)
    cell = np.zeros(len(vectors), dtype=np.int64)
    for j in range(1, probes):
        farthest = np.maximum.reduceat(nearest, starts) if n else np.empty(0)
        pick = _segment_first(nearest == farthest[owner], owner, n)
        grows = farthest > 0
        chosen[:, j] = np.where(grows, pick, chosen[:, 0])
        to_pick = _row_distances(vectors, vectors[chosen[:, j]].astype(np.float64), owner)
        moves = (to_pick < nearest) & grows[owner]
        cell[moves] = j
        nearest = np.where(moves, to_pick, nearest)
    key = owner * probes + cell
    probe_radii = np.zeros(n * probes)
    np.maximum.at(probe_radii, key, nearest)
    weights = np.bincount(key, minlength=n * probes).reshape(n, probes) / counts[:, None]
    probe_radii = probe_radii.reshape(n, probes)
    empty = weights == 0  # padding probes: copies of probe 0 carry its radius and no weight
    probe_radii[empty] = np.broadcast_to(probe_radii[:, :1], probe_radii.shape)[empty]
    return centroids, radii, vectors[chosen], probe_radii, weights


class MotionSummaries:
    """Summaries of every motion in growable arrays (slots); removed motions are masked."""

    _ARRAYS = ("motion_ids", "alive", "centroids", "centroid_sq", "radii", "probe_vectors", "probe_sq",
               "probe_radii", "probe_weights")

    def __init__(self, dim: int, probes: int = 4) -> None:
        self.dim = dim
        self.probes = max(1, int(probes))
        self._allocate(0)

    # -- storage ------------------------------------------------------------------------
    def _allocate(self, capacity: int) -> None:
        p, d = self.probes, self.dim
        self.motion_ids = np.full(capacity, -1, dtype=np.int64)
        self.alive = np.zeros(capacity, dtype=bool)
        self.centroids = np.zeros((capacity, d), dtype=np.float32)
        self.centroid_sq = np.zeros(capacity)
        self.radii = np.zeros(capacity)
        self.probe_vectors = np.zeros((capacity, p, d), dtype=np.float32)
        self.probe_sq = np.zeros((capacity, p))
        self.probe_radii = np.zeros((capacity, p))
        self.probe_weights = np.zeros((capacity, p))
        self.used = 0
        self.slot_of: dict[int, int] = {}
        self._last_stage0: tuple | None = None

    def _grow(self, extra: int) -> None:
        needed = self.used + extra
        if needed <= len(self.motion_ids):
            return
        capacity = max(needed, 2 * len(self.motion_ids), 64)
        for name in self._ARRAYS:
            old = getattr(self, name)
            new = np.full((capacity,) + old.shape[1:], -1 if name == "motion_ids" else 0, dtype=old.dtype)
            new[: self.used] = old[: self.used]
            setattr(self, name, new)

    def nbytes(self) -> int:
        return sum(getattr(self, name).nbytes for name in self._ARRAYS)

    def __len__(self) -> int:
        return len(self.slot_of)

    # -- maintenance --------------------------------------------------------------------
    def rebuild(self, motion_ids: np.ndarray, vectors: np.ndarray, offsets: np.ndarray) -> None:
        """Summaries of all motions (codebook i = ``vectors[offsets[i]:offsets[i+1]]``)."""
        self._allocate(len(motion_ids))
        self.extend(motion_ids, vectors, offsets)

    def extend(self, motion_ids: np.ndarray, vectors: np.ndarray, offsets: np.ndarray) -> None:
        """Add summaries of new motions."""
        n = len(motion_ids)
        if n == 0:
            return
        self._grow(n)
        rows = slice(self.used, self.used + n)
        centroids, radii, probes, probe_radii, weights = summarize(vectors, offsets, self.probes)
        self.motion_ids[rows] = motion_ids
        self.alive[rows] = True
        self.centroids[rows] = centroids
        self.centroid_sq[rows] = _norms(centroids)
        self.radii[rows] = radii
        self.probe_vectors[rows] = probes
        self.probe_sq[rows] = np.einsum("ijk,ijk->ij", probes.astype(np.float64), probes.astype(np.float64))
        self.probe_radii[rows] = probe_radii
        self.probe_weights[rows] = weights
        for offset, motion_id in enumerate(np.asarray(motion_ids).tolist()):
            self.slot_of[motion_id] = self.used + offset
        self.used += n

    def discard(self, motion_id: int) -> None:
        self.alive[self.slot_of.pop(int(motion_id))] = False
        self._last_stage0 = None

    # -- bounds -------------------------------------------------------------------------
    def _first_stage(self, q32: np.ndarray, aggregate: Aggregate) -> np.ndarray:
        """Stage 0 for every slot: motion centroids against the query's own summary (a few
        points instead of all of Q). Dead slots get inf. The last query's result is kept,
        since a top-k search asks for seeds and then candidates of the same query."""
        key = (q32.tobytes(), q32.shape, aggregate, self.used, len(self.slot_of))
        if self._last_stage0 is not None and self._last_stage0[0] == key:
            return self._last_stage0[1]
        bound = self._stage0_bounds(q32, aggregate)
        self._last_stage0 = (key, bound)
        return bound

    def _stage0_bounds(self, q32: np.ndarray, aggregate: Aggregate) -> np.ndarray:
        centroid, radius, probes, probe_radii, weights = summarize(q32, np.array([0, len(q32)]), self.probes)
        points = np.vstack([centroid, probes[0]])
        used = slice(0, self.used)
        radii = self.radii[used]
        to_points = lower_distances32(self.centroids[used], points, self.centroid_sq[used], _norms(points))
        centre_gap = to_points[:, 0] - np.maximum(radii, radius[0])
        if aggregate == "max":
            forward = (to_points[:, 1:] - radii[:, None]).max(axis=1)
        else:
            forward = (np.maximum(to_points[:, 1:] - radii[:, None] - probe_radii[0], 0.0) * weights[0]).sum(axis=1)
        bound = deflate(np.maximum(centre_gap, forward))
        bound[~self.alive[used]] = np.inf
        return bound

    def _refine_bounds(self, slots: np.ndarray, q32: np.ndarray, bound: np.ndarray, radius: float,
                       aggregate: Aggregate) -> tuple[np.ndarray, np.ndarray]:
        """Stages 1 and 2 for ``slots`` (with their stage-0 ``bound``): keep those <= radius."""
        q_sq = _norms(q32)
        n_query = len(q32)
        radii = self.radii[slots]
        to_centroid = lower_distances32(self.centroids[slots], q32, self.centroid_sq[slots], q_sq)  # (S, n)
        gap = np.maximum(to_centroid - radii[:, None], 0.0)
        forward = gap.max(axis=1) if aggregate == "max" else gap.mean(axis=1)
        bound = np.maximum(bound, np.maximum(forward, np.maximum(to_centroid.min(axis=1) - radii, 0.0)))
        keep = deflate(bound) <= radius
        slots, bound = slots[keep], bound[keep]
        if len(slots) == 0:
            return slots, bound
        probes = self.probe_vectors[slots].reshape(-1, self.dim)
        to_probe = lower_distances32(probes, q32, self.probe_sq[slots].ravel(), q_sq)
        to_probe = to_probe.reshape(len(slots), self.probes, n_query)
        cell_gap = np.maximum(to_probe - self.probe_radii[slots][:, :, None], 0.0).min(axis=1)   # d(q, M) >=
        probe_to_query = to_probe.min(axis=2)                                                      # d(p_j, Q) >=
        if aggregate == "max":
            forward, backward = cell_gap.max(axis=1), probe_to_query.max(axis=1)
        else:
            forward = cell_gap.mean(axis=1)
            backward = (np.maximum(probe_to_query - self.probe_radii[slots], 0.0) * self.probe_weights[slots]).sum(axis=1)
        bound = deflate(np.maximum(bound, np.maximum(forward, backward)))
        inside = bound <= radius
        return slots[inside], bound[inside]

    def lower_bounds(self, query: np.ndarray, radius: float, aggregate: Aggregate) -> tuple[np.ndarray, np.ndarray]:
        """``(motion_ids, bounds)`` of every live motion whose bound is at most ``radius``."""
        q32 = np.asarray(query, dtype=np.float32)
        first = self._first_stage(q32, aggregate)
        slots = np.flatnonzero(first <= radius)
        slots, bounds = self._refine_bounds(slots, q32, first[slots], radius, aggregate)
        return self.motion_ids[slots], bounds

    def nearest(self, query: np.ndarray, count: int, aggregate: Aggregate) -> np.ndarray:
        """``count`` motions with the smallest bounds among those with the smallest stage-0
        bounds: seeds that give an exact top-k search its first threshold."""
        q32 = np.asarray(query, dtype=np.float32)
        first = self._first_stage(q32, aggregate)
        take = min(max(8 * count, 64), int(np.isfinite(first).sum()))
        if take == 0:
            return np.empty(0, dtype=np.int64)
        slots = np.argpartition(first, take - 1)[:take] if take < len(first) else np.arange(len(first))
        slots = slots[np.isfinite(first[slots])]
        slots, bounds = self._refine_bounds(slots, q32, first[slots], np.inf, aggregate)
        return self.motion_ids[slots[np.argsort(bounds, kind="stable")[:count]]]
