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
