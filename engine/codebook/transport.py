"""Distribution-level codebook distances: the occupancy-weighted earth mover's distance (EMD).

A codebook is a set of codewords; its *occupancy* (how many keyframes each codeword stands
for, the bincount of the stored index sequence) makes it a distribution. The EMD between two
such distributions, with Euclidean ground distance between codewords, is the least total
"mass times distance" that turns one into the other. Unlike Hausdorff, it weighs a codeword by
how much of the motion it covers, so one stray keyframe does not rule the distance.

Exact search (:func:`emd_search`). With a Euclidean ground distance, EMD(a, b) >= ||c_a - c_b||,
the distance between the weighted centroids, so an index of the centroids bounds it; the
search itself is the index layer's (:mod:`indexes.transport_search`), with EMD handed in.

Solver: POT's compiled network simplex (``ot.emd2``; its C entry point directly, which skips
the Python-side argument checks at every pair), or ``scipy.optimize.linprog`` when POT is
missing.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from engine.codebook.distances import get_distance, pairwise
from indexes.base import CodewordIndex
from indexes.transport_search import TransportSearch

try:  # POT's C solver without the Python-side checks of ot.emd2 (same result)
    from ot.lp.emd_wrap import emd_c as _emd_c
except Exception:  # pragma: no cover - depends on the POT version
    _emd_c = None
try:
    import ot as _ot
except Exception:  # pragma: no cover - POT missing
    _ot = None


def emd(a_codewords: np.ndarray, a_weights: np.ndarray, b_codewords: np.ndarray, b_weights: np.ndarray,
        *, solver: str = "auto") -> float:
    """Occupancy-weighted EMD between two codebooks, Euclidean ground distance, in float64.
    ``solver``: ``"auto"`` (POT if installed, else linprog), ``"pot"`` or ``"linprog"``."""
    cost = pairwise(a_codewords, b_codewords)
    a = np.ascontiguousarray(a_weights, dtype=np.float64) / float(np.sum(a_weights))
    b = np.ascontiguousarray(b_weights, dtype=np.float64) / float(np.sum(b_weights))
    if solver in ("auto", "pot") and _ot is not None:
        if _emd_c is not None:
            return float(_emd_c(a, b, np.ascontiguousarray(cost), 100000, 1)[1])
        return float(_ot.emd2(a, b, cost))
    if solver == "pot":
        raise RuntimeError("POT is not installed (pip install pot)")
    return _emd_linprog(a, b, cost)


def _emd_linprog(a: np.ndarray, b: np.ndarray, cost: np.ndarray) -> float:
    from scipy.optimize import linprog

    n, m = cost.shape
    rows = np.zeros((n + m, n * m))
    for i in range(n):
        rows[i, i * m:(i + 1) * m] = 1.0
    for j in range(m):
        rows[n + j, j::m] = 1.0
    result = linprog(cost.ravel(), A_eq=rows[:-1], b_eq=np.concatenate([a, b])[:-1], bounds=(0, None), method="highs")
    return float(result.fun)


def emd_search(books: dict[int, tuple[np.ndarray, np.ndarray]],
               make_index: Callable[[int], CodewordIndex]) -> TransportSearch:
    """The exact EMD and ``centroid`` search over ``books`` (motion id -> stored codewords and
    occupancy weights), through a centroid index that ``make_index(dim)`` makes: the index
    layer's :class:`~indexes.transport_search.TransportSearch` with :func:`emd` and Hausdorff
    (the distance of the rows, for the one-row centroid codebooks) handed in."""
    return TransportSearch(books, make_index, emd, get_distance("hausdorff"))
