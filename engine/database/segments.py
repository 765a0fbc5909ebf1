"""The segment search of one database session: which windows it keeps, their index (a second
codeword index keyed by window id, under the same rules as the motions' one: saved as
``DB.<backend>.window-index``, loaded when current, else rebuilt from the ``motion_window``
table), and the queries. The method itself (cutting windows, the window search, the hits) is
:mod:`engine.segments`'.

A database keeps windows once it has a window spec recorded (``meta`` key ``windows``); from
then on every motion it stores is windowed by that spec in the motion's own transaction, and
removing a motion removes its windows in the same transaction. Settings may turn windows on
(``[segments] windows = true``: the motions stored so far are windowed by :meth:`Segments.make_windows`,
which the next add runs first), but never change the spec of a database that has one.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from typing import Callable

import numpy as np

from engine import progress
from engine.codebook.distances import DISTANCES, CodebookDistance
from engine.codebook.quantize import quantize
from engine.settings import Settings
from engine.errors import ConfigError
from engine.segments import search
from engine.segments.hits import SegmentHit, SegmentResult
from engine.segments.windows import TIME_SLACK_S, keyframe_range, window_records
from engine.settings.segments import DEFAULT_HOP_S, DEFAULT_WINDOW_S
from engine.settings import WindowSpec
from engine.database.index_cache import IndexCache, IndexSource
from engine.store import MotionRecord, MotionStore
from indexes.search import SearchStats


WINDOW_INDEX_SUFFIX = ".window-index"
"""``DB.<backend>.window-index``: not ``*.index``, so nothing that reads the motions' index files takes it for one."""

WINDOWS = IndexSource("windows", WINDOW_INDEX_SUFFIX, lambda store: store.window_state(),
                      lambda store: store.window_count(), lambda store: store.window_codebooks(),
                      lambda store: store.written_window_digest,
                      lambda store: {row.id: row for row in store.window_rows()})
"""The windows of segment search: the source the window index is built and checked from."""


class Segments:
    """Windows, the window index and segment queries of one database session: its store, the
    index of its whole motions (``motions``, which names the hits and follows the windows'
    writes), the session's settings and codebook distance (``settings()`` and ``distance()``
    give the current ones) and its recipe check (``check_recipe()``)."""

    def __init__(self, store: MotionStore, motions: IndexCache, settings: Callable[[], Settings],
                 distance: Callable[[], CodebookDistance], check_recipe: Callable[[], None]) -> None:
        self.store = store
        self.motions = motions
        self._settings = settings
        self._distance = distance
        self._check_recipe = check_recipe
        self._cache: IndexCache | None = None
        self._longest: tuple[int, float] | None = None

    # -- the spec ---------------------------------------------------------------------------
    def recorded(self) -> WindowSpec | None:
        """The window spec the database's windows were cut by (None: it keeps no windows)."""
        text = self.store.window_spec()
        return None if text is None else WindowSpec.from_dict(json.loads(text))

    def spec(self) -> WindowSpec | None:
        """The spec new motions are windowed by (None: no windows), or ConfigError when the
        settings ask for other windows than the database keeps."""
        asked = self._settings().segments
        recorded = self.recorded()
        if recorded is None:
            return asked.spec if asked.windows else None
        if asked.windows is False:
            raise ConfigError(f"{self.store.path} keeps windows ({_shown(recorded)}); [segments] windows = false"
                              " would leave new motions out of segment search (drop the key, or use another database)")
        if (asked.window_s, asked.hop_s) not in ((DEFAULT_WINDOW_S, DEFAULT_HOP_S), (recorded.window_s, recorded.hop_s)):
            raise ConfigError(f"{self.store.path} keeps windows of {_shown(recorded)}, but the settings ask for"
                              f" {_shown(asked.spec)}: a database has one window spec (drop the keys, or use another"
                              " database)")
        return recorded

    # -- the index --------------------------------------------------------------------------
    @property
    def cache(self) -> IndexCache:
        """The window index, loaded or built at first use."""
        if self._cache is None:
            self._cache = IndexCache(self.store, self._settings, WINDOWS)
            self._cache.sync()
        return self._cache

    def is_current(self, generation: int) -> bool:
        """Whether the window index is read and holds the store's state ``generation``."""
        return self._cache is not None and self._cache.generation == generation

    def rebuild(self) -> None:
        """Build the window index from the store now (the database has just started keeping
        windows); it is saved beside the database at close."""
        self._cache = None
        _ = self.cache

    def save(self) -> None:
        if self._cache is not None:
            self._cache.save()

    # -- writes -----------------------------------------------------------------------------
    def with_windows(self, records: list[MotionRecord]) -> tuple[list[MotionRecord], str | None]:
        """The records with their windows when the database keeps (or starts keeping) windows,
        and the spec to record (JSON); the motions stored before without windows are windowed
        first, in their own transaction."""
        spec = self.spec()
        if spec is None:
            return records, None
        if self.store.count() and self.store.motions_without_windows():
            self.make_windows()
        quantizer = self._settings().quantizer
        records = [replace(r, windows=tuple(window_records(r.times_s, r.state_vectors, spec, quantizer)))
                   for r in records]
        return records, json.dumps(spec.to_dict(), sort_keys=True)

    def before_write(self) -> int | None:
        """The generation the window index holds before a write (None: the database keeps no windows)."""
        if self.store.window_spec() is None:
            return None
        self.cache.check_fresh()
        return self.cache.generation

    def after_add(self, previous: int | None, motion_ids: list[int]) -> None:
        """A committed add: its windows reach the window index (held at ``previous``), or the
        index is built now from the store when the database had no windows before."""
        if previous is None:
            self.rebuild()
            return
        cache = self.cache
        windows = self.store.windows_of(motion_ids)
        cache.committed(previous, lambda: [cache.add(w, codewords) for w, codewords in windows],
                        f"windows of motion(s) {', '.join(map(str, motion_ids))} stored")

    def window_ids(self, motion_id: int) -> list[int]:
        return [w for w, _ in self.store.windows_of([motion_id])]

    def after_remove(self, previous: int | None, window_ids: list[int], motion_id: int) -> None:
        if previous is None:
            return
        cache = self.cache
        cache.committed(previous, lambda: [cache.discard(w) for w in window_ids], f"windows of motion {motion_id} removed")

    def make_windows(self) -> int:
        """Window every stored motion that has no windows yet (one transaction); returns how
        many windows were made. ConfigError when windows are not asked for, or when the
        window is longer than every motion (each would be one window: nothing to search inside)."""
        spec = self.spec()
        if spec is None:
            raise ConfigError("windows are off for this database: turn them on with [segments] windows = true"
                              " (docs/segments.md)")
        store = self.store
        missing = store.motions_without_windows()
        if not missing:
            return 0
        if self.recorded() is None:
            longest = 0.0
            for motion_id in missing:
                times = store.get(motion_id).record.times_s
                longest = max(longest, float(times[-1] - times[0]))
            _refuse_long_window(spec, longest, str(store.path))
        windows = {}
        quantizer = self._settings().quantizer
        with progress.progress(len(missing), "cutting windows") as bar:
            for motion_id in missing:
                record = store.get(motion_id).record
                windows[motion_id] = window_records(record.times_s, record.state_vectors, spec, quantizer)
                bar.update(1)
        previous = self.cache.generation if store.window_spec() is not None else None
        main = self.motions
        main.check_fresh()
        before = main.generation
        store.add_windows(windows, json.dumps(spec.to_dict(), sort_keys=True))
        main.committed(before, lambda: None, "windows stored")
        if previous is None:
            self.rebuild()
        else:
            made = store.windows_of(list(windows))
            self.cache.committed(previous, lambda: [self.cache.add(w, c) for w, c in made], "windows stored")
        return sum(len(w) for w in windows.values())

    # -- queries ----------------------------------------------------------------------------
    def _ready(self) -> WindowSpec:
        """The spec of a database whose every motion is windowed, or the error that says why not."""
        store, settings = self.store, self._settings()
        self._check_recipe()
        spec = self.spec()
        recorded = self.recorded()
        if recorded is None:
            raise ConfigError(f"{store.path} keeps no windows: turn them on with [segments] windows = true and"
                              f" cut them with: biped windows {store.path}")
        missing = store.motions_without_windows()
        if missing:
            raise ConfigError(f"{len(missing)} motion(s) of {store.path} have no windows yet (first: {missing[0]}):"
                              f" cut them with: biped windows {store.path}")
        if settings.distance not in DISTANCES or settings.cascade.candidates > 0:
            raise ConfigError(f"segment search ranks windows by {' or '.join(sorted(DISTANCES))}; distance"
                              f" {settings.distance!r}" + (" with the cascade" if settings.cascade.candidates else "")
                              + " is for whole motions")
        _refuse_long_window(spec, self._longest_window(), str(store.path))
        return spec

    def _longest_window(self) -> float:
        """The longest stored window (s), read once per state of the window index: shorter than
        ``window_s`` means every motion is shorter than a window."""
        cache = self.cache
        if self._longest is None or self._longest[0] != cache.generation:
            rows = cache.rows()
            self._longest = (cache.generation, max((w.end_s - w.start_s for w in rows.values()), default=np.inf))
        return self._longest[1]

    def query(self, vectors: np.ndarray, times_s: np.ndarray, what: str, *, k: int | None, radius: float | None,
              start_s: float | None, end_s: float | None, per_motion: int | None,
              exclude_motion: int | None = None) -> SegmentResult:
        """Segment hits of the keyframes of ``vectors`` (times ``times_s``) inside ``[start_s,
        end_s]``: the top ``k`` or all within ``radius``, at most ``per_motion`` a motion (None:
        every window). The options come checked, with their defaults
        (:class:`engine.database.query.QueryRequest`)."""
        settings, distance = self._settings(), self._distance()
        self._ready()
        rows = keyframe_range(times_s, start_s, end_s, what)
        started = time.perf_counter()
        book = quantize(np.asarray(vectors)[rows], settings.quantizer)
        cache = self.cache
        windows = cache.rows()
        exclude = frozenset(w for w in self.window_ids(exclude_motion)) if exclude_motion is not None else frozenset()
        stats = SearchStats()
        if cache.index is None:
            matches = []
        elif radius is not None:
            matches = search.within(cache.index, book.codewords, radius, distance, windows, per_motion, exclude, stats)
        else:
            matches = search.top_k(cache.index, book.codewords, k, distance, windows, per_motion, exclude,
                                   stats)
        names = self.motions.rows()
        hits = [SegmentHit(windows[m.motion_id].motion_id, names[windows[m.motion_id].motion_id].name,
                           names[windows[m.motion_id].motion_id].label, windows[m.motion_id].start_s,
                           windows[m.motion_id].end_s, m.distance, m.motion_id) for m in matches]
        elapsed_ms = 1e3 * (time.perf_counter() - started)
        times = np.asarray(times_s)[rows]
        return SegmentResult(hits, settings.backend, elapsed_ms, float(times[0]), float(times[-1]), stats, radius)


def _shown(spec: WindowSpec) -> str:
    return f"window_s {spec.window_s:g} s, hop_s {spec.hop_s:g} s"


def _refuse_long_window(spec: WindowSpec, longest_s: float, where: str) -> None:
    if longest_s < spec.window_s - TIME_SLACK_S:
        raise ConfigError(f"window_s {spec.window_s:g} s is longer than every motion of {where} (the longest is"
                          f" {longest_s:.3g} s): each would be one window, and segment search would only compare whole"
                          " motions; choose a shorter window_s; nothing was changed")
