"""Where a stored motion's source file comes from: kept in the database, or read back from its
recorded path while its bytes still hash to the stored content hash."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from engine.errors import MotionError, SourceChangedError, SourceUnavailableError
from engine.store import MotionRow, MotionStore, shown_text
from engine.synthetic import SYNTHETIC_PREFIX

UPLOAD_PREFIX = "upload:"
"""What a motion uploaded to ``biped serve`` records as its source (``upload:NAME``): a name,
not a path; no file of any machine holds it (:mod:`engine.serve.uploads`)."""


def names_a_file(file: str) -> bool:
    """Whether a motion's recorded source names a file (not a generated clip or an upload),
    so the file at that path may be read back."""
    return bool(file) and not file.startswith((UPLOAD_PREFIX, SYNTHETIC_PREFIX))


def offers_source_file(row: MotionRow) -> bool:
    """Whether :func:`source_file` may hand out a motion's file: its bytes are kept, or its
    source names a file (which must still hold the stored bytes)."""
    return row.file_kept or names_a_file(row.file)


@dataclass(frozen=True)
class SourceFile:
    """A stored motion's source file: its recorded path, its bytes, and where they came from:
    ``"database"`` (kept with ``store.keep_files``) or ``"path"`` (read from the recorded path,
    whose bytes still hash to the stored content hash)."""

    motion_id: int
    path: str
    data: bytes
    origin: str

    @property
    def name(self) -> str:
        """The file's base name (what a download is called)."""
        return Path(self.path).name


def source_file(store: MotionStore, motion_id: int) -> SourceFile:
    """The source file of stored motion ``motion_id`` (see
    :meth:`MotionDatabase.source_file <engine.database.MotionDatabase.source_file>`)."""
    source = store.source(motion_id)
    if source.data is not None:
        return SourceFile(source.id, source.file, source.data, "database")
    from engine.ingest import read_limited

    shown = shown_text(source.file) or "(none)"
    hint = "; add files with store.keep_files on to keep their bytes in the database"
    if not names_a_file(source.file):
        why = "it was uploaded to the server" if source.file.startswith(UPLOAD_PREFIX) else \
            "it was not read from a file"
        raise SourceUnavailableError(f"motion {source.id} has no source file to hand out: {why}, and its bytes"
                                     f" were not kept{hint}")
    try:
        data = read_limited(source.file)
    except (MotionError, OSError):
        raise SourceUnavailableError(f"motion {source.id} has no source file to hand out: its bytes were not kept"
                                     f" and its recorded path {shown} cannot be read{hint}") from None
    if hashlib.sha256(data).hexdigest() != source.content_hash:
        raise SourceChangedError(f"motion {source.id}'s source file {shown} holds other bytes than when it was"
                                 f" stored, and its bytes were not kept{hint}")
    return SourceFile(source.id, source.file, data, "path")
