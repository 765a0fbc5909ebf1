"""What every route handler is given: the shared database, the server's rules and the upload slots.

The handlers of :mod:`engine.serve.routes` are plain functions of ``(context, request)``; the
one :class:`ServeContext` that :func:`~engine.serve.app.create_app` builds is all the state
they share, so a route module says in its signatures what it uses, and nothing lives in the
locals of the function that assembles the application.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

from engine.serve import uploads
from engine.serve.security import Access
from engine.serve.session import SharedDatabase

#: Uploads read and parsed at once; more wait their turn, so memory stays within this many
#: times the upload limit whatever the number of clients.
UPLOADS_IN_FLIGHT = 4


@dataclass
class ServerConfig:
    """What ``biped serve`` was started with, beyond the database."""

    access: Access
    max_upload_bytes: int = uploads.DEFAULT_MAX_UPLOAD_BYTES
    amc_fps: float | None = None


@dataclass(frozen=True)
class ServeContext:
    """The state the routes share: the database behind its lock, the server's rules, and the
    slots that bound how many uploads are held in memory at once."""

    shared: SharedDatabase
    config: ServerConfig
    upload_slots: asyncio.Semaphore

    @classmethod
    def create(cls, shared: SharedDatabase, config: ServerConfig) -> ServeContext:
        """A context with :data:`UPLOADS_IN_FLIGHT` free upload slots."""
        return cls(shared, config, asyncio.Semaphore(UPLOADS_IN_FLIGHT))
