"""A stored motion's source file, as the download of the web page and the API hands it out.

The one place that decides where a motion's file comes from: today, the path the store
recorded when the file was added (``biped add`` keeps it as given), read within the readers'
size limit. The bytes are handed out only when their SHA-256 is the content hash stored with
the motion, so what goes out is exactly the file that was stored: a file changed or replaced
since is refused (410), and a path recorded in the database cannot be used to read any other
file. Motions without a file on this machine (generated clips, ``upload:NAME`` motions added
through the server) have none to give (404). When the store keeps the files' bytes, this
function is where they are read instead.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from engine.errors import FormatError, MotionError, UnknownMotionError
from engine.formats.files import read_limited
from engine.serve.uploads import UPLOAD_PREFIX

#: What a generated clip's source starts with (:func:`engine.synthetic.generate`).
SYNTHETIC_PREFIX = "synthetic:"


class NoSourceFileError(UnknownMotionError):
    """The motion has no source file the server can hand out (HTTP 404)."""


class SourceChangedError(MotionError):
    """The recorded file is no longer the one stored: its bytes changed (HTTP 410)."""


def has_source_file(file: str) -> bool:
    """Whether a stored ``file`` names a file of this machine (not an upload or a generated clip)."""
    return bool(file) and not file.startswith(UPLOAD_PREFIX) and not file.startswith(SYNTHETIC_PREFIX)


def source_file(db, motion_id: int) -> tuple[str, bytes]:
    """``(file name, bytes)`` of a stored motion's source file."""
    record = db.get(motion_id).record
    file = record.file
    if not has_source_file(file):
        why = "it was uploaded to the server, which keeps its motion, not its file" if file.startswith(UPLOAD_PREFIX) \
            else "it was not read from a file"
        raise NoSourceFileError(f"motion {motion_id} has no source file to download: {why}")
    try:
        data = read_limited(file)
    except FormatError:
        raise NoSourceFileError(f"motion {motion_id}: its source file is no longer where it was added from") from None
    if hashlib.sha256(data).hexdigest() != record.content_hash:
        raise SourceChangedError(f"motion {motion_id}: its source file changed since it was stored")
    return Path(file).name, data
