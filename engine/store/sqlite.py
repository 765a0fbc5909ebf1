"""The motion store on one SQLite file (:class:`SQLiteStore`), after the paper's E-R model.

Tables (docs/architecture.md draws them):

* ``animation`` — one row per motion: ``number_animation`` (primary key), ``file_animation``
  (its source), name, label, skeleton, feature kind, number of keyframes, keyframe times and
  state vectors, and a content hash so a re-import is recognised;
* ``representation`` — the codewords of a motion, keyed by (``number_animation``,
  ``number_representation``);
* ``codebook`` — per motion: the per-keyframe codeword index sequence, the distortion and the
  quantizer parameters the codebook was made with;
* ``skeleton`` — skeleton definitions (JSON), shared by the motions that use them;
* ``rig`` (schema 2) — per motion stored with the rig-free ``canonical`` feature: its rig's
  name and how its joints map onto the canonical body (JSON, :meth:`Rig.to_dict
  <engine.body.canonical.Rig.to_dict>`), gone with its ``animation`` row;
* ``motion_window`` (schema 3, issue 16) — the windows of segment search: per window its
  motion, time range, keyframes and codebook (one BLOB), gone with its ``animation`` row; the
  ``meta`` keys ``windows`` (the window spec) and ``window_digest`` (as ``codebook_digest``);
* ``meta`` — the database's id, its write generation (bumped by every write transaction, so an index file
  can tell it is stale), the layout every motion must share, and ``codebook_digest``
  (:mod:`engine.store.digest`), updated in the transaction of every add and remove.

Text: a source path that is not valid UTF-8 (a file name of other bytes, which Python holds
with ``surrogateescape``) is stored losslessly as a BLOB of its bytes in ``file_animation`` and
read back as the same ``str``; names and labels are stored as shown (:func:`shown_text`,
``caf\\xe9``). A database that cannot be written (the file, or the folder its write-ahead log
needs) is opened read-only; writes to it raise :class:`DatabaseReadOnlyError`.

Arrays are BLOBs (:mod:`engine.store.arrays`), never pickles. Every write is one ``BEGIN
IMMEDIATE`` transaction: an error halfway leaves the file as it was. Files kept beside the
database (index files, backups) are named ``DB.<suffix>`` (:meth:`SQLiteStore.sidecar_path`).
Everything SQLite-specific (SQL, PRAGMAs, URIs, file paths) stays in this module.
"""

from __future__ import annotations

import json
import os
import re
import sqlite3
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np

from engine.errors import (CorruptDatabaseError, DatabaseBusyError, DatabaseError, DatabaseNotFoundError,
                           DatabaseReadOnlyError, NotADatabaseError, SchemaVersionError, UnknownMotionError)
from engine.body.skeleton import Skeleton
from engine.store.arrays import pack_array, unpack_array
from engine.store.digest import DIGEST_KEY, DIGEST_MODULUS, WINDOW_DIGEST_KEY, digest_text, digest_value, motion_digest
from engine.store.protocol import (Layout, MotionRecord, MotionRow, RawCodebook, RawMotion, SnapshotReadError,
                                   StoredMotion, WindowRow)
from engine.store.text import shown_text

SCHEMA_VERSION = 3
"""1: the paper's tables; 2: adds ``rig`` (each clip's rig and canonical mapping, issue 14);
3: adds ``motion_window`` (the windows of segment search, issue 16)."""
APPLICATION_ID = 0x42495044  # "BIPD": marks the file as a motion database
BUSY_TIMEOUT_MS = 5000

_SCHEMA = """
CREATE TABLE skeleton (
    skeleton_id INTEGER PRIMARY KEY,
    name        TEXT NOT NULL,
    layout_hash TEXT NOT NULL,
    definition  TEXT NOT NULL UNIQUE
);
CREATE TABLE animation (
    number_animation INTEGER PRIMARY KEY AUTOINCREMENT,
    file_animation   TEXT NOT NULL,
    name             TEXT NOT NULL,
    label            TEXT NOT NULL DEFAULT '',
    skeleton_id      INTEGER NOT NULL REFERENCES skeleton(skeleton_id),
    feature          TEXT NOT NULL,
    n_keyframes      INTEGER NOT NULL CHECK (n_keyframes > 0),
    keyframe_times   BLOB NOT NULL,
    state_vectors    BLOB NOT NULL,
    content_hash     TEXT NOT NULL,
    added_at         TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%SZ', 'now'))
);
CREATE INDEX animation_by_hash ON animation(content_hash);
CREATE TABLE codebook (
    number_animation INTEGER PRIMARY KEY REFERENCES animation(number_animation) ON DELETE CASCADE,
    quantizer        TEXT NOT NULL,
    n_codewords      INTEGER NOT NULL CHECK (n_codewords > 0),
    distortion       REAL NOT NULL,
    index_sequence   BLOB NOT NULL
);
CREATE TABLE representation (
    number_animation      INTEGER NOT NULL REFERENCES animation(number_animation) ON DELETE CASCADE,
    number_representation INTEGER NOT NULL,
    codeword              BLOB NOT NULL,
    PRIMARY KEY (number_animation, number_representation)
) WITHOUT ROWID;
CREATE TABLE meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE rig (
    number_animation INTEGER PRIMARY KEY REFERENCES animation(number_animation) ON DELETE CASCADE,
    name             TEXT NOT NULL,
    mapping          TEXT NOT NULL
);
CREATE TABLE motion_window (
    number_window    INTEGER PRIMARY KEY AUTOINCREMENT,
    number_animation INTEGER NOT NULL REFERENCES animation(number_animation) ON DELETE CASCADE,
    start_s          REAL NOT NULL,
    end_s            REAL NOT NULL CHECK (end_s >= start_s),
    first_keyframe   INTEGER NOT NULL CHECK (first_keyframe >= 0),
    n_keyframes      INTEGER NOT NULL CHECK (n_keyframes > 0),
    codewords        BLOB NOT NULL
);
CREATE INDEX motion_window_by_motion ON motion_window(number_animation);
"""

#: What schema 1 -> 2 adds (run on open, once, in one transaction: :meth:`SQLiteStore._migrate_1_to_2`).
_MIGRATE_1_TO_2 = """
CREATE TABLE IF NOT EXISTS rig (
    number_animation INTEGER PRIMARY KEY REFERENCES animation(number_animation) ON DELETE CASCADE,
    name             TEXT NOT NULL,
    mapping          TEXT NOT NULL
)
"""

#: What schema 2 -> 3 adds (issue 16: :meth:`SQLiteStore._migrate`): the windows of segment search.
_MIGRATE_2_TO_3 = [statement for statement in _SCHEMA.split(";") if "motion_window" in statement]

WINDOWS_KEY = "windows"
"""The ``meta`` key of the window spec (JSON ``{"window_s", "hop_s"}``) a database's windows were cut by."""



#: :meth:`SQLiteStore.content`: each table's columns but ``added_at``, and meta but ``database_id``.
_CONTENT_QUERIES = {
    "skeleton": "SELECT skeleton_id, name, layout_hash, definition FROM skeleton ORDER BY skeleton_id",
    "animation": "SELECT number_animation, file_animation, name, label, skeleton_id, feature, n_keyframes,"
                 " keyframe_times, state_vectors, content_hash FROM animation ORDER BY number_animation",
    "codebook": "SELECT number_animation, quantizer, n_codewords, distortion, index_sequence FROM codebook"
                " ORDER BY number_animation",
    "representation": "SELECT number_animation, number_representation, codeword FROM representation"
                      " ORDER BY number_animation, number_representation",
    "rig": "SELECT number_animation, name, mapping FROM rig ORDER BY number_animation",
    "meta": "SELECT key, value FROM meta WHERE key != 'database_id' ORDER BY key",
}


def _path_value(text: str) -> str | bytes:
    """A source path as stored: TEXT when it is valid UTF-8, else a BLOB of its bytes."""
    try:
        text.encode("utf-8")
        return text
    except UnicodeEncodeError:
        try:
            return text.encode("utf-8", "surrogateescape")
        except UnicodeEncodeError:
            return shown_text(text)


def _path_text(value: object) -> str:
    """Inverse of :func:`_path_value`: the stored source path as the ``str`` it was."""
    if isinstance(value, bytes):
        return value.decode("utf-8", "surrogateescape")
    return str(value)


def reader_uri(path: str | os.PathLike) -> str:
    """The SQLite URI of a read-only connection to the database file at ``path`` (what
    ``biped check`` reads through): ``mode=ro``, and ``immutable=1`` when the folder cannot
    take the ``-shm`` file WAL reading needs and no write-ahead log is left to read."""
    file = Path(path).absolute()
    base = _file_uri(file)
    wal, shm = Path(f"{file}-wal"), Path(f"{file}-shm")
    if not os.access(file.parent, os.W_OK | os.X_OK) and not shm.exists() \
            and (not wal.exists() or wal.stat().st_size == 0):
        return base + "?mode=ro&immutable=1"
    return base + "?mode=ro"


class _NeedsReadOnly(Exception):
    """Opening for writing failed because the file or its folder is write-protected."""


def _read_only_failure(exc: sqlite3.Error) -> bool:
    text = str(exc)
    return isinstance(exc, sqlite3.OperationalError) and ("readonly" in text or "unable to open" in text)


def _file_uri(path: str | os.PathLike) -> str:
    """The URI of the file at ``path``, percent-encoded (any bytes, '?' and '#' included)."""
    from urllib.parse import quote

    return "file:" + quote(os.fsencode(Path(path).absolute()), safe="/")


def _glob_escape(name: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", name)


def sidecar_files(path: str | os.PathLike, pattern: str) -> dict[str, Path]:
    """The files ``PATH.<suffix>`` beside the database at ``path`` whose suffix matches the glob
    ``pattern``, sorted: suffix -> file (none for ``":memory:"``)."""
    if str(path) == ":memory:":
        return {}
    path = Path(path)
    prefix = path.name + "."
    return {file.name[len(prefix):]: file
            for file in sorted(path.parent.glob(f"{_glob_escape(path.name)}.{pattern}"))}


class SQLiteStore:
    """The motion store on one SQLite file (:class:`~engine.store.protocol.MotionStore`); every
    method is one statement or transaction."""

    def __init__(self, connection: sqlite3.Connection, path: str) -> None:
        self._db = connection
        self.path = path
        self.written_generation: int | None = None
        """The generation this connection's last write committed (None before any write)."""
        self.written_digest: str | None = None
        """The codebook digest this connection's last write committed (None before any write)."""
        self.read_only = False
        """True when this process may only read the database (writes raise DatabaseReadOnlyError)."""
        self.written_window_digest: str | None = None
        """The window digest this connection's last write committed (None before any write)."""

    # -- opening ----------------------------------------------------------------------------
    @classmethod
    def open(cls, path: str | Path, *, create: bool = False) -> SQLiteStore:
        """Open the database at ``path`` (``":memory:"`` for a private in-memory one).

        A missing file is created only when ``create`` is true; a file that is not a motion
        database, or one of a newer schema, is refused without being changed.
        """
        path = str(path)
        memory = path == ":memory:"
        if not memory:
            file = Path(path)
            if file.is_dir():
                raise NotADatabaseError(f"{path} is a directory, not a motion database")
            if not file.exists() and not create:
                raise DatabaseNotFoundError(f"database {path} does not exist (create it with: biped init {path})")
        if memory:
            return cls._connect(path, "file::memory:", create=create, memory=True)
        base = _file_uri(path)
        try:
            store = cls._connect(path, f"{base}?mode={'rwc' if create else 'rw'}", create=create, memory=False)
        except _NeedsReadOnly:
            store = None
        if store is not None:
            if not os.access(path, os.W_OK):
                store.read_only = True  # SQLite opened the write-protected file for reading only
            return store
        if create and not Path(path).exists():
            raise DatabaseReadOnlyError(f"cannot create database {path}: its folder is read-only")
        # The folder is read-only, so SQLite cannot make the -shm file that WAL reading needs:
        # read the file as it is (immutable), which is exact when no write-ahead log is left
        # (a cleanly closed database has none); with a log left, read through it.
        wal = Path(f"{path}-wal")
        immutable = not wal.exists() or wal.stat().st_size == 0
        uri = f"{base}?mode=ro" + ("&immutable=1" if immutable else "")
        try:
            store = cls._connect(path, uri, create=False, memory=False)
        except _NeedsReadOnly:
            raise DatabaseReadOnlyError(
                f"database {path} is read-only and its write-ahead log ({wal.name}) cannot be read without"
                " write access to its folder; open it once where it can be written") from None
        store.read_only = True
        return store

    @classmethod
    def _connect(cls, path: str, uri: str, *, create: bool, memory: bool) -> SQLiteStore:
        try:
            connection = sqlite3.connect(uri, uri=True, isolation_level=None, timeout=BUSY_TIMEOUT_MS / 1000,
                                         check_same_thread=False)
        except sqlite3.Error as exc:
            if not memory and not create and _read_only_failure(exc):
                raise _NeedsReadOnly() from None
            if not memory and create and _read_only_failure(exc) and not Path(path).exists():
                raise DatabaseReadOnlyError(f"cannot create database {path}: its folder is read-only") from None
            raise DatabaseError(f"cannot open database {path}: {exc}") from None
        store = cls(connection, path)
        try:
            store._prepare(create=create, memory=memory)
        except BaseException:
            connection.close()
            raise
        return store

    def _prepare(self, *, create: bool, memory: bool) -> None:
        try:
            self._db.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
            self._db.execute("PRAGMA foreign_keys = ON")
            version = self._db.execute("PRAGMA user_version").fetchone()[0]
            app = self._db.execute("PRAGMA application_id").fetchone()[0]
            tables = self._db.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
        except sqlite3.DatabaseError as exc:
            if not memory and not create and _read_only_failure(exc):
                raise _NeedsReadOnly() from None
            if "malformed" in str(exc):
                raise self._translate(exc) from None
            raise NotADatabaseError(f"{self.path} is not a motion database ({exc})") from None
        if version == 0 and tables == 0 and app == 0:
            if not (create or memory):
                raise NotADatabaseError(f"{self.path} is an empty file, not a motion database (create it with: biped init)")
            self._initialise()
            return
        if app != APPLICATION_ID:
            raise NotADatabaseError(f"{self.path} is an SQLite file but not a motion database")
        if version > SCHEMA_VERSION:
            raise SchemaVersionError(
                f"{self.path} has schema version {version}, newer than this program's {SCHEMA_VERSION}; upgrade the program")
        if version < 1:
            raise NotADatabaseError(f"{self.path} has no schema version; it is not a complete motion database")
        if version < SCHEMA_VERSION:
            self._migrate()

    def _migrate(self) -> None:
        """Schema 1 -> 2 (the ``rig`` table) -> 3 (the ``motion_window`` table), once, in one
        transaction. A database this process cannot write stays at its version and is read as
        it is (it has no rigs and no windows recorded)."""
        try:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                version = self._db.execute("PRAGMA user_version").fetchone()[0]
                if version == 1:
                    self._db.execute(_MIGRATE_1_TO_2)
                if version in (1, 2):
                    for statement in _MIGRATE_2_TO_3:
                        self._db.execute(statement)
                    self._db.execute("PRAGMA user_version = 3")  # SCHEMA_VERSION
                self._db.execute("COMMIT")
            except BaseException:
                self._rollback()
                raise
        except sqlite3.OperationalError as exc:
            if not _read_only_failure(exc) and "readonly" not in str(exc) and "read-only" not in str(exc):
                raise self._translate(exc) from None

    def _initialise(self) -> None:
        if self.path != ":memory:":
            self._db.execute("PRAGMA journal_mode = WAL")
        with self.transaction() as db:
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    db.execute(statement)
            db.execute("INSERT INTO meta(key, value) VALUES ('database_id', ?), ('generation', '0'), (?, ?)",
                       (uuid.uuid4().hex, DIGEST_KEY, digest_text(0)))
            db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
            db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    def close(self) -> None:
        self._db.close()

    # -- transactions -------------------------------------------------------------------
    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """``BEGIN IMMEDIATE`` ... ``COMMIT``; any exception rolls everything back (an SQLite
        error comes out as the project's :class:`DatabaseError` saying what it means)."""
        if self.read_only:
            raise self._read_only_error()
        try:
            self._db.execute("BEGIN IMMEDIATE")
        except sqlite3.Error as exc:
            raise self._translate(exc) from None
        try:
            yield self._db
        except sqlite3.Error as exc:
            self._rollback()
            raise self._translate(exc) from None
        except BaseException:
            self._rollback()
            raise
        try:
            self._db.execute("COMMIT")
        except sqlite3.Error as exc:
            self._rollback()
            raise self._translate(exc) from None

    def _rollback(self) -> None:
        # SQLite has already rolled back after some errors (corruption, I/O, full disk); a
        # second ROLLBACK would then raise and hide the error that matters
        if self._db.in_transaction:
            try:
                self._db.execute("ROLLBACK")
            except sqlite3.Error:
                pass  # the error being raised is the one that matters

    def _read_only_error(self) -> DatabaseReadOnlyError:
        return DatabaseReadOnlyError(f"database {self.path} is read-only (the file or its folder cannot be"
                                     " written); nothing was changed")

    def _translate(self, exc: sqlite3.Error) -> DatabaseError:
        text = str(exc)
        if "locked" in text or "busy" in text:
            return DatabaseBusyError(f"database {self.path} is busy (another process is writing); tried for {BUSY_TIMEOUT_MS} ms")
        if "readonly" in text or "read-only" in text:
            return self._read_only_error()
        if isinstance(exc, sqlite3.DatabaseError) and "malformed" in text:
            return CorruptDatabaseError(f"database {self.path} is damaged (SQLite: {text}); nothing was changed;"
                                        f" see what is damaged with: biped check {self.path}")
        if isinstance(exc, sqlite3.DatabaseError) and "not a database" in text:
            return NotADatabaseError(f"{self.path} is corrupt or not a motion database ({text})")
        return DatabaseError(f"database {self.path}: {text}")

    def _execute(self, sql: str, params: tuple = ()) -> sqlite3.Cursor:
        try:
            return self._db.execute(sql, params)
        except sqlite3.Error as exc:
            raise self._translate(exc) from None

    def _fetch(self, sql: str, params: tuple = ()) -> list[tuple]:
        """Every row of one statement, SQLite errors (also those met while stepping) translated."""
        try:
            return self._db.execute(sql, params).fetchall()
        except sqlite3.Error as exc:
            raise self._translate(exc) from None

    def _fetch_one(self, sql: str, params: tuple = ()) -> tuple | None:
        rows = self._fetch(sql, params)
        return rows[0] if rows else None

    # -- meta ---------------------------------------------------------------------------
    def meta(self, key: str) -> str | None:
        row = self._fetch_one("SELECT value FROM meta WHERE key = ?", (key,))
        return None if row is None else row[0]

    def set_meta(self, key: str, value: str) -> None:
        """Record a setting of the database itself (e.g. the preset it was created with), in
        one transaction. It changes no motion, so the write generation stays."""
        with self.transaction() as db:
            db.execute("INSERT INTO meta(key, value) VALUES (?, ?)"
                       " ON CONFLICT(key) DO UPDATE SET value = excluded.value", (key, value))

    @property
    def database_id(self) -> str:
        return self.meta("database_id") or ""

    @property
    def generation(self) -> int:
        return self._generation_of(self.meta("generation"))

    def _bump(self, db: sqlite3.Connection, digest: int | None = None) -> None:
        db.execute("UPDATE meta SET value = CAST(value AS INTEGER) + 1 WHERE key = 'generation'")
        row = db.execute("SELECT value FROM meta WHERE key = 'generation'").fetchone()
        if row is None:
            raise NotADatabaseError(f"{self.path}: meta has no generation counter"
                                    f" (repair it with: biped check {self.path} --repair); nothing was changed")
        self.written_generation = int(row[0])
        if digest is None:  # a writer that does not keep the running digest (repair): recompute it
            digest = self._computed_digest(db)
        self.written_digest = self._store_digest(db, digest)
        if _has_table(db, "motion_window"):  # issue 16: what a window index of this state must match
            row = db.execute("SELECT value FROM meta WHERE key = ?", (WINDOW_DIGEST_KEY,)).fetchone()
            value = None if row is None else digest_value(row[0])
            self.written_window_digest = digest_text(self._computed_window_digest(db) if value is None else value)

    # -- the codebook digest ------------------------------------------------------------
    @staticmethod
    def _computed_digest(db: sqlite3.Connection) -> int:
        """The digest of the codebooks as stored now: every whole motion's :func:`motion_digest`."""
        total, current, blobs = 0, None, []
        for motion_id, blob in db.execute(
                "SELECT number_animation, codeword FROM representation WHERE number_animation IN"
                " (SELECT number_animation FROM codebook JOIN animation USING (number_animation))"
                " ORDER BY number_animation, number_representation"):
            if motion_id != current:
                total += motion_digest(current, blobs) if current is not None else 0
                current, blobs = motion_id, []
            blobs.append(blob)
        if current is not None:
            total += motion_digest(current, blobs)
        return total % DIGEST_MODULUS

    def _digest_in(self, db: sqlite3.Connection) -> int:
        """The recorded digest (inside a transaction); computed from the codebooks when the
        database has none yet (made before the digest existed) or it is not valid."""
        row = db.execute("SELECT value FROM meta WHERE key = ?", (DIGEST_KEY,)).fetchone()
        value = None if row is None else digest_value(row[0])
        return self._computed_digest(db) if value is None else value

    @staticmethod
    def _store_digest(db: sqlite3.Connection, digest: int) -> str:
        text = digest_text(digest)
        db.execute("INSERT INTO meta(key, value) VALUES (?, ?) ON CONFLICT(key) DO UPDATE SET value = excluded.value",
                   (DIGEST_KEY, text))
        return text

    def state(self) -> tuple[int, str]:
        """``(generation, codebook digest)`` of one committed state. A database without a
        digest gets it computed from its codebooks (and recorded, when it can be written)."""
        rows = dict(self._fetch("SELECT key, value FROM meta WHERE key IN ('generation', ?)", (DIGEST_KEY,)))
        if digest_value(rows.get(DIGEST_KEY)) is not None:
            return self._generation_of(rows.get("generation")), rows[DIGEST_KEY]
        if not self.read_only:
            try:
                with self.transaction() as db:
                    generation = db.execute("SELECT value FROM meta WHERE key = 'generation'").fetchone()
                    return (self._generation_of(generation[0] if generation else None),
                            self._store_digest(db, self._digest_in(db)))
            except (DatabaseReadOnlyError, DatabaseBusyError):
                pass  # compute it without recording it
        try:
            self._db.execute("BEGIN")
            try:
                generation = self._db.execute("SELECT value FROM meta WHERE key = 'generation'").fetchone()
                digest = self._digest_in(self._db)
            finally:
                self._rollback()
        except sqlite3.Error as exc:
            raise self._translate(exc) from None
        return self._generation_of(generation[0] if generation else None), digest_text(digest)

    def _generation_of(self, value: object) -> int:
        value = value or 0
        try:
            return int(value)
        except (TypeError, ValueError):
            raise NotADatabaseError(f"{self.path}: meta generation is {value!r}, not a number"
                                    f" (repair it with: biped check {self.path} --repair)") from None

    # -- writes -------------------------------------------------------------------------
    def add(self, record: MotionRecord, *, layout: Layout | None = None) -> int:
        """Store one motion with its codebook in one transaction; returns its id.
        ``layout`` (skeleton layout hash, DOF and feature) is recorded on the first add."""
        return self.add_many([record], layout=layout)[0]

    def add_many(self, records: list[MotionRecord], *, layout: Layout | None = None,
                 window_spec: str | None = None) -> list[int]:
        """Store several motions in one transaction: all or none. Records that carry windows
        (issue 16) have them stored in the same transaction; ``window_spec`` (JSON) is recorded
        as the database's window spec when it has none yet."""
        with self.transaction() as db:
            digest = self._digest_in(db)
            ids = []
            windows = {}
            for record in records:
                motion_id, blobs = self._insert(db, record, layout)
                ids.append(motion_id)
                digest += motion_digest(motion_id, blobs)
                if record.windows is not None:
                    windows[motion_id] = record.windows
            if windows or window_spec is not None:
                self._insert_windows(db, windows, window_spec)
            self._bump(db, digest)
            return ids

    # -- windows (issue 16) -------------------------------------------------------------
    def add_windows(self, windows: dict, window_spec: str) -> None:
        """Store the windows of motions already stored (motion id -> window records) and record
        ``window_spec``, in one transaction (a database that starts keeping windows)."""
        with self.transaction() as db:
            missing = [m for m in windows if db.execute("SELECT 1 FROM animation WHERE number_animation = ?",
                                                        (int(m),)).fetchone() is None]
            if missing:
                raise UnknownMotionError(f"no motion with id {missing[0]} in {self.path}")
            self._insert_windows(db, windows, window_spec)
            self._bump(db, self._digest_in(db))

    def _insert_windows(self, db: sqlite3.Connection, windows: dict, window_spec: str | None) -> None:
        if window_spec is not None:
            row = db.execute("SELECT value FROM meta WHERE key = ?", (WINDOWS_KEY,)).fetchone()
            if row is None:
                db.execute("INSERT INTO meta(key, value) VALUES (?, ?)", (WINDOWS_KEY, window_spec))
            elif row[0] != window_spec:
                raise DatabaseError(f"database {self.path} keeps windows cut by {row[0]}, not {window_spec}")
        total = self._window_digest_in(db)
        for motion_id, records in windows.items():
            for window in records:
                blob = pack_array(np.asarray(window.codewords, dtype=np.float32))
                cursor = db.execute(
                    "INSERT INTO motion_window(number_animation, start_s, end_s, first_keyframe, n_keyframes, codewords)"
                    " VALUES (?, ?, ?, ?, ?, ?)", (int(motion_id), float(window.start_s), float(window.end_s),
                                                   int(window.first), int(window.count), blob))
                total += motion_digest(int(cursor.lastrowid), [blob])
        self._store_window_digest(db, total)

    @staticmethod
    def _computed_window_digest(db: sqlite3.Connection) -> int:
        """The window digest as stored now: every window's :func:`motion_digest` of its id and blob."""
        total = 0
        for window_id, blob in db.execute("SELECT number_window, codewords FROM motion_window WHERE number_animation"
                                          " IN (SELECT number_animation FROM animation)"):
            total += motion_digest(int(window_id), [blob])
        return total % DIGEST_MODULUS

    def _window_digest_in(self, db: sqlite3.Connection) -> int:
        row = db.execute("SELECT value FROM meta WHERE key = ?", (WINDOW_DIGEST_KEY,)).fetchone()
        value = None if row is None else digest_value(row[0])
        return self._computed_window_digest(db) if value is None else value

    def _store_window_digest(self, db: sqlite3.Connection, digest: int) -> None:
        text = digest_text(digest)
        db.execute("INSERT INTO meta(key, value) VALUES (?, ?) ON CONFLICT(key) DO UPDATE SET value = excluded.value",
                   (WINDOW_DIGEST_KEY, text))
        self.written_window_digest = text

    def window_spec(self) -> str | None:
        """The recorded window spec (JSON), or None: the database keeps no windows."""
        return self.meta(WINDOWS_KEY)

    def window_state(self) -> tuple[int, str]:
        """``(generation, window digest)`` of one committed state (what a window index file must match)."""
        rows = dict(self._fetch("SELECT key, value FROM meta WHERE key IN ('generation', ?)", (WINDOW_DIGEST_KEY,)))
        digest = rows.get(WINDOW_DIGEST_KEY)
        if digest_value(digest) is None and not self._windowed():
            digest = digest_text(0)
        elif digest_value(digest) is None:
            try:
                digest = digest_text(self._computed_window_digest(self._db))
            except sqlite3.Error as exc:
                raise self._translate(exc) from None
        return self._generation_of(rows.get("generation")), digest

    def _windowed(self) -> bool:
        """Whether the ``motion_window`` table exists (a read-only file of schema 2 has none)."""
        try:
            return _has_table(self._db, "motion_window")
        except sqlite3.Error as exc:
            raise self._translate(exc) from None

    def window_count(self) -> int:
        if not self._windowed():
            return 0
        return int(self._fetch_one("SELECT count(*) FROM motion_window WHERE number_animation IN"
                                   " (SELECT number_animation FROM animation)")[0])

    def motions_without_windows(self) -> list[int]:
        """Motions that have no window (stored before the database kept windows)."""
        if not self._windowed():
            return [int(m) for (m,) in self._fetch("SELECT number_animation FROM animation ORDER BY 1")]
        return [int(m) for (m,) in self._fetch(
            "SELECT number_animation FROM animation WHERE number_animation NOT IN"
            " (SELECT number_animation FROM motion_window) ORDER BY 1")]

    def window_rows(self) -> list[WindowRow]:
        """Every window's id, motion, time range and keyframes, in id order."""
        if not self._windowed():
            return []
        return [WindowRow(int(w), int(m), float(a), float(b), int(f), int(n)) for w, m, a, b, f, n in self._fetch(
            "SELECT number_window, number_animation, start_s, end_s, first_keyframe, n_keyframes FROM motion_window"
            " WHERE number_animation IN (SELECT number_animation FROM animation) ORDER BY number_window")]

    def windows_of(self, motion_ids: list[int]) -> list[tuple[int, np.ndarray]]:
        """``(window id, codewords)`` of the windows of the given motions, in id order."""
        if not self._windowed():
            return []
        found = []
        for motion_id in motion_ids:
            found.extend((int(w), unpack_array(b)) for w, b in self._fetch(
                "SELECT number_window, codewords FROM motion_window WHERE number_animation = ? ORDER BY 1",
                (int(motion_id),)))
        return sorted(found, key=lambda item: item[0])

    def window_codebooks(self) -> Iterator[tuple[int, np.ndarray]]:
        """Every window's codewords, in id order, read in one pass."""
        if not self._windowed():
            return
        cursor = self._execute("SELECT number_window, codewords FROM motion_window WHERE number_animation IN"
                               " (SELECT number_animation FROM animation) ORDER BY number_window")
        while True:
            try:
                rows = cursor.fetchmany(4096)
            except sqlite3.Error as exc:
                raise self._translate(exc) from None
            if not rows:
                break
            for window_id, blob in rows:
                yield int(window_id), unpack_array(blob)

    def _insert(self, db: sqlite3.Connection, record: MotionRecord, layout: Layout | None) -> tuple[int, list[bytes]]:
        if layout is not None and self._layout(db) is None:
            db.execute("INSERT INTO meta(key, value) VALUES ('layout', ?)", (layout.to_json(),))
        definition = json.dumps(record.skeleton.to_dict(), sort_keys=True)
        db.execute("INSERT OR IGNORE INTO skeleton(name, layout_hash, definition) VALUES (?, ?, ?)",
                   (record.skeleton.name, record.skeleton.layout_hash, definition))
        (skeleton_id,) = db.execute("SELECT skeleton_id FROM skeleton WHERE definition = ?", (definition,)).fetchone()
        cursor = db.execute(
            "INSERT INTO animation(file_animation, name, label, skeleton_id, feature, n_keyframes,"
            " keyframe_times, state_vectors, content_hash) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (_path_value(record.file), shown_text(record.name), shown_text(record.label), skeleton_id,
             json.dumps(record.feature, sort_keys=True),
             int(record.state_vectors.shape[0]), pack_array(np.asarray(record.times_s, dtype=np.float64)),
             pack_array(np.asarray(record.state_vectors, dtype=np.float64)), record.content_hash))
        motion_id = int(cursor.lastrowid)
        db.execute("INSERT INTO codebook(number_animation, quantizer, n_codewords, distortion, index_sequence)"
                   " VALUES (?, ?, ?, ?, ?)",
                   (motion_id, json.dumps(record.quantizer, sort_keys=True), len(record.codewords),
                    float(record.distortion), pack_array(np.asarray(record.index_sequence, dtype=np.int32))))
        codewords = np.asarray(record.codewords, dtype=np.float32)
        blobs = [pack_array(vector) for vector in codewords]
        db.executemany("INSERT INTO representation(number_animation, number_representation, codeword) VALUES (?, ?, ?)",
                       [(motion_id, number, blob) for number, blob in enumerate(blobs)])
        if record.rig is not None:  # schema 2: the clip's rig and mapping
            db.execute("INSERT INTO rig(number_animation, name, mapping) VALUES (?, ?, ?)",
                       (motion_id, shown_text(str(record.rig.get("rig", record.skeleton.name))),
                        json.dumps(record.rig, sort_keys=True)))
        return motion_id, blobs

    def remove(self, motion_id: int) -> None:
        """Delete a motion and (by cascade) its codebook and codewords."""
        with self.transaction() as db:
            digest = self._digest_in(db)
            whole = db.execute("SELECT 1 FROM codebook JOIN animation USING (number_animation)"
                               " WHERE number_animation = ?", (int(motion_id),)).fetchone()
            if whole is not None:
                blobs = [b for (b,) in db.execute("SELECT codeword FROM representation WHERE number_animation = ?"
                                                  " ORDER BY number_representation", (int(motion_id),))]
                digest -= motion_digest(int(motion_id), blobs)
            windows = db.execute("SELECT number_window, codewords FROM motion_window WHERE number_animation = ?",
                                 (int(motion_id),)).fetchall()
            if windows:  # issue 16: the motion's windows go by cascade; the digest follows
                self._store_window_digest(db, self._window_digest_in(db)
                                          - sum(motion_digest(int(w), [b]) for w, b in windows))
            deleted = db.execute("DELETE FROM animation WHERE number_animation = ?", (int(motion_id),)).rowcount
            if not deleted:
                raise UnknownMotionError(f"no motion with id {motion_id} in {self.path}")
            self._bump(db, digest)

    # -- reads --------------------------------------------------------------------------
    @staticmethod
    def _layout(db: sqlite3.Connection) -> Layout | None:
        row = db.execute("SELECT value FROM meta WHERE key = 'layout'").fetchone()
        if row is None:
            return None
        try:
            return Layout.from_json(row[0])
        except ValueError:
            raise NotADatabaseError(f"the database's meta layout is not valid: {str(row[0])[:60]!r}"
                                    " (repair it with: biped check DB --repair)") from None

    def layout(self) -> Layout | None:
        """The skeleton layout and feature all motions share (None while empty)."""
        try:
            return self._layout(self._db)
        except sqlite3.Error as exc:
            raise self._translate(exc) from None

    def count(self) -> int:
        return int(self._fetch_one("SELECT count(*) FROM animation")[0])

    def rigs(self) -> dict[str, int]:
        """Skeleton (rig) name -> number of motions stored with it."""
        rows = self._fetch("SELECT s.name, count(*) FROM animation a JOIN skeleton s USING (skeleton_id)"
                           " GROUP BY s.name ORDER BY s.name")
        return {str(name): int(n) for name, n in rows}

    def rig_of(self, motion_id: int) -> dict | None:
        """The rig and mapping recorded with a motion (None: not recorded, or schema 1)."""
        try:
            row = self._fetch_one("SELECT mapping FROM rig WHERE number_animation = ?", (int(motion_id),))
        except DatabaseError:
            return None
        return None if row is None else json.loads(row[0])

    def find_by_hash(self, content_hash: str) -> int | None:
        row = self._fetch_one("SELECT number_animation FROM animation WHERE content_hash = ? LIMIT 1",
                              (content_hash,))
        return None if row is None else int(row[0])

    def content(self) -> dict[str, list[tuple]]:
        """Issue 18: every stored row of every table, in key order, as stored, except the time
        each motion was added and the database's random identity: what two ingests of the same
        files must agree on byte for byte (``bench ingest``, tests/ingest)."""
        return {table: self._db.execute(query).fetchall() for table, query in _CONTENT_QUERIES.items()}

    def rows(self) -> list[MotionRow]:
        """Every whole motion's summary; ``file`` is the source path as it was given (see
        :func:`shown_text` to print it)."""
        rows = self._fetch(
            "SELECT a.number_animation, a.name, a.label, a.file_animation, a.n_keyframes, c.n_codewords, a.added_at"
            " FROM animation a JOIN codebook c USING (number_animation) ORDER BY a.number_animation")
        return [MotionRow(i, name, label, _path_text(file), *rest) for i, name, label, file, *rest in rows]

    def get(self, motion_id: int) -> StoredMotion:
        row = self._fetch_one(
            "SELECT a.name, a.label, a.file_animation, s.definition, a.feature, a.keyframe_times, a.state_vectors,"
            " a.content_hash, c.index_sequence, c.distortion, c.quantizer"
            " FROM animation a JOIN skeleton s USING (skeleton_id) JOIN codebook c USING (number_animation)"
            " WHERE a.number_animation = ?", (int(motion_id),))
        if row is None:
            raise UnknownMotionError(f"no motion with id {motion_id} in {self.path}")
        name, label, file, definition, feature, times, vectors, content_hash, sequence, distortion, quantizer = row
        codewords = self._codewords_of(int(motion_id))
        record = MotionRecord(name, label, _path_text(file), Skeleton.from_dict(json.loads(definition)), json.loads(feature),
                              unpack_array(times), unpack_array(vectors), content_hash, codewords,
                              unpack_array(sequence), float(distortion), json.loads(quantizer))
        return StoredMotion(int(motion_id), record)

    def _codewords_of(self, motion_id: int) -> np.ndarray:
        blobs = self._fetch("SELECT codeword FROM representation WHERE number_animation = ?"
                            " ORDER BY number_representation", (motion_id,))
        return np.stack([unpack_array(b) for (b,) in blobs]) if blobs else np.empty((0, 0), dtype=np.float32)

    def codebooks(self) -> Iterator[tuple[int, np.ndarray]]:
        """Every motion's codewords, in id order, read in one pass. Codeword rows of a motion
        that is gone or has no codebook row (outside SQL can leave such orphans) are left
        out: an index must hold only motions a query can name."""
        cursor = self._execute("SELECT number_animation, codeword FROM representation WHERE number_animation IN"
                               " (SELECT number_animation FROM codebook JOIN animation USING (number_animation))"
                               " ORDER BY number_animation, number_representation")
        current, vectors = None, []
        while True:
            try:  # stepping the cursor reads pages: a damaged one fails here
                row = next(cursor, None)
            except sqlite3.Error as exc:
                raise self._translate(exc) from None
            if row is None:
                break
            motion_id, blob = row
            if motion_id != current:
                if current is not None:
                    yield current, np.stack(vectors)
                current, vectors = motion_id, []
            vectors.append(unpack_array(blob))
        if current is not None:
            yield current, np.stack(vectors)

    def sequences(self) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """Every motion's ``(id, state vectors, index sequence)``, in id order (issue 13)."""
        rows = self._fetch("SELECT a.number_animation, a.state_vectors, c.index_sequence FROM animation a"
                           " JOIN codebook c USING (number_animation) ORDER BY a.number_animation")
        for motion_id, vectors, sequence in rows:
            yield int(motion_id), unpack_array(vectors), unpack_array(sequence)

    # -- files beside the database --------------------------------------------------------
    def sidecar_path(self, suffix: str) -> Path | None:
        """``DB.<suffix>`` beside the database file (None for ``":memory:"``)."""
        if self.path == ":memory:":
            return None
        return Path(f"{self.path}.{suffix}")

    def sidecar_files(self, pattern: str) -> dict[str, Path]:
        return sidecar_files(self.path, pattern)

    # -- snapshots (what engine/database/check.py reads) -----------------------------------
    @contextmanager
    def snapshot(self) -> Iterator[SQLiteSnapshot]:
        """One read transaction on a separate read-only connection (:func:`reader_uri`): a
        consistent snapshot that never blocks writers (WAL) and cannot change the file. A
        private in-memory database is read on its own connection."""
        memory = self.path == ":memory:"
        try:
            db = self._db if memory else sqlite3.connect(reader_uri(self.path), uri=True, isolation_level=None,
                                                         timeout=BUSY_TIMEOUT_MS / 1000)
        except sqlite3.Error as exc:
            raise DatabaseError(f"cannot read database {self.path}: {exc}") from None
        try:
            try:
                db.execute("BEGIN")
            except sqlite3.Error as exc:
                raise DatabaseError(f"cannot read database {self.path}: {exc}") from None
            try:
                yield SQLiteSnapshot(db)
            except sqlite3.Error as exc:
                raise DatabaseError(f"cannot read database {self.path}: {exc}") from None
            if db.in_transaction:
                try:
                    db.execute("COMMIT")
                except sqlite3.Error:
                    pass  # only the end of the read transaction failed: what was read stands
        finally:
            if memory:
                self._rollback()
            else:
                db.close()

    @contextmanager
    def repair(self) -> Iterator[SQLiteSnapshot]:
        """The repair's write transaction (:meth:`transaction`), yielding a snapshot of the state
        it acts on, read under the write lock."""
        with self.transaction() as db:
            yield SQLiteSnapshot(db)

    # -- repair (used by engine/database/check.py) --
    # Each write below must be called inside ``with store.transaction():`` (the one repair
    # transaction); none commits on its own, so an error anywhere rolls the whole repair back.
    def repair_backup(self, target: str | Path) -> None:
        """Copy the database to ``target`` (a new, empty file) with SQLite's online backup API.

        Called inside the repair's write transaction before its first write: the copy is read
        through a second, read-only connection, which sees exactly the committed state the
        repair acts on (this connection holds the write lock, so nobody can change it)."""
        source = sqlite3.connect(f"file:{Path(self.path).absolute().as_posix()}?mode=ro", uri=True,
                                 timeout=BUSY_TIMEOUT_MS / 1000)
        try:
            destination = sqlite3.connect(str(target))
            try:
                source.backup(destination)
            finally:
                destination.close()
        except sqlite3.Error as exc:
            raise self._translate(exc) from None
        finally:
            source.close()

    def repair_set_meta(self, key: str, value: str) -> None:
        self._db.execute("INSERT INTO meta(key, value) VALUES (?, ?)"
                         " ON CONFLICT(key) DO UPDATE SET value = excluded.value", (key, value))

    def repair_delete_meta(self, key: str) -> None:
        self._db.execute("DELETE FROM meta WHERE key = ?", (key,))

    def repair_skeleton_hash(self, skeleton_id: int, layout_hash: str) -> None:
        """Store the layout hash a skeleton row's definition gives (it is derived from it)."""
        self._db.execute("UPDATE skeleton SET layout_hash = ? WHERE skeleton_id = ?", (layout_hash, int(skeleton_id)))

    def repair_replace_codebook(self, motion_id: int, *, quantizer: dict, codewords: np.ndarray,
                                index_sequence: np.ndarray, distortion: float) -> None:
        """Replace a motion's codebook row and codewords, written as :meth:`_insert` writes them."""
        db, motion_id = self._db, int(motion_id)
        db.execute("DELETE FROM representation WHERE number_animation = ?", (motion_id,))
        db.execute("DELETE FROM codebook WHERE number_animation = ?", (motion_id,))
        db.execute("INSERT INTO codebook(number_animation, quantizer, n_codewords, distortion, index_sequence)"
                   " VALUES (?, ?, ?, ?, ?)",
                   (motion_id, json.dumps(quantizer, sort_keys=True), len(codewords), float(distortion),
                    pack_array(np.asarray(index_sequence, dtype=np.int32))))
        db.executemany("INSERT INTO representation(number_animation, number_representation, codeword) VALUES (?, ?, ?)",
                       [(motion_id, number, pack_array(vector))
                        for number, vector in enumerate(np.asarray(codewords, dtype=np.float32))])

    def repair_remove_motion(self, motion_id: int) -> None:
        """Delete a motion and every row of it (explicitly: the rows may predate foreign keys)."""
        for statement in ("DELETE FROM representation WHERE number_animation = ?",
                          "DELETE FROM codebook WHERE number_animation = ?",
                          *(("DELETE FROM rig WHERE number_animation = ?",) if _has_rig_table(self._db) else ()),
                          *(("DELETE FROM motion_window WHERE number_animation = ?",)
                            if _has_table(self._db, "motion_window") else ()),
                          "DELETE FROM animation WHERE number_animation = ?"):
            self._db.execute(statement, (int(motion_id),))

    def repair_remove_orphans(self, motion_id: int) -> None:
        """Delete the codebook, codeword and rig rows of a motion that does not exist."""
        self._db.execute("DELETE FROM codebook WHERE number_animation = ?", (int(motion_id),))
        self._db.execute("DELETE FROM representation WHERE number_animation = ?", (int(motion_id),))
        if _has_rig_table(self._db):
            self._db.execute("DELETE FROM rig WHERE number_animation = ?", (int(motion_id),))
        if _has_table(self._db, "motion_window"):
            self._db.execute("DELETE FROM motion_window WHERE number_animation = ?", (int(motion_id),))

    def repair_bump_generation(self) -> None:
        """The repair is a write like any other: saved indexes become stale (the window digest
        is recomputed too: the repair may have deleted windows)."""
        self._bump(self._db)
        if _has_table(self._db, "motion_window"):
            self._store_window_digest(self._db, self._computed_window_digest(self._db))


_RIG_TABLE = "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'rig'"


def _has_rig_table(db: sqlite3.Connection) -> bool:
    """Whether the ``rig`` table exists (schema 2; a read-only schema-1 file has none)."""
    return db.execute(_RIG_TABLE).fetchone() is not None


def _has_table(db: sqlite3.Connection, name: str) -> bool:
    """Whether table ``name`` exists (a read-only file of an older schema may lack it)."""
    return db.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (name,)).fetchone() is not None


class SQLiteSnapshot:
    """The :class:`~engine.store.protocol.Snapshot` of one SQLite read (or repair) transaction:
    the stored values as they are; a damaged page raises :class:`SnapshotReadError`."""

    def __init__(self, connection: sqlite3.Connection) -> None:
        self._db = connection

    def _rows(self, sql: str, params: tuple = ()) -> list[tuple]:
        try:
            return self._db.execute(sql, params).fetchall()
        except sqlite3.DatabaseError as exc:
            raise SnapshotReadError(str(exc)) from None

    def integrity(self, limit: int = 20) -> list[str]:
        rows = [str(row[0]) for row in self._rows(f"PRAGMA integrity_check({int(limit)})")]
        return [line for row in rows for line in row.splitlines() if not line.startswith("***")]

    def meta(self) -> dict[str, object]:
        return {str(key): value for key, value in self._rows("SELECT key, value FROM meta")}

    def motions(self) -> list[RawMotion]:
        rows = self._rows(
            "SELECT a.number_animation, a.name, a.feature, a.n_keyframes, a.keyframe_times, a.state_vectors,"
            " s.definition, s.layout_hash, s.skeleton_id FROM animation a LEFT JOIN skeleton s USING (skeleton_id)"
            " ORDER BY a.number_animation")
        return [RawMotion(*row) for row in rows]

    def codebook(self, motion_id: int) -> RawCodebook | None:
        rows = self._rows("SELECT quantizer, n_codewords, distortion, index_sequence FROM codebook"
                          " WHERE number_animation = ?", (int(motion_id),))
        return RawCodebook(*rows[0]) if rows else None

    def codeword_blobs(self, motion_id: int) -> list[tuple[object, object]]:
        return self._rows("SELECT number_representation, codeword FROM representation WHERE number_animation = ?"
                          " ORDER BY number_representation", (int(motion_id),))

    def orphan_codebooks(self) -> list[int]:
        return [int(m) for (m,) in self._rows("SELECT number_animation FROM codebook WHERE number_animation NOT IN"
                                              " (SELECT number_animation FROM animation) ORDER BY 1")]

    def orphan_codewords(self) -> list[tuple[int, int]]:
        return [(int(m), int(n)) for m, n in self._rows(
            "SELECT number_animation, count(*) FROM representation WHERE"
            " number_animation NOT IN (SELECT number_animation FROM animation)"
            " GROUP BY number_animation ORDER BY 1")]

    def orphan_windows(self) -> list[tuple[int, int]]:
        """``(motion id, window rows)`` of motions that have windows but no ``animation`` row (issue 16)."""
        if not self._rows("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'motion_window'"):
            return []  # an older schema, read as it is
        return [(int(m), int(n)) for m, n in self._rows(
            "SELECT number_animation, count(*) FROM motion_window WHERE"
            " number_animation NOT IN (SELECT number_animation FROM animation)"
            " GROUP BY number_animation ORDER BY 1")]

    def orphan_rigs(self) -> list[int]:
        if not self._rows(_RIG_TABLE):
            return []  # schema 1, read as it is
        return [int(m) for (m,) in self._rows("SELECT number_animation FROM rig WHERE number_animation NOT IN"
                                              " (SELECT number_animation FROM animation) ORDER BY 1")]
