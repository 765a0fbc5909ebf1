"""Where motions are kept: the :class:`MotionStore` contract and the store for a location.

:func:`open_store` gives the store of a location (today a SQLite file path or ``":memory:"``;
server URLs land here later). Everything the engine asks of a store is in
:mod:`engine.store.protocol`; SQLite specifics stay in :mod:`engine.store.sqlite`.
"""

from __future__ import annotations

import os
from pathlib import Path

from engine.store.arrays import pack_array, unpack_array
from engine.store.digest import DIGEST_KEY, WINDOW_DIGEST_KEY, motion_digest
from engine.store.protocol import (Layout, MotionRecord, MotionRow, MotionStore, RawCodebook, RawMotion, Snapshot,
                                   SnapshotReadError, StoredMotion, WindowRow)
from engine.store import sqlite
from engine.store.sqlite import SQLiteStore
from engine.store.text import shown_text

__all__ = ["DIGEST_KEY", "WINDOW_DIGEST_KEY", "Layout", "MotionRecord", "MotionRow", "MotionStore", "RawCodebook", "RawMotion",
           "SQLiteStore", "Snapshot", "SnapshotReadError", "StoredMotion", "motion_digest", "open_store",
           "pack_array", "shown_text", "sidecar_files", "unpack_array", "WindowRow"]


def open_store(location: str | os.PathLike, *, create: bool = False) -> MotionStore:
    """The store at ``location`` (a database file, or ``":memory:"`` for a private in-memory
    one). A missing file is created only when ``create`` is true; a file that is not a motion
    database, or one of a newer schema, is refused without being changed."""
    return SQLiteStore.open(location, create=create)


def sidecar_files(location: str | os.PathLike, pattern: str) -> dict[str, Path]:
    """The files kept beside the store at ``location`` whose suffix matches the glob
    ``pattern`` (suffix -> file), found without opening the store."""
    return sqlite.sidecar_files(location, pattern)
