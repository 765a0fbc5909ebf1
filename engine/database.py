"""The library API: a motion database you can add to, query, list and remove from.

>>> from engine import MotionDatabase, synthetic
>>> with MotionDatabase.open(":memory:") as db:
...     ids = db.add_many(synthetic.named_set("30motions"))
...     hits = db.query_id(ids[0], k=3).hits
>>> [hit.label for hit in hits]  # doctest: +SKIP
['walk', 'walk', 'walk']

A :class:`MotionDatabase` joins three parts: the SQLite store (:mod:`engine.store`), the
quantizer that turns state vectors into codebooks (:mod:`engine.quantize`), and a codeword
index (:mod:`indexes`) rebuilt from the store when the database is opened. Every change goes
to the store first, in one transaction, and reaches the index only once it is committed.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from engine import progress
from engine.config import Settings
from engine.distances import get_distance
from engine.errors import (ConfigError, CorruptDatabaseError, DatabaseBusyError, IndexFileError, InvalidMotionError, MotionError,
                           SkeletonMismatchError, UnknownMotionError)
from engine.features import FeatureSpec, resolve_feature, state_vectors
from engine.motion import Motion
from engine.quantize import Codebook, quantize
from engine.search import Match, SearchStats, top_k, within_radius
from engine.store import MotionRecord, MotionRow, MotionStore, StoredMotion
from indexes import CodewordIndex, backend_class

log = logging.getLogger(__name__)

CALIBRATION_PAIRS = 20_000
"""Pairs of stored motions measured to calibrate ``radius = "auto"`` in a large database."""

#: Largest magnitude a state-vector value may have: far beyond any angle or position, and small
#: enough that float32 codewords and the squared distances of every back-end stay finite.
MAX_ABS_STATE = 1e9

#: Searches before a query gives up on a database that another process keeps changing under it.
_SEARCH_ATTEMPTS = 5


@dataclass(frozen=True)
class Hit:
    """One retrieved motion."""

    id: int
    name: str
    label: str
    distance: float

    def to_dict(self) -> dict:
        return {"id": self.id, "name": self.name, "label": self.label, "distance": self.distance}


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


class MotionDatabase:
    """A motion database on one SQLite file, searched through a codeword index."""

    def __init__(self, store: MotionStore, settings: Settings | None = None) -> None:
        self.store = store
        self.settings = settings or Settings()
        self.distance = get_distance(self.settings.distance)
        self._rows: dict[int, MotionRow] = {}
        self.index_status = ""
        self._index_dirty = False
        self._generation = -1
        self._content = ""
        """The codebook digest of the state the index holds (``MotionStore.state``)."""
        self._calibration: tuple[tuple, np.ndarray] | None = None
        self.index: CodewordIndex | None = None
        self._sync_index()

    @classmethod
    def open(cls, path: str | Path, settings: Settings | None = None, *, create: bool = False) -> MotionDatabase:
        """Open (or with ``create``, create) the database at ``path``; ``":memory:"`` works.
        Without ``settings``, those of the preset the database was created with. A new
        database records the preset of its settings."""
        store = MotionStore.open(path, create=create)
        try:
            if settings is None:
                settings = Settings(preset=store.meta("preset") or "paper").with_preset()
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
        finally:
            self.store.close()

    def __enter__(self) -> MotionDatabase:
        return self

    def __exit__(self, exc_type: type | None, *exc: object) -> None:
        if exc_type is not None and issubclass(exc_type, CorruptDatabaseError):
            self.store.close()  # write nothing beside a damaged database, not even its index
            return
        self.close()

    # -- layout -------------------------------------------------------------------------
    @property
    def dimension(self) -> int | None:
        layout = self.store.layout()
        return None if layout is None else int(layout["dimension"])

    def feature(self, motion: Motion | None = None) -> FeatureSpec:
        """The feature spec state vectors are computed with: the configured one, except that
        an expmap reference still to be fitted (``"first-motion"``) is the database's fitted
        one, or, in an empty database, fitted on ``motion``."""
        spec = self.settings.feature
        if spec.resolved:
            return spec
        stored = self.store.layout()
        if stored is not None and spec.accepts(stored["feature"]):
            return FeatureSpec.from_dict(stored["feature"])
        if motion is None:
            return spec
        return resolve_feature(spec, motion)

    def _layout_of(self, motion: Motion, feature: FeatureSpec | None = None) -> dict:
        feature = feature or self.feature(motion)
        return {"skeleton": motion.skeleton.name, "layout_hash": motion.skeleton.layout_hash,
                "dof": motion.skeleton.dof, "feature": feature.to_dict(),
                "dimension": feature.dimension(motion.skeleton)}

    def _check_layout(self, motion: Motion, what: str) -> None:
        if not isinstance(motion, Motion):
            raise InvalidMotionError(f"{what} must be an engine.motion.Motion, got {type(motion).__name__}")
        stored = self.store.layout()
        if stored is None:
            return
        mine = self._layout_of(motion, self.feature(motion))
        if mine["dof"] != stored["dof"]:
            raise SkeletonMismatchError(
                f"{what} has {mine['dof']} DOF but the database skeleton {stored['skeleton']!r} has {stored['dof']}")
        if mine["layout_hash"] != stored["layout_hash"]:
            raise SkeletonMismatchError(
                f"{what} uses skeleton {motion.skeleton.name!r}, whose joints or axes differ from the"
                f" database skeleton {stored['skeleton']!r}")
        if not FeatureSpec.from_dict(mine["feature"]).accepts(stored["feature"]):
            raise SkeletonMismatchError(
                f"{what} would use feature {_describe_feature(mine['feature'])} but the database holds"
                f" {_describe_feature(stored['feature'])} motions; use the database's feature kind"
                " (or another database)")

    # -- writes -------------------------------------------------------------------------
    def codebook(self, motion: Motion) -> Codebook:
        """The codebook of a motion under this database's quantizer settings."""
        return quantize(state_vectors(motion, self.feature(motion)), self.settings.quantizer)

    def _record(self, motion: Motion, digest: str | None, feature: FeatureSpec) -> MotionRecord:
        vectors = state_vectors(motion, feature)
        if not np.all(np.abs(vectors) <= MAX_ABS_STATE):  # also false for NaN
            raise InvalidMotionError(
                f"motion {motion.name!r}: its {feature.kind} state vectors hold values beyond ±{MAX_ABS_STATE:g}"
                " (or not finite); nothing was stored")
        book = quantize(vectors, self.settings.quantizer)
        return MotionRecord(
            name=motion.name or "unnamed", label=motion.label, file=motion.source, skeleton=motion.skeleton,
            feature=feature.to_dict(), times_s=motion.times_s, state_vectors=vectors,
            content_hash=digest or motion_content_hash(motion), codewords=book.codewords, index_sequence=book.assignment,
            distortion=book.distortion, quantizer=book.params.to_dict())

    def add(self, motion: Motion, *, content_hash: str | None = None) -> int:
        """Store one motion and its codebook; returns its id (``number_animation``).

        ``content_hash`` is what recognises a re-import (:meth:`find`): by default a digest
        of the motion itself; a file ingest passes the SHA-256 of the file's bytes."""
        return self.add_many([motion], content_hashes=None if content_hash is None else [content_hash])[0]

    def add_many(self, motions: Iterable[Motion], *, progress: Callable[[int], None] | None = None,
                 content_hashes: Iterable[str | None] | None = None) -> list[int]:
        """Store several motions in one transaction (all or none); returns their ids.
        ``content_hashes``, one per motion (None for the default), as in :meth:`add`."""
        motions = list(motions)
        if not motions:
            return []
        digests = [None] * len(motions) if content_hashes is None else list(content_hashes)
        if len(digests) != len(motions):
            raise InvalidMotionError(f"{len(digests)} content hashes for {len(motions)} motions")
        first = motions[0]
        self._check_layout(first, f"motion {first.name!r}" if isinstance(first, Motion) else "motion")
        feature = self.feature(first)
        layout = self.store.layout() or self._layout_of(first, feature)
        records = []
        for motion, digest in zip(motions, digests):
            self._check_layout(motion, f"motion {motion.name!r}" if isinstance(motion, Motion) else "motion")
            if self._layout_of(motion)["layout_hash"] != layout["layout_hash"]:
                raise SkeletonMismatchError(f"motion {motion.name!r} uses a skeleton layout that differs from the others in this batch")
            records.append(self._record(motion, digest, feature))
            if progress:
                progress(1)
        self._check_fresh()
        previous = self._generation
        ids = self.store.add_many(records, layout=layout)
        try:
            for motion_id, record in zip(ids, records):
                self._index_add(motion_id, record.codewords)
            self._after_write(previous)
        except Exception as exc:  # committed: the motions are in; only the index is behind
            self._index_failed(exc, f"motion(s) {', '.join(map(str, ids))} stored")
        return ids

    def remove(self, motion_id: int) -> None:
        """Delete one motion (its codebook and codewords go with it)."""
        self._check_fresh()
        previous = self._generation
        self.store.remove(int(motion_id))
        try:
            if self.index is not None and int(motion_id) in self.index.table:
                self.index.remove(int(motion_id))
            self._after_write(previous)
        except Exception as exc:  # committed: the motion is gone; only the index is behind
            self._index_failed(exc, f"motion {int(motion_id)} removed")

    def _index_failed(self, exc: Exception, done: str) -> None:
        """A change is committed but the index could not follow it: say so in one note and
        rebuild the index from the database before it answers anything again."""
        log.warning("%s, but the %s index could not be updated (%s: %s); it is rebuilt from the database"
                    " before the next query", done, self.settings.backend, type(exc).__name__, exc)
        self.index, self._generation, self._content = None, -1, ""
        self._index_dirty = False
        self._rows.clear()

    def _index_add(self, motion_id: int, codewords: np.ndarray) -> None:
        if self.index is None:
            self.index = self._new_index(codewords.shape[1])
        self.index.add(motion_id, codewords)

    def _new_index(self, dim: int) -> CodewordIndex:
        """An empty index of the configured back-end; options it cannot take are a ConfigError
        (a config file can name any option: it must not end in a traceback)."""
        cls = backend_class(self.settings.backend)
        try:
            return cls(dim, **self.settings.backend_options)
        except (TypeError, ValueError, OverflowError) as exc:
            if isinstance(exc, MotionError):
                raise
            raise ConfigError(f"back-end {self.settings.backend!r} cannot take options"
                              f" {self.settings.backend_options}: {exc}") from None

    def _after_write(self, previous_generation: int) -> None:
        """Our change is in the index; if another process wrote in between, re-sync."""
        self._index_dirty = True
        self._rows.clear()
        if self.store.written_generation == previous_generation + 1:
            self._generation = self.store.written_generation
            self._content = self.store.written_digest or ""
        else:
            self._sync_index()

    # -- the index file -----------------------------------------------------------------
    @property
    def index_path(self) -> Path | None:
        """Where this back-end's index is saved: beside the database (None for :memory:)."""
        if self.store.path == ":memory:":
            return None
        return Path(f"{self.store.path}.{self.settings.backend}.index")

    def _token(self, generation: int) -> str:
        options = json.dumps(self.settings.backend_options, sort_keys=True)
        return f"{self.store.database_id}:{generation}:{options}"

    def save_index(self) -> Path | None:
        """Write the index file now if it is newer than the saved one; returns its path."""
        path = self.index_path
        if path is None or self.index is None or not self._index_dirty or self.store.read_only:
            return None  # (a read-only database: the index lives in memory only)
        if self.store.generation != self._generation:
            return None  # someone else wrote since: the next open rebuilds anyway
        try:
            self.index.save(path, token=self._token(self._generation), content=self._content)
        except OSError as exc:
            log.warning("could not save the index to %s (%s); it will be rebuilt next time", path, exc)
            return None
        self._index_dirty = False
        return path

    def _sync_index(self) -> None:
        """Make the in-memory index match the database: load the saved index file if it is
        current and sound, otherwise rebuild it from the database (saying why)."""
        generation, content = self.store.state()
        dimension = self.dimension
        self._rows.clear()
        self._content = content
        if dimension is None:
            # validate the back-end name and options now, not at the first add
            self._new_index(1)
            self.index, self._generation, self.index_status = None, generation, "empty"
            return
        cls = backend_class(self.settings.backend)
        path = self.index_path
        if path is not None and path.exists():
            try:
                index = cls.load(path, token=self._token(generation), content=content)
                if index.dim != dimension or index.n_motions != self.store.count():
                    raise IndexFileError(f"index file {path} does not match the database")
                self.index, self._generation, self.index_status = index, generation, "loaded"
                self._index_dirty = False
                return
            except IndexFileError as exc:
                log.warning("%s; rebuilding it from the database", exc)
                self.index_status = "rebuilt"
        else:
            self.index_status = "built"
        started = time.perf_counter()
        index = self._new_index(dimension)
        codebooks = []
        with progress.progress(self.store.count(), f"reading codebooks for the {self.settings.backend} index") as bar:
            for item in self.store.codebooks():
                codebooks.append(item)
                bar.update(1)
        with progress.progress(None, f"building the {self.settings.backend} index of {len(codebooks)} motions"):
            index.build(codebooks)
        log.debug("built %s index over %d motions in %.1f ms", self.settings.backend, index.n_motions,
                  1e3 * (time.perf_counter() - started))
        self.index, self._generation = index, generation
        self._index_dirty = True

    def _check_fresh(self) -> None:
        if self.store.generation != self._generation:
            log.info("the database changed since the index was read; re-reading it")
            self._sync_index()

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
            content_hash = motion_content_hash(motion)
        return self.store.find_by_hash(content_hash)

    def get(self, motion_id: int) -> StoredMotion:
        """One stored motion with its state vectors and codebook."""
        return self.store.get(int(motion_id))

    def query(self, motion: Motion, *, k: int | None = None, radius: float | str | None = None) -> QueryResult:
        """Motions nearest to ``motion``: the top ``k``, or all within ``radius`` (a distance,
        or "auto" for :meth:`calibrated_radius`; default: top-k with the configured k)."""
        self._check_layout(motion, "query")
        self._check_fresh()
        started = time.perf_counter()
        book = self.codebook(motion)
        return self._search(book.codewords, k, radius, frozenset(), started)

    def query_id(self, motion_id: int, *, k: int | None = None, radius: float | str | None = None,
                 include_self: bool = False) -> QueryResult:
        """Query with a stored motion's own codebook; the motion itself is left out of the
        hits unless ``include_self``."""
        motion_id = int(motion_id)
        self._check_fresh()
        if self.index is None or motion_id not in self.index.table:
            raise UnknownMotionError(f"no motion with id {motion_id} in {self.store.path}")
        started = time.perf_counter()
        exclude = frozenset() if include_self else frozenset({motion_id})
        return self._search(np.array(self.index.codewords(motion_id)), k, radius, exclude, started)

    def calibrated_radius(self, quantile: float | None = None) -> float:
        """The distance under which a share ``quantile`` (default: the configured
        ``radius_quantile``) of the pairs of stored motions fall, by the configured distance:
        a threshold that means the same on every feature, skeleton and distance (``radius =
        "auto"``). Measured over all pairs, or :data:`CALIBRATION_PAIRS` seeded random ones in
        a larger database; remembered until the database changes."""
        quantile = self.settings.radius_quantile if quantile is None else quantile
        if isinstance(quantile, bool) or not isinstance(quantile, (int, float)) or not 0 < quantile < 1:
            raise InvalidMotionError(f"quantile must be a number between 0 and 1 (exclusive), got {quantile!r}")
        self._check_fresh()
        key = (self._generation, self.distance.name)
        if self._calibration is None or self._calibration[0] != key:
            self._calibration = (key, self._pair_distances())
        return float(np.quantile(self._calibration[1], quantile, method="inverted_cdf"))

    def _pair_distances(self) -> np.ndarray:
        ids = sorted(self._row_cache())
        n = len(ids)
        if self.index is None or n < 2:
            raise InvalidMotionError(f"a calibrated radius needs at least 2 stored motions; {self.store.path} has {n}")
        if n * (n - 1) // 2 <= CALIBRATION_PAIRS:
            firsts, seconds = np.triu_indices(n, 1)
        else:
            rng = np.random.default_rng(0)
            firsts = rng.integers(n, size=CALIBRATION_PAIRS)
            seconds = rng.integers(n - 1, size=CALIBRATION_PAIRS)
            seconds += seconds >= firsts
        values = []
        for first in np.unique(firsts):
            others = seconds[firsts == first]
            values.append(self.distance.many(self.index.codewords(ids[first]),
                                             [self.index.codewords(ids[j]) for j in others]))
        return np.concatenate(values)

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
        if self.index is None:
            return []
        radius = self._radius(radius)
        if radius is not None:
            return within_radius(self.index, codewords, radius, self.distance, exclude)
        return top_k(self.index, codewords, k or self.settings.k, self.distance, exclude)

    def _search(self, codewords: np.ndarray, k: int | None, radius: float | None,
                exclude: frozenset[int], started: float) -> QueryResult:
        if k is not None and radius is not None:
            raise InvalidMotionError("give k or radius, not both")
        radius = self._radius(radius)
        for _ in range(_SEARCH_ATTEMPTS):
            stats = SearchStats()
            if self.index is None:
                matches = []
            elif radius is not None:
                matches = within_radius(self.index, codewords, radius, self.distance, exclude, stats)
            else:
                matches = top_k(self.index, codewords, k or self.settings.k, self.distance, exclude, stats)
            rows = self._row_cache()
            if any(m.motion_id not in rows for m in matches):
                self._rows.clear()  # names read before another process added a motion
                rows = self._row_cache()
            if all(m.motion_id in rows for m in matches):
                break
            # another process removed a hit after the index was read: answer from a newer state
            self._sync_index()
        else:
            raise DatabaseBusyError(f"database {self.store.path} changed during each of {_SEARCH_ATTEMPTS}"
                                    " attempts to answer the query; try again")
        elapsed_ms = 1e3 * (time.perf_counter() - started)
        hits = [Hit(m.motion_id, rows[m.motion_id].name, rows[m.motion_id].label, m.distance) for m in matches]
        return QueryResult(hits, self.settings.backend, elapsed_ms, stats, radius)

    def _row_cache(self) -> dict[int, MotionRow]:
        if not self._rows:
            self._rows = {row.id: row for row in self.store.rows()}
        return self._rows

    def info(self) -> dict:
        """Counts, layout and settings of the database (what ``biped info`` prints)."""
        rows = self.list()
        labels: dict[str, int] = {}
        for row in rows:
            labels[row.label] = labels.get(row.label, 0) + 1
        return {
            "path": self.store.path, "database_id": self.store.database_id, "generation": self.store.generation,
            "motions": len(rows), "codewords": sum(r.n_codewords for r in rows),
            "keyframes": sum(r.n_keyframes for r in rows), "labels": labels, "layout": self.store.layout(),
            "preset": self.store.meta("preset"), "backend": self.settings.backend,
            "index": self.index.describe() if self.index is not None else f"{self.settings.backend}: empty",
            "index_file": str(self.index_path) if self.index_path else None, "index_status": self.index_status,
        }


def _describe_feature(feature: dict) -> str:
    params = feature.get("params") or {}
    shown = ", ".join(f"{k}=" + (f"fitted ({len(v)} joints)" if isinstance(v, dict) else f"{v}")
                      for k, v in sorted(params.items()) if v or k not in ("velocity_horizon_s", "column_weights"))
    return f"{feature.get('kind')!r}" + (f" ({shown})" if shown else "")


def motion_content_hash(motion: Motion) -> str:
    """Digest of what makes a motion: skeleton layout, keyframe times and angles (the default
    content hash; a file ingest stores the SHA-256 of the file's bytes instead)."""
    digest = hashlib.sha256(motion.skeleton.layout_hash.encode())
    digest.update(np.ascontiguousarray(motion.times_s, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(motion.angles_deg, dtype=np.float64).tobytes())
    return digest.hexdigest()


#: The default content hash (kept under its first name).
content_hash = motion_content_hash
