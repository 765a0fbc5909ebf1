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
* ``motion_window`` (schema 3) — the windows of segment search: per window its
  motion, time range, keyframes and codebook (one BLOB), gone with its ``animation`` row; the
  ``meta`` keys ``windows`` (the window spec) and ``window_digest`` (as ``codebook_digest``);
* ``source`` (schema 4) — the bytes of a motion's source file, when
  ``store.keep_files`` kept them, gone with its ``animation`` row; since schema 4 the content
  hash is unique;
* ``meta`` — the database's id, its write generation (bumped by every write transaction, so an index file
  can tell it is stale), the layout every motion must share, and ``codebook_digest``
  (:mod:`engine.store.digest`), updated in the transaction of every add and remove.

Text: a source path that is not valid UTF-8 (a file name of other bytes, which Python holds
with ``surrogateescape``) is stored losslessly as a BLOB of its bytes in ``file_animation`` and
read back as the same ``str``; names and labels are stored as shown (:func:`shown_text`,
``caf\\xe9``). Every TEXT value is read through :func:`~engine.store.text.read_text`: one
that is not UTF-8 (a flipped byte, outside SQL) is read as shown instead of failing the read. A database that cannot be written (the file, or the folder its write-ahead log
needs) is opened read-only; writes to it raise :class:`DatabaseReadOnlyError`.

Arrays are BLOBs (:mod:`engine.store.arrays`), never pickles. Every write is one ``BEGIN
IMMEDIATE`` transaction (SQLite's one writer lock): an error halfway leaves the file as it was.
Files kept beside the database (index files, backups) are named ``DB.<suffix>``
(:meth:`SQLiteStore.sidecar_path`). The statements every SQL store shares are in
:mod:`engine.store.sql`; what is SQLite's own (connecting, DDL and migrations, PRAGMAs, URIs,
file paths, error texts) stays in this module.
"""

from __future__ import annotations

import os
import re
import sqlite3
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


from engine.errors import (CorruptDatabaseError, DatabaseBusyError, DatabaseError, DatabaseNotFoundError,
                           DatabaseReadOnlyError, NotADatabaseError, SchemaVersionError)
from engine.store.digest import DIGEST_KEY, digest_text
from engine.store.sql import Dialect, SQLSnapshot, SQLStore, path_bytes
from engine.store.protocol import SnapshotReadError
from engine.store.text import is_utf8, read_text, shown_text

SCHEMA_VERSION = 4
"""1: the paper's tables; 2: adds ``rig`` (each clip's rig and canonical mapping);
3: adds ``motion_window`` (the windows of segment search); 4: adds ``source`` (a
motion's file bytes, kept on request) and makes the content hash unique."""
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
CREATE UNIQUE INDEX animation_by_hash ON animation(content_hash);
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
CREATE TABLE source (
    number_animation INTEGER PRIMARY KEY REFERENCES animation(number_animation) ON DELETE CASCADE,
    data             BLOB NOT NULL
);
"""

#: What each schema version adds to the one before (run on open, once, each step in one
#: transaction: :meth:`SQLiteStore._migrate`). 3 -> 4 makes the content-hash index unique only
#: when the rows already stored have no repeated hash (older versions allowed a repeat through
#: the library); writes check for a stored hash inside their transaction either way.
_MIGRATIONS = {
    1: ["""CREATE TABLE IF NOT EXISTS rig (
    number_animation INTEGER PRIMARY KEY REFERENCES animation(number_animation) ON DELETE CASCADE,
    name             TEXT NOT NULL,
    mapping          TEXT NOT NULL
)"""],
    2: [statement for statement in _SCHEMA.split(";") if "motion_window" in statement],
    3: ["""CREATE TABLE IF NOT EXISTS source (
    number_animation INTEGER PRIMARY KEY REFERENCES animation(number_animation) ON DELETE CASCADE,
    data             BLOB NOT NULL
)""", "unique content hash"],
}



def _path_value(text: str) -> str | bytes:
    """A source path as stored: TEXT when it is valid UTF-8, else a BLOB of its bytes (read
    back by :func:`engine.store.sql.path_text`)."""
    try:
        text.encode("utf-8")
        return text
    except UnicodeEncodeError:
        return path_bytes(text)


def stored_path(text: str) -> str | bytes:
    """A source path as this store keeps it in ``file_animation`` (:func:`_path_value`)."""
    return _path_value(text)


def schema_statements() -> list[str]:
    """The statements that make today's tables in an empty SQLite file."""
    return [statement for statement in _SCHEMA.split(";") if statement.strip()]


def mark_as_motion_database(db: sqlite3.Connection) -> None:
    """Mark a file whose tables were just made (inside their transaction) as a motion database
    of today's schema version."""
    db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")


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


def _log_missing_beside_shm(path: str | os.PathLike) -> bool:
    """Whether the ``-shm`` file of WAL mode is there but its write-ahead log is gone (or was
    made again empty): the shared memory then names log frames no file holds."""
    wal, shm = Path(f"{path}-wal"), Path(f"{path}-shm")
    return shm.exists() and (not wal.exists() or wal.stat().st_size == 0)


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



class SQLiteStore(SQLStore):
    """The motion store on one SQLite file (:class:`~engine.store.protocol.MotionStore`); every
    method is one statement or transaction."""

    dialect = Dialect(placeholder="?", system="SQLite")
    driver_errors = (sqlite3.Error,)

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
            connection.text_factory = read_text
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
            if not memory and "disk I/O error" in str(exc) and _log_missing_beside_shm(self.path):
                raise CorruptDatabaseError(
                    f"database {self.path} cannot be read: its write-ahead log {Path(self.path).name}-wal is missing"
                    f" beside its shared-memory file {Path(self.path).name}-shm (deleted while the database was"
                    " open?); nothing was changed. The writes it held since the last checkpoint are lost unless it"
                    " is put back; to open the database as last checkpointed, stop every process using it and"
                    f" remove {Path(self.path).name}-shm") from None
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
        """Bring an older schema up to :data:`SCHEMA_VERSION`, one step (:data:`_MIGRATIONS`) a
        transaction, each re-reading the version under the write lock (another process may have
        migrated first). A database this process cannot write stays at its version and is read
        as it is (what a newer table would hold is simply absent)."""
        try:
            while True:
                self._db.execute("BEGIN IMMEDIATE")
                try:
                    version = self._db.execute("PRAGMA user_version").fetchone()[0]
                    if version >= SCHEMA_VERSION:
                        self._db.execute("COMMIT")
                        return
                    for statement in _MIGRATIONS[version]:
                        if statement == "unique content hash":
                            self._unique_hash_index()
                        else:
                            self._db.execute(statement)
                    self._db.execute(f"PRAGMA user_version = {version + 1}")
                    self._db.execute("COMMIT")
                except BaseException:
                    self._rollback()
                    raise
        except sqlite3.OperationalError as exc:
            if not _read_only_failure(exc) and "readonly" not in str(exc) and "read-only" not in str(exc):
                raise self._translate(exc) from None

    def _unique_hash_index(self) -> None:
        repeats = self._db.execute("SELECT count(*) - count(DISTINCT content_hash) FROM animation").fetchone()[0]
        if repeats == 0:
            self._db.execute("DROP INDEX IF EXISTS animation_by_hash")
            self._db.execute("CREATE UNIQUE INDEX animation_by_hash ON animation(content_hash)")

    def _initialise(self) -> None:
        if self.path != ":memory:":
            self._db.execute("PRAGMA journal_mode = WAL")
        with self.transaction() as db:
            for statement in schema_statements():
                db.execute(statement)
            db.execute("INSERT INTO meta(key, value) VALUES ('database_id', ?), ('generation', '0'), (?, ?)",
                       (uuid.uuid4().hex, DIGEST_KEY, digest_text(0)))
            mark_as_motion_database(db)

    def close(self) -> None:
        self._db.close()

    # -- what SQLite supplies to the shared logic -----------------------------------------------
    def _begin_write(self) -> None:
        self._db.execute("BEGIN IMMEDIATE")

    def _rollback(self) -> None:
        # SQLite has already rolled back after some errors (corruption, I/O, full disk); a
        # second ROLLBACK would then raise and hide the error that matters
        if self._db.in_transaction:
            try:
                self._db.execute("ROLLBACK")
            except sqlite3.Error:
                pass  # the error being raised is the one that matters

    def _translate(self, exc: BaseException) -> DatabaseError:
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

    def _path_value(self, text: str) -> str | bytes:
        return _path_value(text)

    def _has_table(self, db: sqlite3.Connection, name: str) -> bool:
        """Whether table ``name`` exists (a read-only file of an older schema may lack one)."""
        return _has_table(db, name)

    def _run_many(self, db: sqlite3.Connection, sql: str, rows: list[tuple]) -> None:
        db.executemany(sql, rows)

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
            db.text_factory = read_text
        except sqlite3.Error as exc:
            raise DatabaseError(f"cannot read database {self.path}: {exc}") from None
        try:
            try:
                db.execute("BEGIN")
            except sqlite3.Error as exc:
                raise DatabaseError(f"cannot read database {self.path}: {exc}") from None
            try:
                yield SQLiteSnapshot(db, self)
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
            yield SQLiteSnapshot(db, self)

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


def _has_table(db: sqlite3.Connection, name: str) -> bool:
    return db.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (name,)).fetchone() is not None


class SQLiteSnapshot(SQLSnapshot):
    """The :class:`~engine.store.protocol.Snapshot` of one SQLite read (or repair) transaction:
    the stored values as they are; a damaged page raises :class:`SnapshotReadError`."""

    def _rows(self, sql: str, params: tuple = ()) -> list[tuple]:
        try:
            return self._db.execute(sql, params).fetchall()
        except sqlite3.DatabaseError as exc:
            raise SnapshotReadError(str(exc)) from None

    def _has_table(self, name: str) -> bool:
        return bool(self._rows("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (name,)))

    def damaged_text(self) -> list[tuple[int, str, bytes]]:
        """Read as bytes (a source path kept as a BLOB is not text), each checked for UTF-8."""
        columns = [c for c in SQLiteStore.REPAIRABLE_TEXT]
        rows = self._rows("SELECT number_animation, " + ", ".join(
            f"CASE WHEN typeof({c}) = 'text' THEN CAST({c} AS BLOB) END" for c in columns) + " FROM animation"
            " ORDER BY number_animation")
        found = []
        for motion_id, *values in rows:
            for column, value in zip(columns, values):
                if isinstance(value, bytes) and not is_utf8(value):
                    found.append((int(motion_id), column, value))
        return found

    def integrity(self, limit: int = 20) -> list[str]:
        rows = [str(row[0]) for row in self._rows(f"PRAGMA integrity_check({int(limit)})")]
        return [line for row in rows for line in row.splitlines() if not line.startswith("***")]
