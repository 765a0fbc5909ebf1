"""Where motions are kept: the :class:`MotionStore` contract and the store for a location.

:func:`open_store` gives the store of a location (a SQLite file path, ``":memory:"``, or a
``postgresql://`` URL). Everything the engine asks of a store is in
:mod:`engine.store.protocol`; SQLite specifics stay in :mod:`engine.store.sqlite`.
"""

from __future__ import annotations

import os
from pathlib import Path

from engine.store.arrays import pack_array, unpack_array
from engine.store.digest import DIGEST_KEY, WINDOW_DIGEST_KEY, motion_digest
from engine.store.protocol import (Layout, MotionRecord, MotionRow, MotionStore, RawCodebook, RawMotion, Snapshot,
                                   SnapshotReadError, StoredMotion, StoredSource, WindowRow)
from engine.store import sqlite
from engine.store.sql import DAMAGED_SUFFIX
from engine.store.sqlite import SQLiteStore
from engine.store.text import shown_text

__all__ = ["DAMAGED_SUFFIX", "DIGEST_KEY", "WINDOW_DIGEST_KEY", "Layout", "MotionRecord", "MotionRow", "MotionStore", "RawCodebook", "RawMotion",
           "SQLiteStore", "Snapshot", "SnapshotReadError", "StoredMotion", "StoredSource", "WindowRow", "is_server_location",
           "motion_digest", "open_store", "pack_array", "shown_location", "shown_text", "sidecar_files",
           "unpack_array"]

SERVER_SCHEMES = ("postgresql://", "postgres://")


def is_server_location(location: object) -> bool:
    """Whether ``location`` names a server database (a ``postgresql://`` or ``postgres://`` URL)
    rather than a file."""
    return isinstance(location, str) and location.lower().startswith(SERVER_SCHEMES)


def shown_location(location: str | os.PathLike) -> str:
    """``location`` as messages may show it: a server URL without its password."""
    if is_server_location(location):
        from engine.store.postgres import shown_location as shown

        return shown(str(location))
    return str(location)


def open_store(location: str | os.PathLike, *, create: bool = False) -> MotionStore:
    """The store at ``location``: a database file, ``":memory:"`` for a private in-memory one,
    or ``postgresql://USER@HOST:PORT/DATABASE``. A missing file (a server database without
    the tables) is created only when ``create`` is true; one that is not a motion database, or
    one of a newer schema, is refused without being changed. A server that cannot be reached,
    refuses the login or has no such database raises its :class:`~engine.errors.DatabaseError`
    subclass, saying so in one line without the password."""
    if is_server_location(location):
        from engine.store.postgres import PostgresStore

        return PostgresStore.open(str(location), create=create)
    return SQLiteStore.open(location, create=create)


def sidecar_files(location: str | os.PathLike, pattern: str) -> dict[str, Path]:
    """The files kept for the store at ``location`` whose suffix matches the glob ``pattern``
    (suffix -> file): for a file, found beside it without opening it; a server store is asked
    for its database id, which names its folder."""
    if is_server_location(location):
        store = open_store(location)
        try:
            return store.sidecar_files(pattern)
        finally:
            store.close()
    return sqlite.sidecar_files(location, pattern)
