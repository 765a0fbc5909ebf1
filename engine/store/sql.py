"""What every SQL motion store shares: the statements, the write generation, the codebook digest
and the snapshot reads, written once (:class:`SQLStore`, :class:`SQLSnapshot`).

A store on one database system (:mod:`engine.store.sqlite`, :mod:`engine.store.postgres`)
subclasses these and supplies only what differs between systems: how to connect, the schema
(DDL) and its migrations, how a write transaction takes the one writer's lock, how the
system's errors read, how a source path is kept, and where files beside the store live.

Every statement here is written with ``?`` placeholders and in SQL both systems speak
(``ON CONFLICT ... DO UPDATE``, ``RETURNING``, ``JOIN ... USING``); a store turns the
placeholders into its driver's (:meth:`SQLStore._q`).

Write semantics (the same on every store): each write is one transaction that first takes
the store's single writer lock, so writers queue and every read inside sees the latest
committed state; the transaction bumps the ``generation`` counter in ``meta`` and keeps the
running ``codebook_digest`` (:mod:`engine.store.digest`), and ``window_digest`` over the
windows of segment search when the database keeps them; a motion whose content hash
is already stored is refused (:class:`~engine.errors.DuplicateMotionError`, naming the stored
one), so two writers racing with the same file store it once.
"""

from __future__ import annotations

import json
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import numpy as np

from engine.body.skeleton import Skeleton
from engine.errors import (CorruptDatabaseError, DatabaseBusyError, DatabaseError, DatabaseReadOnlyError,
                           DuplicateMotionError, NotADatabaseError, SkeletonMismatchError, UnknownMotionError)
from engine.store.arrays import pack_array, unpack_array
from engine.store.digest import DIGEST_KEY, DIGEST_MODULUS, WINDOW_DIGEST_KEY, digest_text, digest_value, motion_digest
from engine.store.protocol import (Layout, MotionRecord, MotionRow, RawCodebook, RawMotion, SnapshotReadError,
                                   StoredMotion, StoredSource, WindowRow)
from engine.store.text import shown_text

#: Motions whose codewords one read of :meth:`SQLStore.codebooks` holds at a time (bounded memory
#: on a server store, whose driver would otherwise fetch a whole result at once).
STREAM_BATCH_ROWS = 4096

_WHOLE_MOTIONS = "SELECT number_animation FROM codebook JOIN animation USING (number_animation)"

DAMAGED_SUFFIX = "integrity-errors"
"""The file kept for a store (``DB.integrity-errors``) while ``biped check`` has found integrity
errors in it: the database's id, then the first error. Writes that change motions are refused
while it is there; a check that finds the integrity sound again removes it."""

WINDOWS_KEY = "windows"
"""The ``meta`` key of the window spec (JSON ``{"window_s", "hop_s"}``) a database's windows were cut by."""

_STORED_WINDOWS = "FROM motion_window WHERE number_animation IN (SELECT number_animation FROM animation)"

#: :meth:`SQLStore.content`: each table's columns but ``added_at``, and meta but ``database_id``
#: (the optional tables when present).
_CONTENT_QUERIES = {
    "skeleton": "SELECT skeleton_id, name, layout_hash, definition FROM skeleton ORDER BY skeleton_id",
    "animation": "SELECT number_animation, file_animation, name, label, skeleton_id, feature, n_keyframes,"
                 " keyframe_times, state_vectors, content_hash FROM animation ORDER BY number_animation",
    "codebook": "SELECT number_animation, quantizer, n_codewords, distortion, index_sequence FROM codebook"
                " ORDER BY number_animation",
    "representation": "SELECT number_animation, number_representation, codeword FROM representation"
                      " ORDER BY number_animation, number_representation",
    "rig": "SELECT number_animation, name, mapping FROM rig ORDER BY number_animation",
    "motion_window": "SELECT number_window, number_animation, start_s, end_s, first_keyframe, n_keyframes,"
                     " codewords FROM motion_window ORDER BY number_window",
    "source": "SELECT number_animation, data FROM source ORDER BY number_animation",
    "meta": "SELECT key, value FROM meta WHERE key != 'database_id' ORDER BY key",
}


def path_text(value: object) -> str:
    """A stored source path as the ``str`` it was given as: bytes (a path that was not UTF-8,
    or any path on a store that keeps paths as bytes) decode with ``surrogateescape``."""
    if isinstance(value, (bytes, bytearray, memoryview)):
        return bytes(value).decode("utf-8", "surrogateescape")
    return str(value)


def path_bytes(text: str) -> bytes:
    """A source path as bytes (what :func:`path_text` turns back into the same ``str``)."""
    try:
        return text.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:  # a lone surrogate that is no escaped byte
        return shown_text(text).encode("utf-8")


@dataclass(frozen=True)
class Dialect:
    """How one database system differs in the statements :class:`SQLStore` runs."""

    placeholder: str
    """The driver's parameter marker (``?`` for sqlite3, ``%s`` for psycopg)."""
    system: str
    """The system's name in messages ("SQLite", "PostgreSQL")."""


class SQLStore:
    """The store logic shared by every SQL system (a :class:`~engine.store.protocol.MotionStore`
    once a subclass supplies the system's parts). ``self._db`` is the driver connection, used
    in autocommit mode: a read outside :meth:`transaction` is one statement on the latest
    committed state."""

    dialect: Dialect
    driver_errors: tuple[type[BaseException], ...] = ()
    """The driver's exception classes (translated by :meth:`_translate`)."""

    def __init__(self, connection: Any, path: str) -> None:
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

    # -- what a system supplies ---------------------------------------------------------------
    def _begin_write(self) -> None:
        """Start a write transaction holding the store's one writer lock."""
        raise NotImplementedError

    def _commit(self) -> None:
        self._db.execute("COMMIT")

    def _rollback(self) -> None:
        """Roll back the open transaction, if any, hiding a failure of the rollback itself."""
        raise NotImplementedError

    def _translate(self, exc: BaseException) -> DatabaseError:
        """The project's error for a driver error, saying what it means."""
        raise NotImplementedError

    def _path_value(self, text: str) -> object:
        """A source path as this system stores it."""
        raise NotImplementedError

    def _has_table(self, db: Any, name: str) -> bool:
        raise NotImplementedError

    def _stored_text(self, text: str) -> str:
        """A name or label as stored (:func:`shown_text`)."""
        return shown_text(text)

    # -- statements -----------------------------------------------------------------------------
    def _q(self, sql: str) -> str:
        """``sql`` with this driver's placeholders."""
        if self.dialect.placeholder == "?":
            return sql
        return sql.replace("%", "%%").replace("?", self.dialect.placeholder)

    def _run(self, db: Any, sql: str, params: tuple = ()) -> Any:
        """One statement on ``db`` (untranslated errors: inside a transaction, which translates)."""
        return db.execute(self._q(sql), params)

    def _run_many(self, db: Any, sql: str, rows: list[tuple]) -> None:
        if rows:
            db.cursor().executemany(self._q(sql), rows)

    def _execute(self, sql: str, params: tuple = ()) -> Any:
        try:
            return self._run(self._db, sql, params)
        except self.driver_errors as exc:
            raise self._translate(exc) from None

    def _reading(self, read: Callable[[], Any]) -> Any:
        """``read()`` (a read outside any transaction), run once more on a new connection when
        the connection was lost (:meth:`_reconnected`); driver errors translated."""
        try:
            try:
                return read()
            except self.driver_errors:
                if not self._reconnected():
                    raise
                return read()
        except self.driver_errors as exc:
            raise self._translate(exc) from None

    def _fetch(self, sql: str, params: tuple = ()) -> list[tuple]:
        """Every row of one statement, driver errors (also those met while stepping) translated."""
        return self._reading(lambda: self._run(self._db, sql, params).fetchall())

    def _reconnected(self) -> bool:
        """Whether the connection was lost and a new one is made (a store on a server; a file's
        connection is never lost). A failure to connect again raises its one-line error."""
        return False

    def _fetch_one(self, sql: str, params: tuple = ()) -> tuple | None:
        rows = self._fetch(sql, params)
        return rows[0] if rows else None

    def _read_only_error(self) -> DatabaseReadOnlyError:
        return DatabaseReadOnlyError(f"database {self.path} is read-only (the file or its folder cannot be"
                                     " written); nothing was changed")

    # -- transactions -------------------------------------------------------------------------
    @contextmanager
    def transaction(self) -> Iterator[Any]:
        """One write transaction under the writer lock; any exception rolls everything back (a
        driver error comes out as the project's :class:`DatabaseError` saying what it means)."""
        if self.read_only:
            raise self._read_only_error()
        try:
            self._begin_write()
        except self.driver_errors as exc:
            self._rollback()
            raise self._translate(exc) from None
        try:
            yield self._db
        except self.driver_errors as exc:
            self._rollback()
            raise self._translate(exc) from None
        except BaseException:
            self._rollback()
            raise
        try:
            self._commit()
        except self.driver_errors as exc:
            self._rollback()
            raise self._translate(exc) from None

    def _refuse_if_damaged(self) -> None:
        """Refuse a write that adds to or removes from a database ``biped check`` found integrity
        errors in (:data:`DAMAGED_SUFFIX`): a write would build on damaged pages, and a repair
        would have more to undo. One stat of a file per write; the marker names the database
        by its id, so one left by another database of the same name is ignored."""
        marker = self.sidecar_path(DAMAGED_SUFFIX)
        if marker is None or not marker.is_file():
            return
        try:
            database_id, _, said = marker.read_text(encoding="utf-8", errors="replace")[:1000].partition("\n")
        except OSError:
            return
        if database_id.strip() == self.database_id:
            raise CorruptDatabaseError(f"database {self.path} has integrity errors ({said.strip() or 'biped check'}"
                                       " found them); nothing was changed; repair it first: biped check"
                                       f" {self.path} --repair")

    # -- meta ---------------------------------------------------------------------------------
    def meta(self, key: str) -> str | None:
        row = self._fetch_one("SELECT value FROM meta WHERE key = ?", (key,))
        return None if row is None else row[0]

    def _put_meta(self, db: Any, key: str, value: str) -> None:
        self._run(db, "INSERT INTO meta(key, value) VALUES (?, ?)"
                      " ON CONFLICT(key) DO UPDATE SET value = excluded.value", (key, value))

    def set_meta(self, key: str, value: str) -> None:
        """Record a setting of the database itself (e.g. the preset it was created with), in
        one transaction. It changes no motion, so the write generation stays."""
        with self.transaction() as db:
            self._put_meta(db, key, value)

    @property
    def database_id(self) -> str:
        return self.meta("database_id") or ""

    @property
    def generation(self) -> int:
        return self._generation_of(self.meta("generation"))

    def _generation_of(self, value: object) -> int:
        value = value or 0
        try:
            return int(value)
        except (TypeError, ValueError):
            raise NotADatabaseError(f"{self.path}: meta generation is {value!r}, not a number"
                                    f" (repair it with: biped check {self.path} --repair)") from None

    def _bump(self, db: Any, digest: int | None = None) -> None:
        self._run(db, "UPDATE meta SET value = CAST(CAST(value AS INTEGER) + 1 AS TEXT) WHERE key = 'generation'")
        row = self._run(db, "SELECT value FROM meta WHERE key = 'generation'").fetchone()
        if row is None:
            raise NotADatabaseError(f"{self.path}: meta has no generation counter"
                                    f" (repair it with: biped check {self.path} --repair); nothing was changed")
        self.written_generation = int(row[0])
        if digest is None:  # a writer that does not keep the running digest (repair): recompute it
            digest = self._computed_digest(db)
        self.written_digest = self._store_digest(db, digest)
        if self._has_table(db, "motion_window"):  # what a window index of this state must match
            self.written_window_digest = digest_text(self._digest_in(db, WINDOW_DIGEST_KEY))

    # -- the codebook digest ------------------------------------------------------------------
    def _computed_digest(self, db: Any) -> int:
        """The digest of the codebooks as stored now: every whole motion's :func:`motion_digest`."""
        total, current, blobs = 0, None, []
        for motion_id, blob in self._run(db, "SELECT number_animation, codeword FROM representation WHERE"
                                             f" number_animation IN ({_WHOLE_MOTIONS})"
                                             " ORDER BY number_animation, number_representation"):
            if motion_id != current:
                total += motion_digest(current, blobs) if current is not None else 0
                current, blobs = motion_id, []
            blobs.append(bytes(blob) if isinstance(blob, memoryview) else blob)
        if current is not None:
            total += motion_digest(current, blobs)
        return total % DIGEST_MODULUS

    def _digest_in(self, db: Any, key: str = DIGEST_KEY) -> int:
        """The recorded digest of ``key`` (the codebooks', or :data:`WINDOW_DIGEST_KEY`: the
        windows'), inside a transaction; computed from what is stored when the database has
        none yet (made before that digest existed) or it is not valid."""
        row = self._run(db, "SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        value = None if row is None else digest_value(row[0])
        if value is not None:
            return value
        return self._computed_digest(db) if key == DIGEST_KEY else self._computed_window_digest(db)

    def _store_digest(self, db: Any, digest: int, key: str = DIGEST_KEY) -> str:
        text = digest_text(digest)
        self._put_meta(db, key, text)
        if key == WINDOW_DIGEST_KEY:
            self.written_window_digest = text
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
                    generation = self._run(db, "SELECT value FROM meta WHERE key = 'generation'").fetchone()
                    return (self._generation_of(generation[0] if generation else None),
                            self._store_digest(db, self._digest_in(db)))
            except (DatabaseReadOnlyError, DatabaseBusyError):
                pass  # compute it without recording it
        try:
            self._db.execute("BEGIN")
            try:
                generation = self._run(self._db, "SELECT value FROM meta WHERE key = 'generation'").fetchone()
                digest = self._digest_in(self._db)
            finally:
                self._rollback()
        except self.driver_errors as exc:
            raise self._translate(exc) from None
        return self._generation_of(generation[0] if generation else None), digest_text(digest)

    # -- writes -------------------------------------------------------------------------------
    def add(self, record: MotionRecord, *, layout: Layout | None = None) -> int:
        """Store one motion with its codebook in one transaction; returns its id.
        ``layout`` (skeleton layout hash, DOF and feature) is recorded on the first add."""
        return self.add_many([record], layout=layout)[0]

    def add_many(self, records: list[MotionRecord], *, layout: Layout | None = None,
                 window_spec: str | None = None) -> list[int]:
        """Store several motions in one transaction: all or none. A motion whose content hash
        is stored already (also by another writer a moment ago) raises DuplicateMotionError.
        Records that carry windows have them stored in the same transaction;
        ``window_spec`` (JSON) is recorded as the database's window spec when it has none yet."""
        self._refuse_if_damaged()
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

    def _insert(self, db: Any, record: MotionRecord, layout: Layout | None) -> tuple[int, list[bytes]]:
        stored_layout = self._layout(db)
        if layout is not None and stored_layout is None:
            self._run(db, "INSERT INTO meta(key, value) VALUES ('layout', ?)", (layout.to_json(),))
        elif layout is not None and stored_layout.to_dict() != layout.to_dict():
            # another writer stored the first motion, of another layout, after our caller read it
            raise SkeletonMismatchError(f"motion {record.name!r}: another writer stored motions of another layout"
                                        f" ({stored_layout.skeleton!r}, {stored_layout.dimension} numbers per state"
                                        " vector) first; nothing was stored")
        existing = self._run(db, "SELECT number_animation FROM animation WHERE content_hash = ? LIMIT 1",
                             (record.content_hash,)).fetchone()
        if existing is not None:
            raise DuplicateMotionError(f"motion {record.name!r} is stored already (motion {int(existing[0])}, same"
                                       " content); nothing was stored", int(existing[0]))
        definition = json.dumps(record.skeleton.to_dict(), sort_keys=True)
        self._run(db, "INSERT INTO skeleton(name, layout_hash, definition) SELECT ?, ?, ?"
                      " WHERE NOT EXISTS (SELECT 1 FROM skeleton WHERE definition = ?)",
                  (record.skeleton.name, record.skeleton.layout_hash, definition, definition))
        (skeleton_id,) = self._run(db, "SELECT skeleton_id FROM skeleton WHERE definition = ?",
                                   (definition,)).fetchone()
        (motion_id,) = self._run(
            db, "INSERT INTO animation(file_animation, name, label, skeleton_id, feature, n_keyframes,"
                " keyframe_times, state_vectors, content_hash) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)"
                " RETURNING number_animation",
            (self._path_value(record.file), self._stored_text(record.name), self._stored_text(record.label),
             skeleton_id, json.dumps(record.feature, sort_keys=True),
             int(record.state_vectors.shape[0]), pack_array(np.asarray(record.times_s, dtype=np.float64)),
             pack_array(np.asarray(record.state_vectors, dtype=np.float64)), record.content_hash)).fetchone()
        motion_id = int(motion_id)
        self._run(db, "INSERT INTO codebook(number_animation, quantizer, n_codewords, distortion, index_sequence)"
                      " VALUES (?, ?, ?, ?, ?)",
                  (motion_id, json.dumps(record.quantizer, sort_keys=True), len(record.codewords),
                   float(record.distortion), pack_array(np.asarray(record.index_sequence, dtype=np.int32))))
        codewords = np.asarray(record.codewords, dtype=np.float32)
        blobs = [pack_array(vector) for vector in codewords]
        self._run_many(db, "INSERT INTO representation(number_animation, number_representation, codeword)"
                           " VALUES (?, ?, ?)", [(motion_id, number, blob) for number, blob in enumerate(blobs)])
        if record.rig is not None:  # the clip's rig and mapping
            self._run(db, "INSERT INTO rig(number_animation, name, mapping) VALUES (?, ?, ?)",
                      (motion_id, self._stored_text(str(record.rig.get("rig", record.skeleton.name))),
                       json.dumps(record.rig, sort_keys=True)))
        if record.source_bytes is not None:  # the file itself (store.keep_files)
            self._run(db, "INSERT INTO source(number_animation, data) VALUES (?, ?)",
                      (motion_id, bytes(record.source_bytes)))
        return motion_id, blobs

    def remove(self, motion_id: int) -> None:
        """Delete a motion and (by cascade) its codebook, codewords, rig, windows and kept file."""
        self._refuse_if_damaged()
        with self.transaction() as db:
            digest = self._digest_in(db)
            whole = self._run(db, f"{_WHOLE_MOTIONS} WHERE number_animation = ?", (int(motion_id),)).fetchone()
            if whole is not None:
                blobs = [bytes(b) for (b,) in self._run(db, "SELECT codeword FROM representation WHERE"
                                                            " number_animation = ? ORDER BY number_representation",
                                                        (int(motion_id),)).fetchall()]
                digest -= motion_digest(int(motion_id), blobs)
            windows = self._run(db, "SELECT number_window, codewords FROM motion_window WHERE number_animation = ?",
                                (int(motion_id),)).fetchall() if self._has_table(db, "motion_window") else []
            if windows:  # the motion's windows go by cascade; the window digest follows
                self._store_digest(db, self._digest_in(db, WINDOW_DIGEST_KEY)
                                   - sum(motion_digest(int(w), [bytes(b)]) for w, b in windows), WINDOW_DIGEST_KEY)
            deleted = self._run(db, "DELETE FROM animation WHERE number_animation = ?", (int(motion_id),)).rowcount
            if not deleted:
                raise UnknownMotionError(f"no motion with id {motion_id} in {self.path}")
            self._bump(db, digest)

    # -- windows (segment search) ---------------------------------------------------------------
    def add_windows(self, windows: dict, window_spec: str) -> None:
        """Store the windows of motions already stored (motion id -> window records) and record
        ``window_spec``, in one transaction (a database that starts keeping windows)."""
        self._refuse_if_damaged()
        with self.transaction() as db:
            missing = [m for m in windows if self._run(db, "SELECT 1 FROM animation WHERE number_animation = ?",
                                                       (int(m),)).fetchone() is None]
            if missing:
                raise UnknownMotionError(f"no motion with id {missing[0]} in {self.path}")
            self._insert_windows(db, windows, window_spec)
            self._bump(db, self._digest_in(db))

    def _insert_windows(self, db: Any, windows: dict, window_spec: str | None) -> None:
        if window_spec is not None:
            row = self._run(db, "SELECT value FROM meta WHERE key = ?", (WINDOWS_KEY,)).fetchone()
            if row is None:
                self._put_meta(db, WINDOWS_KEY, window_spec)
            elif row[0] != window_spec:
                raise DatabaseError(f"database {self.path} keeps windows cut by {row[0]}, not {window_spec}")
        total = self._digest_in(db, WINDOW_DIGEST_KEY)
        for motion_id, records in windows.items():
            for window in records:
                blob = pack_array(np.asarray(window.codewords, dtype=np.float32))
                (window_id,) = self._run(
                    db, "INSERT INTO motion_window(number_animation, start_s, end_s, first_keyframe, n_keyframes,"
                        " codewords) VALUES (?, ?, ?, ?, ?, ?) RETURNING number_window",
                    (int(motion_id), float(window.start_s), float(window.end_s), int(window.first),
                     int(window.count), blob)).fetchone()
                total += motion_digest(int(window_id), [blob])
        self._store_digest(db, total, WINDOW_DIGEST_KEY)

    def _computed_window_digest(self, db: Any) -> int:
        """The window digest as stored now: every window's :func:`motion_digest` of its id and blob."""
        total = 0
        for window_id, blob in self._run(db, f"SELECT number_window, codewords {_STORED_WINDOWS}").fetchall():
            total += motion_digest(int(window_id), [bytes(blob)])
        return total % DIGEST_MODULUS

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
            except self.driver_errors as exc:
                raise self._translate(exc) from None
        return self._generation_of(rows.get("generation")), digest

    def _windowed(self) -> bool:
        """Whether the ``motion_window`` table exists (a read-only file of schema 2 has none)."""
        return self._present("motion_window")

    def _present(self, table: str) -> bool:
        """Whether ``table`` exists (a read-only file of an older schema may lack one), driver
        errors translated."""
        return self._reading(lambda: self._has_table(self._db, table))

    def window_count(self) -> int:
        if not self._windowed():
            return 0
        return int(self._fetch_one(f"SELECT count(*) {_STORED_WINDOWS}")[0])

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
            f"SELECT number_window, number_animation, start_s, end_s, first_keyframe, n_keyframes {_STORED_WINDOWS}"
            " ORDER BY number_window")]

    def windows_of(self, motion_ids: list[int]) -> list[tuple[int, np.ndarray]]:
        """``(window id, codewords)`` of the windows of the given motions, in id order."""
        if not self._windowed() or not motion_ids:
            return []
        found = []
        for motion_id in motion_ids:
            found.extend((int(w), unpack_array(bytes(b))) for w, b in self._fetch(
                "SELECT number_window, codewords FROM motion_window WHERE number_animation = ? ORDER BY 1",
                (int(motion_id),)))
        return sorted(found, key=lambda item: item[0])

    def window_codebooks(self) -> Iterator[tuple[int, np.ndarray]]:
        """Every window's codewords, in id order, read a batch at a time."""
        if not self._windowed():
            return
        for window_id, blob in self._stream(f"SELECT number_window, codewords {_STORED_WINDOWS} ORDER BY number_window"):
            yield int(window_id), unpack_array(bytes(blob))

    # -- reads --------------------------------------------------------------------------------
    def content(self) -> dict[str, list[tuple]]:
        """Every stored row of every table, in key order, as stored (BLOBs as
        ``bytes``), except the time each motion was added and the database's random identity:
        what two ingests of the same files must agree on byte for byte (``bench ingest``,
        tests/ingest). A table an older schema lacks is left out."""
        return {table: [tuple(bytes(v) if isinstance(v, memoryview) else v for v in row)
                        for row in self._fetch(query)]
                for table, query in _CONTENT_QUERIES.items()
                if table in ("meta", "skeleton", "animation", "codebook", "representation")
                or self._present(table)}

    def _layout(self, db: Any) -> Layout | None:
        row = self._run(db, "SELECT value FROM meta WHERE key = 'layout'").fetchone()
        if row is None:
            return None
        try:
            return Layout.from_json(row[0])
        except ValueError:
            raise NotADatabaseError(f"the database's meta layout is not valid: {str(row[0])[:60]!r}"
                                    " (repair it with: biped check DB --repair)") from None

    def layout(self) -> Layout | None:
        """The skeleton layout and feature all motions share (None while empty)."""
        return self._reading(lambda: self._layout(self._db))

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

    def rows(self) -> list[MotionRow]:
        """Every whole motion's summary; ``file`` is the source path as it was given (see
        :func:`shown_text` to print it)."""
        kept = self._present("source")
        rows = self._fetch(
            "SELECT a.number_animation, a.name, a.label, a.file_animation, a.n_keyframes, c.n_codewords, a.added_at, "
            + ("s.number_animation IS NOT NULL FROM animation a JOIN codebook c USING (number_animation)"
               " LEFT JOIN source s USING (number_animation)" if kept else
               "0 FROM animation a JOIN codebook c USING (number_animation)")
            + " ORDER BY a.number_animation")
        return [MotionRow(int(i), name, label, path_text(file), int(n), int(m), str(added), bool(has_file))
                for i, name, label, file, n, m, added, has_file in rows]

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
        record = MotionRecord(name, label, path_text(file), Skeleton.from_dict(json.loads(definition)),
                              json.loads(feature), unpack_array(bytes(times)), unpack_array(bytes(vectors)),
                              content_hash, codewords, unpack_array(bytes(sequence)), float(distortion),
                              json.loads(quantizer))
        return StoredMotion(int(motion_id), record)

    def source(self, motion_id: int) -> StoredSource:
        """Where a motion came from (its source path and content hash) and the file's bytes
        when they were kept (``store.keep_files``); UnknownMotionError for an id not stored."""
        keeps = self._present("source")
        row = self._fetch_one("SELECT a.file_animation, a.content_hash"
                              + (", s.data FROM animation a LEFT JOIN source s USING (number_animation)" if keeps
                                 else ", NULL FROM animation a")
                              + " WHERE a.number_animation = ?", (int(motion_id),))
        if row is None:
            raise UnknownMotionError(f"no motion with id {motion_id} in {self.path}")
        file, content_hash, data = row
        return StoredSource(int(motion_id), path_text(file), str(content_hash), None if data is None else bytes(data))

    def kept_files(self) -> tuple[int, int]:
        """How many source files are kept (``source`` rows), and their bytes in all."""
        if not self._present("source"):
            return 0, 0
        count, size = self._fetch_one("SELECT count(*), coalesce(sum(length(data)), 0) FROM source")
        return int(count), int(size)

    def _codewords_of(self, motion_id: int) -> np.ndarray:
        blobs = self._fetch("SELECT codeword FROM representation WHERE number_animation = ?"
                            " ORDER BY number_representation", (motion_id,))
        return np.stack([unpack_array(bytes(b)) for (b,) in blobs]) if blobs \
            else np.empty((0, 0), dtype=np.float32)

    def _stream(self, sql: str, params: tuple = ()) -> Iterator[tuple]:
        """The rows of one statement, read a batch at a time (a system may override how)."""
        yield from self._batches(self._execute(sql, params))

    def _batches(self, cursor: Any) -> Iterator[tuple]:
        """Every row of an executed cursor, :data:`STREAM_BATCH_ROWS` at a time."""
        while True:
            try:  # stepping the cursor reads pages: a damaged one fails here
                batch = cursor.fetchmany(STREAM_BATCH_ROWS)
            except self.driver_errors as exc:
                raise self._translate(exc) from None
            if not batch:
                return
            yield from batch

    def codebooks(self) -> Iterator[tuple[int, np.ndarray]]:
        """Every motion's codewords, in id order, read in one statement. Codeword rows of a
        motion that is gone or has no codebook row (outside SQL can leave such orphans) are
        left out: an index must hold only motions a query can name."""
        current, vectors = None, []
        for motion_id, blob in self._stream(
                f"SELECT number_animation, codeword FROM representation WHERE number_animation IN ({_WHOLE_MOTIONS})"
                " ORDER BY number_animation, number_representation"):
            if motion_id != current:
                if current is not None:
                    yield int(current), np.stack(vectors)
                current, vectors = motion_id, []
            vectors.append(unpack_array(bytes(blob)))
        if current is not None:
            yield int(current), np.stack(vectors)

    def sequences(self) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """Every motion's ``(id, state vectors, index sequence)``, in id order."""
        for motion_id, vectors, sequence in self._stream(
                "SELECT a.number_animation, a.state_vectors, c.index_sequence FROM animation a"
                " JOIN codebook c USING (number_animation) ORDER BY a.number_animation"):
            yield int(motion_id), unpack_array(bytes(vectors)), unpack_array(bytes(sequence))

    # -- repair (used by engine/database/check.py) ----------------------------------------------
    # Each write below must be called inside ``with store.repair():`` (the one repair
    # transaction); none commits on its own, so an error anywhere rolls the whole repair back.
    def repair_set_meta(self, key: str, value: str) -> None:
        self._put_meta(self._db, key, value)

    def repair_delete_meta(self, key: str) -> None:
        self._run(self._db, "DELETE FROM meta WHERE key = ?", (key,))

    def repair_skeleton_hash(self, skeleton_id: int, layout_hash: str) -> None:
        """Store the layout hash a skeleton row's definition gives (it is derived from it)."""
        self._run(self._db, "UPDATE skeleton SET layout_hash = ? WHERE skeleton_id = ?",
                  (layout_hash, int(skeleton_id)))

    def repair_replace_codebook(self, motion_id: int, *, quantizer: dict, codewords: np.ndarray,
                                index_sequence: np.ndarray, distortion: float) -> None:
        """Replace a motion's codebook row and codewords, written as :meth:`_insert` writes them."""
        db, motion_id = self._db, int(motion_id)
        self._run(db, "DELETE FROM representation WHERE number_animation = ?", (motion_id,))
        self._run(db, "DELETE FROM codebook WHERE number_animation = ?", (motion_id,))
        self._run(db, "INSERT INTO codebook(number_animation, quantizer, n_codewords, distortion, index_sequence)"
                      " VALUES (?, ?, ?, ?, ?)",
                  (motion_id, json.dumps(quantizer, sort_keys=True), len(codewords), float(distortion),
                   pack_array(np.asarray(index_sequence, dtype=np.int32))))
        self._run_many(db, "INSERT INTO representation(number_animation, number_representation, codeword)"
                           " VALUES (?, ?, ?)", [(motion_id, number, pack_array(vector)) for number, vector
                                                 in enumerate(np.asarray(codewords, dtype=np.float32))])

    def _motion_tables(self) -> list[str]:
        """The tables holding rows of a motion besides ``animation`` (the optional ones when present)."""
        return ["representation", "codebook"] + [t for t in ("rig", "motion_window", "source")
                                                 if self._has_table(self._db, t)]

    def repair_remove_motion(self, motion_id: int) -> None:
        """Delete a motion and every row of it (explicitly: the rows may predate foreign keys)."""
        for table in self._motion_tables() + ["animation"]:
            self._run(self._db, f"DELETE FROM {table} WHERE number_animation = ?", (int(motion_id),))

    def repair_remove_orphans(self, motion_id: int) -> None:
        """Delete the codebook, codeword, rig, window and kept-file rows of a motion that does not exist."""
        for table in self._motion_tables():
            self._run(self._db, f"DELETE FROM {table} WHERE number_animation = ?", (int(motion_id),))

    #: The ``animation`` columns a repair may rewrite as text (:meth:`repair_text`).
    REPAIRABLE_TEXT = ("name", "label", "file_animation", "added_at", "content_hash")

    def repair_text(self, motion_id: int, column: str, value: str | bytes) -> None:
        if column not in self.REPAIRABLE_TEXT:
            raise ValueError(f"{column!r} is not a text column a repair rewrites")
        self._run(self._db, f"UPDATE animation SET {column} = ? WHERE number_animation = ?", (value, int(motion_id)))

    def repair_replace_states(self, motion_id: int, keyframe_times: np.ndarray, state_vectors: np.ndarray) -> None:
        self._run(self._db, "UPDATE animation SET n_keyframes = ?, keyframe_times = ?, state_vectors = ?"
                            " WHERE number_animation = ?",
                  (len(keyframe_times), pack_array(np.asarray(keyframe_times, dtype=np.float64)),
                   pack_array(np.asarray(state_vectors, dtype=np.float64)), int(motion_id)))

    def repair_reindex(self) -> None:
        self._run(self._db, "REINDEX")

    def repair_bump_generation(self) -> None:
        """The repair is a write like any other: saved indexes become stale (the window digest
        is recomputed too: the repair may have deleted windows)."""
        self._bump(self._db)
        if self._has_table(self._db, "motion_window"):
            self._store_digest(self._db, self._computed_window_digest(self._db), WINDOW_DIGEST_KEY)


class SQLSnapshot:
    """The :class:`~engine.store.protocol.Snapshot` of one read (or repair) transaction: the
    stored values as they are; a damaged part raises :class:`SnapshotReadError`. A system
    supplies :meth:`integrity` and :meth:`_has_table`."""

    def __init__(self, connection: Any, store: SQLStore) -> None:
        self._db = connection
        self._store = store
        self.system = store.dialect.system

    def _rows(self, sql: str, params: tuple = ()) -> list[tuple]:
        try:
            rows = self._store._run(self._db, sql, params).fetchall()
        except self._store.driver_errors as exc:
            raise SnapshotReadError(str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)) from None
        return [tuple(bytes(v) if isinstance(v, memoryview) else v for v in row) for row in rows]

    def _has_table(self, name: str) -> bool:
        raise NotImplementedError

    def integrity(self, limit: int = 20) -> list[str]:
        raise NotImplementedError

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

    def _orphans(self, table: str) -> list[int]:
        if not self._has_table(table):
            return []  # an older schema, read as it is
        return [int(m) for (m,) in self._rows(f"SELECT number_animation FROM {table} WHERE number_animation NOT IN"
                                              " (SELECT number_animation FROM animation) ORDER BY 1")]

    def orphan_codebooks(self) -> list[int]:
        return self._orphans("codebook")

    def _orphan_counts(self, table: str) -> list[tuple[int, int]]:
        """``(motion id, rows)`` of the rows of ``table`` whose motion has no ``animation`` row."""
        if not self._has_table(table):
            return []  # an older schema, read as it is
        return [(int(m), int(n)) for m, n in self._rows(
            f"SELECT number_animation, count(*) FROM {table} WHERE"
            " number_animation NOT IN (SELECT number_animation FROM animation)"
            " GROUP BY number_animation ORDER BY 1")]

    def orphan_codewords(self) -> list[tuple[int, int]]:
        return self._orphan_counts("representation")

    def orphan_rigs(self) -> list[int]:
        return self._orphans("rig")

    def orphan_windows(self) -> list[tuple[int, int]]:
        """``(motion id, window rows)`` of motions that have windows but no ``animation`` row."""
        return self._orphan_counts("motion_window")

    def orphan_sources(self) -> list[int]:
        """Motions that have a kept file (``source`` row) but no ``animation`` row."""
        return self._orphans("source")

    def damaged_text(self) -> list[tuple[int, str, bytes]]:
        """None here: a system that checks text on write (PostgreSQL's UTF8) holds no such value."""
        return []

    def source_of(self, motion_id: int) -> tuple[str, str, bytes | None]:
        keeps = self._has_table("source")
        rows = self._rows("SELECT a.file_animation, a.content_hash"
                          + (", s.data FROM animation a LEFT JOIN source s USING (number_animation)" if keeps
                             else ", NULL FROM animation a") + " WHERE a.number_animation = ?", (int(motion_id),))
        if not rows:
            return "", "", None
        file, content_hash, data = rows[0]
        return path_text(file), str(content_hash), data
