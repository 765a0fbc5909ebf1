"""The index file format: what :meth:`CodewordIndex.save <indexes.base.CodewordIndex.save>`
writes and :meth:`~indexes.base.CodewordIndex.load` reads.

A file is ``MAGIC``, the format version and the header's length (two little-endian uint32),
the header (JSON: back-end, dimension, token, content digest, options, and where each array
lies in the payload), the arrays' raw bytes, and the SHA-256 of everything before it. No
pickle, no FAISS blob: only plain arrays, checked before anything uses them. A file is written
to a temporary file of the writing process's own, flushed and synced, then moved into place
and its folder synced, so a reader sees the old file or the new one, never a torn one.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import tempfile
from pathlib import Path

import numpy as np

from indexes.errors import IndexFileError

MAGIC = b"BIPEDIDX"
FORMAT_VERSION = 1
_DIGEST = 32  # bytes of the SHA-256 that ends a file


def write_index_file(path: str | os.PathLike, header: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write ``header`` (completed with where each array lies) and the contiguous ``arrays``
    to ``path`` atomically; a failed write leaves no temporary file behind."""
    header = dict(header, arrays=[])
    offset = 0
    for key, value in arrays.items():
        header["arrays"].append({"name": key, "dtype": value.dtype.str, "shape": list(value.shape),
                                 "offset": offset, "nbytes": value.nbytes})
        offset += value.nbytes
    blob = json.dumps(header).encode()
    digest = hashlib.sha256()

    def write(out) -> None:
        for chunk in (MAGIC, struct.pack("<II", FORMAT_VERSION, len(blob)), blob,
                      *(_raw_bytes(a) for a in arrays.values())):
            digest.update(chunk)
            out.write(chunk)
        out.write(digest.digest())

    atomic_write(path, write)


def atomic_write(path: str | os.PathLike, write) -> None:
    """Write through ``write(handle)`` (a binary handle) into a temporary file of this process's
    own beside ``path`` (two processes saving at once never share one), flush it to disk, move
    it into place and flush the folder: a failed write leaves neither half a file under the real
    name nor the temporary file, and a finished one survives a crash. The project's one atomic
    write (motion-file writers use it too, through ``engine.formats.files.replace_file``)."""
    path = Path(path)
    handle, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; keep the usual permissions
        with open(handle, "wb") as out:
            write(out)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _sync_folder(path.parent)


def read_index_file(path: str | os.PathLike) -> tuple[dict, dict[str, np.ndarray]]:
    """The header (back-end, dim, token, options) and the arrays (``vectors``, ``ids``,
    ``state.*``) of an index file, after checking its magic, version and checksum, without
    building any search structure; :class:`IndexFileError` otherwise. ``biped check`` uses
    it to say why a file is not current and to compare its codewords with the database."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise IndexFileError(f"index file {path} cannot be read: {exc.strerror or exc}") from None
    return _parse(path, data)


def check_header(path: str | os.PathLike, header: dict, backend: str, token: str | None, content: str | None) -> None:
    """IndexFileError unless the file belongs to ``backend`` and (when given) carries ``token``
    (the database and its generation) and ``content`` (the digest of its codebooks)."""
    if header.get("backend") != backend:
        raise IndexFileError(f"index file {path} belongs to back-end {header.get('backend')!r}, not {backend!r}")
    if token is not None and header.get("token") != token:
        raise IndexFileError(f"index file {path} is stale or from another database")
    if content is not None and header.get("content", "") != content:
        raise IndexFileError(f"index file {path} is stale or from another database (it was saved for"
                             " other codebooks: a copy of this database?)")


def _parse(path: Path, data: bytes) -> tuple[dict, dict[str, np.ndarray]]:
    def corrupt(why: str) -> IndexFileError:
        return IndexFileError(f"index file {path} is corrupt ({why})")

    fixed = len(MAGIC) + 8
    if len(data) < fixed + _DIGEST or not data.startswith(MAGIC):
        raise corrupt("not an index file")
    if hashlib.sha256(data[:-_DIGEST]).digest() != data[-_DIGEST:]:
        raise corrupt("checksum mismatch")
    version, header_len = struct.unpack_from("<II", data, len(MAGIC))
    if version != FORMAT_VERSION:
        raise IndexFileError(f"index file {path} has format version {version}; this program reads {FORMAT_VERSION}")
    try:
        header = json.loads(data[fixed: fixed + header_len])
        if not isinstance(header, dict):
            raise corrupt("the header is not a JSON object")
        base = fixed + header_len
        payload_end = len(data) - _DIGEST
        arrays = {}
        for entry in header["arrays"]:
            start = base + int(entry["offset"])
            stop = start + int(entry["nbytes"])
            if start < base or stop > payload_end:
                raise corrupt(f"array {entry['name']} lies outside the payload")
            arrays[entry["name"]] = np.frombuffer(data, dtype=np.dtype(entry["dtype"]), offset=start,
                                                  count=int(np.prod(entry["shape"], dtype=np.int64))
                                                  ).reshape(entry["shape"]).copy()
        return header, arrays
    except (ValueError, KeyError, TypeError) as exc:
        raise corrupt(f"bad header: {exc}") from None


def _raw_bytes(array: np.ndarray) -> memoryview | bytes:
    """The bytes of a contiguous array without a copy; an empty array (an empty database's
    index: shape (0, dim)) is no bytes (memoryview cannot cast a view with a zero in its shape)."""
    return memoryview(array).cast("B") if array.nbytes else b""


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _sync_folder(folder: Path) -> None:
    """Make the rename durable. Best effort: the file is already in place, and a folder
    some systems cannot open or sync costs durability only."""
    try:
        handle = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(handle)
    except OSError:
        pass
    finally:
        os.close(handle)
