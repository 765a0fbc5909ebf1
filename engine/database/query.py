"""A query asked of a database: :class:`QueryRequest`, checked once, and its execution.

The library (:meth:`MotionDatabase.query <engine.database.MotionDatabase.query>` and its
siblings), ``biped query`` and ``biped serve`` all build a :class:`QueryRequest`, so a query
option means the same and is refused with the same words wherever it is given: ``k`` (1 to
:data:`~engine.limits.MAX_K`) or ``radius`` (a finite distance up to
:data:`~engine.limits.MAX_RADIUS`, or ``"auto"``), not both; ``from``/``to``/``per_motion``
only with a segment query. The rules of each option, and the readers of options given as text,
are :mod:`engine.settings.query`'s, which a config file's defaults go through too.

:class:`Queries` runs a request against the index cache, the cascade or the window index and
names the hits with the stored rows.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from engine.codebook.distances import CodebookDistance, occupancy
from engine.codebook.quantize import quantize
from engine.settings import Settings
from engine.settings.query import (AUTO, checked_k, checked_per_motion, checked_radius, checked_seconds)
from engine.database import cascade as cascades
from engine.ingest import encoding
from engine.database.calibration import Calibration
from engine.database.index_cache import IndexCache
from engine.errors import QueryError, UnknownMotionError
from engine.features import state_vectors
from engine.motion import Motion
from engine.segments.hits import SegmentResult
from engine.database.segments import Segments
from engine.store import MotionStore
from indexes.search import SearchStats

SEGMENT_OPTIONS = (("start_s", "from"), ("end_s", "to"), ("per_motion", "per_motion"))
"""The options of a segment query: (field, the name a message gives it)."""


@dataclass(frozen=True)
class QueryRequest:
    """One query, its options checked when it is made (:class:`QueryError` naming the option
    and its value).

    ``k`` or ``radius`` (neither: the settings' default, :meth:`with_defaults`); ``segments``
    asks for windows of stored motions, with the stretch ``start_s``..``end_s`` of the query
    (seconds on its own clock) and ``per_motion`` hits a motion may give, which go only with
    it; ``include_self`` keeps a stored query motion in its own hits.
    """

    k: int | None = None
    radius: float | str | None = None
    segments: bool = False
    start_s: float | None = None
    end_s: float | None = None
    per_motion: int | None = None
    include_self: bool = False

    def __post_init__(self) -> None:
        for name in ("segments", "include_self"):
            if not isinstance(getattr(self, name), bool):
                raise QueryError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if self.k is not None and self.radius is not None:
            raise QueryError(f"give k or radius, not both (got k={self.k!r}, radius={self.radius!r})")
        if self.k is not None:
            object.__setattr__(self, "k", checked_k(self.k))
        if self.radius is not None:
            object.__setattr__(self, "radius", checked_radius(self.radius))
        given = [shown for name, shown in SEGMENT_OPTIONS if getattr(self, name) is not None]
        if not self.segments:
            if given:
                raise QueryError(f"{', '.join(given)} {'goes' if len(given) == 1 else 'go'} with segments"
                                 " (a segment query)")
            return
        if self.radius == AUTO:
            raise QueryError("radius \"auto\" is calibrated on whole motions; give segment queries a distance")
        for name, shown in SEGMENT_OPTIONS[:2]:
            if getattr(self, name) is not None:
                object.__setattr__(self, name, checked_seconds(shown, getattr(self, name)))
        if self.start_s is not None and self.end_s is not None and self.start_s >= self.end_s:
            raise QueryError(f"from ({self.start_s:g} s) must come before to ({self.end_s:g} s)")
        if self.per_motion is not None:
            object.__setattr__(self, "per_motion", checked_per_motion(self.per_motion))

    def with_defaults(self, settings: Settings) -> QueryRequest:
        """The request with what it leaves open taken from ``settings``: a threshold query by
        ``settings.radius`` when ``settings.threshold``, else the top ``settings.k``; for a
        segment query, ``[segments] per_motion``."""
        asked = self
        if self.k is None and self.radius is None:
            asked = replace(asked, radius=settings.radius) if settings.threshold else replace(asked, k=settings.k)
        if self.segments and self.per_motion is None and settings.segments.per_motion is not None:
            asked = replace(asked, per_motion=settings.segments.per_motion)
        return asked


# -- what a whole-motion query returns -----------------------------------------------------------
@dataclass(frozen=True)
class Hit:
    """One retrieved motion."""

    id: int
    name: str
    label: str
    distance: float
    stage: str = ""
    """Which stage ranked the hit: "first" or "rerank" for a cascade (:mod:`.cascade`), "" otherwise."""

    def to_dict(self) -> dict:
        found = {"id": self.id, "name": self.name, "label": self.label, "distance": self.distance}
        if self.stage:
            found["stage"] = self.stage
        return found


@dataclass(frozen=True)
class QueryResult:
    """Ranked hits of one query, the back-end that answered, and how long it took."""

    hits: list[Hit]
    backend: str
    elapsed_ms: float
    stats: SearchStats
    radius: float | None = None
    """The radius searched (the calibrated value for ``radius="auto"``); None for top-k."""

    def to_dict(self) -> dict:
        found = {"hits": [h.to_dict() for h in self.hits], "backend": self.backend, "elapsed_ms": self.elapsed_ms}
        if self.radius is not None:
            found["radius"] = self.radius
        return found


# -- running a request ------------------------------------------------------------------------------
class Queries:
    """The queries of one database session: whole motions through the codeword index or the
    cascade, segments through the window index, each hit named by the stored rows."""

    def __init__(self, store: MotionStore, cache: IndexCache, cascade: cascades.Cascade, segments: Segments,
                 calibration: Calibration, settings: Callable[[], Settings], distance: Callable[[], CodebookDistance],
                 check_recipe: Callable[[], None]) -> None:
        self.store = store
        self.cache = cache
        self.cascade = cascade
        self.segments = segments
        self.calibration = calibration
        self._settings = settings
        self._distance = distance
        self._check_recipe = check_recipe

    def checked(self, motion: Motion) -> Motion:
        """A query motion with the configured joint map, its layout checked against the database's."""
        settings = self._settings()
        motion = encoding.joint_mapped(motion, settings)
        encoding.check_layout(motion, "query", settings, self.store.layout(), lambda: self.store.meta("preset"))
        return motion

    def feature(self, motion: Motion):
        """The feature spec a query motion's state vectors are computed with."""
        return encoding.feature_of(self._settings(), self.store.layout(), motion)

    def resolved_radius(self, radius: float | str | None) -> float | None:
        """A checked radius as a distance: ``"auto"`` is the calibrated one."""
        return self.calibration.radius() if radius == AUTO else radius

    def by_motion(self, motion: Motion, request: QueryRequest) -> QueryResult | SegmentResult:
        """The hits nearest to ``motion``."""
        motion = self.checked(motion)
        if request.segments:
            vectors = state_vectors(motion, self.feature(motion))
            return self._windows(vectors, motion.times_s, f"query {motion.name or 'motion'!r}", request, None)
        self._check_recipe()
        self.cache.check_fresh()
        started = time.perf_counter()
        settings = self._settings()
        if cascades.active(settings):
            vectors = state_vectors(motion, self.feature(motion))
            book = quantize(vectors, settings.quantizer)
            weights = occupancy(book.assignment, len(book.codewords))
            return self._cascaded(vectors, book.codewords, weights, request, frozenset(), started)
        book = encoding.codebook_of(motion, settings, self.feature(motion))
        return self._indexed(book.codewords, request, frozenset(), started)

    def by_id(self, motion_id: int, request: QueryRequest) -> QueryResult | SegmentResult:
        """The hits nearest to stored motion ``motion_id`` (left out unless ``include_self``)."""
        if request.segments:
            record = self.store.get(motion_id).record  # UnknownMotionError for an id not stored
            return self._windows(record.state_vectors, record.times_s, f"motion {motion_id}", request,
                                 None if request.include_self else motion_id)
        self._check_recipe()
        cache = self.cache
        cache.check_fresh()
        if not cache.holds(motion_id):
            raise UnknownMotionError(f"no motion with id {motion_id} in {self.store.path}")
        started = time.perf_counter()
        exclude = frozenset() if request.include_self else frozenset({motion_id})
        if cascades.active(self._settings()):
            state = self.cascade.state()
            return self._cascaded(state.vectors[motion_id], np.array(cache.codewords(motion_id)),
                                  state.weights[motion_id], request, exclude, started)
        return self._indexed(np.array(cache.codewords(motion_id)), request, exclude, started)

    def _windows(self, vectors: np.ndarray, times_s: np.ndarray, what: str, request: QueryRequest,
                 exclude_motion: int | None) -> SegmentResult:
        asked = request.with_defaults(self._settings())
        return self.segments.query(vectors, times_s, what, k=asked.k, radius=asked.radius, start_s=asked.start_s,
                                   end_s=asked.end_s, per_motion=asked.per_motion, exclude_motion=exclude_motion)

    def _indexed(self, codewords: np.ndarray, request: QueryRequest, exclude: frozenset[int],
                 started: float) -> QueryResult:
        settings = self._settings()
        request = request.with_defaults(settings)
        radius = self.resolved_radius(request.radius)
        matches, stats, rows = self.cache.answer(codewords, request.k, radius, self._distance(), exclude)
        elapsed_ms = 1e3 * (time.perf_counter() - started)
        hits = [Hit(m.motion_id, rows[m.motion_id].name, rows[m.motion_id].label, m.distance) for m in matches]
        return QueryResult(hits, settings.backend, elapsed_ms, stats, radius)

    def _cascaded(self, vectors: np.ndarray, codewords: np.ndarray, weights: np.ndarray, request: QueryRequest,
                  exclude: frozenset[int], started: float) -> QueryResult:
        """A query through the cascade: its stages rank, the rows name the hits."""
        settings = self._settings()
        request = request.with_defaults(settings)
        radius = self.resolved_radius(request.radius)
        matches = self.cascade.search(vectors, codewords, weights, k=None if radius is not None else request.k,
                                      radius=radius, exclude=exclude)
        rows = self.cache.rows()
        hits = [Hit(m.motion_id, rows[m.motion_id].name, rows[m.motion_id].label, m.distance, m.stage)
                for m in matches if m.motion_id in rows]
        elapsed_ms = 1e3 * (time.perf_counter() - started)
        return QueryResult(hits, settings.backend, elapsed_ms, SearchStats(), radius)
