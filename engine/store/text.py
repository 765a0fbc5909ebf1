"""Text as a store keeps names and labels: printable, whatever bytes a file name held."""

from __future__ import annotations


def shown_text(text: str) -> str:
    """``text`` as it can be printed, stored as TEXT and drawn: bytes that were not UTF-8 (held
    by Python as surrogate escapes, e.g. a file name from ``os.listdir``) become ``\\xNN``
    escapes, so ``caf\\udce9.bvh`` is shown as ``caf\\xe9.bvh``. Valid text is unchanged."""
    text = str(text)
    try:
        text.encode("utf-8")
        return text
    except UnicodeEncodeError:
        pass
    try:
        return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    except UnicodeEncodeError:  # a lone surrogate that is no escaped byte
        return text.encode("utf-8", "backslashreplace").decode("utf-8")


def read_text(data: bytes) -> str:
    """A stored TEXT value as a ``str``, whatever its bytes: valid UTF-8 as it is, anything else
    (a flipped byte, text written by outside SQL) as :func:`shown_text` shows it (``\\xNN``
    escapes), so one damaged value never makes a read fail and prints as what it holds.
    ``biped check`` finds such values by their bytes and mends them."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return shown_text(data.decode("utf-8", "surrogateescape"))


def is_utf8(data: bytes) -> bool:
    """Whether stored bytes are valid UTF-8 text."""
    try:
        data.decode("utf-8")
        return True
    except UnicodeDecodeError:
        return False
