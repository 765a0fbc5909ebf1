"""The codeword index of a database: its lifecycle, its file, and the one error seam.

:class:`IndexCache` keeps the in-memory index equal to the store: it loads the saved index
file when it is current and sound (same database id, generation, back-end options and
codebook digest), rebuilds it from the store otherwise (saying why, with progress), follows
every committed add and remove, re-syncs when another process wrote in between, and saves
the file (``DB.<backend>.index``, where the store keeps its files) when it changed.

The index layer (:mod:`indexes`) raises its own exceptions (:mod:`indexes.errors`); this is
the one place where they become the engine's (:func:`index_errors`), with their messages.
The file's token (``database id:generation:options``) is private to this module:
:func:`read_saved` says what a saved file holds, for ``biped check``.
"""

from __future__ import annotations

import json
import logging
import os
import re
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from engine import progress
from engine.settings import Settings
from engine.errors import (BackendUnavailableError, ConfigError, DatabaseBusyError, IndexFileError,
                           InvalidMotionError, MotionError, UnknownBackendError, UnknownMotionError)
from engine.store import MotionRow, MotionStore, sidecar_files
from indexes import CodewordIndex, backend_class
from indexes import errors as index_layer
from indexes.persist import read_index_file
from indexes.search import Match, SearchStats, SetDistance

log = logging.getLogger(__name__)

#: Searches before a query gives up on a database that another process keeps changing under it.
SEARCH_ATTEMPTS = 5

_INDEX_SUFFIX = ".index"
#: What a back-end name looks like (no dot): ``DB.backup-...`` files and their own indexes are not ours.
_BACKEND_NAME = re.compile(r"[A-Za-z0-9_-]+")
# what an index save's temporary file is named (a sharded index's parts, ``.part-S-of-N``, too)
_LEFTOVER_NAME = re.compile(r"[A-Za-z0-9_-]+\.index(\.part-\d+-of-\d+)?(\.[^.]+)?\.tmp")


# -- the error seam ----------------------------------------------------------------------------
def translated(exc: index_layer.IndexLayerError) -> MotionError:
    """The engine error an index-layer error stands for, with the same message."""
    message = str(exc)
    if isinstance(exc, index_layer.UnknownBackendError):
        return UnknownBackendError(message)
    if isinstance(exc, index_layer.IndexOptionError):
        return ConfigError(message)
    if isinstance(exc, index_layer.BackendUnavailableError):
        return BackendUnavailableError(message)
    if isinstance(exc, index_layer.IndexFileError):
        return IndexFileError(message)
    if isinstance(exc, index_layer.ShardUnavailableError):  # a sharded index's Ray cluster
        return BackendUnavailableError(message)
    if isinstance(exc, index_layer.UnknownMotionIdError):
        return UnknownMotionError(message)
    return InvalidMotionError(message)  # CodebookError, and any other


@contextmanager
def index_errors() -> Iterator[None]:
    """Run index-layer calls: their errors come out as the engine's."""
    try:
        yield
    except index_layer.IndexLayerError as exc:
        raise translated(exc) from None


def backend(name: str) -> type[CodewordIndex]:
    """The index class of back-end ``name`` (UnknownBackendError, BackendUnavailableError)."""
    with index_errors():
        return backend_class(name)


def backend_options(name: str) -> list[str]:
    """The options back-end ``name``'s constructor takes (``[index.options]``), sorted."""
    import inspect

    parameters = inspect.signature(backend(name).__init__).parameters
    return sorted(p.name for p in parameters.values() if p.name not in ("self", "dim")
                  and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))


def check_backend_options(name: str, options: dict) -> None:
    """ConfigError for an option back-end ``name`` does not have, listing the valid ones
    (before any index file is read, so no misleading note comes first)."""
    valid = backend_options(name)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ConfigError(f"back-end {name!r} has no option(s) {unknown} in [index.options]; valid:"
                          f" {', '.join(valid) or 'none'}")


def new_index(name: str, options: dict, dim: int) -> CodewordIndex:
    """An empty index of back-end ``name``; options it cannot take are a ConfigError (a config
    file can name any option: it must not end in a traceback)."""
    cls = backend(name)
    check_backend_options(name, options)
    try:
        with index_errors():
            return cls(dim, **options)
    except (TypeError, ValueError, OverflowError) as exc:
        if isinstance(exc, MotionError):
            raise
        raise ConfigError(f"back-end {name!r} cannot take options {options}: {exc}") from None


# -- the files -------------------------------------------------------------------------------
def index_file(store: MotionStore, backend_name: str) -> Path | None:
    """Where ``backend_name``'s index of ``store`` is saved (None: the store keeps no files)."""
    return store.sidecar_path(f"{backend_name}{_INDEX_SUFFIX}")


def _indexes(found: dict[str, Path]) -> dict[str, Path]:
    named = {suffix[: -len(_INDEX_SUFFIX)]: file for suffix, file in found.items()}
    return {name: file for name, file in named.items() if _BACKEND_NAME.fullmatch(name) and file.is_file()}


def _leftovers(found: dict[str, Path]) -> list[Path]:
    return [file for suffix, file in found.items() if _LEFTOVER_NAME.fullmatch(suffix) and file.is_file()]


def saved_indexes(store: MotionStore) -> dict[str, Path]:
    """The saved index files of ``store``: back-end name -> file."""
    return _indexes(store.sidecar_files(f"*{_INDEX_SUFFIX}"))


def saved_leftovers(store: MotionStore) -> list[Path]:
    """Temporary files an interrupted index save left beside ``store``."""
    return _leftovers(store.sidecar_files(f"*{_INDEX_SUFFIX}*.tmp"))


def index_files(location: str | os.PathLike) -> dict[str, Path]:
    """The saved index files of the database at ``location``: back-end name -> file."""
    return _indexes(sidecar_files(location, f"*{_INDEX_SUFFIX}"))


def leftover_files(location: str | os.PathLike) -> list[Path]:
    """Temporary files an interrupted index save left beside the database at ``location``."""
    return _leftovers(sidecar_files(location, f"*{_INDEX_SUFFIX}*.tmp"))


def _token(database_id: str, generation: int, options: dict) -> str:
    return f"{database_id}:{generation}:{json.dumps(options, sort_keys=True)}"


@dataclass(frozen=True)
class SavedIndex:
    """What a readable index file says of itself (see :func:`read_saved`)."""

    backend: object
    database_id: str
    generation: str
    """The generation it was saved at, as written ("" when the token has none)."""
    options: dict
    """The back-end options of the session that saved it (what a rebuild should use)."""
    vectors: np.ndarray | None
    ids: np.ndarray | None
    content: str = ""
    """The content digest it was saved for (what ``biped check`` compares a window index with)."""


def read_saved(file: Path) -> SavedIndex:
    """An index file's header and codeword table, checked (magic, version, checksum) but not
    built into an index; IndexFileError when it cannot be read."""
    with index_errors():
        header, arrays = read_index_file(file)
        vectors, ids = _saved_codewords(file, header, arrays)
    database_id, _, rest = str(header.get("token", "")).partition(":")
    generation, _, opened_with = rest.partition(":")
    try:
        options = json.loads(opened_with)
        options = options if isinstance(options, dict) else {}
    except ValueError:
        options = {}
    return SavedIndex(header.get("backend"), database_id, generation, options, vectors, ids,
                      str(header.get("content", "")))


def _saved_codewords(file: Path, header: dict, arrays: dict) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The codeword table a file holds, read by its back-end (a sharded index's is in its parts)."""
    try:
        cls = backend_class(str(header.get("backend")))
    except (index_layer.IndexOptionError, index_layer.BackendUnavailableError):
        cls = CodewordIndex
    return cls.saved_codewords(file, header, arrays)


# -- what an index holds ------------------------------------------------------------------------
@dataclass(frozen=True)
class IndexSource:
    """What an index of a store holds and how to read it: the whole motions (:data:`MOTIONS`),
    or the windows of segment search (:data:`engine.database.segments.WINDOWS`), each with its own file
    (``DB.<backend><suffix>``), its own committed state (generation and content digest) and
    its own rows (what names a hit). The lifecycle rules are the same for both."""

    name: str
    suffix: str
    state: Callable[[MotionStore], tuple[int, str]]
    count: Callable[[MotionStore], int]
    codebooks: Callable[[MotionStore], Iterable[tuple[int, np.ndarray]]]
    written_digest: Callable[[MotionStore], str | None]
    rows: Callable[[MotionStore], dict]


MOTIONS = IndexSource("motions", _INDEX_SUFFIX, lambda store: store.state(), lambda store: store.count(),
                      lambda store: store.codebooks(), lambda store: store.written_digest,
                      lambda store: {row.id: row for row in store.rows()})
"""The whole motions: the index every query uses."""


# -- the in-memory index -------------------------------------------------------------------------
class IndexCache:
    """The in-memory index of one store under the settings ``settings()`` gives, kept current."""

    def __init__(self, store: MotionStore, settings: Callable[[], Settings], source: IndexSource = MOTIONS) -> None:
        self.store = store
        self._settings = settings
        self.source = source
        self.index: CodewordIndex | None = None
        self.status = ""
        """How the index came to be: "empty", "loaded", "built" or "rebuilt"."""
        self.dirty = False
        """True when the in-memory index is newer than the saved file."""
        self.generation = -1
        """The store generation the index holds."""
        self.content = ""
        """The codebook digest of the state the index holds (``MotionStore.state``)."""
        self._rows: dict[int, MotionRow] = {}
        self._rows_lock = threading.Lock()

    @property
    def backend(self) -> str:
        return self._settings().backend

    @property
    def path(self) -> Path | None:
        """Where this back-end's index is saved (None when the store keeps no files)."""
        return self.store.sidecar_path(f"{self.backend}{self.source.suffix}")

    def token(self, generation: int) -> str:
        return _token(self.store.database_id, generation, self._settings().backend_options)

    def new_index(self, dim: int) -> CodewordIndex:
        settings = self._settings()
        return self._sourced(new_index(settings.backend, settings.backend_options, dim))

    def _sourced(self, index: CodewordIndex) -> CodewordIndex:
        """``index``, told where to read the stored codebooks again (a sharded index
        rebuilds a shard that died from them)."""
        index.set_codebook_source(lambda: self.source.codebooks(self.store))
        return index

    # -- loading and rebuilding --
    def sync(self) -> None:
        """Make the in-memory index match the store: load the saved index file if it is
        current and sound, otherwise rebuild it from the store (saying why)."""
        settings = self._settings()
        check_backend_options(settings.backend, settings.backend_options)
        generation, content = self.source.state(self.store)
        layout = self.store.layout()
        self._rows = {}
        self.content = content
        if layout is None:
            self.new_index(1)  # validate the back-end name and options now, not at the first add
            self.index, self.generation, self.status = None, generation, "empty"
            return
        dimension, name = layout.dimension, self.backend
        cls = backend(name)
        path = self.path
        if path is not None and path.exists():
            try:
                with index_errors():
                    index = self._sourced(cls.load(path, token=self.token(generation), content=content))
                if index.dim != dimension or index.n_motions != self.source.count(self.store):
                    raise IndexFileError(f"index file {path} does not match the database")
                self.index, self.generation, self.status = index, generation, "loaded"
                self.dirty = False
                return
            except IndexFileError as exc:
                log.warning("%s; rebuilding it from the database", exc)
                self.status = "rebuilt"
        else:
            self.status = "built"
        started = time.perf_counter()
        index = self.new_index(dimension)
        codebooks = []
        what = self.source.name
        with progress.progress(self.source.count(self.store), f"reading codebooks for the {name} index of {what}") as bar:
            for item in self.source.codebooks(self.store):
                codebooks.append(item)
                bar.update(1)
        with progress.progress(None, f"building the {name} index of {len(codebooks)} {what}"), index_errors():
            index.build(codebooks)
        log.debug("built %s index over %d %s in %.1f ms", name, index.n_motions, what,
                  1e3 * (time.perf_counter() - started))
        self.index, self.generation = index, generation
        self.dirty = True

    def check_fresh(self) -> None:
        """Re-read the store when another process wrote since the index was read."""
        if self.store.generation != self.generation:
            log.info("the database changed since the index was read; re-reading it")
            self.sync()

    def save(self) -> Path | None:
        """Write the index file now if it is newer than the saved one; returns its path."""
        path = self.path
        if path is None or self.index is None or not self.dirty or self.store.read_only:
            return None  # (a read-only database: the index lives in memory only)
        if self.store.generation != self.generation:
            return None  # someone else wrote since: the next open rebuilds anyway
        try:
            with index_errors():
                self.index.save(path, token=self.token(self.generation), content=self.content)
        except OSError as exc:
            log.warning("could not save the index to %s (%s); it will be rebuilt next time", path, exc)
            return None
        self.dirty = False
        return path

    # -- following committed writes --
    def committed(self, previous_generation: int, change: Callable[[], None], done: str) -> None:
        """A write is committed: apply ``change`` to the index. When the index cannot follow,
        say so in one note and rebuild it from the store before it answers anything again."""
        try:
            with index_errors():
                change()
            self._after_write(previous_generation)
        except Exception as exc:  # committed: the store has it; only the index is behind
            log.warning("%s, but the %s index could not be updated (%s: %s); it is rebuilt from the database"
                        " before the next query", done, self.backend, type(exc).__name__, exc)
            self.index, self.generation, self.content = None, -1, ""
            self.dirty = False
            self._rows = {}

    def add(self, motion_id: int, codewords: np.ndarray) -> None:
        if self.index is None:
            self.index = self.new_index(codewords.shape[1])
        self.index.add(motion_id, codewords)

    def discard(self, motion_id: int) -> None:
        if self.index is not None and motion_id in self.index:
            self.index.remove(motion_id)

    def _after_write(self, previous_generation: int) -> None:
        """Our change is in the index; if another process wrote in between, re-sync."""
        self.dirty = True
        self._rows = {}
        if self.store.written_generation == previous_generation + 1:
            self.generation = self.store.written_generation
            self.content = self.source.written_digest(self.store) or ""
        else:
            self.sync()

    # -- reading --
    def holds(self, motion_id: int) -> bool:
        return self.index is not None and motion_id in self.index

    def codewords(self, motion_id: int) -> np.ndarray:
        """The codebook the index holds for one motion."""
        if self.index is None:
            raise UnknownMotionError(f"no motion with id {motion_id} in {self.store.path}")
        with index_errors():
            return self.index.codewords(motion_id)

    def rows(self) -> dict[int, MotionRow]:
        """The summary rows of the stored motions (read once per state). A new state gets a
        new dict, never the old one cleared, so a search in another thread (``biped serve``)
        keeps the rows it was handed; threads that find them missing at once read them once."""
        rows = self._rows
        if rows:
            return rows
        with self._rows_lock:
            if not self._rows:
                self._rows = self.source.rows(self.store)
            return self._rows

    def search(self, codewords: np.ndarray, k: int | None, radius: float | None, distance: SetDistance,
               exclude: frozenset[int] = frozenset(), stats: SearchStats | None = None) -> list[Match]:
        """One search of the index as it is: all within ``radius`` when given, else the top ``k``."""
        if self.index is None:
            return []
        with index_errors():
            if radius is not None:
                return self.index.within(codewords, radius, distance, exclude, stats)
            return self.index.top_k(codewords, k, distance, exclude, stats)

    def answer(self, codewords: np.ndarray, k: int | None, radius: float | None, distance: SetDistance,
               exclude: frozenset[int]) -> tuple[list[Match], SearchStats, dict[int, MotionRow]]:
        """Matches whose motions are all still stored, with the rows that name them: a hit
        another process removed after the index was read makes the search run again on a
        newer state (at most :data:`SEARCH_ATTEMPTS` times)."""
        for _ in range(SEARCH_ATTEMPTS):
            stats = SearchStats()
            matches = self.search(codewords, k, radius, distance, exclude, stats)
            rows = self.rows()
            if any(m.motion_id not in rows for m in matches):
                self._rows = {}  # names read before another process added a motion
                rows = self.rows()
            if all(m.motion_id in rows for m in matches):
                return matches, stats, rows
            # another process removed a hit after the index was read: answer from a newer state
            self.sync()
        raise DatabaseBusyError(f"database {self.store.path} changed during each of {SEARCH_ATTEMPTS}"
                                " attempts to answer the query; try again")
