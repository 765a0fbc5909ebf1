"""Exact linear scan (the paper's "FastScan"; not FAISS's 4-bit FastScan quantizers).

Good at: small and medium collections, any dimension, instant incremental add and remove, no
build step. Motion search scans per-motion summaries (centroid, covering radius, probe
codewords) with a few matrix products and refines only motions whose lower bound can still
win, so most codebooks are never touched. Bad at: very large collections, where even the
summary scan grows linearly with the number of motions.
"""

from __future__ import annotations

import numpy as np

from indexes.base import Aggregate, Capabilities, CodewordIndex, Neighbours
from indexes.bounds import MotionSummaries, exact_knn, exact_within


class FastScanIndex(CodewordIndex):
    """Exact linear scan over all codewords, with per-motion lower bounds for motion search."""

    name = "fastscan"
    capabilities = Capabilities(
        exact=True, incremental_add=True, incremental_remove=True,
        good_at="any dimension; no build step; instant add and remove",
        bad_at="cost grows linearly with the number of motions")

    def __init__(self, dim: int, probes: int = 4) -> None:
        super().__init__(dim, probes=int(probes))
        self.summaries = MotionSummaries(dim, probes=int(probes))

    def _rebuild(self) -> None:
        self.summaries.rebuild([(int(m), self.table.codewords(int(m))) for m in self.table.motion_ids()])

    def _added(self, motion_id: int, rows: slice) -> None:
        self.summaries.extend([(motion_id, self.table.codewords(motion_id))])

    def _removed(self, motion_id: int, rows: slice) -> None:
        self.summaries.discard(motion_id)

    def _knn(self, queries: np.ndarray, k: int) -> Neighbours:
        vectors, ids = self.table.live()
        distances, found = exact_knn(queries, vectors, ids, k)
        return Neighbours(distances, found)

    def _within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        vectors, ids = self.table.live()
        return [Neighbours(d, i) for d, i in exact_within(queries, vectors, ids, radius)]

    def _seeds(self, query: np.ndarray, count: int) -> np.ndarray:
        # The summary bounds rank motions well enough to find the top-k directly.
        return np.empty(0, dtype=np.int64)

    def _candidates(self, query: np.ndarray, radius: float, aggregate: Aggregate):
        return self.summaries.lower_bounds(query, radius, aggregate)
