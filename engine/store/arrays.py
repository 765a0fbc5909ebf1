"""Arrays as bytes: how every array a store holds is written (never a pickle).

The format is backend-neutral (an SQLite BLOB today, a PostgreSQL ``bytea`` later): a magic,
the dtype string, the shape, then the raw little-endian data.
"""

from __future__ import annotations

import struct

import numpy as np

from engine.errors import NotADatabaseError

_ARRAY_MAGIC = b"NPA1"


def pack_array(array: np.ndarray) -> bytes:
    """An array as bytes: magic, dtype string, shape, then the raw little-endian data."""
    array = np.ascontiguousarray(array)
    if array.dtype.byteorder == ">":
        array = array.astype(array.dtype.newbyteorder("<"))
    dtype = array.dtype.str.encode()
    header = _ARRAY_MAGIC + struct.pack("<B", len(dtype)) + dtype + struct.pack("<B", array.ndim)
    header += struct.pack(f"<{array.ndim}q", *array.shape)
    return header + array.tobytes()


def unpack_array(blob: bytes) -> np.ndarray:
    """Inverse of :func:`pack_array`; a malformed blob raises :class:`NotADatabaseError`."""
    try:
        if not blob.startswith(_ARRAY_MAGIC):
            raise ValueError("bad magic")
        at = len(_ARRAY_MAGIC)
        (dtype_len,) = struct.unpack_from("<B", blob, at)
        at += 1
        dtype = np.dtype(blob[at: at + dtype_len].decode())
        if dtype.hasobject:
            raise ValueError("object arrays are not allowed")
        at += dtype_len
        (ndim,) = struct.unpack_from("<B", blob, at)
        at += 1
        shape = struct.unpack_from(f"<{ndim}q", blob, at)
        at += 8 * ndim
        count = int(np.prod(shape, dtype=np.int64))
        if count * dtype.itemsize != len(blob) - at:
            raise ValueError("size does not match the shape")
        array = np.frombuffer(blob, dtype=dtype, offset=at, count=count).reshape(shape)
    except (ValueError, TypeError, struct.error) as exc:
        raise NotADatabaseError(f"the database holds a malformed array ({exc})") from None
    array.setflags(write=False)
    return array
