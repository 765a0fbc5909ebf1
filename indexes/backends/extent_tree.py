"""One base for the back-ends that keep a tree of motion extents (kdtree, rtree).

Motion search (Hausdorff) runs on a tree of *motions*: each motion is a point of its projected
extents (the largest and smallest projection of its codewords on the top principal axes,
:mod:`indexes.summaries`); a query's largest coordinate gap to that point bounds its distance
from below, so a box of half-width r around the query's extents holds every motion that can
be within r, and the motion summaries (all extents, probe codewords) and one matrix product
per batch then leave little more than the answers for the exact refinement. A small
collection is measured whole (the tree costs more than it saves). The modified (mean)
Hausdorff distance has no extents bound: it goes through the back-end's codeword structure,
the union of the radius hits of every query codeword.

A subclass supplies the trees: :meth:`ExtentTreeIndex._build_trees` (after the summaries are
rebuilt), :meth:`~ExtentTreeIndex._motion_added` (one new motion's slot and rows),
:meth:`~ExtentTreeIndex._slots_within` (the box query), :meth:`~ExtentTreeIndex._nearest_slots`
and :meth:`~ExtentTreeIndex._probe_hits` (the codeword radius search of the mean aggregate).
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np

from indexes.base import Aggregate, CodewordIndex, refit_due
from indexes.bounds import CodebookRows, candidate_probes, codebook_bounds, contiguous_codebooks, motions_hit
from indexes.summaries import MotionSummaries


class ExtentTreeIndex(CodewordIndex):
    """Abstract: motion search on a tree of motion extents; see the module docstring."""

    _columns: np.ndarray  # the columns of the extents the motion tree indexes (set by _build_trees)

    def __init__(self, dim: int, **options) -> None:
        super().__init__(dim, **options)
        self._motions = MotionSummaries(dim, probes=self.options["probes"], group_size=None)
        self._rebuild()

    # -- maintenance --------------------------------------------------------------------
    def _rebuild(self) -> None:
        vectors, motions, offsets = contiguous_codebooks(self.table)  # summaries record table rows
        self._motions.rebuild(motions, vectors, offsets)
        self._codebooks = CodebookRows(self.table.arrays()[1])
        self._build_trees()

    def _added(self, motion_id: int, rows: slice) -> None:
        if refit_due(self.n_motions, self._motions.fitted):
            self._rebuild()  # refit the extent directions once the data has doubled
            return
        self._codebooks.append(rows)
        self._motions.add_motion(motion_id, self.table.codewords(motion_id), rows.start)
        self._motion_added(rows)

    def _removed(self, motion_id: int, rows: slice) -> None:
        self._motions.discard(motion_id)  # the table's alive mask hides the rows until it compacts

    def _structure_bytes(self) -> int:
        return self._motions.nbytes()

    # -- motion queries -----------------------------------------------------------------
    def _tree_point(self, query: np.ndarray) -> tuple[np.ndarray, float]:
        """``(the query's point in the motion tree, its extents allowance)``."""
        q_ext, slack = self._motions.query_extents(np.asarray(query, dtype=np.float32))
        return q_ext[self._columns].astype(np.float64), slack

    def _seeds(self, query: np.ndarray, count: int) -> np.ndarray:
        m = self._motions
        vectors = self.table.arrays()[0]
        if m.small():
            return m.seed_motions(query, count, vectors)
        point, _ = self._tree_point(query)
        return m.seed_motions(query, count, vectors, slots=self._nearest_slots(point, 2 * m.SEED_POOL * count))

    def _candidates(self, query: np.ndarray, radius: float, aggregate: Aggregate
                    ) -> tuple[np.ndarray, np.ndarray]:
        vectors, ids, _ = self.table.arrays()
        m = self._motions
        if m.small():
            return m.candidate_motions(query, radius, aggregate, vectors)
        if aggregate == "max" or not np.isfinite(radius):
            slots = None
            if np.isfinite(radius):
                point, slack = self._tree_point(query)
                slots = self._slots_within(point, m.extent_reach(radius, slack))
            return m.candidate_motions(query, radius, aggregate, vectors, slots=slots)
        # mean aggregate: a motion within r has some codeword within r of some query codeword
        probes = query[candidate_probes(query, aggregate, self.options["query_probes"])]
        rows, which = self._probe_hits(probes, radius)
        numbers = motions_hit(self._codebooks, rows, which, len(probes), aggregate)
        return codebook_bounds(query, radius, aggregate, numbers, vectors, ids, self._codebooks)

    # -- what a subclass supplies -------------------------------------------------------
    @abstractmethod
    def _build_trees(self) -> None:
        """Build the motion tree over ``self._motions`` (and set ``self._columns``); drop or
        build the codeword structure. Called after every full rebuild."""

    @abstractmethod
    def _motion_added(self, rows: slice) -> None:
        """The motion in the last slot of ``self._motions`` (codewords at table ``rows``) is new."""

    @abstractmethod
    def _slots_within(self, point: np.ndarray, reach: float) -> np.ndarray:
        """Sorted slots of every motion whose tree point is within ``reach`` of ``point``
        (largest coordinate gap), and of any motion the tree does not hold yet."""

    @abstractmethod
    def _nearest_slots(self, point: np.ndarray, count: int) -> np.ndarray:
        """Slots of about the ``count`` motions nearest ``point`` in the tree, and of any it
        does not hold yet."""

    @abstractmethod
    def _probe_hits(self, probes: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """``(rows, which)``: live table rows (a superset of those) within ``radius`` of
        ``probes[which]``."""
