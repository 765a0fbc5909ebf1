"""Distribution-level codebook distances: the occupancy-weighted earth mover's distance (EMD).

A codebook is a set of codewords; its *occupancy* (how many keyframes each codeword stands
for, the bincount of the stored index sequence) makes it a distribution. The EMD between two
such distributions, with Euclidean ground distance between codewords, is the least total
"mass times distance" that turns one into the other. Unlike Hausdorff, it weighs a codeword by
how much of the motion it covers, so one stray keyframe does not rule the distance.

Exact search. With a Euclidean ground distance, EMD(a, b) >= ||c_a - c_b||, the distance
between the weighted centroids (the transport plan's marginals average to the centroids and
the norm is convex). So the search keeps every motion's centroid as a one-codeword codebook in
a second index of the same back-end (Hausdorff between one-row codebooks is the distance of
their rows), enumerates motions by increasing centroid distance (the exact top m, m doubling),
solves EMD for each, and stops once the next centroid bound exceeds the k-th best EMD. A radius
query takes every motion whose centroid lies within the radius, then keeps those whose EMD does.
Centroids are stored as float32; the rounding (at most the largest ``||c - float32(c)||`` of the
stored motions plus the query's) is subtracted from every bound, so the search stays exact.

Solver: POT's compiled network simplex (``ot.emd2``; its C entry point directly, which skips
about 0.1 ms of argument checks per pair on 16-codeword books), or ``scipy.optimize.linprog``
when POT is missing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.codebook.distances import get_distance, pairwise
from engine.settings.distances import TRANSPORT_DISTANCES

try:  # POT's C solver without the Python-side checks of ot.emd2 (same result)
    from ot.lp.emd_wrap import emd_c as _emd_c
except Exception:  # pragma: no cover - depends on the POT version
    _emd_c = None
try:
    import ot as _ot
except Exception:  # pragma: no cover - POT missing
    _ot = None


def emd(a_codewords: np.ndarray, a_weights: np.ndarray, b_codewords: np.ndarray, b_weights: np.ndarray,
        *, solver: str = "auto") -> float:
    """Occupancy-weighted EMD between two codebooks, Euclidean ground distance, in float64.
    ``solver``: ``"auto"`` (POT if installed, else linprog), ``"pot"`` or ``"linprog"``."""
    cost = pairwise(a_codewords, b_codewords)
    a = np.ascontiguousarray(a_weights, dtype=np.float64) / float(np.sum(a_weights))
    b = np.ascontiguousarray(b_weights, dtype=np.float64) / float(np.sum(b_weights))
    if solver in ("auto", "pot") and _ot is not None:
        if _emd_c is not None:
            return float(_emd_c(a, b, np.ascontiguousarray(cost), 100000, 1)[1])
        return float(_ot.emd2(a, b, cost))
    if solver == "pot":
        raise RuntimeError("POT is not installed (pip install pot)")
    return _emd_linprog(a, b, cost)


def _emd_linprog(a: np.ndarray, b: np.ndarray, cost: np.ndarray) -> float:
    from scipy.optimize import linprog

    n, m = cost.shape
    rows = np.zeros((n + m, n * m))
    for i in range(n):
        rows[i, i * m:(i + 1) * m] = 1.0
    for j in range(m):
        rows[n + j, j::m] = 1.0
    result = linprog(cost.ravel(), A_eq=rows[:-1], b_eq=np.concatenate([a, b])[:-1], bounds=(0, None), method="highs")
    return float(result.fun)


def centroid(codewords: np.ndarray, weights: np.ndarray) -> np.ndarray:
    return np.asarray(weights, dtype=np.float64) @ np.asarray(codewords, dtype=np.float64)


@dataclass
class TransportMatch:
    motion_id: int
    distance: float


class EMDSearch:
    """Exact EMD top-k and radius search over stored codebooks through a centroid index.

    ``books``: motion id -> (codewords as stored, float32, and occupancy weights).
    ``make_index``: a callable ``dim -> CodewordIndex`` (the database's back-end). Index-layer
    errors are the caller's to translate (:func:`engine.database.index_cache.index_errors`)."""

    def __init__(self, books: dict[int, tuple[np.ndarray, np.ndarray]], make_index) -> None:
        self.books = {m: (np.asarray(c, dtype=np.float64), np.asarray(w, dtype=np.float64)) for m, (c, w) in books.items()}
        self.centroids = {m: centroid(c, w) for m, (c, w) in self.books.items()}
        self.hausdorff = get_distance("hausdorff")
        self.rounding = max((float(np.linalg.norm(c - c.astype(np.float32))) for c in self.centroids.values()),
                            default=0.0)
        self.index = None
        if self.centroids:
            dim = len(next(iter(self.centroids.values())))
            self.index = make_index(dim)
            self.index.build([(m, c[None].astype(np.float32)) for m, c in sorted(self.centroids.items())])
        self.solved = 0

    def distance(self, codewords: np.ndarray, weights: np.ndarray, motion_id: int) -> float:
        self.solved += 1
        stored, w = self.books[motion_id]
        return emd(codewords, weights, stored, w)

    def centroid_distance(self, codewords: np.ndarray, weights: np.ndarray, motion_id: int) -> float:
        """The ``centroid`` distance, as the index measures it (both centroids as float32)."""
        query = centroid(np.asarray(codewords, dtype=np.float32), weights).astype(np.float32).astype(np.float64)
        return float(np.linalg.norm(query - self.centroids[motion_id].astype(np.float32)))

    def centroid_top_k(self, codewords: np.ndarray, weights: np.ndarray, k: int,
                       exclude: frozenset[int] = frozenset()) -> list[TransportMatch]:
        """The exact top ``k`` by the ``centroid`` distance (one index search)."""
        if self.index is None or k <= 0:
            return []
        query = centroid(np.asarray(codewords, dtype=np.float32), weights)[None].astype(np.float32)
        return [TransportMatch(m.motion_id, m.distance) for m in self.index.top_k(query, k, self.hausdorff, exclude)]

    def centroid_within(self, codewords: np.ndarray, weights: np.ndarray, radius: float,
                        exclude: frozenset[int] = frozenset()) -> list[TransportMatch]:
        """Every motion within ``radius`` by the ``centroid`` distance (one index search)."""
        if self.index is None:
            return []
        query = centroid(np.asarray(codewords, dtype=np.float32), weights)[None].astype(np.float32)
        return [TransportMatch(m.motion_id, m.distance) for m in self.index.within(query, radius, self.hausdorff, exclude)]

    def _slack(self, query_centroid: np.ndarray, bound: float) -> float:
        q_round = float(np.linalg.norm(query_centroid - query_centroid.astype(np.float32)))
        return q_round + self.rounding + 1e-9 * (1.0 + abs(bound))

    def top_k(self, codewords: np.ndarray, weights: np.ndarray, k: int,
              exclude: frozenset[int] = frozenset()) -> list[TransportMatch]:
        codewords = np.asarray(np.asarray(codewords, dtype=np.float32), dtype=np.float64)
        available = len(self.books) - sum(1 for m in exclude if m in self.books)
        k = min(int(k), available)
        if k <= 0 or self.index is None:
            return []
        query_centroid = centroid(codewords, weights)
        found: dict[int, float] = {}
        m = max(2 * k, 16)
        while True:
            m = min(m, available)
            bounds = self.index.top_k(query_centroid[None], m, self.hausdorff, exclude)
            for match in bounds:
                if match.motion_id not in found:
                    found[match.motion_id] = self.distance(codewords, weights, match.motion_id)
            best = sorted(found.items(), key=lambda item: (item[1], item[0]))[:k]
            if m >= available:
                break
            last = bounds[-1].distance
            if len(best) == k and last - self._slack(query_centroid, last) > best[-1][1]:
                break
            m *= 2
        return [TransportMatch(i, d) for i, d in best]

    def within(self, codewords: np.ndarray, weights: np.ndarray, radius: float,
               exclude: frozenset[int] = frozenset()) -> list[TransportMatch]:
        codewords = np.asarray(np.asarray(codewords, dtype=np.float32), dtype=np.float64)
        if self.index is None:
            return []
        query_centroid = centroid(codewords, weights)
        reach = radius + self._slack(query_centroid, radius)
        found = []
        for match in self.index.within(query_centroid[None], reach, self.hausdorff, exclude):
            d = self.distance(codewords, weights, match.motion_id)
            if d <= radius:
                found.append(TransportMatch(match.motion_id, d))
        return sorted(found, key=lambda m: (m.distance, m.motion_id))
