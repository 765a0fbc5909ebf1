"""Exact R-tree search (``rtree``, libspatialindex) over a PCA projection of the codewords.

Good at: few dimensions, native incremental insert (new codewords go straight into the tree,
projected on the axes of the last fit; removed ones are masked until the table compacts),
and box queries. The tree holds each codeword as a point in ``dims`` principal axes
(default 8): projected distances are lower bounds of true ones, so a box around a query
codeword, filtered to the ball, returns a superset of its true ball. Radius queries measure
that superset exactly; k-NN takes the tree's nearest rows in the projection, measures them,
and collects every row projected within the k-th exact distance found, so it is exact too.
Motion search intersects the boxes of a few spread-out query codewords (``query_probes``:
with the Hausdorff distance a motion within r has a codeword within r of every one) and
measures the motions in all of them by one matrix product; the mean aggregate needs the
union of every query codeword's box. Bad at: many dimensions (R-trees degrade past ~10 axes,
which is why only a projection is indexed; a box holds several times its ball), data
whose variance is spread over many axes, wide radii, bulk building, and per-item Python
overhead on insert. The tree is not saved; loading rebuilds it.
"""

from __future__ import annotations

import numpy as np
from rtree import index as rtree_index

from indexes.base import Aggregate, Capabilities, CodewordIndex, Neighbours, check_positive_ints
from indexes.bounds import (PROJECTION_SLACK, CodebookRows, candidate_probes, codebook_bounds,
                            live_codebooks, motions_hit, pca_basis, project_rows, rank_rows,
                            seed_motions)

_SEED_PROBES = 4  # query codewords whose nearest rows propose seed motions (each search is slow)


class RTreeIndex(CodewordIndex):
    """Exact R-tree search over a PCA projection of all codewords, refined exactly."""

    name = "rtree"
    capabilities = Capabilities(
        exact=True, incremental_add=True, incremental_remove=True,
        good_at="few dimensions; native incremental insert; box and radius queries",
        bad_at="many dimensions (only a projection is indexed); wide radii; slow bulk builds")

    def __init__(self, dim: int, dims: int = 8, query_probes: int = 4, leaf_capacity: int = 64) -> None:
        super().__init__(dim, **check_positive_ints("rtree", dims=dims, query_probes=query_probes,
                                                    leaf_capacity=leaf_capacity))
        self._rebuild()

    # -- maintenance --------------------------------------------------------------------
    def _rebuild(self) -> None:
        vectors, ids, alive = self.table.arrays()
        self._fitted = len(self.table)
        self._codebooks = CodebookRows(ids)
        self._centre, self._basis = pca_basis(vectors[alive], self.options["dims"])
        if self._basis.shape[1] == 1:  # libspatialindex needs 2 axes: add a constant one
            self._basis = np.c_[self._basis, np.zeros(self.dim)]
        self._points, self._spread = project_rows(vectors, self._centre, self._basis)  # dead rows too
        self._new_points: list[np.ndarray] = []
        live = np.flatnonzero(alive)
        properties = rtree_index.Property()
        properties.dimension = self._basis.shape[1]
        properties.leaf_capacity = self.options["leaf_capacity"]
        if len(live):  # bulk load (sort-tile-recursive) from arrays
            points = self._points[live]
            self._tree = rtree_index.Index((live, points, points), properties=properties)
        else:
            self._tree = rtree_index.Index(properties=properties)

    def _added(self, motion_id: int, rows: slice) -> None:
        if len(self.table) > 2 * self._fitted:  # refit the axes once the data has doubled
            self._rebuild()
            return
        self._codebooks.append(rows)
        points, spread = project_rows(self.table.arrays()[0][rows], self._centre, self._basis)
        self._spread = max(self._spread, spread)
        self._new_points.append(points)
        for row, point in zip(range(rows.start, rows.stop), points):
            self._tree.insert(row, np.r_[point, point])

    def _removed(self, motion_id: int, rows: slice) -> None:
        pass  # the table's alive mask hides the rows until it compacts (then: rebuild)

    def _merge(self) -> None:
        """Fold rows added since the last query into the projected points."""
        if self._new_points:
            self._points = np.concatenate([self._points] + self._new_points)
            self._new_points = []

    def _query_points(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(projected queries, slack)``: a row within r of a query is within r + slack of it
        in the projection, and its projected distance minus slack is a lower bound."""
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
        vectors, ids, alive = self.table.arrays()
        distances = np.full((len(queries), k), np.inf)
        found = np.full((len(queries), k), -1, dtype=np.int64)
        if len(self.table) == 0:
            return Neighbours(distances, found)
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
            d, i = rank_rows(query, vectors, ids, rows, k)
            distances[q, : len(d)], found[q, : len(d)] = d, i
        return Neighbours(distances, found)

    def _within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        vectors, ids, alive = self.table.arrays()
        if not np.isfinite(radius) or len(self.table) == 0:
            hits = [np.flatnonzero(alive)] * len(queries)
        else:
            which, rows, _ = self._box_pairs(queries, np.full(len(queries), radius))
            hits = np.split(rows, np.searchsorted(which, np.arange(1, len(queries))))
        return [Neighbours(*rank_rows(query, vectors, ids, rows, radius=radius))
                for query, rows in zip(queries, hits)]

    # -- motion queries -----------------------------------------------------------------
    def _seeds(self, query: np.ndarray, count: int) -> np.ndarray:
        vectors, ids, alive = self.table.arrays()
        projected, _ = self._query_points(query[candidate_probes(query, "max", _SEED_PROBES)])
        rows, _ = self._tree.nearest_v(projected, projected, num_results=2 * count + 4, strict=True)
        return seed_motions(query, rows[alive[rows]], vectors, ids, self._codebooks, count)

    def _candidates(self, query: np.ndarray, radius: float, aggregate: Aggregate
                    ) -> tuple[np.ndarray, np.ndarray]:
        vectors, ids, alive = self.table.arrays()
        if not np.isfinite(radius):
            numbers = live_codebooks(self._codebooks, alive)
        else:
            probes = query[candidate_probes(query, aggregate, self.options["query_probes"])]
            which, rows, _ = self._box_pairs(probes, np.full(len(probes), radius))
            numbers = motions_hit(self._codebooks, rows, which, len(probes), aggregate)
        return codebook_bounds(query, radius, aggregate, numbers, vectors, ids, self._codebooks)
