"""Exact search by a transport distance between weighted codebooks, through a centroid index.

A weighted codebook is a distribution over its codewords. For a transport distance with a
Euclidean ground distance (the occupancy-weighted earth mover's distance), ``d(a, b) >= ||c_a -
c_b||``, the distance between the weighted centroids (the transport plan's marginals average to
the centroids and the norm is convex). So the search keeps every motion's centroid as a
one-codeword codebook in a second index of the same back-end (under a set distance that, for
one-row codebooks, is the distance of their rows: Hausdorff), enumerates motions by increasing
centroid distance (the exact top m, m doubling), measures the transport distance of each, and
stops once the next centroid bound exceeds the k-th best. A radius query takes every motion
whose centroid lies within the radius, then keeps those whose distance does. Centroids are
stored as float32; the rounding (at most the largest ``||c - float32(c)||`` of the stored
motions plus the query's) is subtracted from every bound, so the search stays exact.

The distances are handed in (the engine's EMD, :mod:`engine.codebook.transport`): this module,
like the rest of :mod:`indexes`, imports nothing of the engine.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from indexes.base import CodewordIndex
from indexes.search import Match, SetDistance

TransportDistance = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], float]
"""``distance(a_codewords, a_weights, b_codewords, b_weights)``: a distance between weighted
codebooks that the distance of their weighted centroids bounds from below."""


def centroid(codewords: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The weighted centroid of a codebook, in float64 (weights summing to one give the mean)."""
    return np.asarray(weights, dtype=np.float64) @ np.asarray(codewords, dtype=np.float64)


class TransportSearch:
    """Exact top-k and radius search by ``transport`` over stored codebooks, through an index
    of their centroids.

    ``books``: motion id -> (codewords as stored, float32, and occupancy weights).
    ``make_index``: a callable ``dim -> CodewordIndex`` (the database's back-end).
    ``transport``: the distance searched (:data:`TransportDistance`).
    ``rows``: the set distance the centroid index is searched by, the distance of the rows for
    one-row codebooks. Index-layer errors are the caller's to translate."""

    def __init__(self, books: dict[int, tuple[np.ndarray, np.ndarray]], make_index: Callable[[int], CodewordIndex],
                 transport: TransportDistance, rows: SetDistance) -> None:
        self.books = {m: (np.asarray(c, dtype=np.float64), np.asarray(w, dtype=np.float64)) for m, (c, w) in books.items()}
        self.centroids = {m: centroid(c, w) for m, (c, w) in self.books.items()}
        self.transport = transport
        self.rows = rows
        self.rounding = max((float(np.linalg.norm(c - c.astype(np.float32))) for c in self.centroids.values()),
                            default=0.0)
        self.index = None
        if self.centroids:
            dim = len(next(iter(self.centroids.values())))
            self.index = make_index(dim)
            self.index.build([(m, c[None].astype(np.float32)) for m, c in sorted(self.centroids.items())])
        self.solved = 0

    def distance(self, codewords: np.ndarray, weights: np.ndarray, motion_id: int) -> float:
        """The transport distance from the query to one stored motion (counted in ``solved``)."""
        self.solved += 1
        stored, w = self.books[motion_id]
        return self.transport(codewords, weights, stored, w)

    def centroid_distance(self, codewords: np.ndarray, weights: np.ndarray, motion_id: int) -> float:
        """The ``centroid`` distance, as the index measures it (both centroids as float32)."""
        query = centroid(np.asarray(codewords, dtype=np.float32), weights).astype(np.float32).astype(np.float64)
        return float(np.linalg.norm(query - self.centroids[motion_id].astype(np.float32)))

    def centroid_top_k(self, codewords: np.ndarray, weights: np.ndarray, k: int,
                       exclude: frozenset[int] = frozenset()) -> list[Match]:
        """The exact top ``k`` by the ``centroid`` distance (one index search)."""
        if self.index is None or k <= 0:
            return []
        return self.index.top_k(self._centroid_query(codewords, weights), k, self.rows, exclude)

    def centroid_within(self, codewords: np.ndarray, weights: np.ndarray, radius: float,
                        exclude: frozenset[int] = frozenset()) -> list[Match]:
        """Every motion within ``radius`` by the ``centroid`` distance (one index search)."""
        if self.index is None:
            return []
        return self.index.within(self._centroid_query(codewords, weights), radius, self.rows, exclude)

    @staticmethod
    def _centroid_query(codewords: np.ndarray, weights: np.ndarray) -> np.ndarray:
        return centroid(np.asarray(codewords, dtype=np.float32), weights)[None].astype(np.float32)

    def _slack(self, query_centroid: np.ndarray, bound: float) -> float:
        q_round = float(np.linalg.norm(query_centroid - query_centroid.astype(np.float32)))
        return q_round + self.rounding + 1e-9 * (1.0 + abs(bound))

    def top_k(self, codewords: np.ndarray, weights: np.ndarray, k: int,
              exclude: frozenset[int] = frozenset()) -> list[Match]:
        """The exact top ``k`` by the transport distance, nearest first, ties by lower id."""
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
            bounds = self.index.top_k(query_centroid[None], m, self.rows, exclude)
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
        return [Match(i, d) for i, d in best]

    def within(self, codewords: np.ndarray, weights: np.ndarray, radius: float,
               exclude: frozenset[int] = frozenset()) -> list[Match]:
        """Every motion within ``radius`` by the transport distance, nearest first."""
        codewords = np.asarray(np.asarray(codewords, dtype=np.float32), dtype=np.float64)
        if self.index is None:
            return []
        query_centroid = centroid(codewords, weights)
        reach = radius + self._slack(query_centroid, radius)
        found = []
        for match in self.index.within(query_centroid[None], reach, self.rows, exclude):
            d = self.distance(codewords, weights, match.motion_id)
            if d <= radius:
                found.append(Match(match.motion_id, d))
        return sorted(found, key=lambda m: (m.distance, m.motion_id))
