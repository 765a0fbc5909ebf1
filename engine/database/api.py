"""The library API: a motion database you can add to, query, list and remove from.

>>> from engine import MotionDatabase, synthetic
>>> with MotionDatabase.open(":memory:") as db:
...     ids = db.add_many(synthetic.named_set("30motions"))
...     hits = db.query_id(ids[0], k=3).hits
>>> [hit.label for hit in hits]  # doctest: +SKIP
['walk', 'walk', 'walk']

A :class:`MotionDatabase` is a facade over the parts of :mod:`engine.database`, each given
the collaborators it needs: the store (:mod:`engine.store`), the encoding of motions into
codebooks (:mod:`.encoding`), the codeword index kept equal to the store (:mod:`.index_cache`),
the cascade (:mod:`.cascade`), the windows (:mod:`.segments`), the radius
calibration (:mod:`.calibration`), the queries (:mod:`.query`), the source files
(:mod:`.sources`) and the summary (:mod:`.info`). Every change goes to the store first, in one
transaction, and reaches the index only once it is committed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from engine.threads import limited
from engine.codebook.distances import get_distance
from engine.codebook.quantize import Codebook
from engine.settings import FeatureSpec, Settings, load_settings, recipe
from engine.errors import MotionError, CorruptDatabaseError, InvalidMotionError
from engine.motion import Motion
from engine.ingest import encoding
from engine.ingest.encoding import Batch
from engine.store import Layout, MotionRecord, MotionRow, MotionStore, StoredMotion, open_store
from engine.database import calibration, cascade, info, sources, writes
from engine.database.index_cache import IndexCache
from engine.database.query import Queries, QueryRequest, QueryResult, checked_radius
from engine.database.sources import SourceFile
from engine.segments.hits import SegmentResult
from engine.database.segments import Segments
from indexes import CodewordIndex
from indexes.search import Match

class MotionDatabase:
    """A motion database on one store, searched through a codeword index."""

    def __init__(self, store: MotionStore, settings: Settings | None = None) -> None:
        self.store = store
        self.settings = settings or Settings()
        self._recipe_accepted: tuple[Settings, str] | None = None
        """The settings and recorded recipe text :meth:`check_recipe` last found to agree."""
        current, distance = (lambda: self.settings), (lambda: self.distance)
        self.index_cache = IndexCache(store, current)
        self.cascade = cascade.Cascade(store, self.index_cache, current, distance)
        self._calibration = calibration.Calibration(store, self.index_cache, self.cascade, current, distance)
        self.index_cache.sync()
        self.segments = Segments(store, self.index_cache, current, distance, self.check_recipe)
        self._queries = Queries(store, self.index_cache, self.cascade, self.segments, self._calibration, current,
                                distance, self.check_recipe)

    @classmethod
    def open(cls, path: str | Path, settings: Settings | None = None, *, create: bool = False) -> MotionDatabase:
        """Open (or with ``create``, create) the database at ``path``; ``":memory:"`` works.
        Without ``settings``, those of the preset the database was created with, and the
        database's recorded codebook recipe (feature, keyframe rule, quantizer, distance). With
        ``settings``, every part of the recipe they leave at the database preset's values is
        the recorded one; a part they change is refused at the first add or query
        (:mod:`.recipe`). A new database records the preset of its settings."""
        store = open_store(path, create=create)
        try:
            recorded = recipe.parse(store.meta(recipe.RECIPE_KEY)) if store.count() > 0 else None
            settings = load_settings(env={}, settings=settings, database_preset=store.meta("preset"), recorded=recorded)
            if create and not store.read_only and store.meta("preset") is None and store.count() == 0:
                store.set_meta("preset", settings.preset)
            return cls(store, settings)
        except BaseException:
            store.close()
            raise

    def close(self) -> None:
        """Save the index beside the database if it changed, then close the file."""
        try:
            self.save_index()
            self.segments.save()
        finally:
            self.store.close()

    def __enter__(self) -> MotionDatabase:
        return self

    def __exit__(self, exc_type: type | None, *exc: object) -> None:
        if exc_type is not None and issubclass(exc_type, CorruptDatabaseError):
            self.store.close()  # write nothing beside a damaged database, not even its index
            return
        self.close()

    @property
    def settings(self) -> Settings:
        return self._settings

    @settings.setter
    def settings(self, settings: Settings) -> None:
        if not isinstance(settings, Settings):
            raise InvalidMotionError(f"settings must be an engine.Settings, got {type(settings).__name__}")
        self._settings = settings
        self.distance = get_distance(cascade.index_distance_name(settings.distance))

    @property
    def preset(self) -> str | None:
        """The preset the database was created with (None when it records none)."""
        return self.store.meta("preset")

    # -- the recipe -------------------------------------------------------------------------
    def recipe(self) -> dict | None:
        """The recorded codebook recipe (None while the database is empty or has none)."""
        return recipe.parse(self._recipe_text())

    def _recipe_text(self) -> str | None:
        return self.store.meta(recipe.RECIPE_KEY) if self.store.count() else None

    def check_recipe(self) -> None:
        """ConfigError when the settings ask for another recipe than the database's. Checked
        once for the same settings and recorded text (a parallel ingest asks before every file)."""
        text = self._recipe_text()
        accepted = self._recipe_accepted
        if text is None or (accepted is not None and accepted[0] is self.settings and accepted[1] == text):
            return
        recipe.check(self.settings, recipe.parse(text), str(self.store.path))
        self._recipe_accepted = (self.settings, text)

    # -- the index ----------------------------------------------------------------------
    @property
    def index(self) -> CodewordIndex | None:
        """The in-memory codeword index (None while the database is empty)."""
        return self.index_cache.index

    @property
    def index_status(self) -> str:
        """How the index came to be: "empty", "loaded", "built" or "rebuilt"."""
        return self.index_cache.status

    @property
    def index_path(self) -> Path | None:
        """Where this back-end's index is saved: beside the database (None for :memory:)."""
        return self.index_cache.path

    def save_index(self) -> Path | None:
        """Write the index file now if it is newer than the saved one; returns its path."""
        return self.index_cache.save()

    # -- the state another process may change ---------------------------------------------------
    @property
    def generation(self) -> int:
        """The store's committed generation: it changes with every write of any process."""
        return self.store.generation

    def is_current(self, *, windows: bool = False) -> bool:
        """Whether the index holds the store's committed state (``windows``: and, in a database
        that keeps windows, the window index is read and holds it too), so a query reads
        nothing again."""
        generation = self.store.generation
        if self.index_cache.generation != generation:
            return False
        if not windows or self.store.window_spec() is None:
            return True
        return self.segments.is_current(generation)

    def refresh(self, *, windows: bool = False) -> None:
        """Re-read the index when another process wrote since it was read (``windows``: in a
        database that keeps windows, the window index too, read at first use)."""
        self.index_cache.check_fresh()
        if windows and self.store.window_spec() is not None:
            self.segments.cache.check_fresh()

    def indexed_rows(self) -> dict[int, MotionRow]:
        """The summary rows of the motions the index holds, by id (read once per state)."""
        return self.index_cache.rows()

    # -- layout -------------------------------------------------------------------------
    @property
    def layout(self) -> Layout | None:
        """The layout every stored motion shares (None while the database is empty)."""
        return self.store.layout()

    @property
    def dimension(self) -> int | None:
        layout = self.store.layout()
        return None if layout is None else layout.dimension

    def feature(self, motion: Motion | None = None) -> FeatureSpec:
        """The feature spec state vectors are computed with: the configured one, except that
        an expmap reference still to be fitted (``"first-motion"``) is the database's fitted
        one, or, in an empty database, fitted on ``motion``."""
        return encoding.feature_of(self.settings, self.store.layout(), motion)

    def _check_layout(self, motion: Motion, what: str) -> None:
        encoding.check_layout(motion, what, self.settings, self.store.layout(), lambda: self.store.meta("preset"))

    def with_joint_map(self, motion: Motion) -> Motion:
        """``motion`` carrying the configured joint map (``settings.joint_map``, a TOML file:
        docs/rigs.md) in its meta, when one is set and the motion has none."""
        return encoding.joint_mapped(motion, self.settings)

    # -- writes (engine/database/writes.py: the one write path) ----------------------------
    def codebook(self, motion: Motion) -> Codebook:
        """The codebook of a motion under this database's quantizer settings."""
        return encoding.codebook_of(motion, self.settings, self.feature(motion))

    def add(self, motion: Motion, *, content_hash: str | None = None, source_bytes: bytes | None = None) -> int:
        """Store one motion and its codebook; returns its id (``number_animation``).

        ``content_hash`` is what recognises a re-import (:meth:`find`): by default a digest
        of the motion itself; a file ingest passes the SHA-256 of the file's bytes. A motion
        whose content hash is stored already raises DuplicateMotionError (naming the stored
        one), also when another writer stored it a moment ago. ``source_bytes``: the file's
        bytes, kept in the database (what a file ingest passes when ``keep_files`` is on)."""
        return self.add_many([motion], content_hashes=None if content_hash is None else [content_hash],
                             source_bytes=None if source_bytes is None else [source_bytes])[0]

    def add_many(self, motions: Iterable[Motion], *, progress: Callable[[int], None] | None = None,
                 content_hashes: Iterable[str | None] | None = None,
                 source_bytes: Iterable[bytes | None] | None = None) -> list[int]:
        """Store several motions in one transaction (all or none); returns their ids.
        ``content_hashes`` and ``source_bytes``, one per motion (None for none), as in :meth:`add`."""
        return writes.add_motions(self, motions, progress=progress, content_hashes=content_hashes,
                                  source_bytes=source_bytes)

    def add_encoded(self, records: list[MotionRecord], layout: Layout, feature: FeatureSpec,
                    encoded_for: Layout | None) -> list[int]:
        """Store records that :func:`encoding.encode <engine.ingest.encoding.encode>` made
        elsewhere (a worker of a parallel ingest, say) for this database when its layout was
        ``encoded_for``, in one transaction; returns their ids. Records encoded for another
        state of the database (emptied and refilled meanwhile) are refused."""
        return writes.add_encoded(self, Batch(records, layout, feature, encoded_for))

    # -- files (what the command line does) ----------------------------------------------
    def load_file(self, path: str | Path, *, label: str = "", amc_fps: float | None = None) -> tuple[Motion, str]:
        """The motion of a BVH, Milkshape 3D ASCII or AMC file as this database cuts and
        compares it (its keyframe rule and feature), and the SHA-256 of the file's bytes."""
        from engine.ingest import load_motion

        return load_motion(path, keyframes=self.settings.keyframes, feature=self.feature(), label=label,
                           amc_fps=amc_fps)

    def add_file(self, path: str | Path, *, label: str | None = None, amc_fps: float | None = None) -> int:
        """Store one motion file (read, keyframes, features by the database's recipe) and
        return its id; a file whose bytes are already stored is not stored again: the id of
        the stored one is returned. A file that cannot be read raises its error."""
        return writes.add_file(self, path, label=label, amc_fps=amc_fps)

    def add_files(self, paths: Iterable[str | Path], *, label: str | None = None, label_pattern: str | None = None,
                  amc_fps: float | None = None, workers: int = 1, executor=None):
        """Store many files, folders or glob patterns as ``biped add`` does, one transaction
        per file; returns the :class:`~engine.database.writes.IngestReport` (added,
        duplicates, failed, skipped: files of a folder that are no motion files).

        ``workers`` local processes read and quantize the files (1: all in this process), or
        ``executor``, a pool of :mod:`engine.ingest.pools` (``RayPool()`` for Ray), which the
        caller closes; the database is the same as a serial ingest's, and Ctrl-C raises
        :class:`~engine.database.writes.IngestInterrupted` with what was stored."""
        return writes.add_files(self, paths, label=label, label_pattern=label_pattern, amc_fps=amc_fps,
                                workers=workers, executor=executor)

    def query_file(self, path: str | Path, *, k: int | None = None, radius: float | str | None = None,
                   amc_fps: float | None = None) -> QueryResult:
        """:meth:`query` with the motion of a file, cut and compared by the database's recipe."""
        return self.query(self.load_file(path, amc_fps=amc_fps)[0], k=k, radius=radius)

    def remove(self, motion_id: int) -> None:
        """Delete one motion (its codebook and codewords go with it)."""
        cache = self.index_cache
        windows_before = self.segments.before_write()  # its windows go in the same transaction
        window_ids = self.segments.window_ids(int(motion_id)) if windows_before is not None else []
        cache.check_fresh()
        previous = cache.generation
        self.store.remove(int(motion_id))
        cache.committed(previous, lambda: cache.discard(int(motion_id)), f"motion {int(motion_id)} removed")
        self.segments.after_remove(windows_before, window_ids, int(motion_id))

    # -- reads --------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.store.count()

    def list(self) -> list[MotionRow]:
        """Every stored motion, in id order."""
        return self.store.rows()

    def find(self, motion: Motion | None = None, *, content_hash: str | None = None) -> int | None:
        """The id of a stored motion with the same content (skeleton, times, angles), if any;
        or, with ``content_hash``, the one stored under that hash (a file's SHA-256)."""
        if content_hash is None:
            if motion is None:
                raise InvalidMotionError("find needs a motion or a content_hash")
            content_hash = encoding.motion_content_hash(motion)
        return self.store.find_by_hash(content_hash)

    def get(self, motion_id: int) -> StoredMotion:
        """One stored motion with its state vectors and codebook."""
        return self.store.get(int(motion_id))

    def source_file(self, motion_id: int) -> SourceFile:
        """The source file of a stored motion: the bytes kept in the database
        (``store.keep_files``), else the file at its recorded path when its bytes still hash to
        the stored content hash. UnknownMotionError for an id not stored;
        SourceUnavailableError when neither is there (a generated clip and an upload name no
        file: their recorded source is never opened), SourceChangedError when the file at the
        recorded path holds other bytes now. The one place that decides where a motion's file
        comes from (``biped serve`` hands out what it returns)."""
        return sources.source_file(self.store, int(motion_id))

    # -- queries --------------------------------------------------------------------------
    @limited
    def answer(self, request: QueryRequest, *, motion: Motion | None = None,
               motion_id: int | None = None) -> QueryResult | SegmentResult:
        """Run ``request`` with ``motion`` or with stored motion ``motion_id`` (one of them): a
        :class:`QueryResult`, or a :class:`~engine.segments.hits.SegmentResult` for a segment
        query. What the other query methods, ``biped query`` and ``biped serve`` all call."""
        if (motion is None) == (motion_id is None):
            raise InvalidMotionError("a query needs a motion or a motion_id (one of them)")
        if motion is not None:
            return self._queries.by_motion(motion, request)
        return self._queries.by_id(int(motion_id), request)

    def query(self, motion: Motion, *, k: int | None = None, radius: float | str | None = None) -> QueryResult:
        """Motions nearest to ``motion``: the top ``k``, or all within ``radius`` (a distance,
        or "auto" for :meth:`calibrated_radius`; default: top-k with the configured k)."""
        return self.answer(QueryRequest(k=k, radius=radius), motion=motion)

    def query_id(self, motion_id: int, *, k: int | None = None, radius: float | str | None = None,
                 include_self: bool = False) -> QueryResult:
        """Query with a stored motion's own codebook; the motion itself is left out of the
        hits unless ``include_self``."""
        return self.answer(QueryRequest(k=k, radius=radius, include_self=include_self), motion_id=motion_id)

    # -- segment search (engine/segments/, docs/segments.md) ------------------------------------
    def query_segments(self, motion: Motion, *, k: int | None = None, radius: float | None = None,
                       start_s: float | None = None, end_s: float | None = None,
                       per_motion: int | None = None) -> SegmentResult:
        """The windows of stored motions nearest to ``motion`` (or to its keyframes from
        ``start_s`` to ``end_s``): the top ``k`` hits or all within ``radius``, overlapping
        windows of one motion merged into the best one (``per_motion``: how many
        non-overlapping hits a motion may give; default ``[segments] per_motion``). Exact: the
        windows a brute force over every window codebook ranks first, suppressed the same way."""
        return self.answer(QueryRequest(k=k, radius=radius, segments=True, start_s=start_s, end_s=end_s,
                                        per_motion=per_motion), motion=motion)

    def query_segments_file(self, path: str | Path, *, k: int | None = None, radius: float | None = None,
                            start_s: float | None = None, end_s: float | None = None, per_motion: int | None = None,
                            amc_fps: float | None = None) -> SegmentResult:
        """:meth:`query_segments` with the motion of a file, cut by the database's recipe."""
        return self.query_segments(self.load_file(path, amc_fps=amc_fps)[0], k=k, radius=radius, start_s=start_s,
                                   end_s=end_s, per_motion=per_motion)

    def query_segments_id(self, motion_id: int, *, k: int | None = None, radius: float | None = None,
                          start_s: float | None = None, end_s: float | None = None, per_motion: int | None = None,
                          include_self: bool = False) -> SegmentResult:
        """:meth:`query_segments` with a stored motion (its windows left out unless ``include_self``)."""
        return self.answer(QueryRequest(k=k, radius=radius, segments=True, start_s=start_s, end_s=end_s,
                                        per_motion=per_motion, include_self=include_self), motion_id=motion_id)

    def make_windows(self) -> int:
        """Cut windows of every stored motion that has none (``[segments] windows = true``); returns how many."""
        return self.segments.make_windows()

    @limited
    def calibrated_radius(self, quantile: float | None = None) -> float:
        """The distance under which a share ``quantile`` (default: the configured
        ``radius_quantile``) of the pairs of stored motions fall, by the configured distance:
        a threshold that means the same on every feature, skeleton and distance (``radius =
        "auto"``). Measured over all pairs, or :data:`~engine.database.calibration.CALIBRATION_PAIRS`
        seeded random ones in a larger database; remembered until the database changes."""
        return self._calibration.radius(quantile)

    def search_codebook(self, codewords: np.ndarray, *, k: int | None = None, radius: float | str | None = None,
                        exclude: frozenset[int] = frozenset()) -> list[Match]:
        """Raw matches (id, distance) for a query codebook, without names: the benchmark path."""
        if self.index_cache.index is None:
            return []
        radius = None if radius is None else self._queries.resolved_radius(checked_radius(radius))
        return self.index_cache.search(codewords, k or self.settings.k, radius, self.distance, exclude)

    def info(self) -> dict:
        """Counts, layout and settings of the database (what ``biped info`` prints)."""
        return info.described(self.store, self.index_cache, self.segments.recorded(), self.settings)


def stored_preset(path: str | Path) -> str | None:
    """The preset the database at ``path`` was created with (None when it has none, or cannot
    be read: opening it later says what is wrong)."""
    try:
        store = open_store(path)
    except MotionError:
        return None
    try:
        return store.meta("preset")
    except MotionError:
        return None
    finally:
        store.close()


def read_stored(path: str | Path, motion_id: int) -> StoredMotion:
    """One stored motion of the database at ``path``, read without building its index."""
    store = open_store(path)
    try:
        return store.get(motion_id)
    finally:
        store.close()
