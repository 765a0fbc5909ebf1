"""Request bodies to motions, in memory: the size limit, multipart parts, and the readers.

Nothing a request says reaches the file system. A body is read into memory, counting its
bytes against the limit as they arrive (a ``Content-Length`` above it is refused before a
byte is read; a body that grows past it while streaming is cut off), multipart parts are
split from those bytes by python-multipart's streaming parser (no temporary files), and the
readers of :mod:`engine.formats` take the bytes and a file *name*, which is only shown in
messages and stored as the motion's name: a client's file name is reduced to its last path
component with control characters removed, and never opened. An AMC motion comes with its
ASF skeleton as a second part, since the server cannot look for it beside the file.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import PurePosixPath

from engine.database.sources import UPLOAD_PREFIX  # what an upload records as its source
from engine.errors import FormatError
from engine.formats.detect import detect_format

#: Default largest body (bytes): a motion file is text of one line a frame; a three-minute take
#: at 120 fps of a 60-joint rig (180 channels of about 10 characters) is about 40 MB.
DEFAULT_MAX_UPLOAD_BYTES = 64 * 2**20
#: Longest file name kept (what file systems allow for one component).
MAX_NAME_CHARS = 255
#: Parts a multipart body may have: the motion, its ASF skeleton, and nothing else.
MAX_PARTS = 2
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


class TooLargeError(FormatError):
    """A request body above the upload limit (HTTP 413)."""


def safe_name(name: str | None, fallback: str = "upload") -> str:
    """A client's file name as a bare name: its last component (``/`` or ``\\`` separated),
    without control characters, at most :data:`MAX_NAME_CHARS` long; ``fallback`` if empty."""
    text = _CONTROL.sub("", (name or "").replace("\\", "/")).strip()
    text = PurePosixPath(text).name if text else ""
    if text in ("", ".", ".."):
        text = fallback
    return text[:MAX_NAME_CHARS]


def too_large(limit: int) -> TooLargeError:
    return TooLargeError(f"the request body is larger than the upload limit of {limit} bytes")


@dataclass(frozen=True)
class Upload:
    """A motion file as uploaded: its bytes and name, and an ASF skeleton for an AMC motion."""

    data: bytes
    name: str
    asf: bytes | None = None
    asf_name: str = ""

    @property
    def sha256(self) -> str:
        """The SHA-256 of the motion file's bytes: the content hash of a file ingest."""
        return hashlib.sha256(self.data).hexdigest()


def parse_body(body: bytes, content_type: str, name: str | None) -> Upload:
    """The upload in a request body: the raw file (any content type but multipart; ``name``
    from the ``name`` query parameter), or a ``multipart/form-data`` body with a ``file`` part
    and, for an AMC motion, an ``asf`` part."""
    kind = content_type.split(";", 1)[0].strip().lower()
    if kind != "multipart/form-data":
        if not body:
            raise FormatError("the request has no body: send the motion file's bytes (or a multipart form)")
        return Upload(body, safe_name(name))
    parts = _multipart(body, content_type)
    unknown = sorted(set(parts) - {"file", "asf"})
    if unknown:
        raise FormatError(f"unknown form part(s) {', '.join(map(repr, unknown))}; valid: 'file' and 'asf'")
    if "file" not in parts:
        raise FormatError("the form has no 'file' part: send the motion file as 'file'")
    data, filename = parts["file"]
    asf, asf_name = parts.get("asf", (None, ""))
    return Upload(data, safe_name(name or filename), asf, safe_name(asf_name, "skeleton.asf") if asf is not None else "")


def _multipart(body: bytes, content_type: str) -> dict[str, tuple[bytes, str]]:
    """Form parts of a multipart body: field name -> (bytes, file name), in memory."""
    from python_multipart.multipart import MultipartParser, parse_options_header

    _, options = parse_options_header(content_type)
    boundary = options.get(b"boundary")
    if not boundary:
        raise FormatError("a multipart/form-data body needs a boundary in its Content-Type")
    parts: dict[str, tuple[bytes, str]] = {}
    current: dict = {}

    def begin() -> None:
        current.clear()
        current.update(headers={}, field=b"", value=b"", data=[])

    def header_field(data: bytes, start: int, end: int) -> None:
        current["field"] += data[start:end]

    def header_value(data: bytes, start: int, end: int) -> None:
        current["value"] += data[start:end]

    def header_end() -> None:
        current["headers"][current["field"].decode("latin-1").lower()] = current["value"].decode("utf-8", "replace")
        current["field"], current["value"] = b"", b""

    def part_data(data: bytes, start: int, end: int) -> None:
        current["data"].append(data[start:end])

    def part_end() -> None:
        _, disposition = parse_options_header(current["headers"].get("content-disposition", ""))
        field = disposition.get(b"name", b"").decode("utf-8", "replace")
        if field in parts:
            raise FormatError(f"the form has part {field!r} twice")
        if len(parts) >= MAX_PARTS:
            raise FormatError(f"the form has more than {MAX_PARTS} parts; send 'file' and, for AMC, 'asf'")
        parts[field] = (b"".join(current["data"]), disposition.get(b"filename", b"").decode("utf-8", "replace"))

    parser = MultipartParser(boundary, {"on_part_begin": begin, "on_header_field": header_field,
                                        "on_header_value": header_value, "on_header_end": header_end,
                                        "on_part_data": part_data, "on_part_end": part_end})
    try:
        parser.write(body)
        parser.finalize()
    except FormatError:
        raise
    except Exception as exc:  # python-multipart's own parse errors: a malformed body
        raise FormatError(f"malformed multipart body: {exc}") from None
    return parts


def read_upload(upload: Upload, *, amc_fps: float | None = None):
    """The :class:`~engine.ingest.LoadedFile` of an upload, read from its bytes only.

    BVH and Milkshape go through :func:`engine.ingest.read_motion_file` with the bytes given
    (the name is only a label there); an AMC motion is read with the uploaded ASF part, never
    with one looked for on disk."""
    from engine.formats.asfamc import DEFAULT_AMC_FPS, asfamc_to_clip, read_amc, read_asf
    from engine.ingest import LoadedFile, read_motion_file

    kind = detect_format(upload.data, upload.name)
    if kind == "asf":
        raise FormatError(f"{upload.name}: an ASF file is a skeleton without motion; send the .amc motion as"
                          " 'file' and this skeleton as 'asf'")
    if upload.asf is not None and kind != "amc":
        raise FormatError(f"{upload.name}: an 'asf' part goes with an AMC motion, but this is a {kind} file")
    if kind == "amc":
        if upload.asf is None:
            raise FormatError(f"{upload.name}: an AMC motion needs its ASF skeleton: send it as the form part 'asf'")
        asf = read_asf(upload.asf, upload.asf_name)
        amc = read_amc(upload.data, upload.name, asf)
        clip = asfamc_to_clip(asf, amc, fps=DEFAULT_AMC_FPS if amc_fps is None else amc_fps,
                              name=PurePosixPath(upload.name).stem, source=UPLOAD_PREFIX + upload.name)
        return LoadedFile(clip, kind, upload.sha256)
    return read_motion_file(PurePosixPath(upload.name), data=upload.data)


def motion_of(loaded, name: str, db, *, label: str = ""):
    """The motion of an uploaded file (:func:`read_upload`) as ``db`` cuts and compares it
    (its keyframe rule and feature), stored under ``upload:NAME`` (no path of this machine)."""
    from engine.ingest import motion_from_clip

    return motion_from_clip(loaded.clip, keyframes=db.settings.keyframes, feature=db.feature(),
                            key_times_s=loaded.key_times_s, key_rotations_deg=loaded.key_rotations_deg,
                            label=label, source=UPLOAD_PREFIX + name)
