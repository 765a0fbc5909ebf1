"""One open database shared by the server's worker threads: reads together, writes alone.

uvicorn runs one process; every :class:`~engine.database.MotionDatabase` call runs in a worker
thread (the event loop never waits on SQL or numpy). The database object holds one store
connection and one in-memory index, so :class:`SharedDatabase` guards it with a
readers-writer lock: any number of reads at once (queries, listings, downloads; SQLite's WAL
lets them read while another process writes), and a write (add, remove) alone, after the
reads in flight and before any read that arrived after it (writers are preferred, so a steady
stream of queries cannot starve an upload). A read therefore never sees a write half-applied
to the index, and the index holds every acknowledged write before the next read starts.

Three things a read would otherwise change are done under the write lock instead: re-reading
the index when another process (``biped add``, a second server on the same PostgreSQL
database) wrote; for a segment query, loading or building the window index at the first
one and re-reading it after another process wrote; and measuring the calibrated radius of
``radius=auto`` (it is written to the database's ``meta``). After a write, the motion rows
that name the hits are read again under the write lock, once, so the write pays for that
read rather than the first queries after it. BLAS is held at the configured thread count
for the whole serve (:func:`engine.threads.blas_threads`), so the per-call limits of the
library, entered from many threads, always set the same count.
"""

from __future__ import annotations

import threading
from contextlib import contextmanager
from typing import Callable, Iterator, TypeVar

from starlette.concurrency import run_in_threadpool

from engine.database import MotionDatabase

_T = TypeVar("_T")


class ReadWriteLock:
    """Many readers or one writer; a waiting writer goes before readers that come after it."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._readers = 0
        self._writing = False
        self._writers_waiting = 0

    @contextmanager
    def reading(self) -> Iterator[None]:
        with self._cond:
            while self._writing or self._writers_waiting:
                self._cond.wait()
            self._readers += 1
        try:
            yield
        finally:
            with self._cond:
                self._readers -= 1
                if not self._readers:
                    self._cond.notify_all()

    @contextmanager
    def writing(self) -> Iterator[None]:
        with self._cond:
            self._writers_waiting += 1
            try:
                while self._writing or self._readers:
                    self._cond.wait()
            finally:
                self._writers_waiting -= 1
            self._writing = True
        try:
            yield
        finally:
            with self._cond:
                self._writing = False
                self._cond.notify_all()


class SharedDatabase:
    """A :class:`MotionDatabase` behind a :class:`ReadWriteLock`, called from worker threads."""

    def __init__(self, db: MotionDatabase) -> None:
        self.db = db
        self.lock = ReadWriteLock()
        self._auto: tuple[int, float] | None = None  # (generation, calibrated radius)

    def read_now(self, action: Callable[[MotionDatabase], _T], *, windows: bool = False) -> _T:
        """Run ``action(db)`` as a read, in this thread; first, when another process wrote,
        re-read the index under the write lock (``windows``: a segment query, the window index too)."""
        while True:
            with self.lock.reading():
                if self.db.is_current(windows=windows):
                    return action(self.db)
            with self.lock.writing():
                self.db.refresh(windows=windows)

    def write_now(self, action: Callable[[MotionDatabase], _T]) -> _T:
        """Run ``action(db)`` as the only call on the database, in this thread; the motion
        rows that name hits are read again before the lock is released, once, rather than by
        the first reads after it."""
        with self.lock.writing():
            self.db.refresh()
            try:
                return action(self.db)
            finally:
                self.db.indexed_rows()

    async def read(self, action: Callable[[MotionDatabase], _T]) -> _T:
        return await run_in_threadpool(self.read_now, action)

    async def write(self, action: Callable[[MotionDatabase], _T]) -> _T:
        return await run_in_threadpool(self.write_now, action)

    def auto_radius_now(self) -> float:
        """The calibrated radius of ``radius=auto`` for the current state, measured (and saved
        in the database's meta) under the write lock once per generation."""
        generation = self.read_now(lambda db: db.generation)
        if self._auto is not None and self._auto[0] == generation:
            return self._auto[1]
        radius = self.write_now(lambda db: db.calibrated_radius())
        self._auto = (generation, radius)
        return radius
