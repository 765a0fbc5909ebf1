"""``radius = "auto"``: a radius calibrated on the distances between stored motions.

The radius under which a share ``quantile`` of the pairs of stored motions fall, by the
configured distance, means the same on every feature, skeleton and distance. It is measured
over all pairs, or :data:`CALIBRATION_PAIRS` seeded random ones in a larger database, and
remembered until the database changes.
"""

from __future__ import annotations

import json
from typing import Callable, Protocol, Sequence

import numpy as np

from engine.codebook.distances import CodebookDistance
from engine.settings import Settings
from engine.errors import InvalidMotionError, MotionError
from engine.database.index_cache import IndexCache
from engine.store import MotionStore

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


RADIUS_KEY = "calibrated_radius"
"""The ``meta`` key of the calibrated radii of one database state (generation and codebook
digest), by distance and quantile; a change of the database makes them stale."""


class FusedPairs(Protocol):
    """What a calibration needs of the cascade (:class:`engine.database.cascade.Cascade`):
    whether queries go through it, the state its values belong to, and the final distance of
    its sampled pairs."""

    def in_use(self) -> bool: ...

    def key(self) -> tuple: ...

    def pair_values(self) -> np.ndarray: ...


class Calibration:
    """The calibrated radius of one database session: measured once per database state and
    distance, and kept in the store's ``meta`` (a cascade's is the quantile of its final
    distance over its sampled pairs, :meth:`Cascade.pair_values <engine.database.cascade.Cascade.pair_values>`)."""

    def __init__(self, store: MotionStore, cache: IndexCache, cascade: FusedPairs, settings: Callable[[], Settings],
                 distance: Callable[[], CodebookDistance]) -> None:
        self.store = store
        self.cache = cache
        self.cascade = cascade
        self._settings = settings
        self._distance = distance
        self._cached: tuple[tuple, np.ndarray] | None = None

    def radius(self, quantile: float | None = None) -> float:
        """The distance under which a share ``quantile`` (default: the configured
        ``radius_quantile``) of the pairs of stored motions fall."""
        settings, distance, cache = self._settings(), self._distance(), self.cache
        quantile = check_quantile(settings.radius_quantile if quantile is None else quantile)
        cache.check_fresh()

        def measure() -> np.ndarray:
            return pair_distances(list(cache.rows()), cache.codewords, distance, self.store.path,
                                  searchable=cache.index is not None)

        if self.cascade.in_use():
            return self._quantile(quantile, ("cascade",) + self.cascade.key(), self.cascade.pair_values)
        state = {"generation": cache.generation, "digest": cache.content}
        name = f"{distance.name}:{float(quantile)!r}"
        saved = self._saved(state)
        if name in saved:  # measured once per database state, kept in the file
            return float(saved[name])
        radius = self._quantile(quantile, (cache.generation, distance.name), measure)
        if not self.store.read_only:  # a read-only database keeps it in memory only
            try:
                self.store.set_meta(RADIUS_KEY, json.dumps({**state, "radii": {**saved, name: radius}}))
            except MotionError:  # busy: the next command measures it again
                pass
        return radius

    def _saved(self, state: dict) -> dict:
        """The calibrated radii stored for this database state (``distance:quantile`` -> radius)."""
        try:
            saved = json.loads(self.store.meta(RADIUS_KEY) or "{}")
        except ValueError:
            return {}
        if not isinstance(saved, dict) or any(saved.get(k) != v for k, v in state.items()):
            return {}
        radii = saved.get("radii")
        return {k: v for k, v in radii.items() if isinstance(v, (int, float))} if isinstance(radii, dict) else {}

    def _quantile(self, quantile: float, key: tuple, measure: Callable[[], np.ndarray]) -> float:
        """The ``quantile`` of the pair distances of the state ``key`` (``measure`` gives them)."""
        if self._cached is None or self._cached[0] != key:
            self._cached = (key, measure())
        return float(np.quantile(self._cached[1], quantile, method="inverted_cdf"))
