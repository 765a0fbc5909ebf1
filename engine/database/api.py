"""The library API: a motion database you can add to, query, list and remove from.

>>> from engine import MotionDatabase, synthetic
>>> with MotionDatabase.open(":memory:") as db:
...     ids = db.add_many(synthetic.named_set("30motions"))
...     hits = db.query_id(ids[0], k=3).hits
>>> [hit.label for hit in hits]  # doctest: +SKIP
['walk', 'walk', 'walk']

A :class:`MotionDatabase` joins the parts of :mod:`engine.database`: the store
(:mod:`engine.store`), the encoding of motions into codebooks (:mod:`.encoding`), the codeword
index kept equal to the store (:mod:`.index_cache`) and the radius calibration
(:mod:`.calibration`). Every change goes to the store first, in one transaction, and reaches
the index only once it is committed.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from engine.threads import limited
from engine.codebook.distances import get_distance, occupancy
from engine.codebook.quantize import Codebook, quantize
from engine.config import Settings
from engine.errors import (MotionError, CorruptDatabaseError, InvalidMotionError,
                           SkeletonMismatchError, SourceChangedError, SourceUnavailableError, UnknownMotionError)
from engine.features import FeatureSpec, state_vectors
from engine.motion import Motion
from engine.ingest import encoding
from engine.ingest.encoding import Batch
from engine.store import Layout, MotionRecord, MotionRow, MotionStore, StoredMotion, open_store
from engine.database import calibration, cascade, recipe, writes
from engine.database.index_cache import IndexCache
from engine.segments.hits import SegmentResult
from engine.segments.session import Segments
from engine.synthetic import SYNTHETIC_PREFIX
from indexes import CodewordIndex
from indexes.search import Match, SearchStats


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
        if self.stage:  # issue 13
            found["stage"] = self.stage
        return found


UPLOAD_PREFIX = "upload:"
"""What a motion uploaded to ``biped serve`` records as its source (``upload:NAME``): a name,
not a path; no file of any machine holds it (:mod:`engine.serve.uploads`)."""


def names_a_file(file: str) -> bool:
    """Whether a motion's recorded source names a file (not a generated clip or an upload),
    so the file at that path may be read back."""
    return bool(file) and not file.startswith((UPLOAD_PREFIX, SYNTHETIC_PREFIX))


def offers_source_file(row: MotionRow) -> bool:
    """Whether :meth:`MotionDatabase.source_file` may hand out a motion's file: its bytes are
    kept, or its source names a file (which must still hold the stored bytes)."""
    return row.file_kept or names_a_file(row.file)


@dataclass(frozen=True)
class SourceFile:
    """A stored motion's source file (issue 17): its recorded path, its bytes, and where they
    came from: ``"database"`` (kept with ``store.keep_files``) or ``"path"`` (read from the
    recorded path, whose bytes still hash to the stored content hash)."""

    motion_id: int
    path: str
    data: bytes
    origin: str

    @property
    def name(self) -> str:
        """The file's base name (what a download is called)."""
        return Path(self.path).name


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


RADIUS_KEY = "calibrated_radius"
"""Issue 15: the ``meta`` key of the calibrated radii of one database state (generation and
codebook digest), by distance and quantile; a change of the database makes them stale."""


class MotionDatabase:
    """A motion database on one store, searched through a codeword index."""

    def __init__(self, store: MotionStore, settings: Settings | None = None) -> None:
        self.store = store
        self.settings = settings or Settings()
        self._recipe_accepted: tuple[Settings, str] | None = None
        """The settings and recorded recipe text :meth:`check_recipe` last found to agree."""
        self.cascade = cascade.Cascade(self)  # issue 13: EMD first stage and re-rank (engine/database/cascade.py)
        self._calibration = calibration.Calibration()
        self.index_cache = IndexCache(store, lambda: self.settings)
        self.index_cache.sync()
        self.segments = Segments(self)  # issue 16: windows and segment search (engine/segments/)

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
            baseline = Settings(preset=store.meta("preset") or "paper").with_preset()
            if store.count() > 0:  # issue 15: the database's one codebook recipe
                settings = recipe.adopt(settings or baseline, recipe.parse(store.meta(recipe.RECIPE_KEY)),
                                        None if settings is None else baseline)
            elif settings is None:
                settings = baseline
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
        self.distance = get_distance(cascade.index_distance_name(settings.distance))  # issue 13

    # -- the recipe (issue 15) ------------------------------------------------------------
    def recipe(self) -> dict | None:
        """The recorded codebook recipe (None while the database is empty or has none)."""
        return recipe.parse(self._recipe_text())

    def _recipe_text(self) -> str | None:
        return self.store.meta(recipe.RECIPE_KEY) if self.store.count() else None

    def check_recipe(self) -> None:
        """ConfigError when the settings ask for another recipe than the database's. Checked
        once for the same settings and recorded text (a parallel ingest asks before every
        file, issue 18)."""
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
        windows_before = self.segments.before_write()  # issue 16: its windows go in the same transaction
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
        """The source file of a stored motion (issue 17): the bytes kept in the database
        (``store.keep_files``), else the file at its recorded path when its bytes still hash to
        the stored content hash. UnknownMotionError for an id not stored;
        SourceUnavailableError when neither is there (a generated clip and an upload name no
        file: their recorded source is never opened), SourceChangedError when the file at the
        recorded path holds other bytes now. The one place that decides where a motion's file
        comes from (``biped serve`` hands out what it returns)."""
        source = self.store.source(int(motion_id))
        if source.data is not None:
            return SourceFile(source.id, source.file, source.data, "database")
        from engine.ingest import read_limited
        from engine.store import shown_text

        shown = shown_text(source.file) or "(none)"
        hint = "; add files with store.keep_files on to keep their bytes in the database"
        if not names_a_file(source.file):
            why = "it was uploaded to the server" if source.file.startswith(UPLOAD_PREFIX) else \
                "it was not read from a file"
            raise SourceUnavailableError(f"motion {source.id} has no source file to hand out: {why}, and its bytes"
                                         f" were not kept{hint}")
        try:
            data = read_limited(source.file)
        except (MotionError, OSError):
            raise SourceUnavailableError(f"motion {source.id} has no source file to hand out: its bytes were not kept"
                                         f" and its recorded path {shown} cannot be read{hint}") from None
        if hashlib.sha256(data).hexdigest() != source.content_hash:
            raise SourceChangedError(f"motion {source.id}'s source file {shown} holds other bytes than when it was"
                                     f" stored, and its bytes were not kept{hint}")
        return SourceFile(source.id, source.file, data, "path")

    @limited
    def query(self, motion: Motion, *, k: int | None = None, radius: float | str | None = None) -> QueryResult:
        """Motions nearest to ``motion``: the top ``k``, or all within ``radius`` (a distance,
        or "auto" for :meth:`calibrated_radius`; default: top-k with the configured k)."""
        motion = self.with_joint_map(motion)
        self._check_layout(motion, "query")
        self.check_recipe()
        self.index_cache.check_fresh()
        started = time.perf_counter()
        if cascade.active(self.settings):  # issue 13
            vectors = state_vectors(motion, self.feature(motion))
            book = quantize(vectors, self.settings.quantizer)
            weights = occupancy(book.assignment, len(book.codewords))
            return self._cascade(vectors, book.codewords, weights, k, radius, frozenset(), started)
        book = self.codebook(motion)
        return self._search(book.codewords, k, radius, frozenset(), started)

    @limited
    def query_id(self, motion_id: int, *, k: int | None = None, radius: float | str | None = None,
                 include_self: bool = False) -> QueryResult:
        """Query with a stored motion's own codebook; the motion itself is left out of the
        hits unless ``include_self``."""
        motion_id = int(motion_id)
        self.check_recipe()
        cache = self.index_cache
        cache.check_fresh()
        if not cache.holds(motion_id):
            raise UnknownMotionError(f"no motion with id {motion_id} in {self.store.path}")
        started = time.perf_counter()
        exclude = frozenset() if include_self else frozenset({motion_id})
        if cascade.active(self.settings):  # issue 13
            state = self.cascade.state()
            return self._cascade(state.vectors[motion_id], np.array(cache.codewords(motion_id)),
                                 state.weights[motion_id], k, radius, exclude, started)
        return self._search(np.array(cache.codewords(motion_id)), k, radius, exclude, started)

    # -- segment search (issue 16: engine/segments/, docs/segments.md) --------------------------
    @limited
    def query_segments(self, motion: Motion, *, k: int | None = None, radius: float | None = None,
                       start_s: float | None = None, end_s: float | None = None,
                       per_motion: int | None = None) -> SegmentResult:
        """The windows of stored motions nearest to ``motion`` (or to its keyframes from
        ``start_s`` to ``end_s``): the top ``k`` hits or all within ``radius``, overlapping
        windows of one motion merged into the best one (``per_motion``: how many
        non-overlapping hits a motion may give; default ``[segments] per_motion``). Exact: the
        windows a brute force over every window codebook ranks first, suppressed the same way."""
        return self.segments.query_motion(motion, k=k, radius=radius, start_s=start_s, end_s=end_s,
                                          per_motion=per_motion)

    def query_segments_file(self, path: str | Path, *, k: int | None = None, radius: float | None = None,
                            start_s: float | None = None, end_s: float | None = None, per_motion: int | None = None,
                            amc_fps: float | None = None) -> SegmentResult:
        """:meth:`query_segments` with the motion of a file, cut by the database's recipe."""
        return self.query_segments(self.load_file(path, amc_fps=amc_fps)[0], k=k, radius=radius, start_s=start_s,
                                   end_s=end_s, per_motion=per_motion)

    @limited
    def query_segments_id(self, motion_id: int, *, k: int | None = None, radius: float | None = None,
                          start_s: float | None = None, end_s: float | None = None, per_motion: int | None = None,
                          include_self: bool = False) -> SegmentResult:
        """:meth:`query_segments` with a stored motion (its windows left out unless ``include_self``)."""
        return self.segments.query_id(int(motion_id), k=k, radius=radius, start_s=start_s, end_s=end_s,
                                      per_motion=per_motion, include_self=include_self)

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
        quantile = self.settings.radius_quantile if quantile is None else quantile
        quantile = calibration.check_quantile(quantile)
        cache = self.index_cache
        cache.check_fresh()

        def measure() -> np.ndarray:
            return calibration.pair_distances(list(cache.rows()), cache.codewords, self.distance, self.store.path,
                                              searchable=cache.index is not None)

        if cascade.active(self.settings):  # issue 13: the quantile of the cascade's final distance
            return self._calibration.radius(quantile, ("cascade",) + self.cascade.key(), self.cascade.pair_values)
        state = {"generation": cache.generation, "digest": cache.content}
        name = f"{self.distance.name}:{float(quantile)!r}"
        saved = self._saved_radii(state)
        if name in saved:  # issue 15: measured once per database state, kept in the file
            return float(saved[name])
        radius = self._calibration.radius(quantile, (cache.generation, self.distance.name), measure)
        if not self.store.read_only:  # a read-only database keeps it in memory only
            try:
                self.store.set_meta(RADIUS_KEY, json.dumps({**state, "radii": {**saved, name: radius}}))
            except MotionError:  # busy: the next command measures it again
                pass
        return radius

    def _saved_radii(self, state: dict) -> dict:
        """The calibrated radii stored for this database state (``distance:quantile`` -> radius)."""
        try:
            saved = json.loads(self.store.meta(RADIUS_KEY) or "{}")
        except ValueError:
            return {}
        if not isinstance(saved, dict) or any(saved.get(k) != v for k, v in state.items()):
            return {}
        radii = saved.get("radii")
        return {k: v for k, v in radii.items() if isinstance(v, (int, float))} if isinstance(radii, dict) else {}

    def _asked(self, k: int | None, radius: float | str | None) -> tuple[int | None, float | str | None]:
        """The query asked for: ``k`` or ``radius`` (not both; k an integer >= 1), else the
        settings' default (a threshold query by ``settings.radius`` when ``settings.threshold``)."""
        if k is not None and radius is not None:
            raise InvalidMotionError("give k or radius, not both")
        if k is not None and (isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1):
            raise InvalidMotionError(f"k must be an integer >= 1, got {k!r}")
        if k is None and radius is None and self.settings.threshold:
            return None, self.settings.radius
        return k, radius

    def _radius(self, radius: float | str | None) -> float | None:
        """A radius given as a number, or "auto" (the calibrated one)."""
        if radius is None:
            return None
        if radius == "auto":
            return self.calibrated_radius()
        if isinstance(radius, bool) or not isinstance(radius, (int, float, np.floating)) or not radius >= 0:
            raise InvalidMotionError(f"radius must be a number >= 0 or \"auto\", got {radius!r}")
        return float(radius)

    def search_codebook(self, codewords: np.ndarray, *, k: int | None = None, radius: float | str | None = None,
                        exclude: frozenset[int] = frozenset()) -> list[Match]:
        """Raw matches (id, distance) for a query codebook, without names: the benchmark path."""
        if self.index_cache.index is None:
            return []
        radius = self._radius(radius)
        return self.index_cache.search(codewords, k or self.settings.k, radius, self.distance, exclude)

    def _search(self, codewords: np.ndarray, k: int | None, radius: float | str | None,
                exclude: frozenset[int], started: float) -> QueryResult:
        k, radius = self._asked(k, radius)
        radius = self._radius(radius)
        matches, stats, rows = self.index_cache.answer(codewords, k or self.settings.k, radius, self.distance,
                                                       exclude)
        elapsed_ms = 1e3 * (time.perf_counter() - started)
        hits = [Hit(m.motion_id, rows[m.motion_id].name, rows[m.motion_id].label, m.distance) for m in matches]
        return QueryResult(hits, self.settings.backend, elapsed_ms, stats, radius)

    def _cascade(self, vectors: np.ndarray, codewords: np.ndarray, weights: np.ndarray, k: int | None,
                 radius: float | str | None, exclude: frozenset[int], started: float) -> QueryResult:
        """A query through the cascade (issue 13): its stages rank, the rows name the hits."""
        k, radius = self._asked(k, radius)
        radius = self._radius(radius)
        matches = self.cascade.search(vectors, codewords, weights, k=None if radius is not None else (k or self.settings.k),
                                      radius=radius, exclude=exclude)
        rows = self.index_cache.rows()
        hits = [Hit(m.motion_id, rows[m.motion_id].name, rows[m.motion_id].label, m.distance, m.stage)
                for m in matches if m.motion_id in rows]
        elapsed_ms = 1e3 * (time.perf_counter() - started)
        return QueryResult(hits, self.settings.backend, elapsed_ms, SearchStats(), radius)

    def info(self) -> dict:
        """Counts, layout and settings of the database (what ``biped info`` prints)."""
        rows = self.list()
        labels: dict[str, int] = {}
        for row in rows:
            labels[row.label] = labels.get(row.label, 0) + 1
        layout = self.store.layout()
        index, path = self.index_cache.index, self.index_path
        return {
            "path": self.store.path, "database_id": self.store.database_id, "generation": self.store.generation,
            "motions": len(rows), "codewords": sum(r.n_codewords for r in rows),
            "keyframes": sum(r.n_keyframes for r in rows), "labels": labels,
            "layout": None if layout is None else layout.to_dict(), "rigs": self.store.rigs(),
            "preset": self.store.meta("preset"), "backend": self.settings.backend,
            "index": index.describe() if index is not None else f"{self.settings.backend}: empty",
            "index_file": str(path) if path else None, "index_status": self.index_status,
            "kept_files": dict(zip(("count", "bytes"), self.store.kept_files())),  # issue 17: store.keep_files
            "segments": self._segments_info(),  # issue 16
        }

    def _segments_info(self) -> dict:
        """Windows kept (count and spec) and the segment-query settings, for :meth:`info`."""
        spec = self.segments.recorded()
        asked = self.settings.segments
        return {"windows": self.store.window_count(), "window_spec": None if spec is None else spec.to_dict(),
                "asked": {"windows": asked.windows, "window_s": asked.window_s, "hop_s": asked.hop_s,
                          "per_motion": asked.per_motion}}


def stored_preset(path: str | Path) -> str | None:
    """The preset the database at ``path`` was created with (None when it has none, or cannot
    be read: opening it later says what is wrong)."""
    from engine.errors import MotionError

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
