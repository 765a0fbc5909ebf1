"""The one write path of a motion database: read, encode, commit.

Every way in ends here: :meth:`MotionDatabase.add <engine.database.MotionDatabase.add>` and
``add_many`` (motions, :func:`add_motions`), ``add_file`` (:func:`add_file`), ``add_files``
and ``biped add`` (:func:`ingest_files`: many files, encoded here, in worker processes or on
Ray) and the server's upload (:func:`add_file_bytes`).

* Motions are encoded (state vectors, codebook) for the database's state as it was read
  (:func:`target`: its settings, layout and preset), with no lock and no transaction held.
* A batch is committed in one transaction (:func:`add_encoded`), and only while the database
  is in the state it was encoded for; the codeword index and the windows follow once it is
  committed.
* A file whose bytes are stored already (the same SHA-256) is a duplicate: found by a look-up
  before its work, or, when another writer stored the bytes meanwhile, refused by the store
  inside its transaction and answered as found.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import signal
import threading
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable, Protocol, Sequence, TypeVar

from engine.settings import Settings
from engine.settings import recipe
from engine.database.index_cache import IndexCache
from engine.errors import (CorruptDatabaseError, DatabaseBusyError, DatabaseReadOnlyError, DuplicateMotionError,
                           InvalidMotionError, MotionError)
from engine.settings import KeyframeSpec
from engine.formats.files import DEFAULT_MAX_BYTES, read_limited
from engine.ingest import (FileOutcome, FileTask, FileWork, compile_pattern, encode_file, expand_paths_found,
                           failure_line)
from engine.ingest import encoding
from engine.ingest.encoding import Batch, EncodingTarget
from engine.ingest.pools import InlinePool, Pool, ProcessPool, check_workers
from engine.motion import Motion
from engine.store import Layout, MotionRecord, MotionStore, shown_text
from engine.threads import limited


class WindowWrites(Protocol):
    """What a write does to the windows of a database that keeps them (:mod:`engine.segments`)."""

    def with_windows(self, records: list[MotionRecord]) -> tuple[list[MotionRecord], str | None]: ...

    def before_write(self) -> int | None: ...

    def after_add(self, previous: int | None, motion_ids: list[int]) -> None: ...


class WritableDatabase(Protocol):
    """What the write path uses of a database: a :class:`engine.database.MotionDatabase`."""

    settings: Settings
    store: MotionStore
    index_cache: IndexCache
    segments: WindowWrites

    def __len__(self) -> int: ...

    def check_recipe(self) -> None: ...

    def find(self, motion: Motion | None = None, *, content_hash: str | None = None) -> int | None: ...

    def with_joint_map(self, motion: Motion) -> Motion: ...

    def load_file(self, path: str | Path, *, label: str = "", amc_fps: float | None = None) -> tuple[Motion, str]: ...


_T = TypeVar("_T")
Runner = Callable[[Callable[[WritableDatabase], _T]], _T]
"""Runs an action on the database: directly, or under a lock of the server's shared database."""

ADD_ATTEMPTS = 3
"""Encodings of one file before its add gives up (:func:`add_file_bytes`): the layout it was
encoded for changes only when the database is emptied and refilled meanwhile, so a second
change during one add is a database in churn."""

READ_AHEAD_BYTES = DEFAULT_MAX_BYTES
"""How many bytes of files handed to workers and not yet committed a parallel ingest holds
before it waits for the oldest rather than read the next: the size limit of one file, so the
read-ahead at most doubles what a serial ingest holds. Files of a few MB make that hundreds of
files, so that while the writer waits for one long file the other workers go on with the
files behind it (one long file of a shared set can take half the work)."""


class EncodedForAnotherState(InvalidMotionError):
    """The database left the state a batch was encoded for (emptied and refilled meanwhile)."""


def target(db: WritableDatabase) -> EncodingTarget:
    """The state of ``db`` that motions are encoded for now."""
    return EncodingTarget(db.settings, db.store.layout(), db.store.meta("preset"))


# -- motions ----------------------------------------------------------------------------------

@limited
def add_motions(db: WritableDatabase, motions: Iterable[Motion], *, progress: Callable[[int], None] | None = None,
                content_hashes: Iterable[str | None] | None = None,
                source_bytes: Iterable[bytes | None] | None = None) -> list[int]:
    """Store several motions in one transaction (all or none); returns their ids. Every
    motion is checked against the database before any is encoded, and encoded before any is
    stored (:meth:`MotionDatabase.add_many <engine.database.MotionDatabase.add_many>`)."""
    motions = [db.with_joint_map(m) for m in motions]  # the user's joint map (docs/rigs.md)
    if not motions:
        return []
    digests = [None] * len(motions) if content_hashes is None else list(content_hashes)
    if len(digests) != len(motions):
        raise InvalidMotionError(f"{len(digests)} content hashes for {len(motions)} motions")
    kept = [None] * len(motions) if source_bytes is None else list(source_bytes)
    if len(kept) != len(motions):
        raise InvalidMotionError(f"{len(kept)} source files for {len(motions)} motions")
    state = target(db)
    encoding.check_layout(motions[0], encoding.described(motions[0]), state.settings, state.layout,
                          lambda: state.preset)
    if db.store.count() > 0:
        db.check_recipe()
    return add_encoded(db, state.encode(motions, digests, progress).keeping(kept))


def fits(stored: Layout | None, batch: Batch) -> bool:
    """Whether a batch may be stored under the database's layout ``stored``: the layout it was
    encoded for, or the very layout the batch made. The second is a new database whose first
    motion another writer stored while this batch was encoded for the empty one: encoding for
    that layout gives the same records. (The store checks the layout again in its transaction.)"""
    def text(layout: Layout | None) -> str | None:  # compared as stored: JSON of sorted keys
        return None if layout is None else layout.to_json()

    return text(stored) in (text(batch.encoded_for), text(batch.layout))


def add_encoded(db: WritableDatabase, batch: Batch) -> list[int]:
    """Store a batch in one transaction; returns the ids. A batch encoded for another state
    of the database (emptied and refilled meanwhile) is refused (:class:`EncodedForAnotherState`)."""
    if not batch.records:
        return []
    stored = db.store.layout()
    if not fits(stored, batch):
        raise EncodedForAnotherState("the database's layout changed while the motion was encoded; add it again")
    empty = stored is None or db.store.count() == 0
    if not empty:
        db.check_recipe()
    return _commit(db, batch, empty)


def _commit(db: WritableDatabase, batch: Batch, empty: bool) -> list[int]:
    """One transaction for the records (and their windows), then the indexes follow."""
    records, window_spec = db.segments.with_windows(batch.records)
    windows_before = db.segments.before_write()
    cache = db.index_cache
    cache.check_fresh()
    previous = cache.generation
    if empty and not db.store.read_only:  # the first motion fixes the recipe
        db.store.set_meta(recipe.RECIPE_KEY, json.dumps(recipe.recipe_of(db.settings, batch.feature), sort_keys=True))
    ids = db.store.add_many(records, layout=batch.layout, window_spec=window_spec)

    def change() -> None:
        for motion_id, record in zip(ids, records):
            cache.add(motion_id, record.codewords)

    cache.committed(previous, change, f"motion(s) {', '.join(map(str, ids))} stored")
    if window_spec is not None:
        db.segments.after_add(windows_before, ids)
    return ids


def _added_or_stored(db: WritableDatabase, batch: Batch) -> tuple[int, bool]:
    """Store one file's batch: (its id, True), or, when another writer stored the same bytes
    since the look-up (the store refuses them inside its transaction), (that id, False)."""
    try:
        return add_encoded(db, batch)[0], True
    except DuplicateMotionError as exc:
        return exc.motion_id, False


# -- one file ---------------------------------------------------------------------------------

def add_file_bytes(read: Runner, write: Runner, motion_of: Callable[[WritableDatabase], Motion], data: bytes,
                   name: str) -> tuple[int, bool]:
    """Store the motion of one file's bytes: (its id, whether it was added rather than found
    stored). ``read`` runs the look-up and ``motion_of`` (the file's motion as the database
    cuts it), ``write`` the commit; the encoding runs in between, in this thread, with
    nothing held, for the database's state as ``read`` saw it. When the database left that
    state (emptied and refilled, or given other settings), the motion is encoded again,
    :data:`ADD_ATTEMPTS` times at most. With ``store.keep_files`` the bytes are kept."""
    digest = hashlib.sha256(data).hexdigest()

    def prepare(db: WritableDatabase) -> int | tuple[Motion, EncodingTarget]:
        existing = db.find(content_hash=digest)
        if existing is not None:
            return existing
        return db.with_joint_map(motion_of(db)), target(db)

    for _ in range(ADD_ATTEMPTS):
        prepared = read(prepare)
        if isinstance(prepared, int):
            return prepared, False
        motion, state = prepared
        batch = state.encode([motion], [digest])
        if state.settings.keep_files:
            batch = batch.keeping([data])

        def commit(db: WritableDatabase) -> tuple[int, bool] | None:
            existing = db.find(content_hash=digest)  # the same bytes, added while this one encoded
            if existing is not None:
                return existing, False
            if db.settings is not state.settings:
                return None
            try:
                return _added_or_stored(db, batch)
            except EncodedForAnotherState:
                return None

        outcome = write(commit)
        if outcome is not None:
            return outcome
    raise DatabaseBusyError(f"the database's layout changed during each of {ADD_ATTEMPTS} encodings of"
                            f" {name!r}; try again")


@limited
def add_file(db: WritableDatabase, path: str | os.PathLike, *, label: str | None = None,
             amc_fps: float | None = None) -> int:
    """Store one motion file and return its id; the id of the stored one when its bytes are
    stored already (:meth:`MotionDatabase.add_file <engine.database.MotionDatabase.add_file>`)."""
    def direct(action):
        return action(db)

    return add_file_bytes(direct, direct, lambda db: db.load_file(path, label=label or "", amc_fps=amc_fps)[0],
                          read_limited(path), str(path))[0]


# -- many files -------------------------------------------------------------------------------

@dataclass
class IngestReport:
    """What :func:`ingest_files` did: ids added, files skipped as duplicates (with the id
    they duplicate) and files that failed (with the reason, one line each)."""

    added: list[tuple[str, int]] = field(default_factory=list)
    duplicates: list[tuple[str, int]] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    not_motion: list[str] = field(default_factory=list)
    """Files found in a folder (or by a pattern) whose content is no motion format: skipped."""

    @property
    def ids(self) -> list[int]:
        return [motion_id for _, motion_id in self.added]

    def summary(self) -> str:
        return f"added {len(self.added)}, skipped {len(self.duplicates)} duplicates, failed {len(self.failed)}"

    def notes(self) -> list[str]:
        """One line per duplicate (naming the file and the stored motion), and one for the
        files that are no motion files."""
        lines = [f"{file}: same bytes as stored motion {motion_id}; skipped as a duplicate"
                 for file, motion_id in self.duplicates]
        if self.not_motion:
            shown = ", ".join(self.not_motion[:5]) + (", ..." if len(self.not_motion) > 5 else "")
            lines.append(f"skipped {len(self.not_motion)} file(s) that are not motion files ({shown})")
        return lines

    def to_dict(self) -> dict:
        return {"added": len(self.added), "skipped_duplicates": len(self.duplicates),
                "duplicates": [{"file": f, "id": i} for f, i in self.duplicates],
                "skipped_not_motion": list(self.not_motion),
                "failed": [{"file": f, "error": e} for f, e in self.failed], "ids": self.ids}


class IngestInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) stopped an ingest between two files. Every file committed before it
    is stored whole and listed in :attr:`report`; nothing of the others is."""

    def __init__(self, report: IngestReport, not_added: int) -> None:
        super().__init__(f"interrupted after {len(report.added)} motion(s) were added")
        self.report = report
        self.not_added = not_added
        """Files of the run that were neither added nor reported (duplicate, failed, skipped)."""


@dataclass
class _Pending:
    """A file between reading and committing: decided already (``decided``), or a ticket of
    the pool doing its work."""

    path: str | os.PathLike
    shown: str
    digest: str | None = None
    decided: FileOutcome | None = None
    duplicate_of: int | None = None
    pool: Pool | None = None
    ticket: int = 0
    size: int = 0
    """The file's bytes held while a worker has them (0 when the work runs here)."""
    kept: bytes | None = None
    """The file's bytes, held for the database when ``store.keep_files`` is on."""
    task: FileTask | None = None
    """The work of a file encoded here for an empty database, kept to encode it again when
    another writer's first motion fixed another layout before this file's commit."""


@contextmanager
def _interrupts_held():
    """SIGINT held back while one file is committed (store and index), so that Ctrl-C stops
    an ingest between two files; a held signal is raised right after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda number, frame: held.append(number))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if held and callable(previous):
            previous(signal.SIGINT, None)


class _IngestRun:
    """One run of :func:`ingest_files`: each file read and hashed here, its work handed to a
    pool, and the files committed here, one at a time, in input order."""

    def __init__(self, db: WritableDatabase, paths: list[str | os.PathLike], work: Callable[[], FileWork],
                 found: set[str], workers: int, pool: Pool | None, progress: Callable[[int], None] | None,
                 on_failure: Callable[[str], None] | None) -> None:
        self.db, self.paths, self.file_work, self.found = db, paths, work, found
        self.workers, self.pool, self.progress, self.on_failure = workers, pool, progress, on_failure
        self.report = IngestReport()
        self.inline = InlinePool()
        self.owned: ProcessPool | None = None  # the process pool made here (closed here)
        self.waiting: deque[_Pending] = deque()
        self.work: FileWork | None = None  # the work of every file once the database holds a motion
        self.done = 0

    def run(self) -> IngestReport:
        fixed = False  # the database holds a motion: layout and feature are fixed for the run
        try:
            for position, path in enumerate(self.paths):
                item, data = self._read(path)
                if item.decided is None:
                    fixed = fixed or len(self.db) > 0
                    self._hand_out(item, data, position, fixed)
                self.waiting.append(item)
                self._settle(reading=position + 1 < len(self.paths))
        except KeyboardInterrupt:
            for running in (self.owned, self.pool):
                if running is not None:
                    running.terminate()
            self.owned = None
            raise IngestInterrupted(self.report, len(self.paths) - self.done) from None
        except BaseException:
            if self.owned is not None:
                self.owned.terminate()
            self.owned = None
            raise
        finally:
            if self.owned is not None:
                self.owned.close()
        return self.report

    def _read(self, path: str | os.PathLike) -> tuple[_Pending, bytes]:
        """The file's bytes, hashed, and looked up: a duplicate or a file that cannot be read
        is decided here."""
        item = _Pending(path, shown_text(str(path)))
        data = b""
        try:
            data = read_limited(path)
            item.digest = hashlib.sha256(data).hexdigest()
            item.duplicate_of = self.db.find(content_hash=item.digest)
            if self.db.settings.keep_files and item.duplicate_of is None:
                item.kept = data
        except (DatabaseReadOnlyError, CorruptDatabaseError):
            raise
        except Exception as exc:  # noqa: BLE001 - a file that cannot be read fails alone
            item.decided = FileOutcome(failure=failure_line(path, exc))
        if item.decided is None and item.duplicate_of is not None:
            item.decided = FileOutcome()
        return item, data

    def _hand_out(self, item: _Pending, data: bytes, position: int, fixed: bool) -> None:
        """Give the file's work to a pool: here, one at a time, until the first motion fixes
        the layout and feature; then to the workers, all for that state."""
        if not fixed:
            self._settle(reading=False)
            item.pool, work = self.inline, self.file_work()
        else:
            if self.work is None:
                self.work = self.file_work()
            left = len(self.paths) - position
            if self.pool is None and self.owned is None and self.workers > 1 and left > 1:
                self.owned = ProcessPool(min(self.workers, left))
            item.pool = self.pool or self.owned or self.inline
            item.size = 0 if item.pool is self.inline else len(data)
            work = self.work
        task = FileTask(item.path, data, item.digest, os.path.abspath(item.path) in self.found, work)
        if not fixed:
            item.task = task
        item.ticket = item.pool.submit(encode_file, task)

    def _settle(self, reading: bool) -> None:
        """Commit the files whose results are in, oldest first; when the oldest is still being
        worked on, wait for it, unless ``reading`` (files are left) and a worker wants the next
        file, within :data:`READ_AHEAD_BYTES`."""
        while self.waiting:
            head = self.waiting[0]
            if head.decided is not None or head.pool.ready(head.ticket):
                self._commit(self.waiting.popleft())
                continue
            if reading and sum(item.size for item in self.waiting) < READ_AHEAD_BYTES and head.pool.wants_work():
                return
            head.pool.wait_any()

    def _commit(self, item: _Pending) -> None:
        """Settle one file: a duplicate, a failure, skipped, or stored."""
        try:
            outcome = item.decided or item.pool.result(item.ticket)
        except Exception as exc:  # noqa: BLE001 - its worker died (WorkerDiedError), say: this file fails alone
            outcome = FileOutcome(failure=failure_line(item.path, exc))
        with _interrupts_held():
            try:
                self._store(item, outcome)
            except (DatabaseReadOnlyError, CorruptDatabaseError):
                raise  # no file can be stored: one line for the run, not one per file
            except Exception as exc:  # noqa: BLE001 - one file's failure must cost no other file
                self._fail(item, failure_line(item.path, exc))
            self.done += 1
            if self.progress:
                self.progress(1)

    def _store(self, item: _Pending, outcome: FileOutcome) -> None:
        existing = item.duplicate_of
        if existing is None and item.digest is not None:
            existing = self.db.find(content_hash=item.digest)  # the same bytes earlier in this run
        if existing is not None:
            self.report.duplicates.append((item.shown, existing))
        elif outcome.not_motion:
            self.report.not_motion.append(item.shown)
        elif outcome.failure is not None:
            self._fail(item, outcome.failure)
        else:
            batch = outcome.batch if item.kept is None else outcome.batch.keeping([item.kept])
            try:
                motion_id, added = _added_or_stored(self.db, batch)
            except EncodedForAnotherState:
                if item.task is None:
                    raise
                task, item.task = item.task, None  # once: the layout another writer fixed is fixed
                self._store(item, encode_file(replace(task, work=self.file_work())))
                return
            (self.report.added if added else self.report.duplicates).append((item.shown, motion_id))

    def _fail(self, item: _Pending, line: str) -> None:
        self.report.failed.append((item.shown, line))
        if self.on_failure:
            self.on_failure(line)


@limited  # one BLAS thread by default ($BIPED_THREADS for more)
def ingest_files(db: WritableDatabase, paths: Sequence[str | os.PathLike], *, label: str | None = None,
                 label_pattern: str | re.Pattern | None = None, keyframes: KeyframeSpec | None = None,
                 progress: Callable[[int], None] | None = None,
                 on_failure: Callable[[str], None] | None = None,
                 amc_fps: float | None = None, found_in_folder: Iterable[str | os.PathLike] = (),
                 workers: int = 1, pool: Pool | None = None) -> IngestReport:
    """Add motion files to ``db`` (what ``biped add`` and ``MotionDatabase.add_files`` run).

    Each file is its own transaction: read the bytes, skip it if a motion with the same
    SHA-256 is stored, detect the format, parse, pick keyframes, quantize, store. Any error
    (bad file, label pattern that does not match, skeleton or feature that differs from the
    database's, even an internal error, named by its type) fails that file only; nothing of it
    is stored. ``on_failure`` gets each failure line as it happens. A database that cannot
    take any file (read-only, damaged) stops the run with its error instead. A file is shown
    (report, lines) with :func:`~engine.store.shown_text`; its source path is stored as given.

    The parsing, keyframes, state vectors and codebooks of the files can run in ``workers``
    local processes (:class:`~engine.ingest.pools.ProcessPool`) or in a given ``pool``
    (:class:`~engine.ingest.pools.RayPool`, say; left open for its owner). This process
    still reads and hashes every file, and alone commits, file by file in input order, so the
    database is the one a serial ingest makes: the same ids, bit-identical codebooks and
    state vectors, the same duplicates and failures. Until the database holds a motion, files
    are encoded here, one at a time: the first motion fixes the layout and feature every
    later file is encoded for. Ctrl-C (SIGINT) stops between two commits and raises
    :class:`IngestInterrupted` with the report of what was stored; the pool is terminated.

    Parameters
    ----------
    label, label_pattern
        A fixed label for every file, or a regular expression whose first group, searched
        in the file's name, is the label (a name that does not match fails that file).
    keyframes
        Keyframe rule for dense files (default: ``db.settings.keyframes``).
    amc_fps
        Frame rate of AMC motions, which do not carry one (default 120, CMU's).
    found_in_folder
        Paths that were found in a folder or by a pattern, not named: one whose content is no
        motion format (a README) is skipped (:attr:`IngestReport.not_motion`), not failed.
    workers
        Local worker processes (1: everything in this process, the serial path).
    pool
        A pool of :mod:`engine.ingest.pools` to use instead of ``workers``.
    """
    if label is not None and label_pattern is not None:
        raise MotionError("give a label or a label pattern, not both")
    check_workers(workers)
    pattern = compile_pattern(label_pattern) if isinstance(label_pattern, str) else label_pattern
    keyframes = keyframes or db.settings.keyframes

    def work() -> FileWork:
        return FileWork(label, pattern, keyframes, target(db), amc_fps)

    return _IngestRun(db, list(paths), work, {os.path.abspath(p) for p in found_in_folder}, workers, pool,
                      progress, on_failure).run()


def add_files(db: WritableDatabase, paths: Iterable[str | os.PathLike] | str | os.PathLike, *,
              label: str | None = None, label_pattern: str | None = None, amc_fps: float | None = None,
              workers: int = 1, executor: Pool | None = None) -> IngestReport:
    """Store many files, folders or glob patterns as ``biped add`` does
    (:meth:`MotionDatabase.add_files <engine.database.MotionDatabase.add_files>`)."""
    found = expand_paths_found([paths] if isinstance(paths, (str, Path)) else paths)
    return ingest_files(db, [p for p, _ in found], label=label, label_pattern=label_pattern, amc_fps=amc_fps,
                        found_in_folder=[p for p, f in found if f], workers=workers, pool=executor)
