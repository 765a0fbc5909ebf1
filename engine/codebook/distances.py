"""Distances between codebooks (sets of codewords).

* :func:`directed_hausdorff` h(A, B) = max over a in A of min over b in B of |a - b|;
* :func:`hausdorff` H(A, B) = max(h(A, B), h(B, A)), the default: a metric on finite sets;
* :func:`modified_hausdorff` (Dubuisson and Jain) = max of the two directed *mean*
  distances, less ruled by one outlying codeword;
* :func:`weighted_modified_hausdorff`: the same with each codeword weighted by its share of
  the motion's keyframes (the occupancy of its cell), so a codeword that stands for one
  keyframe counts less than one that stands for ten.

The first two are :class:`CodebookDistance` objects in :data:`DISTANCES`, which also name
the aggregate ("max" or "mean") the search back-ends use to bound them from below; the
weighted one has no index path yet (it needs the weights, which the indexes do not hold)
and is measured by ``bench accuracy``. All are computed in float64 by direct differences,
and every sum runs over one pair's own numbers in one fixed order, so the same pair of
codebooks gives the same number bit for bit on every path (search, brute force, tests).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.spatial.distance import cdist

from engine.errors import ConfigError, InvalidMotionError


def pairwise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances between all rows of ``a`` and ``b`` (float64, each entry from its
    own two rows only)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or not len(a) or not len(b):
        raise InvalidMotionError(f"codebooks must be non-empty arrays of equal width, got {a.shape} and {b.shape}")
    return cdist(a, b)


def directed_hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """h(A, B): how far the worst-placed codeword of A is from B."""
    return float(pairwise(a, b).min(axis=1).max())


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Hausdorff distance H(A, B) = max(h(A, B), h(B, A))."""
    return float(_batched(a, [b], "max")[0])


def modified_hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Modified Hausdorff distance: max of the mean distance of A to B and of B to A."""
    return float(_batched(a, [b], "mean")[0])


def weighted_modified_hausdorff(a: np.ndarray, b: np.ndarray, weights_a: np.ndarray, weights_b: np.ndarray) -> float:
    """max(sum_i wa_i d(a_i, B), sum_j wb_j d(b_j, A)) with weights that sum to 1 per
    codebook (e.g. :func:`occupancy`); equal weights give :func:`modified_hausdorff`."""
    d = pairwise(a, b)
    wa, wb = np.asarray(weights_a, dtype=np.float64), np.asarray(weights_b, dtype=np.float64)
    if wa.shape != (len(d),) or wb.shape != (d.shape[1],):
        raise InvalidMotionError(f"weights of shapes {wa.shape} and {wb.shape} do not fit codebooks of {d.shape}")
    return float(max(d.min(axis=1) @ wa, d.min(axis=0) @ wb))


def occupancy(assignment: np.ndarray, size: int) -> np.ndarray:
    """Share of the keyframes each codeword stands for, from a codebook's index sequence."""
    counts = np.bincount(np.asarray(assignment, dtype=np.int64), minlength=size).astype(np.float64)
    return counts / counts.sum()


def _batched(query: np.ndarray, codebooks: list[np.ndarray], aggregate: str) -> np.ndarray:
    """Symmetric Hausdorff ("max") or modified Hausdorff ("mean") from ``query`` to each of
    ``codebooks`` in one pass. Minima and maxima are exact; each mean is a sum over one
    pair's own minima, laid out contiguously and summed by ``reduceat``, so it does not
    depend on which other codebooks share the pass."""
    sizes = np.array([len(c) for c in codebooks])
    starts = np.r_[0, np.cumsum(sizes)[:-1]]
    d = pairwise(query, np.concatenate(codebooks))           # (|Q|, all codewords)
    to_each = np.minimum.reduceat(d, starts, axis=1)         # d(q, M) per query codeword and motion
    from_each = d.min(axis=0)                                # d(m, Q) per stored codeword
    if aggregate == "max":
        return np.maximum(to_each.max(axis=0), np.maximum.reduceat(from_each, starts))
    rows = len(query)
    forward = np.add.reduceat(np.ascontiguousarray(to_each.T).ravel(), np.arange(len(codebooks)) * rows) / rows
    backward = np.add.reduceat(from_each, starts) / sizes
    return np.maximum(forward, backward)


@dataclass(frozen=True)
class CodebookDistance:
    """A named codebook distance and the aggregate its lower bounds are built on."""

    name: str
    compute: Callable[[np.ndarray, np.ndarray], float]
    aggregate: str

    def __call__(self, a: np.ndarray, b: np.ndarray) -> float:
        return self.compute(a, b)

    def many(self, query: np.ndarray, codebooks: list[np.ndarray]) -> np.ndarray:
        """The distance from ``query`` to each of ``codebooks`` in one vectorized pass; each
        value is bit for bit the single pair's."""
        if not codebooks:
            return np.empty(0)
        return _batched(query, codebooks, self.aggregate)


DISTANCES: dict[str, CodebookDistance] = {
    "hausdorff": CodebookDistance("hausdorff", hausdorff, "max"),
    "modified_hausdorff": CodebookDistance("modified_hausdorff", modified_hausdorff, "mean"),
}


def get_distance(name: str) -> CodebookDistance:
    try:
        return DISTANCES[name]
    except KeyError:
        raise ConfigError(f"unknown distance {name!r}; valid: {', '.join(sorted(DISTANCES))}") from None
