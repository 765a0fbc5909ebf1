"""Per-motion summaries: valid lower bounds of codebook distances for many motions at once,
without touching their codebooks, and groups of motions that let a query skip most of them.

A motion's *summary* holds

* its *extents*: for a few fixed unit directions ``u`` (the 8 top principal axes of the stored
  codewords and the 12 diagonals between the first 4 of them) the largest and the smallest
  projection, ``s_M(u) = max over m of <m, u>`` and ``-s_M(-u)``. A projection is 1-Lipschitz,
  so the largest projection of ``Q`` is within ``H(Q, M)`` of the largest projection of ``M``:
  ``H(Q, M) >= max over u of |s_Q(u) - s_M(u)|`` (the Hausdorff distance of the convex hulls
  bounds it, and the support function measures that). One subtraction per number; on the
  synthetic codebooks of ``bench scale`` it keeps about one motion in 200 at the
  10th-nearest distance;
* its centroid ``c`` with covering radius ``r``, and ``probes`` (default 8) of its codewords
  ``p_j`` (the one nearest the centroid, then farthest-point order), kept as their row in the
  caller's codeword table, with the radius ``r_j`` and share ``w_j`` of the codewords nearest
  to each. Then ``d(q, M) >= |q - c| - r`` and ``d(q, M) >= min_j (|q - p_j| - r_j)`` (the
  cells cover M); ``d(p_j, Q)`` is the exact point-to-set distance of a member of M, and every
  member of cell ``j`` has ``d(m, Q) >= d(p_j, Q) - r_j``; ``H(Q, M) >= |c - c_Q| - min(r,
  r_Q)`` (by convexity, for both aggregates).

*Groups* (``group_size`` motions, default 64, cut by a complete k-d partition of the extents)
keep the box of their members' extents, and boxes of 8, 64, ... consecutive groups above them
(:class:`GroupBoxes`); the distance from the query's extents to a box (largest coordinate gap)
bounds every member at once, so whole groups are skipped. Motions added since the last
partition wait in a linearly scanned tail, removed ones are masked; the partition is redone
once the tail outgrows an eighth of the grouped motions. Back-ends with their own tree over
the extents (kdtree, rtree) keep no groups and pass the slots their tree found.

The Hausdorff (max) bounds are evaluated as groups -> extents -> two probes -> all probes,
each stage only for the motions the previous one kept; :meth:`MotionSummaries.candidate_motions`
then measures the survivors by one matrix product. The modified Hausdorff (mean) has no
extents bound (a largest projection says nothing about a mean); its stages are the query's
summary against each centroid, every query codeword against each centroid, every query
codeword against each probe.

Vectors are float32 (codewords are stored so); products run in float32 and every computed
distance is lowered by a rigorous bound on its rounding error, and every radius raised by
one, so the bounds stay valid. Extents come from one float32 product, with their error
allowance kept beside them (``extent_slack``).
"""

from __future__ import annotations

import numpy as np

from indexes.base import Aggregate, deflate
from indexes.bounds import (UNIT32 as _UNIT32, lower_distances32, lower_distances32_fast, measured_bounds,
                            pca_basis, product_error)

EXTENT_AXES = 8
"""Principal axes whose extents every motion keeps."""
EXTENT_DIAGONALS = 4
"""The diagonals ``(a +- b) / sqrt(2)`` between every pair of the first this many axes are kept too."""
SCREEN_AXES = 4
"""Principal axes whose largest and smallest projections are also kept apart, compactly, to
screen a group's motions before their whole extents are read: 8 float32 columns, 32 bytes a
motion (half a cache line, and their 8 flags one 64-bit word), 2% of the raw codewords of
8-codeword windows; the first axes hold most of the spread, so they drop most slots."""
GROUP_SIZE = 64
"""Motions per group, at most."""
_CHUNK_MOTIONS = 20_000  # summaries are made this many motions at a time


def _norms(vectors: np.ndarray) -> np.ndarray:
    v = vectors.astype(np.float64)
    return np.einsum("ij,ij->i", v, v)


def _query_rows(query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The query codebook as float32 rows, and their squared norms."""
    q32 = np.asarray(query, dtype=np.float32)
    return q32, _norms(q32)


def _no_slots() -> tuple[np.ndarray, np.ndarray]:
    """``(slots, bounds)`` of no motion."""
    return np.empty(0, dtype=np.int64), np.empty(0)


def _segment_first(mask: np.ndarray, owner: np.ndarray, n_segments: int) -> np.ndarray:
    """Row index of the first True of ``mask`` in each segment (segments are contiguous)."""
    rows = np.flatnonzero(mask)
    segments, first = np.unique(owner[rows], return_index=True)
    result = np.full(n_segments, -1, dtype=np.int64)
    result[segments] = rows[first]
    return result


def _row_distances(vectors: np.ndarray, targets: np.ndarray, owner: np.ndarray, chunk: int = 1 << 18) -> np.ndarray:
    """|vectors[i] - targets[owner[i]]| in float32 (``vectors`` and ``targets`` float32), in
    chunks to bound memory. Within a relative ``_distance_error(dim)`` of the true value."""
    out = np.empty(len(vectors), dtype=np.float32)
    for start in range(0, len(vectors), chunk):
        stop = min(start + chunk, len(vectors))
        diff = vectors[start:stop] - targets[owner[start:stop]]
        out[start:stop] = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    return out


def _distance_error(dim: int) -> float:
    """Relative error bound of a float32 distance by differences (rounding of each difference,
    square, the sum of ``dim`` non-negative terms and the square root), with room to spare."""
    return 2.0 * (dim + 4) * _UNIT32


def rows_within(gaps: np.ndarray, reach: float) -> np.ndarray:
    """Which rows of a 2-D float32 array of coordinate gaps have every gap at most ``reach``
    (a boolean per row): ``gaps.max(axis=1) <= reach`` with ``reach`` rounded up to float32
    (never down, so no row within it is dropped). numpy reduces a short row slowly (it sets a
    loop up per row), so the comparison runs on the whole array and each row's flags are read
    as 64-bit words."""
    limit = np.float32(reach)
    if float(limit) < reach:
        limit = np.nextafter(limit, np.float32(np.inf))
    over = np.greater(gaps, limit)
    if over.shape[1] % 8 or not over.flags.c_contiguous:
        return ~over.any(axis=1)
    words = over.view(np.uint64)  # 8 flags a word; a row is within when all its words are 0
    seen = words[:, 0].copy()
    for column in range(1, words.shape[1]):  # a few strided passes, not a loop per row
        np.bitwise_or(seen, words[:, column], out=seen)
    return seen == 0


def fold(values: np.ndarray, ufunc: np.ufunc, axis: int) -> np.ndarray:
    """``ufunc.reduce(values, axis)`` for a short ``axis`` (``np.minimum`` or ``np.maximum``:
    exact in any order), as one strided pass per entry of that axis: numpy sets up a loop per
    row when it reduces a short contiguous row, which costs more than the arithmetic."""
    slices = np.moveaxis(values, axis, 0)
    result = slices[0].copy()
    for entry in slices[1:]:
        ufunc(result, entry, out=result)
    return result


def ranges(starts: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """The integers of ``[starts[i], starts[i] + sizes[i])`` for every i, concatenated."""
    sizes = np.asarray(sizes, dtype=np.int64)
    total = int(sizes.sum())
    if total == 0:
        return np.empty(0, dtype=np.int64)
    shift = np.asarray(starts, dtype=np.int64) - (np.cumsum(sizes) - sizes)
    return np.repeat(shift, sizes) + np.arange(total)


# -- extents ------------------------------------------------------------------------------------
def extent_directions(sample: np.ndarray) -> np.ndarray:
    """Unit directions (rows, float64) whose extents a motion keeps: the ``EXTENT_AXES`` top
    principal axes of ``sample`` (any orthonormal axes keep the bounds valid; principal ones
    make them tight) and the diagonals between the first ``EXTENT_DIAGONALS`` of them."""
    dim = sample.shape[1]
    _, basis = pca_basis(sample, min(EXTENT_AXES, dim))
    axes = basis.T
    first = min(EXTENT_DIAGONALS, len(axes))
    diagonals = [(axes[i] + sign * axes[j]) / np.sqrt(2.0)
                 for i in range(first) for j in range(i + 1, first) for sign in (1.0, -1.0)]
    directions = np.vstack([axes] + diagonals) if diagonals else axes
    return np.ascontiguousarray(directions / np.linalg.norm(directions, axis=1, keepdims=True))


def extent_tree_columns(n_directions: int, axes: int = 4) -> np.ndarray:
    """Columns of the extents (largest and smallest projection on the first ``axes``
    principal axes) that a tree of motions indexes; the other columns are checked after."""
    first = np.arange(min(axes, n_directions))
    return np.r_[first, n_directions + first]


def extents(vectors: np.ndarray, offsets: np.ndarray, directions: np.ndarray,
            chunk_rows: int = 1 << 20) -> tuple[np.ndarray, float]:
    """``(values, allowance)``: per codebook ``vectors[offsets[i]:offsets[i+1]]`` (float32) the
    largest projection on each of the E ``directions``, then the negated smallest, shape
    ``(n, 2E)`` float32 (so the bound is ``max |extents_Q - extents_M|`` over all 2E numbers),
    and how far any value may be from the exact one: the projections are one float32 matrix
    product, off by at most about ``(D + 3)`` float32 roundoffs of the codeword's norm. Made a
    chunk of whole codebooks at a time."""
    n = len(offsets) - 1
    e, dim = len(directions), directions.shape[1]
    out = np.empty((n, 2 * e), dtype=np.float32)
    directions32 = directions.astype(np.float32)
    largest_norm = 0.0
    first = 0
    while first < n:
        last = max(int(np.searchsorted(offsets, offsets[first] + chunk_rows, side="right")) - 1, first + 1)
        last = min(last, n)
        block = np.asarray(vectors[int(offsets[first]): int(offsets[last])], dtype=np.float32)
        projected = directions32 @ block.T  # (E, rows): segments run along the fast axis
        local = offsets[first:last] - offsets[first]
        out[first:last, :e] = np.maximum.reduceat(projected, local, axis=1).T
        out[first:last, e:] = -np.minimum.reduceat(projected, local, axis=1).T
        largest_norm = max(largest_norm, float(np.sqrt(np.einsum("ij,ij->i", block, block).max(initial=0.0))))
        first = last
    return out, 2.0 * (dim + 4) * _UNIT32 * (largest_norm + 1.0)


def extent_allowance(values: np.ndarray) -> float:
    """How far a query's float64 extents, stored as float32, may be from the true ones."""
    if values.size == 0:
        return 0.0
    return float(2.0 * _UNIT32 * (np.abs(values).max() + 1.0))


def kd_groups(points: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """``(order, starts)``: a permutation of the rows of ``points`` that puts each group of at
    most ``size`` rows together (groups start at ``starts``), by k-d splits into halves at the
    median of the coordinate with the widest spread. The tree is complete: there are 2^L
    groups, in depth-first order, so any aligned run of 2^j consecutive groups is a subtree."""
    depth = max(0, int(np.ceil(np.log2(max(len(points), 1) / size))))
    order, starts = [], []
    stack = [(np.arange(len(points)), depth)]
    placed = 0
    while stack:
        rows, levels = stack.pop()
        if levels == 0:
            order.append(rows)
            starts.append(placed)
            placed += len(rows)
            continue
        sample = points[rows[:: max(1, len(rows) // 4096)]]
        axis = int(np.argmax(sample.max(axis=0) - sample.min(axis=0)))
        half = len(rows) // 2
        split = np.argpartition(points[rows, axis], half)
        stack.append((rows[split[half:]], levels - 1))
        stack.append((rows[split[:half]], levels - 1))
    return np.concatenate(order), np.array(starts, dtype=np.int64)


class GroupBoxes:
    """Boxes of the extents of groups of motions, and of runs of ``FANOUT`` consecutive groups
    above them (a tree: each level's node ``i`` covers nodes ``FANOUT*i...`` of the level
    below), so a query visits only the boxes near it."""

    FANOUT = 8

    def __init__(self, points: np.ndarray, starts: np.ndarray) -> None:
        self.start = starts
        self.count = np.diff(np.r_[starts, len(points)])
        low = np.minimum.reduceat(points, starts, axis=0) if len(starts) else np.empty((0, points.shape[1]), points.dtype)
        high = np.maximum.reduceat(points, starts, axis=0) if len(starts) else low
        self.levels = [(low, high)]  # leaves first
        while len(self.levels[-1][0]) > self.FANOUT:
            low, high = self.levels[-1]
            heads = np.arange(0, len(low), self.FANOUT)
            self.levels.append((np.minimum.reduceat(low, heads, axis=0), np.maximum.reduceat(high, heads, axis=0)))

    @property
    def nbytes(self) -> int:
        return self.start.nbytes + self.count.nbytes + sum(a.nbytes + b.nbytes for a, b in self.levels)

    def __len__(self) -> int:
        return len(self.start)

    @staticmethod
    def _coordinate_gaps(low: np.ndarray, high: np.ndarray, point: np.ndarray) -> np.ndarray:
        return np.maximum(low - point, point - high)

    @classmethod
    def _gaps(cls, low: np.ndarray, high: np.ndarray, point: np.ndarray) -> np.ndarray:
        return cls._coordinate_gaps(low, high, point).max(axis=1)

    def _children(self, nodes: np.ndarray, below: int) -> np.ndarray:
        children = (nodes[:, None] * self.FANOUT + np.arange(self.FANOUT)).ravel()
        return children[children < below]

    def within(self, point: np.ndarray, reach: float) -> np.ndarray:
        """Groups whose box is within ``reach`` (largest coordinate gap) of ``point``."""
        nodes = np.arange(len(self.levels[-1][0]))
        for level in range(len(self.levels) - 1, -1, -1):
            low, high = self.levels[level]
            nodes = nodes[rows_within(self._coordinate_gaps(low[nodes], high[nodes], point), reach)]
            if level:
                nodes = self._children(nodes, len(self.levels[level - 1][0]))
        return nodes

    def nearest(self, point: np.ndarray, count: int) -> np.ndarray:
        """About ``count`` groups near ``point``: the nearest boxes of each level (a beam)."""
        nodes = np.arange(len(self.levels[-1][0]))
        for level in range(len(self.levels) - 1, -1, -1):
            low, high = self.levels[level]
            if len(nodes) > count:
                nodes = nodes[np.argpartition(self._gaps(low[nodes], high[nodes], point), count - 1)[:count]]
            if level:
                nodes = self._children(nodes, len(self.levels[level - 1][0]))
        return nodes


def summarize(vectors: np.ndarray, offsets: np.ndarray, probes: int):
    """Summaries of many codebooks at once: ``vectors[offsets[i]:offsets[i+1]]`` is codebook i.

    Returns ``(centroids f32, radii, probe_numbers (N, P), probe_radii, probe_weights)``, the
    probes as numbers within their codebook; codebooks with fewer distinct codewords than
    ``probes`` repeat their first probe with weight 0.
    """
    n = len(offsets) - 1
    counts = np.diff(offsets)
    owner = np.repeat(np.arange(n), counts)
    starts = offsets[:-1]
    vectors = np.asarray(vectors, dtype=np.float32)
    sums = np.add.reduceat(vectors, starts, axis=0, dtype=np.float64) if n else np.empty((0, vectors.shape[1]))
    centroids = (sums / counts[:, None]).astype(np.float32)
    # distances in float32 pick the probes; the radii are made upper bounds by the error allowance
    inflate = 1.0 + _distance_error(vectors.shape[1])
    to_centroid = _row_distances(vectors, centroids, owner)
    radii = np.maximum.reduceat(to_centroid, starts).astype(np.float64) * inflate if n else np.empty(0)
    nearest_centre = np.minimum.reduceat(to_centroid, starts) if n else np.empty(0)
    chosen = np.empty((n, probes), dtype=np.int64)
    chosen[:, 0] = _segment_first(to_centroid == nearest_centre[owner], owner, n)
    nearest = _row_distances(vectors, vectors[chosen[:, 0]], owner)
    cell = np.zeros(len(vectors), dtype=np.int64)
    for j in range(1, probes):
        farthest = np.maximum.reduceat(nearest, starts) if n else np.empty(0)
        pick = _segment_first(nearest == farthest[owner], owner, n)
        grows = farthest > 0
        chosen[:, j] = np.where(grows, pick, chosen[:, 0])
        to_pick = _row_distances(vectors, vectors[chosen[:, j]], owner)
        moves = (to_pick < nearest) & grows[owner]
        cell[moves] = j
        nearest = np.where(moves, to_pick, nearest)
    key = owner * probes + cell
    probe_radii = np.zeros(n * probes)
    np.maximum.at(probe_radii, key, nearest.astype(np.float64) * inflate)
    weights = np.bincount(key, minlength=n * probes).reshape(n, probes) / counts[:, None]
    probe_radii = probe_radii.reshape(n, probes)
    empty = weights == 0  # padding probes: copies of probe 0 carry its radius and no weight
    probe_radii[empty] = np.broadcast_to(probe_radii[:, :1], probe_radii.shape)[empty]
    return centroids, radii, chosen - starts[:, None], probe_radii, weights


class MotionSummaries:
    """Summaries of every motion in growable arrays (slots), grouped; removed motions are
    masked. Each slot also records where its codebook lies in the caller's codeword table
    (``row_start``, ``row_count``), so survivors can be measured without a lookup per motion.

    Slots ``[0, grouped)`` are in groups (:class:`GroupBoxes`: group ``g`` is
    ``groups.count[g]`` slots from ``groups.start[g]``); slots ``[grouped, used)`` are the tail.
    """

    _ARRAYS = ("motion_ids", "alive", "row_start", "row_count", "centroids", "centroid_sq", "radii",
               "extents", "screen", "probe_numbers", "probe_sq", "probe_radii", "probe_weights")

    def __init__(self, dim: int, probes: int = 8, group_size: int | None = GROUP_SIZE) -> None:
        self.dim = dim
        self.probes = max(1, int(probes))
        self.group_size = None if group_size is None else max(2, int(group_size))
        self.directions = extent_directions(np.zeros((1, dim)))
        self.fitted = 0
        self._allocate(0)

    # -- storage ------------------------------------------------------------------------
    def _allocate(self, capacity: int) -> None:
        p, d, e = self.probes, self.dim, 2 * len(self.directions)
        self.motion_ids = np.full(capacity, -1, dtype=np.int64)
        self.alive = np.zeros(capacity, dtype=bool)
        self.row_start = np.zeros(capacity, dtype=np.int64)
        self.row_count = np.zeros(capacity, dtype=np.int64)
        self.centroids = np.zeros((capacity, d), dtype=np.float32)
        self.centroid_sq = np.zeros(capacity)
        self.radii = np.zeros(capacity)
        self.extents = np.zeros((capacity, e), dtype=np.float32)
        # the screen serves the scan of groups; a back-end with its own tree proposes slots its own way
        self.screen_columns = (extent_tree_columns(len(self.directions), SCREEN_AXES) if self.group_size is not None
                               else np.empty(0, dtype=np.int64))
        self.screen = np.zeros((capacity, len(self.screen_columns)), dtype=np.float32)
        self.probe_numbers = np.zeros((capacity, p), dtype=np.int32)
        self.probe_sq = np.zeros((capacity, p))
        self.probe_radii = np.zeros((capacity, p))
        self.probe_weights = np.zeros((capacity, p))
        self.extent_slack = 0.0
        self.used = 0
        self.slot_of: dict[int, int] = {}
        self._no_groups()
        self._last_stage0: tuple | None = None

    def _no_groups(self) -> None:
        self.grouped = 0
        self.groups = GroupBoxes(np.empty((0, 2 * len(self.directions)), dtype=np.float32),
                                 np.empty(0, dtype=np.int64))

    def _grow(self, extra: int) -> None:
        needed = self.used + extra
        if needed <= len(self.motion_ids):
            return
        capacity = max(needed, 2 * len(self.motion_ids), 64)
        for name in self._ARRAYS:
            old = getattr(self, name)
            new = np.full((capacity,) + old.shape[1:], -1 if name == "motion_ids" else 0, dtype=old.dtype)
            new[: self.used] = old[: self.used]
            setattr(self, name, new)

    def nbytes(self) -> int:
        return (sum(getattr(self, name).nbytes for name in self._ARRAYS) + self.groups.nbytes
                + self.directions.nbytes)

    def __len__(self) -> int:
        return len(self.slot_of)

    # -- maintenance --------------------------------------------------------------------
    def rebuild(self, motion_ids: np.ndarray, vectors: np.ndarray, offsets: np.ndarray,
                row_starts: np.ndarray | None = None) -> None:
        """Summaries of all motions (codebook i = ``vectors[offsets[i]:offsets[i+1]]``, at
        rows ``row_starts[i]...`` of the caller's table; default ``offsets``), extent
        directions fitted to ``vectors``, and groups."""
        self.directions = extent_directions(vectors if len(vectors) else np.zeros((1, self.dim)))
        self.fitted = len(motion_ids)
        self._allocate(len(motion_ids))
        self.extend(motion_ids, vectors, offsets, row_starts, regroup=False)
        if self.group_size is not None:
            self.regroup()

    def extend(self, motion_ids: np.ndarray, vectors: np.ndarray, offsets: np.ndarray,
               row_starts: np.ndarray | None = None, regroup: bool = True) -> None:
        """Add summaries of new motions (they join the tail; a long tail is regrouped). Made a
        chunk of motions at a time, so temporaries stay small whatever the collection."""
        n = len(motion_ids)
        if n == 0:
            return
        motion_ids = np.asarray(motion_ids, dtype=np.int64)
        offsets = np.asarray(offsets, dtype=np.int64)
        row_starts = offsets[:-1] if row_starts is None else np.asarray(row_starts, dtype=np.int64)
        self._grow(n)
        for first in range(0, n, _CHUNK_MOTIONS):
            last = min(first + _CHUNK_MOTIONS, n)
            self._fill(motion_ids[first:last], vectors[offsets[first]: offsets[last]],
                       offsets[first: last + 1] - offsets[first], row_starts[first:last])
        self._last_stage0 = None
        if (regroup and self.group_size is not None
                and self.used - self.grouped > max(4 * self.group_size, self.grouped // 8)):
            self.regroup()

    def _fill(self, motion_ids: np.ndarray, vectors: np.ndarray, offsets: np.ndarray, row_starts: np.ndarray) -> None:
        n = len(motion_ids)
        rows = slice(self.used, self.used + n)
        centroids, radii, probes, probe_radii, weights = summarize(vectors, offsets, self.probes)
        self.motion_ids[rows] = motion_ids
        self.alive[rows] = True
        self.row_start[rows] = row_starts
        self.row_count[rows] = np.diff(offsets)
        self.centroids[rows] = centroids
        self.centroid_sq[rows] = _norms(centroids)
        self.radii[rows] = radii
        values, allowance = extents(vectors, offsets, self.directions)
        self.extents[rows] = values
        self.screen[rows] = values[:, self.screen_columns]
        self.extent_slack = max(self.extent_slack, allowance)
        self.probe_numbers[rows] = probes
        self.probe_sq[rows] = _norms(vectors[offsets[:-1, None] + probes].reshape(-1, self.dim)).reshape(n, -1)
        self.probe_radii[rows] = probe_radii
        self.probe_weights[rows] = weights
        for offset, motion_id in enumerate(motion_ids.tolist()):
            self.slot_of[motion_id] = self.used + offset
        self.used += n

    def add_motion(self, motion_id: int, codewords: np.ndarray, row_start: int) -> None:
        """Add the summary of one new motion whose codewords lie at ``row_start...`` of the
        caller's table."""
        self.extend(np.array([motion_id]), codewords, np.array([0, len(codewords)]), row_starts=np.array([row_start]))

    def discard(self, motion_id: int) -> None:
        self.alive[self.slot_of.pop(int(motion_id))] = False
        self._last_stage0 = None
        dead = self.used - len(self.slot_of)
        if self.group_size is not None and dead > max(4 * self.group_size, self.used // 4):
            self.regroup()

    def regroup(self) -> None:
        """Partition the live motions into groups again, moving their slots into group order
        (dead slots are dropped, the tail is emptied). Without a group size, slots never move
        (a caller keeping its own structure over them, a tree, rebuilds instead)."""
        live = np.flatnonzero(self.alive[: self.used])
        if self.group_size is None or len(live) < 2 * self.group_size:
            order, starts = np.arange(len(live)), np.empty(0, dtype=np.int64)
        else:
            order, starts = kd_groups(self.extents[live], self.group_size)
        slots = live[order]
        for name in self._ARRAYS:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[slots]))
        self.used = len(slots)
        self.slot_of = dict(zip(self.motion_ids.tolist(), range(self.used)))
        self._last_stage0 = None
        self._no_groups()
        if len(starts):
            self.grouped = self.used
            self.groups = GroupBoxes(self.extents[: self.used], starts)

    # -- the extents bound (Hausdorff only) ---------------------------------------------
    def query_extents(self, q32: np.ndarray) -> tuple[np.ndarray, float]:
        """``(extents of Q as float32, allowance)``: a bound computed from them (in float32,
        see :meth:`_extent_bounds`) is to be lowered by the allowance, which covers the
        rounding of both sides."""
        projected = q32.astype(np.float64) @ self.directions.T
        values = np.r_[projected.max(axis=0), -projected.min(axis=0)]
        return values.astype(np.float32), self.extent_slack + 2.0 * extent_allowance(values)

    @staticmethod
    def _lowered(gaps: np.ndarray, slack: float) -> np.ndarray:
        """Float32 coordinate gaps made valid bounds: their subtraction's rounding (relative
        2^-24) and the allowance taken off, never below 0."""
        return np.maximum(gaps.astype(np.float64) * (1.0 - 4.0 * _UNIT32) - slack, 0.0)

    @staticmethod
    def _gaps_of(table: np.ndarray, slots: np.ndarray, point: np.ndarray) -> np.ndarray:
        """Float32 ``|table[slots] - point|``, computed in place on the gathered rows."""
        gaps = np.take(table, slots, axis=0)
        np.subtract(gaps, point, out=gaps)
        return np.abs(gaps, out=gaps)

    def _extent_gaps(self, slots: np.ndarray, q_ext: np.ndarray) -> np.ndarray:
        """Float32 ``|extents - q_ext|`` of ``slots``, shape (len(slots), 2E)."""
        return self._gaps_of(self.extents, slots, q_ext)

    def _extent_bounds(self, slots: np.ndarray, q_ext: np.ndarray, slack: float) -> np.ndarray:
        return self._lowered(fold(self._extent_gaps(slots, q_ext), np.maximum, 1), slack)

    def extent_reach(self, radius: float, slack: float) -> float:
        """A float32 coordinate gap above this makes an extents bound above ``radius``."""
        return (radius + slack) * (1.0 + 8.0 * _UNIT32)

    def _within_extents(self, q_ext: np.ndarray, slack: float, radius: float, slots: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """``(slots, bounds)`` of live motions (among ``slots``, default: those the groups and
        the tail propose) whose extents bound is at most ``radius``."""
        if not np.isfinite(radius):
            slots = np.flatnonzero(self.alive[: self.used]) if slots is None else slots[self.alive[slots]]
            return slots, np.zeros(len(slots))
        if slots is None:
            kept = self.groups.within(q_ext, self.extent_reach(radius, slack)) if len(self.groups) else []
            slots = np.r_[ranges(self.groups.start[kept], self.groups.count[kept]), self.grouped: self.used]
        # the slots with a gap above the reach have a bound above the radius: drop them by the
        # screening columns, then (the live ones left) by a comparison of every gap, and reduce
        # the few left to their bounds
        reach = self.extent_reach(radius, slack)
        slots = self._screened(slots, q_ext, reach)
        slots = slots[self.alive[slots]]
        gaps = self._extent_gaps(slots, q_ext)
        near = rows_within(gaps, reach)
        slots = slots[near]
        bound = self._lowered(fold(gaps[near], np.maximum, 1), slack)
        inside = bound <= radius
        return slots[inside], bound[inside]

    def _screened(self, slots: np.ndarray, q_ext: np.ndarray, reach: float) -> np.ndarray:
        """The ``slots`` whose extents gaps (float32 ``|extents - q_ext|``, as
        :meth:`_extent_gaps` computes them) are at most ``reach`` on the screening columns
        (:data:`SCREEN_AXES`), read from their compact copy: most slots of a group near the
        query are far along one of the first principal axes, and their screening columns are
        a fifth of the bytes of their whole rows, so reading them first saves most of the
        memory traffic of a large collection."""
        if len(self.screen_columns) == 0:
            return slots
        return slots[rows_within(self._gaps_of(self.screen, slots, q_ext[self.screen_columns]), reach)]

    def _nearest_extents(self, q_ext: np.ndarray, slack: float, count: int, slots: np.ndarray | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
        """About the ``count`` live motions with the smallest extents bounds (among ``slots``,
        default: from the groups nearest the query, and the tail)."""
        if slots is None:
            slots = np.arange(self.grouped, self.used)
            if len(self.groups):
                nearest = self.groups.nearest(q_ext, max(8, -(-2 * count // (self.group_size or 1))))
                slots = np.r_[ranges(self.groups.start[nearest], self.groups.count[nearest]), slots]
        slots = slots[self.alive[slots]]
        bound = self._extent_bounds(slots, q_ext, slack)
        if len(slots) > count:
            best = np.argpartition(bound, count - 1)[:count]
            slots, bound = slots[best], bound[best]
        return slots, bound

    # -- the centroid and probe bounds --------------------------------------------------
    def _first_stage(self, q32: np.ndarray, aggregate: Aggregate) -> np.ndarray:
        """Stage 0 of the mean aggregate for every slot: motion centroids against the query's
        own summary (a few points instead of all of Q). Dead slots get inf. The last query's
        result is kept, since a top-k search asks for seeds and then candidates of the same
        query."""
        key = (q32.tobytes(), q32.shape, aggregate, self.used, len(self.slot_of))
        if self._last_stage0 is not None and self._last_stage0[0] == key:
            return self._last_stage0[1]
        bound = self._stage0_bounds(q32, aggregate)
        self._last_stage0 = (key, bound)
        return bound

    def _stage0_bounds(self, q32: np.ndarray, aggregate: Aggregate) -> np.ndarray:
        centroid, radius, probes, probe_radii, weights = summarize(q32, np.array([0, len(q32)]), self.probes)
        points = np.vstack([centroid, q32[probes[0]]])
        used = slice(0, self.used)
        radii = self.radii[used]
        to_points = lower_distances32(self.centroids[used], points, self.centroid_sq[used], _norms(points))
        centre_gap = to_points[:, 0] - np.minimum(radii, radius[0])
        if aggregate == "max":
            forward = (to_points[:, 1:] - radii[:, None]).max(axis=1)
        else:
            forward = (np.maximum(to_points[:, 1:] - radii[:, None] - probe_radii[0], 0.0) * weights[0]).sum(axis=1)
        bound = deflate(np.maximum(centre_gap, forward))
        bound[~self.alive[used]] = np.inf
        return bound

    def _centroid_stage(self, slots: np.ndarray, q32: np.ndarray, q_sq: np.ndarray, bound: np.ndarray,
                        radius: float, aggregate: Aggregate) -> tuple[np.ndarray, np.ndarray]:
        """Every query codeword against each motion's centroid ball; keep bounds <= radius."""
        radii = self.radii[slots]
        to_centroid = lower_distances32(self.centroids[slots], q32, self.centroid_sq[slots], q_sq)  # (S, n)
        gap = np.maximum(to_centroid - radii[:, None], 0.0)
        forward = gap.max(axis=1) if aggregate == "max" else gap.mean(axis=1)
        bound = np.maximum(bound, np.maximum(forward, np.maximum(to_centroid.min(axis=1) - radii, 0.0)))
        keep = deflate(bound) <= radius
        return slots[keep], bound[keep]

    def probe_rows(self, slots: np.ndarray) -> np.ndarray:
        """Rows of the caller's table holding the probes of ``slots``, shape (len(slots), P)."""
        return self.row_start[slots, None] + self.probe_numbers[slots]

    def _probe_distances(self, rows: np.ndarray, flat: np.ndarray, q32: np.ndarray, q_sq: np.ndarray,
                         vectors: np.ndarray) -> np.ndarray:
        """Float32 lower bounds of the distances from the probes at table ``rows`` (entries
        ``flat`` of ``probe_sq``) to every query codeword, shape (rows, n)."""
        p_sq = self.probe_sq.reshape(-1)[flat]
        error = (product_error(self.dim) + 16 * _UNIT32) * (p_sq + q_sq.max())
        return lower_distances32_fast(np.take(vectors, rows, axis=0), q32, p_sq - error, q_sq)

    QUICK_PROBES = (1, 2)
    """Probes whose distance to the query is checked first, alone (the two farthest-apart)."""

    def _quick_probes(self) -> bool:
        return self.probes > max(self.QUICK_PROBES)

    def _quick_bounds(self, slots: np.ndarray, q32: np.ndarray, q_sq: np.ndarray, bound: np.ndarray,
                      vectors: np.ndarray) -> np.ndarray:
        """``bound`` raised by the quick probes' distances to the query (max aggregate)."""
        p, quick = self.probes, np.array(self.QUICK_PROBES)
        which = (slots[:, None] * p + quick).ravel()
        rows = (self.row_start[slots, None] + self.probe_numbers[slots][:, quick]).ravel()
        backward = fold(self._probe_distances(rows, which, q32, q_sq, vectors), np.minimum, 1)
        backward = fold(backward.reshape(len(slots), len(quick)), np.maximum, 1).astype(np.float64)
        return deflate(np.maximum(bound, backward))

    def _probe_stage(self, slots: np.ndarray, q32: np.ndarray, q_sq: np.ndarray, bound: np.ndarray,
                     radius: float, aggregate: Aggregate, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every query codeword against each motion's probes; keep bounds <= radius. With the
        max aggregate and many motions, two probes' distances to the query (``d(p_j, Q)``, a
        quarter of the work) are checked first."""
        if len(slots) == 0:
            return slots, bound
        p = self.probes
        if aggregate == "max" and np.isfinite(radius) and self._quick_probes() and len(slots) > 64:
            bound = self._quick_bounds(slots, q32, q_sq, bound, vectors)
            inside = bound <= radius
            slots, bound = slots[inside], bound[inside]
            if len(slots) == 0:
                return slots, bound
        which = (slots[:, None] * p + np.arange(p)).ravel()  # flat (slot, probe) positions
        to_probe = self._probe_distances(self.probe_rows(slots).ravel(), which, q32, q_sq, vectors)
        to_probe = to_probe.reshape(len(slots), p, len(q32))
        radii32 = (self.probe_radii[slots] * (1.0 + 2 * _UNIT32)).astype(np.float32)  # rounded up
        gap = to_probe - radii32[:, :, None]                  # d(q, M) >= min_j of these (the cells cover M)
        np.maximum(gap, 0.0, out=gap)
        cell_gap = fold(gap, np.minimum, 1) * np.float32(1.0 - 2 * _UNIT32)
        probe_to_query = fold(to_probe, np.minimum, 2)        # d(p_j, Q) >= (p_j is a member of M)
        if aggregate == "max":
            forward = fold(cell_gap, np.maximum, 1).astype(np.float64)
            backward = fold(probe_to_query, np.maximum, 1).astype(np.float64)
        else:
            forward = cell_gap.astype(np.float64).mean(axis=1)
            backward = (np.maximum(probe_to_query.astype(np.float64) - self.probe_radii[slots], 0.0)
                        * self.probe_weights[slots]).sum(axis=1)
        bound = deflate(np.maximum(bound, np.maximum(forward, backward)))
        inside = bound <= radius
        return slots[inside], bound[inside]

    # -- queries ------------------------------------------------------------------------
    # ``vectors`` is the caller's codeword table (float32 rows, as ``row_start`` counts them).
    def bounded_slots(self, query: np.ndarray, radius: float, aggregate: Aggregate, vectors: np.ndarray,
                      slots: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(slots, bounds)`` of every live motion whose bound is at most ``radius``; with
        ``slots`` (max aggregate), only among those (a superset found by another structure)."""
        if len(self.slot_of) == 0:
            return _no_slots()
        q32, q_sq = _query_rows(query)
        if aggregate == "max":
            slots, bound = self._within_extents(*self.query_extents(q32), radius, slots)
        else:
            first = self._first_stage(q32, aggregate)
            slots = np.flatnonzero(first <= radius)
            slots, bound = self._centroid_stage(slots, q32, q_sq, first[slots], radius, aggregate)
        return self._probe_stage(slots, q32, q_sq, bound, radius, aggregate, vectors)

    def nearest_slots(self, query: np.ndarray, count: int, aggregate: Aggregate, vectors: np.ndarray,
                      pool: int | None = None, slots: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(slots, bounds)`` of ``count`` motions with the smallest bounds among the ``pool``
        with the smallest first-stage bounds (extents for the max aggregate, the query's
        summary against centroids for the mean), smallest first: seeds that give an exact
        top-k search its first threshold. With ``slots`` (max aggregate), only among those."""
        if len(self.slot_of) == 0:
            return _no_slots()
        q32, q_sq = _query_rows(query)
        pool = max(8 * count, 64) if pool is None else pool
        if aggregate == "max":
            slots, bound = self._nearest_extents(*self.query_extents(q32), pool, slots)
        else:
            first = self._first_stage(q32, aggregate)
            take = min(pool, len(self.slot_of))
            slots = np.argpartition(first, take - 1)[:take] if take < len(first) else np.arange(len(first))
            slots = slots[np.isfinite(first[slots])]
            slots, bound = self._centroid_stage(slots, q32, q_sq, first[slots], np.inf, aggregate)
        if aggregate == "max" and self._quick_probes() and len(slots) > 4 * count:
            # rank by the quick probes first and keep the best quarter: the quick stage reads 2
            # of the 8 probes, so all probes of a quarter of the pool cost as much again
            bound = self._quick_bounds(slots, q32, q_sq, bound, vectors)
            best = np.argpartition(bound, len(slots) // 4 - 1)[: len(slots) // 4]
            slots, bound = slots[best], bound[best]
        slots, bound = self._probe_stage(slots, q32, q_sq, bound, np.inf, aggregate, vectors)
        order = np.lexsort((self.motion_ids[slots], bound))[:count]
        return slots[order], bound[order]

    # -- motion search for a back-end -----------------------------------------------------
    SEED_MEASURED = 8
    """Seeds: this many times the motions asked for are measured by a matrix product..."""
    SEED_POOL = 64
    """...the best by probe bounds among this many times as many, the best by extents (ranked
    by the quick probes first, see :meth:`nearest_slots`). The seeds set the first threshold,
    and the candidate scan's cost grows steeply with its excess over the true k-th distance.
    Fewer seeds leave the threshold looser and the scan longer; more cost more than the
    tighter scan saves (as ``bench segments`` shows on a million windows)."""

    def measure(self, query: np.ndarray, slots: np.ndarray, radius: float, aggregate: Aggregate,
                vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(motion_ids, bounds)`` of ``slots`` within ``radius``, measured by one float32
        matrix product per batch (bounds within about 1e-5 of the squared norms of the true
        distances)."""
        kept, bounds = measured_bounds(query, radius, aggregate, self.row_start[slots], self.row_count[slots],
                                       vectors, precision="float32")
        return self.motion_ids[slots[kept]], bounds

    DIRECT_MOTIONS = 512
    """Up to this many live motions, every one is measured by one matrix product instead of
    going through the staged bounds, whose fixed cost per stage dominates small collections."""

    def small(self) -> bool:
        """Whether the collection is measured whole (see :attr:`DIRECT_MOTIONS`): a back-end
        with its own tree then passes no slots, since the tree costs more than it saves."""
        return len(self.slot_of) <= self.DIRECT_MOTIONS

    def _direct(self, slots: np.ndarray | None) -> np.ndarray | None:
        """All live slots when the collection is small enough to measure whole, else None."""
        if slots is not None or len(self.slot_of) > self.DIRECT_MOTIONS:
            return None
        return np.flatnonzero(self.alive[: self.used])

    def seed_motions(self, query: np.ndarray, count: int, vectors: np.ndarray, slots: np.ndarray | None = None
                     ) -> np.ndarray:
        """Up to ``count`` motion ids likely nearest to ``query`` by Hausdorff distance, nearest
        first: the best by summary bounds (among ``slots`` when given), measured. None in a
        small collection: its candidates are measured whole, so their bounds are the distances
        up to rounding and the search needs no first threshold."""
        if self._direct(slots) is not None:
            return np.empty(0, dtype=np.int64)
        best, _ = self.nearest_slots(query, self.SEED_MEASURED * count, "max", vectors,
                                     pool=self.SEED_POOL * count, slots=slots)
        motions, bounds = self.measure(query, best, np.inf, "max", vectors)
        return motions[np.lexsort((motions, bounds))][:count]

    def candidate_motions(self, query: np.ndarray, radius: float, aggregate: Aggregate, vectors: np.ndarray,
                          slots: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(motion_ids, lower_bounds)`` of every motion that may be within ``radius``: summary
        bounds, then (finite radius) the survivors measured, so the bounds are
        their distances up to rounding and the exact refinement measures little more than
        the answers."""
        live = self._direct(slots)
        if live is not None:
            return self.measure(query, live, radius, aggregate, vectors)
        found, bounds = self.bounded_slots(query, radius, aggregate, vectors, slots=slots)
        if not np.isfinite(radius):
            return self.motion_ids[found], bounds
        return self.measure(query, found, radius, aggregate, vectors)
