"""Exact R-tree search (``rtree``, libspatialindex) over projections of motions and codewords.

Good at: few dimensions, native incremental insert, and box queries. Motion search
(Hausdorff) runs on an R-tree of *motions*: each motion is a point of its projected extents
(the largest and smallest projection of its codewords on the top principal axes,
:mod:`indexes.summaries`); a query's largest coordinate gap to that point bounds its distance
from below, so the box of half-width r around the query's extents holds every motion that
can be within r. The motion summaries (all extents, probe codewords) and one matrix product
per batch then leave little more than the answers for the exact refinement. New motions go
straight into the tree; removed ones are masked. Codeword k-NN, radius queries and the
modified (mean) Hausdorff distance use a second tree of every codeword as a point in ``dims``
principal axes (default 8), built on first use: projected distances are lower bounds of true
ones, so a box around a query codeword, filtered to the ball, returns a superset of its true
ball, measured exactly; k-NN takes the tree's nearest rows in the projection, measures them,
and collects every row projected within the k-th exact distance found; the mean aggregate
needs the union of every query codeword's box (``query_probes`` spread-out ones suffice for
the max rule). Bad at: many dimensions (R-trees degrade past ~10 axes, which is why only
projections are indexed; a box holds several times its ball), data whose variance is spread
over many axes, wide radii, bulk building, and per-item Python overhead on insert. No tree is
saved; loading rebuilds them.
"""

from __future__ import annotations

from typing import Iterator

import numpy as np
from rtree import index as rtree_index

from indexes.backends.extent_tree import ExtentTreeIndex
from indexes.base import Capabilities, CodewordQueries, Neighbours
from indexes.bounds import PROJECTION_SLACK, pca_basis, project_rows, rank_rows, rows_knn, rows_within
from indexes.options import check_options
from indexes.summaries import extent_tree_columns


class RTreeIndex(CodewordQueries, ExtentTreeIndex):
    """Exact R-tree search: a tree of motion extents for Hausdorff search, a tree of projected codewords."""

    name = "rtree"
    capabilities = Capabilities(exact=True)

    def __init__(self, dim: int, dims: int = 8, query_probes: int = 4, leaf_capacity: int = 64, probes: int = 8) -> None:
        super().__init__(dim, **check_options("rtree", dims=dims, query_probes=query_probes,
                                               leaf_capacity=leaf_capacity, probes=probes))

    # -- maintenance --------------------------------------------------------------------
    def _properties(self, dimension: int):
        properties = rtree_index.Property()
        properties.dimension = dimension
        properties.leaf_capacity = self.options["leaf_capacity"]
        return properties

    def _build_trees(self) -> None:
        m = self._motions
        self._tree = None  # the codeword tree: built on first use
        self._columns = extent_tree_columns(len(m.directions))
        if len(self._columns) == 1:  # libspatialindex needs 2 axes: repeat the one
            self._columns = np.r_[self._columns, self._columns]
        properties = self._properties(len(self._columns))
        if m.used:  # bulk load (sort-tile-recursive) from arrays; ids are slots
            points = m.extents[: m.used][:, self._columns].astype(np.float64)
            self._motion_tree = rtree_index.Index((np.arange(m.used), points, points), properties=properties)
        else:
            self._motion_tree = rtree_index.Index(properties=properties)

    def _codeword_tree(self):
        """The R-tree of projected codewords, built (with its projection) on first use."""
        if self._tree is None:
            vectors, _, alive = self.table.arrays()
            self._centre, self._basis = pca_basis(vectors[alive], self.options["dims"])
            if self._basis.shape[1] == 1:  # libspatialindex needs 2 axes: add a constant one
                self._basis = np.c_[self._basis, np.zeros(self.dim)]
            self._points, self._spread = project_rows(vectors, self._centre, self._basis)  # dead rows too
            self._new_points: list[np.ndarray] = []
            live = np.flatnonzero(alive)
            properties = self._properties(self._basis.shape[1])
            if len(live):  # bulk load (sort-tile-recursive) from arrays
                points = self._points[live]
                self._tree = rtree_index.Index((live, points, points), properties=properties)
            else:
                self._tree = rtree_index.Index(properties=properties)
        return self._tree

    def _motion_added(self, rows: slice) -> None:
        m = self._motions
        point = m.extents[m.used - 1, self._columns].astype(np.float64)
        self._motion_tree.insert(m.used - 1, np.r_[point, point])
        if self._tree is not None:
            points, spread = project_rows(self.table.arrays()[0][rows], self._centre, self._basis)
            self._spread = max(self._spread, spread)
            self._new_points.append(points)
            for row, point in zip(range(rows.start, rows.stop), points):
                self._tree.insert(row, np.r_[point, point])

    def _merge(self) -> None:
        """Fold rows added since the last query into the projected points."""
        if self._new_points:
            self._points = np.concatenate([self._points] + self._new_points)
            self._new_points = []

    def _query_points(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(projected queries, slack)``: a row within r of a query is within r + slack of it
        in the projection, and its projected distance minus slack is a lower bound."""
        self._codeword_tree()
        centred = queries - self._centre
        slack = PROJECTION_SLACK * (np.sqrt((centred ** 2).sum(axis=1)) + self._spread)
        return centred @ self._basis, slack

    def _box_pairs(self, queries: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(query index, row, projected lower bound)`` of live rows whose projected distance
        is at most ``reach`` (per query) plus slack."""
        projected, slack = self._query_points(queries)
        half = (reach + slack)[:, None]
        rows, counts = self._tree.intersection_v(projected - half, projected + half)
        which = np.repeat(np.arange(len(queries)), counts.astype(np.int64))
        self._merge()
        lower = np.sqrt(((self._points[rows] - projected[which]) ** 2).sum(axis=1)) - slack[which]
        keep = (lower <= reach[which]) & self.table.arrays()[2][rows]
        return which[keep], rows[keep], np.maximum(lower[keep], 0.0)

    # -- codeword queries ---------------------------------------------------------------
    def _knn(self, queries: np.ndarray, k: int) -> Neighbours:
        return rows_knn(queries, self.table, k, lambda: self._knn_rows(queries, k))

    def _knn_rows(self, queries: np.ndarray, k: int) -> Iterator[np.ndarray]:
        """For each query, live rows among which its ``k`` nearest lie: the nearest in the
        projection until ``k`` live rows are found, then every row within the ``k``-th exact
        distance of those."""
        vectors, ids, alive = self.table.arrays()
        projected, _ = self._query_points(queries)
        for q, query in enumerate(queries):
            want = k + 8
            while True:  # nearest in the projection, until k live rows are among them
                rows, _ = self._tree.nearest_v(projected[q], projected[q], num_results=want)
                rows = rows[alive[rows]]
                if len(rows) >= k or want >= len(alive):
                    break
                want *= 2
            d, _ = rank_rows(query, vectors, ids, rows, k)
            if len(d) < k:  # fewer live rows than k: every one is an answer
                reach = np.inf
            else:  # every row within the k-th exact distance found is within it projected
                reach = d[k - 1]
            if np.isfinite(reach):
                _, rows, _ = self._box_pairs(query[None], np.array([reach]))
            else:
                rows = np.flatnonzero(alive)
            yield rows

    def _within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        return rows_within(queries, self.table, radius, lambda: self._box_pairs(queries, np.full(len(queries), radius))[:2])

    # -- motion queries -----------------------------------------------------------------
    def _slots_within(self, point: np.ndarray, reach: float) -> np.ndarray:
        slots, _ = self._motion_tree.intersection_v(point - reach, point + reach)
        return np.sort(slots)

    def _nearest_slots(self, point: np.ndarray, count: int) -> np.ndarray:
        slots, _ = self._motion_tree.nearest_v(point, point, num_results=count)
        return np.sort(slots)

    def _probe_hits(self, probes: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        self._codeword_tree()
        which, rows, _ = self._box_pairs(probes, np.full(len(probes), radius))
        return rows, which
