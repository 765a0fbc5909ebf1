"""Distances between codebooks (sets of codewords).

* :func:`directed_hausdorff` h(A, B) = max over a in A of min over b in B of |a - b|;
* :func:`hausdorff` H(A, B) = max(h(A, B), h(B, A)), the default: a metric on finite sets;
* :func:`modified_hausdorff` (Dubuisson and Jain) = max of the two directed *mean*
  distances, less ruled by one outlying codeword.

Each is a :class:`CodebookDistance` in :data:`DISTANCES`, which also names the aggregate
("max" or "mean") the search back-ends use to bound it from below. All are computed in
float64 by direct differences, so the same pair of codebooks always gives the same number
on every path (search, brute force, tests).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from engine.errors import ConfigError, InvalidMotionError


def pairwise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances between all rows of ``a`` and ``b`` (float64)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or not len(a) or not len(b):
        raise InvalidMotionError(f"codebooks must be non-empty arrays of equal width, got {a.shape} and {b.shape}")
    diff = a[:, None, :] - b[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))


def directed_hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """h(A, B): how far the worst-placed codeword of A is from B."""
    return float(pairwise(a, b).min(axis=1).max())


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Hausdorff distance H(A, B) = max(h(A, B), h(B, A))."""
    d = pairwise(a, b)
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def modified_hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Modified Hausdorff distance: max of the mean distance of A to B and of B to A."""
    d = pairwise(a, b)
    return float(max(d.min(axis=1).mean(), d.min(axis=0).mean()))


@dataclass(frozen=True)
class CodebookDistance:
    """A named codebook distance and the aggregate its lower bounds are built on."""

    name: str
    compute: Callable[[np.ndarray, np.ndarray], float]
    aggregate: str

    def __call__(self, a: np.ndarray, b: np.ndarray) -> float:
        return self.compute(a, b)

    def many(self, query: np.ndarray, codebooks: list[np.ndarray]) -> np.ndarray:
        """The distance from ``query`` to each of ``codebooks``: for the max aggregate in one
        vectorized pass (minima and maxima are exact, so each value is bit for bit the single
        pair's); for the mean aggregate pair by pair, since a sum's rounding would otherwise
        depend on which codebooks share the pass."""
        if not codebooks:
            return np.empty(0)
        if self.aggregate != "max":
            return np.array([self.compute(query, book) for book in codebooks])
        starts = np.r_[0, np.cumsum([len(c) for c in codebooks])[:-1]]
        d = pairwise(query, np.concatenate(codebooks))           # (|Q|, all codewords)
        to_each = np.minimum.reduceat(d, starts, axis=1)         # d(q, M) per query codeword and motion
        from_each = d.min(axis=0)                                # d(m, Q) per stored codeword
        return np.maximum(to_each.max(axis=0), np.maximum.reduceat(from_each, starts))


DISTANCES: dict[str, CodebookDistance] = {
    "hausdorff": CodebookDistance("hausdorff", hausdorff, "max"),
    "modified_hausdorff": CodebookDistance("modified_hausdorff", modified_hausdorff, "mean"),
}


def get_distance(name: str) -> CodebookDistance:
    try:
        return DISTANCES[name]
    except KeyError:
        raise ConfigError(f"unknown distance {name!r}; valid: {', '.join(sorted(DISTANCES))}") from None
