"""The cascade: an exact indexed first stage, then a re-rank of its first K candidates by an
alignment and a label-free fusion of distances.

Stage 1 ("first") is the database's own exact search: the configured codebook distance
through the codeword index (Hausdorff, modified Hausdorff), or the occupancy-weighted EMD
through the centroid index (:mod:`engine.codebook.transport`). Stage 2 ("rerank") measures the first
``candidates`` hits again by the *final distance*: the sum of the chosen components, each
divided by its median over pairs of stored motions, so that no component's units rule the
sum and no label is needed to weigh them. Components:

``dtw``        DTW between the keyframe state-vector sequences (dtaidistance's C kernel,
               ``dtw_ndim.distance_fast``; optional Sakoe-Chiba window ``window_s``), which keeps
               the order a codebook throws away;
``mean_pose``  Euclidean distance of mean-and-std descriptors of the state vectors;
``first``      the first stage's distance;
``emd``        the occupancy-weighted EMD between the codebooks.

The medians are measured on a seeded sample of ``pairs`` pairs of stored motions (drawn as
:mod:`engine.database.calibration` draws its pairs) and cached until the database changes;
the fused values of the same pairs are what :class:`~engine.database.calibration.Calibration`
takes the calibrated radius from. The threshold query keeps its
meaning for the final distance: ``radius = "auto"`` is the quantile of the final distance over
the same sample, and a radius query is exact for the final distance: every component is >= 0,
so a motion within r has ``first <= r * median(first)`` (an exact index query) or, without
``first``, ``mean_pose <= r * median(mean_pose)`` (a vectorized scan of the descriptors);
the rest is measured exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from engine.codebook.distances import CodebookDistance, occupancy
from engine.codebook.transport import emd_search
from engine.settings.distances import TRANSPORT_DISTANCES
from engine.settings.cascade import STAGE_FIRST, STAGE_RERANK
from engine.settings import CascadeSpec, Settings
from engine.database import calibration
from engine.database.index_cache import IndexCache, index_errors
from engine.store import MotionStore
from indexes.search import as_stored

__all__ = ["Cascade", "CascadeSpec", "Ranked", "active", "index_distance_name", "mean_pose"]


def active(settings) -> bool:
    """Whether a query goes through this module (a re-rank stage, or an EMD first stage)."""
    return settings.cascade.candidates > 0 or settings.distance in TRANSPORT_DISTANCES


def index_distance_name(name: str) -> str:
    """The codebook distance the codeword index is searched with (EMD searches its own
    centroid index; the codeword index then serves the calibration-free paths)."""
    return "modified_hausdorff" if name in TRANSPORT_DISTANCES else name


def mean_pose(vectors: np.ndarray) -> np.ndarray:
    """Mean and standard deviation of the state vectors, column by column."""
    vectors = np.asarray(vectors, dtype=np.float64)
    return np.concatenate([vectors.mean(axis=0), vectors.std(axis=0)])


def dtw_distance(window: int | None):
    """DTW between two keyframe sequences (dtaidistance's C kernel, called directly: the Python
    wrapper's argument checks cost more than a windowed alignment of a few dozen keyframes)."""
    from dtaidistance import dtw_cc
    from dtaidistance.dtw import DTWSettings

    options = DTWSettings(window=window).c_kwargs()
    return lambda a, b: dtw_cc.distance_ndim(a, b, **options)


@dataclass
class Ranked:
    """One motion a cascade ranked: id, distance, and the stage whose distance it is."""

    motion_id: int
    distance: float
    stage: str = STAGE_FIRST


@dataclass
class _State:
    key: tuple
    ids: list[int]
    vectors: dict[int, np.ndarray]
    weights: dict[int, np.ndarray]
    descriptors: np.ndarray
    position: dict[int, int]
    emd: Any = None
    medians: dict[str, float] = field(default_factory=dict)
    pair_values: np.ndarray | None = None


class Cascade:
    """The cascade of one database session (``db.cascade``): its store, its codeword index
    (``cache``), the session's settings and codebook distance (``settings()`` and ``distance()``
    give the current ones)."""

    def __init__(self, store: MotionStore, cache: IndexCache, settings: Callable[[], Settings],
                 distance: Callable[[], CodebookDistance]) -> None:
        self.store = store
        self.cache = cache
        self._settings = settings
        self._distance = distance
        self._state: _State | None = None

    def in_use(self) -> bool:
        """Whether the session's queries go through the cascade (:func:`active`)."""
        return active(self._settings())

    # -- cached per database state --------------------------------------------------------
    def key(self) -> tuple:
        cache, settings = self.cache, self._settings()
        return (cache.generation, cache.content, settings.distance, settings.cascade)

    def state(self) -> _State:
        key = self.key()
        if self._state is not None and self._state.key == key:
            return self._state
        cache = self.cache
        vectors, weights = {}, {}
        for motion_id, vecs, sequence in self.store.sequences():
            if not cache.holds(motion_id):
                continue
            vectors[motion_id] = np.array(vecs, dtype=np.float64, order="C")  # writable: dtaidistance needs it
            weights[motion_id] = occupancy(sequence, len(cache.codewords(motion_id)))
        ids = sorted(vectors)
        descriptors = np.stack([mean_pose(vectors[m]) for m in ids]) if ids else np.zeros((0, 0))
        state = _State(key, ids, vectors, weights, descriptors, {m: k for k, m in enumerate(ids)})
        if self._needs_emd() and ids:
            books = {m: (cache.codewords(m), weights[m]) for m in ids}
            with index_errors():
                state.emd = emd_search(books, cache.new_index)
        self._state = state
        return state

    def _needs_emd(self) -> bool:
        s = self._settings()
        return s.distance in TRANSPORT_DISTANCES or "emd" in s.cascade.fusion

    def window(self) -> int | None:
        """The DTW window in keyframes (``window_s`` over the keyframe step), None for none."""
        settings = self._settings()
        spec = settings.cascade
        if not spec.window_s:
            return None
        step = float(settings.keyframes.step_s) or 1 / 6
        return max(1, int(round(spec.window_s / step)))

    # -- the first stage --------------------------------------------------------------------
    def first_stage(self, codewords, weights, k, exclude) -> list[Ranked]:
        """The exact top ``k`` of the first stage."""
        return self._first(codewords, weights, k, None, exclude)

    def first_within(self, codewords, weights, radius, exclude) -> list[Ranked]:
        """Every motion within ``radius`` of the first stage's distance."""
        return self._first(codewords, weights, None, radius, exclude)

    def _first(self, codewords, weights, k, radius, exclude) -> list[Ranked]:
        state = self.state()
        name = self._settings().distance
        if name not in TRANSPORT_DISTANCES:
            found = self.cache.search(codewords, k, radius, self._distance(), exclude)
        elif state.emd is None:
            found = []
        else:
            emd = state.emd
            if radius is None:
                search, reach = (emd.top_k if name == "emd" else emd.centroid_top_k), k
            else:
                search, reach = (emd.within if name == "emd" else emd.centroid_within), radius
            with index_errors():
                found = search(codewords, weights, reach, exclude)
        return [Ranked(m.motion_id, m.distance) for m in found]

    # -- the components of the final distance --------------------------------------------------
    def components(self, vectors, codewords, weights, ids: list[int],
                   first: dict[int, float] | None = None) -> dict[str, np.ndarray]:
        """Every fusion component from the query to each of ``ids``."""
        state = self.state()
        out = {}
        for name in self._settings().cascade.fusion:
            if name == "dtw":
                dtw = dtw_distance(self.window())
                query = np.array(vectors, dtype=np.float64, order="C")
                out[name] = np.array([dtw(query, state.vectors[m]) for m in ids])
            elif name == "mean_pose":
                rows = state.descriptors[[state.position[m] for m in ids]] if ids else np.zeros((0, 1))
                out[name] = np.sqrt(((rows - mean_pose(vectors)) ** 2).sum(axis=1))
            elif name == "emd":
                stored = np.asarray(as_stored(codewords), dtype=np.float64)
                out[name] = np.array([state.emd.distance(stored, weights, m) for m in ids])
            elif first is not None and all(m in first for m in ids):
                out[name] = np.array([first[m] for m in ids])
            else:
                out[name] = self._first_distances(codewords, weights, ids)
        return out

    def _first_distances(self, codewords, weights, ids) -> np.ndarray:
        state, name = self.state(), self._settings().distance
        if name in TRANSPORT_DISTANCES:
            stored = np.asarray(as_stored(codewords), dtype=np.float64)
            measure = state.emd.distance if name == "emd" else state.emd.centroid_distance
            return np.array([measure(stored, weights, m) for m in ids])
        cache = self.cache
        return self._distance().many(as_stored(codewords), [cache.codewords(m) for m in ids]) if ids else np.zeros(0)

    def fused(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        """The final distance: the sum of the components, each over its median."""
        medians = self.medians()
        return sum(values / medians[name] for name, values in parts.items())

    # -- medians, and the pair values the calibrated radius is taken from ------------------------
    def medians(self) -> dict[str, float]:
        state = self.state()
        if state.medians:
            return state.medians
        spec = self._settings().cascade
        firsts, seconds = calibration.sample_pairs(len(state.ids), spec.pairs, spec.seed,
                                                   what="the cascade's medians", where=self.store.path)
        parts: dict[str, list[float]] = {name: [] for name in spec.fusion}
        cache = self.cache
        for a in np.unique(firsts):
            motion = state.ids[a]
            others = [state.ids[b] for b in seconds[firsts == a]]
            values = self.components(state.vectors[motion], cache.codewords(motion), state.weights[motion], others)
            for name, v in values.items():
                parts[name].extend(v.tolist())
        arrays = {name: np.array(v) for name, v in parts.items()}
        state.medians = {name: (float(np.median(v)) if np.median(v) > 0 else 1.0) for name, v in arrays.items()}
        state.pair_values = self.fused(arrays)
        return state.medians

    def pair_values(self) -> np.ndarray:
        """The final distance of the sampled pairs (``radius = "auto"`` is their quantile)."""
        self.medians()
        return self.state().pair_values

    # -- queries --------------------------------------------------------------------------------
    def search(self, vectors, codewords, weights, *, k: int | None, radius: float | None,
               exclude: frozenset[int] = frozenset()) -> list[Ranked]:
        """Top ``k`` (re-ranking the first ``candidates``) or every motion within ``radius`` of
        the final distance."""
        spec = self._settings().cascade
        if self.cache.index is None:
            return []
        if spec.candidates == 0:  # an EMD first stage alone
            if radius is not None:
                return self.first_within(codewords, weights, radius, exclude)
            return self.first_stage(codewords, weights, k, exclude)
        if radius is not None:
            return self._within(vectors, codewords, weights, radius, exclude)
        first = self.first_stage(codewords, weights, max(k, spec.candidates), exclude)
        head = first[: spec.candidates]
        ids = [m.motion_id for m in head]
        parts = self.components(vectors, codewords, weights, ids, {m.motion_id: m.distance for m in head})
        final = self.fused(parts) if ids else np.zeros(0)
        ranked = sorted((Ranked(m, float(d), STAGE_RERANK) for m, d in zip(ids, final)),
                        key=lambda m: (m.distance, m.motion_id))
        return (ranked + first[spec.candidates:])[:k]

    def _within(self, vectors, codewords, weights, radius, exclude) -> list[Ranked]:
        state, medians = self.state(), self.medians()
        fusion = self._settings().cascade.fusion
        first = None
        if "first" in fusion:
            found = self.first_within(codewords, weights, radius * medians["first"] * (1 + 1e-12), exclude)
            ids = [m.motion_id for m in found]
            first = {m.motion_id: m.distance for m in found}
        elif "mean_pose" in fusion:
            d = np.sqrt(((state.descriptors - mean_pose(vectors)) ** 2).sum(axis=1))
            reach = radius * medians["mean_pose"] * (1 + 1e-12)
            ids = [state.ids[i] for i in np.flatnonzero(d <= reach) if state.ids[i] not in exclude]
        else:
            ids = [m for m in state.ids if m not in exclude]
        final = self.fused(self.components(vectors, codewords, weights, ids, first)) if ids else np.zeros(0)
        found = [Ranked(m, float(d), STAGE_RERANK) for m, d in zip(ids, final) if d <= radius]
        return sorted(found, key=lambda m: (m.distance, m.motion_id))

    def brute_force(self, vectors, codewords, weights, exclude: frozenset[int] = frozenset()) -> list[Ranked]:
        """The final distance to every stored motion (the reference of the radius query)."""
        state = self.state()
        ids = [m for m in state.ids if m not in exclude]
        if self._settings().cascade.candidates == 0:  # the first stage alone: its distance is the final one
            return sorted((Ranked(m, float(d)) for m, d in zip(ids, self._first_distances(codewords, weights, ids))),
                          key=lambda m: (m.distance, m.motion_id))
        final = self.fused(self.components(vectors, codewords, weights, ids))
        return sorted((Ranked(m, float(d), STAGE_RERANK) for m, d in zip(ids, final)),
                      key=lambda m: (m.distance, m.motion_id))
