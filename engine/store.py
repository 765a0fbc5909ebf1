"""The motion database: one SQLite file, after the paper's E-R model.

Tables (docs/architecture.md draws them):

* ``animation`` — one row per motion: ``number_animation`` (primary key), ``file_animation``
  (its source), name, label, skeleton, feature kind, number of keyframes, keyframe times and
  state vectors, and a content hash so a re-import is recognised;
* ``representation`` — the codewords of a motion, keyed by (``number_animation``,
  ``number_representation``);
* ``codebook`` — per motion: the per-keyframe codeword index sequence, the distortion and the
  quantizer parameters the codebook was made with;
* ``skeleton`` — skeleton definitions (JSON), shared by the motions that use them;
* ``meta`` — the database's id, its write generation (bumped by every write transaction, so an index file
  can tell it is stale) and the layout every motion must share.

Arrays are BLOBs with their dtype and shape in a small header, never pickles. Every write is
one ``BEGIN IMMEDIATE`` transaction: an error halfway leaves the file as it was. SQL is kept
behind this class so a server database could replace it.
"""

from __future__ import annotations

import json
import sqlite3
import struct
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from engine.errors import (DatabaseBusyError, DatabaseError, DatabaseNotFoundError, NotADatabaseError,
                           SchemaVersionError, UnknownMotionError)
from engine.skeleton import Skeleton

SCHEMA_VERSION = 1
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
"""


# -- arrays as BLOBs ---------------------------------------------------------------------------
_ARRAY_MAGIC = b"NPA1"


def pack_array(array: np.ndarray) -> bytes:
    """An array as bytes: magic, dtype string, shape, then the raw little-endian data."""
    array = np.ascontiguousarray(array)
    if array.dtype.byteorder == ">":
        array = array.astype(array.dtype.newbyteorder("<"))
    dtype = array.dtype.str.encode()
    header = _ARRAY_MAGIC + struct.pack("<B", len(dtype)) + dtype + struct.pack("<B", array.ndim)
    header += struct.pack(f"<{array.ndim}q", *array.shape)
    return header + array.tobytes()


def unpack_array(blob: bytes) -> np.ndarray:
    """Inverse of :func:`pack_array`; a malformed blob raises :class:`NotADatabaseError`."""
    try:
        if not blob.startswith(_ARRAY_MAGIC):
            raise ValueError("bad magic")
        at = len(_ARRAY_MAGIC)
        (dtype_len,) = struct.unpack_from("<B", blob, at)
        at += 1
        dtype = np.dtype(blob[at: at + dtype_len].decode())
        if dtype.hasobject:
            raise ValueError("object arrays are not allowed")
        at += dtype_len
        (ndim,) = struct.unpack_from("<B", blob, at)
        at += 1
        shape = struct.unpack_from(f"<{ndim}q", blob, at)
        at += 8 * ndim
        count = int(np.prod(shape, dtype=np.int64))
        if count * dtype.itemsize != len(blob) - at:
            raise ValueError("size does not match the shape")
        array = np.frombuffer(blob, dtype=dtype, offset=at, count=count).reshape(shape)
    except (ValueError, TypeError, struct.error) as exc:
        raise NotADatabaseError(f"the database holds a malformed array ({exc})") from None
    array.setflags(write=False)
    return array


# -- records -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class MotionRecord:
    """Everything stored for one motion (what :meth:`MotionStore.add` takes)."""

    name: str
    label: str
    file: str
    skeleton: Skeleton
    feature: dict
    times_s: np.ndarray
    state_vectors: np.ndarray
    content_hash: str
    codewords: np.ndarray
    index_sequence: np.ndarray
    distortion: float
    quantizer: dict


@dataclass(frozen=True)
class MotionRow:
    """The summary line of a stored motion (what listings show)."""

    id: int
    name: str
    label: str
    file: str
    n_keyframes: int
    n_codewords: int
    added_at: str


@dataclass(frozen=True)
class StoredMotion:
    """A stored motion with its state vectors and codebook."""

    id: int
    record: MotionRecord


class MotionStore:
    """Narrow interface over the SQLite file; every method is one statement or transaction."""

    def __init__(self, connection: sqlite3.Connection, path: str) -> None:
        self._db = connection
        self.path = path
        self.written_generation: int | None = None
        """The generation this connection's last write committed (None before any write)."""

    # -- opening ----------------------------------------------------------------------------
    @classmethod
    def open(cls, path: str | Path, *, create: bool = False) -> MotionStore:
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
        uri = "file::memory:" if memory else f"file:{Path(path).absolute().as_posix()}?mode={'rwc' if create else 'rw'}"
        try:
            connection = sqlite3.connect(uri, uri=True, isolation_level=None, timeout=BUSY_TIMEOUT_MS / 1000,
                                         check_same_thread=False)
        except sqlite3.Error as exc:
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

    def _initialise(self) -> None:
        if self.path != ":memory:":
            self._db.execute("PRAGMA journal_mode = WAL")
        with self.transaction() as db:
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    db.execute(statement)
            db.execute("INSERT INTO meta(key, value) VALUES ('database_id', ?), ('generation', '0')",
                       (uuid.uuid4().hex,))
            db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
            db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    def close(self) -> None:
        self._db.close()

    # -- transactions -------------------------------------------------------------------
    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """``BEGIN IMMEDIATE`` ... ``COMMIT``; any exception rolls everything back."""
        try:
            self._db.execute("BEGIN IMMEDIATE")
        except sqlite3.Error as exc:
            raise self._translate(exc) from None
        try:
            yield self._db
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
            self._db.execute("ROLLBACK")

    def _translate(self, exc: sqlite3.Error) -> DatabaseError:
        text = str(exc)
        if "locked" in text or "busy" in text:
            return DatabaseBusyError(f"database {self.path} is busy (another process is writing); tried for {BUSY_TIMEOUT_MS} ms")
        if isinstance(exc, sqlite3.DatabaseError) and ("not a database" in text or "malformed" in text):
            return NotADatabaseError(f"{self.path} is corrupt or not a motion database ({text})")
        return DatabaseError(f"database {self.path}: {text}")

    def _execute(self, sql: str, params: tuple = ()) -> sqlite3.Cursor:
        try:
            return self._db.execute(sql, params)
        except sqlite3.Error as exc:
            raise self._translate(exc) from None

    # -- meta ---------------------------------------------------------------------------
    def meta(self, key: str) -> str | None:
        row = self._execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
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
        value = self.meta("generation") or 0
        try:
            return int(value)
        except ValueError:
            raise NotADatabaseError(f"{self.path}: meta generation is {value!r}, not a number"
                                    f" (repair it with: biped check {self.path} --repair)") from None

    def _bump(self, db: sqlite3.Connection) -> None:
        db.execute("UPDATE meta SET value = CAST(value AS INTEGER) + 1 WHERE key = 'generation'")
        self.written_generation = int(db.execute("SELECT value FROM meta WHERE key = 'generation'").fetchone()[0])

    # -- writes -------------------------------------------------------------------------
    def add(self, record: MotionRecord, *, layout: dict | None = None) -> int:
        """Store one motion with its codebook in one transaction; returns its id.
        ``layout`` (skeleton layout hash, DOF and feature) is recorded on the first add."""
        return self.add_many([record], layout=layout)[0]

    def add_many(self, records: list[MotionRecord], *, layout: dict | None = None) -> list[int]:
        """Store several motions in one transaction: all or none."""
        with self.transaction() as db:
            ids = [self._insert(db, record, layout) for record in records]
            self._bump(db)
            return ids

    def _insert(self, db: sqlite3.Connection, record: MotionRecord, layout: dict | None) -> int:
        if layout is not None and self._layout(db) is None:
            db.execute("INSERT INTO meta(key, value) VALUES ('layout', ?)", (json.dumps(layout, sort_keys=True),))
        definition = json.dumps(record.skeleton.to_dict(), sort_keys=True)
        db.execute("INSERT OR IGNORE INTO skeleton(name, layout_hash, definition) VALUES (?, ?, ?)",
                   (record.skeleton.name, record.skeleton.layout_hash, definition))
        (skeleton_id,) = db.execute("SELECT skeleton_id FROM skeleton WHERE definition = ?", (definition,)).fetchone()
        cursor = db.execute(
            "INSERT INTO animation(file_animation, name, label, skeleton_id, feature, n_keyframes,"
            " keyframe_times, state_vectors, content_hash) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (record.file, record.name, record.label, skeleton_id, json.dumps(record.feature, sort_keys=True),
             int(record.state_vectors.shape[0]), pack_array(np.asarray(record.times_s, dtype=np.float64)),
             pack_array(np.asarray(record.state_vectors, dtype=np.float64)), record.content_hash))
        motion_id = int(cursor.lastrowid)
        db.execute("INSERT INTO codebook(number_animation, quantizer, n_codewords, distortion, index_sequence)"
                   " VALUES (?, ?, ?, ?, ?)",
                   (motion_id, json.dumps(record.quantizer, sort_keys=True), len(record.codewords),
                    float(record.distortion), pack_array(np.asarray(record.index_sequence, dtype=np.int32))))
        codewords = np.asarray(record.codewords, dtype=np.float32)
        db.executemany("INSERT INTO representation(number_animation, number_representation, codeword) VALUES (?, ?, ?)",
                       [(motion_id, number, pack_array(vector)) for number, vector in enumerate(codewords)])
        return motion_id

    def remove(self, motion_id: int) -> None:
        """Delete a motion and (by cascade) its codebook and codewords."""
        with self.transaction() as db:
            deleted = db.execute("DELETE FROM animation WHERE number_animation = ?", (int(motion_id),)).rowcount
            if not deleted:
                raise UnknownMotionError(f"no motion with id {motion_id} in {self.path}")
            self._bump(db)

    # -- reads --------------------------------------------------------------------------
    @staticmethod
    def _layout(db: sqlite3.Connection) -> dict | None:
        row = db.execute("SELECT value FROM meta WHERE key = 'layout'").fetchone()
        if row is None:
            return None
        try:
            layout = json.loads(row[0])
        except (TypeError, ValueError):
            layout = None
        if not isinstance(layout, dict) or not isinstance(layout.get("dimension"), int):
            raise NotADatabaseError(f"the database's meta layout is not valid: {str(row[0])[:60]!r}"
                                    " (repair it with: biped check DB --repair)")
        return layout

    def layout(self) -> dict | None:
        """The skeleton layout and feature all motions share (None while empty)."""
        try:
            return self._layout(self._db)
        except sqlite3.Error as exc:
            raise self._translate(exc) from None

    def count(self) -> int:
        return int(self._execute("SELECT count(*) FROM animation").fetchone()[0])

    def find_by_hash(self, content_hash: str) -> int | None:
        row = self._execute("SELECT number_animation FROM animation WHERE content_hash = ? LIMIT 1",
                            (content_hash,)).fetchone()
        return None if row is None else int(row[0])

    def rows(self) -> list[MotionRow]:
        cursor = self._execute(
            "SELECT a.number_animation, a.name, a.label, a.file_animation, a.n_keyframes, c.n_codewords, a.added_at"
            " FROM animation a JOIN codebook c USING (number_animation) ORDER BY a.number_animation")
        return [MotionRow(*row) for row in cursor.fetchall()]

    def get(self, motion_id: int) -> StoredMotion:
        row = self._execute(
            "SELECT a.name, a.label, a.file_animation, s.definition, a.feature, a.keyframe_times, a.state_vectors,"
            " a.content_hash, c.index_sequence, c.distortion, c.quantizer"
            " FROM animation a JOIN skeleton s USING (skeleton_id) JOIN codebook c USING (number_animation)"
            " WHERE a.number_animation = ?", (int(motion_id),)).fetchone()
        if row is None:
            raise UnknownMotionError(f"no motion with id {motion_id} in {self.path}")
        name, label, file, definition, feature, times, vectors, content_hash, sequence, distortion, quantizer = row
        codewords = self._codewords_of(int(motion_id))
        record = MotionRecord(name, label, file, Skeleton.from_dict(json.loads(definition)), json.loads(feature),
                              unpack_array(times), unpack_array(vectors), content_hash, codewords,
                              unpack_array(sequence), float(distortion), json.loads(quantizer))
        return StoredMotion(int(motion_id), record)

    def _codewords_of(self, motion_id: int) -> np.ndarray:
        blobs = self._execute("SELECT codeword FROM representation WHERE number_animation = ?"
                              " ORDER BY number_representation", (motion_id,)).fetchall()
        return np.stack([unpack_array(b) for (b,) in blobs]) if blobs else np.empty((0, 0), dtype=np.float32)

    def codebooks(self) -> Iterator[tuple[int, np.ndarray]]:
        """Every motion's codewords, in id order, read in one pass. Codeword rows of a motion
        that is gone or has no codebook row (outside SQL can leave such orphans) are left
        out: an index must hold only motions a query can name."""
        cursor = self._execute("SELECT number_animation, codeword FROM representation WHERE number_animation IN"
                               " (SELECT number_animation FROM codebook JOIN animation USING (number_animation))"
                               " ORDER BY number_animation, number_representation")
        current, vectors = None, []
        for motion_id, blob in cursor:
            if motion_id != current:
                if current is not None:
                    yield current, np.stack(vectors)
                current, vectors = motion_id, []
            vectors.append(unpack_array(blob))
        if current is not None:
            yield current, np.stack(vectors)
