"""The codebook digest: a running digest of every stored codebook, kept in ``meta``.

It is summed mod 2**256 over the motions (:func:`motion_digest`), so an add or a remove
updates it in its own transaction without reading the other motions; an index file saved for
a *copy* of the database (same id, generation and count, other content) is told apart by it.
"""

from __future__ import annotations

import hashlib
import struct

DIGEST_KEY = "codebook_digest"
"""The ``meta`` key of the running digest of the stored codebooks (64 hex digits)."""
DIGEST_MODULUS = 1 << 256
WINDOW_DIGEST_KEY = "window_digest"
"""The ``meta`` key of the same running digest over the window codebooks (each
window's id and its one codewords blob)."""


def motion_digest(motion_id: int, blobs: list[bytes]) -> int:
    """One motion's share of the ``codebook_digest``: SHA-256 over its id and its codeword
    blobs in order (as an integer); a motion without codewords adds nothing."""
    if not blobs:
        return 0
    digest = hashlib.sha256(struct.pack("<q", int(motion_id)))
    for blob in blobs:
        data = blob if isinstance(blob, bytes) else repr(blob).encode()
        digest.update(struct.pack("<q", len(data)))
        digest.update(data)
    return int.from_bytes(digest.digest(), "big")


def digest_text(value: int) -> str:
    """A digest as stored: 64 hex digits."""
    return f"{value % DIGEST_MODULUS:064x}"


def digest_value(text: object) -> int | None:
    """Inverse of :func:`digest_text`; None for anything that is not a stored digest."""
    if isinstance(text, str) and len(text) == 64:
        try:
            return int(text, 16)
        except ValueError:
            return None
    return None
