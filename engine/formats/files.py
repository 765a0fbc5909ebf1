"""Files of the readers and writers: the size-limited read and the atomic write.

* :func:`read_limited` reads a file's bytes, refusing a file above a size limit from its size
  alone, before reading it; every I/O failure is a :class:`~engine.errors.FormatError` naming
  the file. :func:`load_source` is the readers' convenience: a path, or a file's text given
  directly.
* :func:`replace_file` writes into a temporary file beside the target, flushes it to disk,
  moves it into place and flushes the folder, so neither a failed write nor a crash leaves
  half a file under the real name.
"""

from __future__ import annotations

import io

import os
from pathlib import Path

from engine.errors import FormatError
from indexes.persist import atomic_write

#: Files larger than this are refused before reading (readers take ``max_bytes=``).
DEFAULT_MAX_BYTES = 512 * 2**20


def _format_size(n_bytes: int) -> str:
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n_bytes >= size:
            return f"{n_bytes / size:.3g} {unit}"
    return f"{n_bytes} bytes"


def read_limited(path: str | os.PathLike, max_bytes: int = DEFAULT_MAX_BYTES) -> bytes:
    """The bytes of the file at ``path``; a missing, unreadable or non-regular file, or one
    larger than ``max_bytes`` (refused from its size before reading), is a
    :class:`~engine.errors.FormatError` starting with the file's name."""
    path = Path(path)
    label = path.name or str(path)
    try:
        size = os.stat(path).st_size
        if not path.is_file():
            raise FormatError(f"{label}: not a regular file")
        if size > max_bytes:
            raise FormatError(
                f"{label}: the file is {_format_size(size)}, larger than the limit of"
                f" {_format_size(max_bytes)} (max_bytes={max_bytes})")
        with open(path, "rb") as handle:
            data = handle.read(size + 1)  # a buffer of the file's size, not of the limit
            if len(data) > size:  # the file grew between stat and read
                data += handle.read(max_bytes + 1 - len(data))
    except OSError as exc:
        raise FormatError(f"{label}: cannot read the file: {exc.strerror or exc}") from None
    if len(data) > max_bytes:  # the file grew between stat and read
        raise FormatError(f"{label}: the file is larger than the limit of {_format_size(max_bytes)} (max_bytes={max_bytes})")
    return data


def load_source(path_or_text: str | os.PathLike | bytes, max_bytes: int) -> tuple[bytes, str, str]:
    """The bytes of a file (or of text given directly), its name and its path.

    A ``str`` that contains a line break is taken as the file's text, any other ``str`` or
    path-like as a path; ``bytes`` are the content. Returns ``(data, name, source)``: the
    file's base name and path, both empty for text. Too much text is refused like a file.
    """
    if isinstance(path_or_text, (bytes, bytearray, memoryview)):
        data = bytes(path_or_text)
    elif isinstance(path_or_text, str) and ("\n" in path_or_text or "\r" in path_or_text):
        data = path_or_text.encode("utf-8")
    elif isinstance(path_or_text, (str, os.PathLike)):
        path = Path(path_or_text)
        return read_limited(path, max_bytes), path.name or str(path), str(path)
    else:
        raise FormatError(f"expected a path or the file's text, got {type(path_or_text).__name__}")
    if len(data) > max_bytes:
        raise FormatError(f"<text>: the text is {_format_size(len(data))}, larger than the limit of"
                          f" {_format_size(max_bytes)} (max_bytes={max_bytes})")
    return data, "", ""


def label_and_stem(name: str) -> tuple[str, str]:
    """How a file named ``name`` is called in messages, and the stem that names what it holds
    (``"<text>"`` and ``""`` for text given directly)."""
    return (name, Path(name).stem) if name else ("<text>", "")


def replace_file(path: str | os.PathLike, writer) -> None:
    """Write through ``writer(handle)`` (a text handle, UTF-8, LF line ends) into a temporary
    file beside ``path``, flush it to disk, then move it into place and flush the folder, so a
    failed write never leaves half a file under the real name, and a finished one survives a
    crash."""
    def write(raw) -> None:
        text = io.TextIOWrapper(raw, encoding="utf-8", newline="\n")
        writer(text)
        text.flush()
        text.detach()  # the atomic write closes the file itself

    atomic_write(path, write)
