"""Exact KD-tree search (scipy ``cKDTree``).

Good at: low dimensions (up to ~10) and data of low intrinsic dimension, where a tree visits
a small part of the codewords; motion search at a tight radius. For that a second tree holds
a PCA projection of the codewords (``dims`` axes, default 8; projected distances are lower
bounds, so the filter is exact): with the Hausdorff (max) distance a motion within r has a
codeword within r of *every* query codeword, so the balls of a few spread-out query codewords
(``query_probes``) are intersected, and only the motions hit by all of them are measured,
by one matrix product. Bad at: many dimensions without structure (a tree then visits almost
everything, no faster than a scan), wide radii (balls hold codewords of many motions), the
mean aggregate (any one ball hit qualifies, so every query codeword's ball is searched and
their union measured), and frequent updates: trees are static, so new codewords wait in a
linearly scanned buffer until it grows past ``pending`` times the tree, removed ones are
masked, and both lead to rebuilds. The full-dimensional tree (codeword k-NN and radius
queries, a float64 copy: 8 D bytes a codeword) is built on first use; neither tree is saved,
loading rebuilds them.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from engine.errors import ConfigError
from indexes.base import Aggregate, Capabilities, CodewordIndex, Neighbours, check_positive_ints
from indexes.bounds import (PROJECTION_SLACK, CodebookRows, candidate_probes, codebook_bounds, exact_knn,
                            exact_within, live_codebooks, motions_hit, pca_basis, project_rows,
                            rank_rows, seed_motions)

_TIE_SLACK = 1e-9  # relative: tree distances and exact distances differ by far less
_SEED_PROBES = 8   # query codewords whose nearest rows propose seed motions (cheap here)


class KDTreeIndex(CodewordIndex):
    """Exact KD-tree search over all codewords, with a PCA-projected tree for motion search."""

    name = "kdtree"
    capabilities = Capabilities(
        exact=True, incremental_add=True, incremental_remove=True,
        good_at="low or low-intrinsic dimension; tight radii; fast static rebuilds",
        bad_at="high dimension without structure; wide radii; updates wait in a scanned buffer")

    def __init__(self, dim: int, dims: int = 8, query_probes: int = 4, pending: float = 0.05) -> None:
        counts = check_positive_ints("kdtree", dims=dims, query_probes=query_probes)
        if not pending > 0:
            raise ConfigError(f"kdtree option pending must be > 0, got {pending!r}")
        super().__init__(dim, **counts, pending=float(pending))
        self._rebuild()

    # -- maintenance --------------------------------------------------------------------
    def _rebuild(self) -> None:
        vectors, ids, alive = self.table.arrays()
        self._tree_rows = len(vectors)
        self._codebooks = CodebookRows(ids)
        self._centre, self._basis = pca_basis(vectors[alive], self.options["dims"])
        self._identity = self._basis.shape[0] == self._basis.shape[1]
        points, self._spread = project_rows(vectors, self._centre, self._basis)
        self._projected = cKDTree(points, balanced_tree=False) if len(vectors) else None
        self._full = self._projected if self._identity else None

    def _added(self, motion_id: int, rows: slice) -> None:
        self._codebooks.append(rows)
        if rows.stop - self._tree_rows > max(64, self.options["pending"] * self._tree_rows):
            self._rebuild()

    def _removed(self, motion_id: int, rows: slice) -> None:
        pass  # the table's alive mask hides the rows until it compacts (then: rebuild)

    def _project(self, vectors: np.ndarray) -> np.ndarray:
        vectors = np.asarray(vectors, dtype=np.float64)
        return vectors if self._identity else (vectors - self._centre) @ self._basis

    def _full_tree(self) -> cKDTree | None:
        if self._full is None and self._tree_rows:
            self._full = cKDTree(self.table.arrays()[0][: self._tree_rows].astype(np.float64),
                                 balanced_tree=False)
        return self._full

    def _pending(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rows, vectors, ids)`` of the live rows not in the trees yet (scanned linearly)."""
        vectors, ids, alive = self.table.arrays()
        rows = self._tree_rows + np.flatnonzero(alive[self._tree_rows:])
        return rows, vectors[rows], ids[rows]

    # -- codeword queries ---------------------------------------------------------------
    def _knn(self, queries: np.ndarray, k: int) -> Neighbours:
        vectors, ids, alive = self.table.arrays()
        _, pending_vectors, pending_ids = self._pending()
        pending_d, pending_i = exact_knn(queries, pending_vectors, pending_ids, k)
        distances = np.full((len(queries), k), np.inf)
        found = np.full((len(queries), k), -1, dtype=np.int64)
        tree = self._full_tree()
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
        return Neighbours(distances, found)

    def _within(self, queries: np.ndarray, radius: float) -> list[Neighbours]:
        vectors, ids, alive = self.table.arrays()
        _, pending_vectors, pending_ids = self._pending()
        pending = exact_within(queries, pending_vectors, pending_ids, radius)
        if not np.isfinite(radius) or not self._tree_rows:
            hits = [np.flatnonzero(alive[: self._tree_rows])] * len(queries)
        else:
            hits = self._full_tree().query_ball_point(queries, radius * (1 + _TIE_SLACK) + 1e-300,
                                                      return_sorted=False)
        results = []
        for query, rows, (more_d, more_i) in zip(queries, hits, pending):
            rows = np.asarray(rows, dtype=np.int64)
            d, i = rank_rows(query, vectors, ids, rows[alive[rows]], radius=radius)
            d, i = np.r_[d, more_d], np.r_[i, more_i]
            order = np.lexsort((i, d))
            results.append(Neighbours(d[order], i[order]))
        return results

    # -- motion queries -----------------------------------------------------------------
    def _seeds(self, query: np.ndarray, count: int) -> np.ndarray:
        vectors, ids, alive = self.table.arrays()
        probes = query[candidate_probes(query, "max", _SEED_PROBES)]
        pending_rows, pending_vectors, _ = self._pending()
        want = 2 * count + 4
        found = [exact_knn(probes, pending_vectors, pending_rows, want)[1].ravel()]
        if self._tree_rows:  # nearest in the projection: good enough for seeds
            _, rows = self._projected.query(self._project(probes), k=min(want, self._tree_rows))
            rows = np.asarray(rows).ravel()
            rows = rows[rows < self._tree_rows]
            found.append(rows[alive[rows]])
        return seed_motions(query, np.concatenate(found), vectors, ids, self._codebooks, count)

    def _candidates(self, query: np.ndarray, radius: float, aggregate: Aggregate
                    ) -> tuple[np.ndarray, np.ndarray]:
        vectors, ids, alive = self.table.arrays()
        if not np.isfinite(radius):
            numbers = live_codebooks(self._codebooks, alive)
        else:
            probes = query[candidate_probes(query, aggregate, self.options["query_probes"])]
            rows, which = [np.empty(0, np.int64)], [np.empty(0, np.int64)]
            if self._tree_rows:  # projected balls: a superset of the true balls
                slack = PROJECTION_SLACK * (np.sqrt(((probes - self._centre) ** 2).sum(axis=1)) + self._spread)
                hits = self._projected.query_ball_point(self._project(probes), radius + slack,
                                                        return_sorted=False)
                rows += [np.asarray(h, dtype=np.int64) for h in hits]
                which += [np.full(len(h), p) for p, h in enumerate(hits)]
            pending_rows, pending_vectors, _ = self._pending()
            for p, (_, position) in enumerate(exact_within(probes, pending_vectors, np.arange(len(pending_rows)),
                                                           radius)):
                rows.append(pending_rows[position])
                which.append(np.full(len(position), p))
            rows, which = np.concatenate(rows), np.concatenate(which)
            live = alive[rows]
            numbers = motions_hit(self._codebooks, rows[live], which[live], len(probes), aggregate)
        return codebook_bounds(query, radius, aggregate, numbers, vectors, ids, self._codebooks)
