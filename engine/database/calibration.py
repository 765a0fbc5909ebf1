"""``radius = "auto"``: a radius calibrated on the distances between stored motions.

The radius under which a share ``quantile`` of the pairs of stored motions fall, by the
configured distance, means the same on every feature, skeleton and distance. It is measured
over all pairs, or :data:`CALIBRATION_PAIRS` seeded random ones in a larger database, and
remembered until the database changes.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from engine.codebook.distances import CodebookDistance
from engine.errors import InvalidMotionError

CALIBRATION_PAIRS = 20_000
"""Pairs of stored motions measured to calibrate ``radius = "auto"`` in a large database."""


def check_quantile(quantile: object) -> float:
    if isinstance(quantile, bool) or not isinstance(quantile, (int, float)) or not 0 < quantile < 1:
        raise InvalidMotionError(f"quantile must be a number between 0 and 1 (exclusive), got {quantile!r}")
    return quantile


def sample_pairs(n: int, count: int, seed: int, *, what: str = "a calibrated radius",
                 where: str = "the database") -> tuple[np.ndarray, np.ndarray]:
    """Positions ``(firsts, seconds)`` of pairs of ``n`` motions: all pairs when there are at
    most ``count``, else ``count`` pairs drawn with ``seed`` (never a motion with itself)."""
    if n < 2:
        raise InvalidMotionError(f"{what} needs at least 2 stored motions; {where} has {n}")
    if n * (n - 1) // 2 <= count:
        return np.triu_indices(n, 1)
    rng = np.random.default_rng(seed)
    firsts = rng.integers(n, size=count)
    seconds = rng.integers(n - 1, size=count)
    seconds += seconds >= firsts
    return firsts, seconds


def pair_distances(ids: Sequence[int], codewords: Callable[[int], np.ndarray], distance: CodebookDistance,
                   where: str, *, searchable: bool = True) -> np.ndarray:
    """The distances of all pairs of the motions ``ids`` (or of :data:`CALIBRATION_PAIRS`
    seeded random pairs), each motion's codebook given by ``codewords``; ``searchable`` false
    (no index to read codebooks from) counts as too few motions."""
    ids = sorted(ids)
    if not searchable and len(ids) >= 2:
        raise InvalidMotionError(f"a calibrated radius needs at least 2 stored motions; {where} has {len(ids)}")
    firsts, seconds = sample_pairs(len(ids), CALIBRATION_PAIRS, 0, where=where)
    values = []
    for first in np.unique(firsts):
        others = seconds[firsts == first]
        values.append(distance.many(codewords(ids[first]), [codewords(ids[j]) for j in others]))
    return np.concatenate(values)


class Calibration:
    """The pair distances of one database state, measured once per (state, distance)."""

    def __init__(self) -> None:
        self._cached: tuple[tuple, np.ndarray] | None = None

    def radius(self, quantile: float, key: tuple, measure: Callable[[], np.ndarray]) -> float:
        """The ``quantile`` of the pair distances of the state ``key`` (``measure`` gives them)."""
        if self._cached is None or self._cached[0] != key:
            self._cached = (key, measure())
        return float(np.quantile(self._cached[1], quantile, method="inverted_cdf"))
