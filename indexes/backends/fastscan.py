"""Exact linear scan (the paper's "FastScan"; not FAISS's 4-bit FastScan quantizers).

Good at: any dimension, instant incremental add and remove, memory close to the raw
codewords, and motion search. Motion search does not scan codewords: it scans per-motion
summaries (:mod:`indexes.summaries`). For the Hausdorff distance the scan is of *groups* of
about 64 similar motions first (one box of extents per group, and boxes over runs of groups,
bound all their members), then of the extents of the motions in groups that can still hold an
answer, then of their probe codewords; the few dozen motions left are measured by one float32
matrix product per batch, which gives bounds within rounding of the true distances, so the
exact refinement in :mod:`indexes.search` measures little more than the answers
(docs/results/scale-perf has the figures). Bad at: small collections (a fixed cost per query,
which a plain brute force undercuts); codeword-level k-nearest and
radius queries, which scan every codeword; the modified (mean) Hausdorff distance, whose
summary bounds are weaker (no extents bound) and scanned for every motion; motions added
since the last grouping sit in a tail scanned one by one (regrouped at an eighth of the
grouped ones). Summaries are not saved: loading rebuilds them from the codewords.
"""

from __future__ import annotations

import numpy as np

from indexes.base import Aggregate, Capabilities, CodewordIndex, CodewordQueries, Neighbours, refit_due
from indexes.bounds import contiguous_codebooks, exact_knn, exact_within
from indexes.options import check_options
from indexes.summaries import GROUP_SIZE, MotionSummaries


class FastScanIndex(CodewordQueries, CodewordIndex):
    """Exact linear scan over all codewords, with grouped per-motion lower bounds for motion search."""

    name = "fastscan"
    capabilities = Capabilities(exact=True)

    def __init__(self, dim: int, probes: int = 8, group_size: int = GROUP_SIZE) -> None:
        super().__init__(dim, **check_options("fastscan", probes=probes, group_size=group_size))
        self.summaries = MotionSummaries(dim, probes=self.options["probes"], group_size=self.options["group_size"])

    # -- maintenance --------------------------------------------------------------------
    def _rebuild(self) -> None:
        vectors, motions, offsets = contiguous_codebooks(self.table)  # summaries record table rows
        self.summaries.rebuild(motions, vectors, offsets)

    def _added(self, motion_id: int, rows: slice) -> None:
        if refit_due(self.n_motions, self.summaries.fitted):
            self._rebuild()  # refit the extent directions once the data has doubled
            return
        self.summaries.add_motion(motion_id, self.table.codewords(motion_id), rows.start)

    def _removed(self, motion_id: int, rows: slice) -> None:
        self.summaries.discard(motion_id)

    def _structure_bytes(self) -> int:
        return self.summaries.nbytes()

    # -- codeword queries ---------------------------------------------------------------
    def _knn(self, queries: np.ndarray, k: int) -> Neighbours:
        vectors, ids = self.table.live()
        distances, found = exact_knn(queries, vectors, ids, k)
        return Neighbours(distances, found)

    def _within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        vectors, ids = self.table.live()
        return [Neighbours(d, i) for d, i in exact_within(queries, vectors, ids, radius)]

    # -- motion queries -----------------------------------------------------------------
    def _seeds(self, query: np.ndarray, count: int) -> np.ndarray:
        return self.summaries.seed_motions(query, count, self.table.arrays()[0])

    def _candidates(self, query: np.ndarray, radius: float, aggregate: Aggregate):
        return self.summaries.candidate_motions(query, radius, aggregate, self.table.arrays()[0])
