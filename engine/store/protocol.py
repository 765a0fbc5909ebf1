"""What the engine needs from a motion store: the :class:`MotionStore` contract and its records.

A store keeps motions after the paper's E-R model (an ``animation`` row per motion, its
``representation`` codewords, its ``codebook``, the shared ``skeleton`` rows and a ``meta``
table), writes each change in one transaction, and keeps a write *generation* and a
*codebook digest* so an index file saved beside it can tell whether it is current.
:class:`engine.store.sqlite.SQLiteStore` (a file) and :class:`engine.store.postgres.PostgresStore`
(a server) implement it on the shared logic of :mod:`engine.store.sql` (nothing outside
``engine/store`` names SQL, PRAGMAs or URIs).

``biped check`` reads a store through a :class:`Snapshot`: one consistent committed state
with typed accessors that hand out the stored values as they are (bytes, text, numbers),
so the check can judge values a damaged or hand-edited database holds.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ContextManager, Iterator, Protocol, runtime_checkable

import numpy as np

from engine.errors import DatabaseError

if TYPE_CHECKING:
    from engine.body.skeleton import Skeleton


# -- the layout every motion of a store shares -------------------------------------------------
@dataclass(frozen=True)
class Layout:
    """The skeleton layout and feature all motions of a store share (the ``meta`` layout).

    ``feature`` is the feature spec as a dict (:meth:`FeatureSpec.to_dict`); :meth:`to_dict`
    gives the stored JSON object back exactly."""

    skeleton: str
    layout_hash: str
    dof: int
    feature: dict
    dimension: int

    def to_dict(self) -> dict:
        return {"skeleton": self.skeleton, "layout_hash": self.layout_hash, "dof": self.dof,
                "feature": self.feature, "dimension": self.dimension}

    def to_json(self) -> str:
        """The layout as stored."""
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: object) -> Layout:
        """The layout of a stored JSON object; ValueError when it is not one."""
        if not isinstance(data, dict) or not isinstance(data.get("dimension"), int):
            raise ValueError("not a layout")
        try:
            return cls(skeleton=data["skeleton"], layout_hash=data["layout_hash"], dof=data["dof"],
                       feature=data["feature"], dimension=data["dimension"])
        except KeyError as exc:
            raise ValueError(f"a layout needs {exc}") from None

    @classmethod
    def from_json(cls, text: object) -> Layout:
        """The layout as stored (JSON text); ValueError when it is not one."""
        try:
            data = json.loads(text)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise ValueError("not JSON") from None
        return cls.from_dict(data)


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
    rig: dict | None = None
    """The clip's rig and its canonical mapping (:meth:`Rig.to_dict
    <engine.body.canonical.Rig.to_dict>`; rig-free features only, schema 2); :meth:`MotionStore.get`
    leaves it None (read it with :meth:`MotionStore.rig_of`)."""
    source_bytes: bytes | None = None
    """The source file's bytes, kept in the database when ``store.keep_files`` is on (schema
    4); :meth:`MotionStore.get` leaves it None (read it with :meth:`MotionStore.source`)."""
    windows: tuple | None = None
    """The motion's windows (:class:`engine.segments.windows.WindowRecord` s), stored
    with it when the database keeps windows; :meth:`MotionStore.get` leaves it None."""


@dataclass(frozen=True)
class WindowRow:
    """One stored window of segment search: its id, its motion, its time range and its keyframes."""

    id: int
    motion_id: int
    start_s: float
    end_s: float
    first_keyframe: int
    n_keyframes: int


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
    file_kept: bool = False
    """Whether the store keeps the source file's bytes (``store.keep_files``)."""


@dataclass(frozen=True)
class StoredSource:
    """Where a stored motion came from: its source path as given, its content hash (the
    SHA-256 of the file's bytes for a file ingest) and the bytes when they were kept."""

    id: int
    file: str
    content_hash: str
    data: bytes | None


@dataclass(frozen=True)
class StoredMotion:
    """A stored motion with its state vectors and codebook."""

    id: int
    record: MotionRecord


# -- what a snapshot hands out (stored values as they are) ------------------------------------
@dataclass(frozen=True)
class RawMotion:
    """One ``animation`` row with its skeleton row (None fields: the skeleton row is missing)."""

    id: int
    name: object
    feature: object
    n_keyframes: object
    keyframe_times: object
    state_vectors: object
    skeleton_definition: object
    skeleton_layout_hash: object
    skeleton_id: object


@dataclass(frozen=True)
class RawCodebook:
    """One ``codebook`` row."""

    quantizer: object
    n_codewords: object
    distortion: object
    index_sequence: object


class SnapshotReadError(DatabaseError):
    """Part of a snapshot cannot be read (a damaged page); the message is the store's own words."""


@runtime_checkable
class Snapshot(Protocol):
    """One consistent committed state of a store, read as stored (what ``biped check`` scans).
    Every accessor raises :class:`SnapshotReadError` for what cannot be read."""

    system: str
    """The database system read ("SQLite", "PostgreSQL"), for messages."""

    def integrity(self, limit: int = 20) -> list[str]:
        """The store's own integrity check: ``["ok"]``, or at most ``limit`` messages."""
        ...

    def meta(self) -> dict[str, object]:
        """Every ``meta`` key with its stored value."""
        ...

    def motions(self) -> list[RawMotion]:
        """Every motion with its skeleton row, in id order."""
        ...

    def codebook(self, motion_id: int) -> RawCodebook | None:
        ...

    def codeword_blobs(self, motion_id: int) -> list[tuple[object, object]]:
        """``(number, stored codeword)`` of one motion, in number order."""
        ...

    def orphan_codebooks(self) -> list[int]:
        """Motions that have a codebook row but no ``animation`` row."""
        ...

    def orphan_codewords(self) -> list[tuple[int, int]]:
        """``(motion id, codeword rows)`` of motions that have codewords but no ``animation`` row."""
        ...

    def orphan_rigs(self) -> list[int]:
        """Motions that have a ``rig`` row but no ``animation`` row."""
        ...

    def orphan_sources(self) -> list[int]:
        """Motions that have a kept file (a ``source`` row) but no ``animation`` row."""
        ...

    def orphan_windows(self) -> list[tuple[int, int]]:
        """``(motion id, window rows)`` of motions that have windows but no ``animation`` row."""
        ...

    def damaged_text(self) -> list[tuple[int, str, bytes]]:
        """``(motion id, column, stored bytes)`` of every ``animation`` TEXT value that is not
        valid UTF-8 (read as :func:`~engine.store.text.read_text` shows it); none on a system
        that refuses such text on write."""
        ...

    def source_of(self, motion_id: int) -> tuple[str, str, bytes | None]:
        """``(source path, content hash, kept file bytes or None)`` of one motion."""
        ...


# -- the contract ------------------------------------------------------------------------------
@runtime_checkable
class MotionStore(Protocol):
    """Every operation the engine needs from a motion store. Each method is one statement or
    one transaction; errors come out as :class:`~engine.errors.DatabaseError` s."""

    path: str
    """Where the store is, as messages show it (a server URL without its password)."""
    read_only: bool
    """True when this process may only read (writes raise DatabaseReadOnlyError)."""
    written_generation: int | None
    """The generation this store's last write committed (None before any write)."""
    written_digest: str | None
    """The codebook digest this store's last write committed (None before any write)."""
    written_window_digest: str | None
    """The window digest this store's last write committed (None before any write)."""

    # -- lifetime, transactions, meta --
    def close(self) -> None: ...

    def transaction(self) -> ContextManager[object]:
        """One write transaction: everything in it commits together, or nothing does."""
        ...

    def meta(self, key: str) -> str | None: ...

    def set_meta(self, key: str, value: str) -> None:
        """Record a setting of the store itself; no motion changes, the generation stays."""
        ...

    @property
    def database_id(self) -> str: ...

    @property
    def generation(self) -> int: ...

    def state(self) -> tuple[int, str]:
        """``(generation, codebook digest)`` of one committed state."""
        ...

    def layout(self) -> Layout | None:
        """The layout all motions share (None while the store is empty)."""
        ...

    # -- motions --
    def add(self, record: MotionRecord, *, layout: Layout | None = None) -> int: ...

    def add_many(self, records: list[MotionRecord], *, layout: Layout | None = None,
                 window_spec: str | None = None) -> list[int]:
        """All or none; records carrying windows have them stored in the same transaction, and
        ``window_spec`` (JSON) is recorded when the store has none."""
        ...

    def remove(self, motion_id: int) -> None: ...

    def count(self) -> int: ...

    def rigs(self) -> dict[str, int]:
        """Skeleton (rig) name -> number of motions stored with it."""
        ...

    def rig_of(self, motion_id: int) -> dict | None:
        """The rig and mapping recorded with a motion (None when none was)."""
        ...

    def find_by_hash(self, content_hash: str) -> int | None: ...

    def rows(self) -> list[MotionRow]: ...

    def get(self, motion_id: int) -> StoredMotion: ...

    def source(self, motion_id: int) -> StoredSource:
        """A motion's source path, content hash and, when kept, its file's bytes."""
        ...

    def kept_files(self) -> tuple[int, int]:
        """How many source files the store keeps, and their bytes in all."""
        ...

    def codebooks(self) -> Iterator[tuple[int, np.ndarray]]:
        """Every whole motion's codewords, in id order."""
        ...

    def sequences(self) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """Every motion's ``(id, state vectors, index sequence)``, in id order (what the
        cascade's alignment and the occupancy weights of EMD read)."""
        ...

    # -- windows (segment search) --
    def add_windows(self, windows: dict, window_spec: str) -> None:
        """Store windows of motions already stored (motion id -> window records) and record
        ``window_spec``, in one transaction."""
        ...

    def window_spec(self) -> str | None:
        """The recorded window spec (JSON), or None: the store keeps no windows."""
        ...

    def window_state(self) -> tuple[int, str]:
        """``(generation, window digest)`` of one committed state."""
        ...

    def window_count(self) -> int: ...

    def motions_without_windows(self) -> list[int]: ...

    def window_rows(self) -> list[WindowRow]:
        """Every window of a stored motion, in id order."""
        ...

    def windows_of(self, motion_ids: list[int]) -> list[tuple[int, np.ndarray]]:
        """``(window id, codewords)`` of the windows of the given motions, in id order."""
        ...

    def window_codebooks(self) -> Iterator[tuple[int, np.ndarray]]:
        """Every window's codewords, in id order."""
        ...

    # -- files kept beside the store (index files, backups) --
    def sidecar_path(self, suffix: str) -> Path | None:
        """Where a file of the store named by ``suffix`` (``"fastscan.index"``) is kept; None
        when the store has no place for files (an in-memory one)."""
        ...

    def sidecar_files(self, pattern: str) -> dict[str, Path]:
        """The files kept beside the store whose suffix matches the glob ``pattern``: suffix -> file."""
        ...

    # -- check and repair --
    def snapshot(self) -> ContextManager[Snapshot]:
        """A consistent read of the committed state that never blocks writers nor changes the store."""
        ...

    def repair(self) -> ContextManager[Snapshot]:
        """The repair's one write transaction, yielding a snapshot of the state it acts on; the
        ``repair_*`` writes below are made inside it (none commits on its own)."""
        ...

    def repair_backup(self, target: str | Path) -> None: ...

    def repair_set_meta(self, key: str, value: str) -> None: ...

    def repair_delete_meta(self, key: str) -> None: ...

    def repair_skeleton_hash(self, skeleton_id: int, layout_hash: str) -> None: ...

    def repair_replace_codebook(self, motion_id: int, *, quantizer: dict, codewords: np.ndarray,
                                index_sequence: np.ndarray, distortion: float) -> None: ...

    def repair_remove_motion(self, motion_id: int) -> None: ...

    def repair_remove_orphans(self, motion_id: int) -> None:
        """Delete every row (codebook, codewords, rig, windows) of a motion that does not exist."""
        ...

    def repair_text(self, motion_id: int, column: str, value: str | bytes) -> None:
        """Store ``value`` in one text column of a motion's ``animation`` row (bytes: a source path's)."""
        ...

    def repair_replace_states(self, motion_id: int, keyframe_times: np.ndarray, state_vectors: np.ndarray) -> None:
        """Store a motion's keyframe times and state vectors again (rebuilt from its source file)."""
        ...

    def repair_reindex(self) -> None:
        """Rebuild every index of the store's tables from the tables (they hold the data)."""
        ...

    def repair_bump_generation(self) -> None: ...
