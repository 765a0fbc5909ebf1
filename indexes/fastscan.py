"""Exact linear scan (the paper's "FastScan"; not FAISS's 4-bit FastScan quantizers).

Good at: any dimension, instant incremental add and remove, no build step beyond one
summary per motion, memory close to the raw codewords. Motion search does not scan codewords:
it scans per-motion summaries (centroid, covering radius, probe codewords) in stages of a few
float32 matrix products and hands only motions whose lower bound can still win to the exact
refinement. Bad at: very large collections, since the summary scan is linear in the number of
motions; codeword-level k-nearest and radius queries, which scan every codeword.
"""

from __future__ import annotations

import numpy as np

from indexes.base import Aggregate, Capabilities, CodewordIndex, Neighbours, split_codeword_ids
from indexes.bounds import exact_knn, exact_within
from indexes.summaries import MotionSummaries


class FastScanIndex(CodewordIndex):
    """Exact linear scan over all codewords, with per-motion lower bounds for motion search."""

    name = "fastscan"
    capabilities = Capabilities(
        exact=True, incremental_add=True, incremental_remove=True,
        good_at="any dimension; instant add and remove; memory near the raw codewords",
        bad_at="cost grows linearly with the number of motions; codeword queries scan every codeword")

    def __init__(self, dim: int, probes: int = 4) -> None:
        super().__init__(dim, probes=int(probes))
        self.summaries = MotionSummaries(dim, probes=int(probes))

    def _rebuild(self) -> None:
        vectors, ids = self.table.live()
        motions, numbers = split_codeword_ids(ids)
        starts = np.flatnonzero(numbers == 0)
        offsets = np.r_[starts, len(ids)].astype(np.int64)
        self.summaries.rebuild(motions[starts], vectors, offsets)

    def _added(self, motion_id: int, rows: slice) -> None:
        codewords = self.table.codewords(motion_id)
        self.summaries.extend(np.array([motion_id]), codewords, np.array([0, len(codewords)]))

    def _removed(self, motion_id: int, rows: slice) -> None:
        self.summaries.discard(motion_id)

    def _structure_bytes(self) -> int:
        return self.summaries.nbytes()

    def _knn(self, queries: np.ndarray, k: int) -> Neighbours:
        vectors, ids = self.table.live()
        distances, found = exact_knn(queries, vectors, ids, k)
        return Neighbours(distances, found)

    def _within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        vectors, ids = self.table.live()
        return [Neighbours(d, i) for d, i in exact_within(queries, vectors, ids, radius)]

    def _seeds(self, query: np.ndarray, count: int) -> np.ndarray:
        return self.summaries.nearest(query, count, "max")

    def _candidates(self, query: np.ndarray, radius: float, aggregate: Aggregate):
        return self.summaries.lower_bounds(query, radius, aggregate)
