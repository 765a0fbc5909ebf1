"""A shard search's messages: plain numbers as bytes, both ways.

Ray passes a bytes object as it is, without its own serializer, whose cost for a search's
four arguments and its list of matches would be a large part of a shard's round trip; the
same bytes travel over a shard's line (:mod:`indexes.sharded.line`).
Nothing here is unpickled.
"""

from __future__ import annotations

import struct

import numpy as np

from indexes.search import Match, SearchStats

_REQUEST = struct.Struct("<qqqqd")  # distance key, query rows, query columns, excluded ids, k or radius
_ANSWER = struct.Struct("<qqqd")  # hits, candidates, refined, seconds of the shard's search


def encode_request(key: int, query: np.ndarray, value: float, exclude: frozenset[int]) -> bytes:
    """A search's arguments: the distance's key, the float32 query, k or the radius, the ids excluded."""
    query = np.ascontiguousarray(query, dtype=np.float32)
    excluded = np.fromiter(exclude, dtype=np.int64, count=len(exclude))
    return _REQUEST.pack(key, *query.shape, len(excluded), float(value)) + query.tobytes() + excluded.tobytes()


def decode_request(data: bytes) -> tuple[int, np.ndarray, float, frozenset[int]]:
    key, rows, columns, excluded, value = _REQUEST.unpack_from(data)
    query = np.frombuffer(data, dtype=np.float32, count=rows * columns, offset=_REQUEST.size).reshape(rows, columns)
    ids = np.frombuffer(data, dtype=np.int64, count=excluded, offset=_REQUEST.size + query.nbytes)
    return key, query, value, frozenset(ids.tolist())


def encode_answer(found: list[Match], stats: SearchStats, seconds: float) -> bytes:
    """A shard's hits (ids and float64 distances, exactly), its work and its search's seconds."""
    ids = np.array([m.motion_id for m in found], dtype=np.int64)
    distances = np.array([m.distance for m in found], dtype=np.float64)
    return _ANSWER.pack(len(found), stats.candidates, stats.refined, seconds) + ids.tobytes() + distances.tobytes()


def decode_answer(data: bytes) -> tuple[list[Match], SearchStats, float]:
    hits, candidates, refined, seconds = _ANSWER.unpack_from(data)
    ids = np.frombuffer(data, dtype=np.int64, count=hits, offset=_ANSWER.size)
    distances = np.frombuffer(data, dtype=np.float64, count=hits, offset=_ANSWER.size + ids.nbytes)
    return [Match(m, d) for m, d in zip(ids.tolist(), distances.tolist())], SearchStats(candidates, refined), seconds
