"""Exact KD-tree search (scipy ``cKDTree``).

Good at: low dimensions (up to ~10) and data of low intrinsic dimension, where a tree visits
a small part of the points. Motion search (Hausdorff) runs on a tree of *motions*, not
codewords: each motion is a point of its projected extents (the largest and smallest
projection of its codewords on the top principal axes, :mod:`indexes.summaries`), and a
query's largest coordinate gap to that point bounds its distance from below, so an L-infinity
ball of the search radius (scipy's ``p=inf``) holds every motion that can be within it; the
motion summaries (all extents, probe codewords) and one matrix product per batch then leave
little more than the answers for the exact refinement. Bad at: many dimensions without
structure (a codeword tree then visits almost everything, no faster than a scan), wide radii,
the modified (mean) Hausdorff distance, which has no extents bound and falls back on a tree
of codewords over a PCA projection (``dims`` axes, default 8): the balls of every query
codeword are searched and their union measured; and frequent updates: trees are static, so
new motions and codewords wait in linearly scanned tails until they grow past ``pending``
times the tree, removed ones are masked, and both lead to rebuilds. The codeword trees
(projected, and full-dimensional for codeword k-NN and radius queries, a float64 copy: 8 D
bytes a codeword) are built on first use; no tree is saved, loading rebuilds them.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from indexes.backends.extent_tree import ExtentTreeIndex
from indexes.base import Capabilities, CodewordQueries, Neighbours
from indexes.bounds import PROJECTION_SLACK, exact_knn, exact_within, pca_basis, project_rows, rank_rows
from indexes.options import PENDING, check_options, check_share
from indexes.summaries import extent_tree_columns

_TIE_SLACK = 1e-9  # relative: tree distances and exact distances differ by far less


class KDTreeIndex(CodewordQueries, ExtentTreeIndex):
    """Exact KD-tree search: a tree of motion extents for Hausdorff search, trees of codewords."""

    name = "kdtree"
    capabilities = Capabilities(exact=True)

    def __init__(self, dim: int, dims: int = 8, query_probes: int = 4, pending: float = 0.05, probes: int = 8) -> None:
        counts = check_options("kdtree", dims=dims, query_probes=query_probes, probes=probes)
        super().__init__(dim, **counts, pending=check_share("kdtree", "pending", pending, PENDING))

    # -- maintenance --------------------------------------------------------------------
    def _build_trees(self) -> None:
        self._drop_codeword_trees()
        self._build_motion_tree()

    def _build_motion_tree(self) -> None:
        m = self._motions
        self._columns = extent_tree_columns(len(m.directions))
        self._tree_slots = m.used
        points = m.extents[: m.used][:, self._columns].astype(np.float64)
        self._motion_tree = cKDTree(points, balanced_tree=False) if m.used else None

    def _drop_codeword_trees(self) -> None:
        self._tree_rows = 0  # codeword rows in the codeword trees; the rest are scanned
        self._projected = self._full = None

    def _codeword_trees(self) -> cKDTree | None:
        """The PCA-projected codeword tree, built (with its projection) on first use."""
        vectors, _, alive = self.table.arrays()
        if self._projected is None and len(vectors):
            self._tree_rows = len(vectors)
            self._centre, self._basis = pca_basis(vectors[alive], self.options["dims"])
            self._identity = self._basis.shape[0] == self._basis.shape[1]
            points, self._spread = project_rows(vectors, self._centre, self._basis)
            self._projected = cKDTree(points, balanced_tree=False)
            self._full = self._projected if self._identity else None
        return self._projected

    def _motion_added(self, rows: slice) -> None:
        if self._motions.used - self._tree_slots > max(64, self.options["pending"] * self._tree_slots):
            self._build_motion_tree()
        if self._projected is not None and rows.stop - self._tree_rows > max(64, self.options["pending"] * self._tree_rows):
            self._drop_codeword_trees()  # rebuilt on next use

    def _structure_bytes(self) -> int:
        tree = 0 if self._motion_tree is None else self._motion_tree.data.nbytes + self._motion_tree.indices.nbytes
        return super()._structure_bytes() + tree

    def _project(self, vectors: np.ndarray) -> np.ndarray:
        vectors = np.asarray(vectors, dtype=np.float64)
        return vectors if self._identity else (vectors - self._centre) @ self._basis

    def _full_tree(self) -> cKDTree | None:
        self._codeword_trees()
        if self._full is None and self._tree_rows:
            self._full = cKDTree(self.table.arrays()[0][: self._tree_rows].astype(np.float64),
                                 balanced_tree=False)
        return self._full

    def _pending(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rows, vectors, ids)`` of the live rows not in the codeword trees (scanned linearly)."""
        vectors, ids, alive = self.table.arrays()
        rows = self._tree_rows + np.flatnonzero(alive[self._tree_rows:])
        return rows, vectors[rows], ids[rows]

    # -- codeword queries ---------------------------------------------------------------
    def _knn(self, queries: np.ndarray, k: int) -> Neighbours:
        tree = self._full_tree()
        vectors, ids, alive = self.table.arrays()
        _, pending_vectors, pending_ids = self._pending()
        pending_d, pending_i = exact_knn(queries, pending_vectors, pending_ids, k)
        result = Neighbours.missing(len(queries), k)
        distances, found = result.distances, result.ids
        want = min(k + 8, self._tree_rows)
        if want:
            batch_d, batch_rows = (a.reshape(len(queries), want) for a in tree.query(queries, k=want))
        for q, query in enumerate(queries):
            size = want
            tree_d, tree_rows = (batch_d[q], batch_rows[q]) if want else (np.empty(0), np.empty(0, np.int64))
            while True:
                rows = tree_rows[tree_rows < self._tree_rows]
                d, i = rank_rows(query, vectors, ids, rows[alive[rows]], k)
                d, i = np.r_[d, pending_d[q]], np.r_[i, pending_i[q]]
                order = np.lexsort((i, d))[:k]
                d, i = d[order], i[order]
                if size >= self._tree_rows or tree_d[-1] > d[-1] * (1 + _TIE_SLACK):
                    break  # every tree row not returned is farther than the k-th found
                size = min(2 * size, self._tree_rows)
                tree_d, tree_rows = (np.atleast_1d(a) for a in tree.query(query, k=size))
            distances[q], found[q] = d, i
        return result

    def _within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        tree = self._full_tree()
        vectors, ids, alive = self.table.arrays()
        _, pending_vectors, pending_ids = self._pending()
        pending = exact_within(queries, pending_vectors, pending_ids, radius)
        if not np.isfinite(radius) or not self._tree_rows:
            hits = [np.flatnonzero(alive[: self._tree_rows])] * len(queries)
        else:
            hits = tree.query_ball_point(queries, radius * (1 + _TIE_SLACK) + 1e-300, return_sorted=False)
        results = []
        for query, rows, (more_d, more_i) in zip(queries, hits, pending):
            rows = np.asarray(rows, dtype=np.int64)
            d, i = rank_rows(query, vectors, ids, rows[alive[rows]], radius=radius)
            d, i = np.r_[d, more_d], np.r_[i, more_i]
            order = np.lexsort((i, d))
            results.append(Neighbours(d[order], i[order]))
        return results

    # -- motion queries -----------------------------------------------------------------
    def _pending_slots(self) -> np.ndarray:
        """Slots of the motions added since the motion tree was built (scanned linearly)."""
        return np.arange(self._tree_slots, self._motions.used)

    def _slots_within(self, point: np.ndarray, reach: float) -> np.ndarray:
        if self._motion_tree is None:
            return self._pending_slots()
        found = self._motion_tree.query_ball_point(point, reach, p=np.inf, return_sorted=False)
        return np.r_[np.sort(np.asarray(found, dtype=np.int64)), self._pending_slots()]

    def _nearest_slots(self, point: np.ndarray, count: int) -> np.ndarray:
        if self._motion_tree is None:
            return self._pending_slots()
        _, found = self._motion_tree.query(point, k=min(count, self._tree_slots), p=np.inf)
        return np.r_[np.atleast_1d(found), self._pending_slots()]

    def _probe_hits(self, probes: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        self._codeword_trees()
        rows, which = [np.empty(0, np.int64)], [np.empty(0, np.int64)]
        if self._tree_rows:  # projected balls: a superset of the true balls
            slack = PROJECTION_SLACK * (np.sqrt(((probes - self._centre) ** 2).sum(axis=1)) + self._spread)
            hits = self._projected.query_ball_point(self._project(probes), radius + slack, return_sorted=False)
            rows += [np.asarray(h, dtype=np.int64) for h in hits]
            which += [np.full(len(h), p) for p, h in enumerate(hits)]
        pending_rows, pending_vectors, _ = self._pending()
        for p, (_, position) in enumerate(exact_within(probes, pending_vectors, np.arange(len(pending_rows)), radius)):
            rows.append(pending_rows[position])
            which.append(np.full(len(position), p))
        rows, which = np.concatenate(rows), np.concatenate(which)
        live = self.table.arrays()[2][rows]
        return rows[live], which[live]
