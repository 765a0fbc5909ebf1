"""A direct line to each shard for its searches: one TCP connection from the driver to the
shard's actor, carrying a search's request and answer as the plain bytes of
:func:`indexes.sharded.wire.encode_request` and :func:`~indexes.sharded.wire.encode_answer`.

Why: a Ray actor call adds its own submitting, scheduling on the actor's thread and returning
to every shard's part of a query, which on a machine of few cores decides whether sharding
beats the unsharded back-end; a search is a few hundred bytes each way, and a blocking socket
round trip costs far less (docs/scaling.md has the measurements). Ray still starts, places,
watches and restarts the shards, and carries every other call (building, adding, saving,
memory); a line that breaks (its shard died, or the search was interrupted) is closed and the
search goes by Ray instead, which notices a dead shard and rebuilds it. Ray's compiled graphs
would cut a call as far, but their actors poll their channels at full speed while idle (a
whole core each), which starves everything else on a small machine.

A frame is its length (4 bytes, little-endian) and then its body. The driver opens a line
with the shard's secret (random, handed over by Ray) as its first frame; a connection that
does not is closed. A request's body is a method byte and the request; an answer's is a
status byte and the answer, or the failure's one-line text (the driver then asks again by
Ray, which raises the shard's own exception).
"""

from __future__ import annotations

import secrets
import socket
import struct
import threading
from typing import Callable

_LENGTH = struct.Struct("<I")
METHODS = ("top_k", "within", "ping")
"""What a line carries, by its byte (its position here): the two searches, and a ping that
the line answers itself (an empty answer), a search's round trip without its scan."""
ANSWERED, FAILED = 0, 1
SECRET_BYTES = 16
MAX_FRAME = 1 << 30
"""Bytes of a frame at most: far above any search (a query codebook is kilobytes), far below
what reading a stranger's length would cost."""


class LineBroken(Exception):
    """The line cannot carry this search (closed, reset, or its shard gone): ask by Ray."""


class LineFailed(Exception):
    """The shard could not answer this search: ask by Ray, which raises the shard's exception."""


def _read_exactly(connection: socket.socket, count: int) -> bytes:
    chunks, left = [], count
    while left:
        chunk = connection.recv(min(left, 1 << 20))
        if not chunk:
            raise LineBroken("the shard's end of the line closed")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _read_frame(connection: socket.socket, limit: int) -> bytes:
    (length,) = _LENGTH.unpack(_read_exactly(connection, _LENGTH.size))
    if length > limit:
        raise LineBroken(f"a frame of {length} bytes, over the {limit} this line carries")
    return _read_exactly(connection, length)


def _write_frame(connection: socket.socket, body: bytes) -> None:
    connection.sendall(_LENGTH.pack(len(body)) + body)


class LineServer:
    """The shard's end: a listening socket and a thread a connection, answering searches by
    ``answer(method, request) -> answer bytes``."""

    def __init__(self, host: str, answer: Callable[[str, bytes], bytes]) -> None:
        self._answer = answer
        self.secret = secrets.token_bytes(SECRET_BYTES)
        self._listener = socket.create_server((host, 0))
        self.address = (host, self._listener.getsockname()[1])
        threading.Thread(target=self._accept, name="shard-line", daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                connection, _ = self._listener.accept()
            except OSError:  # the listener was closed
                return
            threading.Thread(target=self._serve, args=(connection,), name="shard-line-search", daemon=True).start()

    def _serve(self, connection: socket.socket) -> None:
        with connection:
            connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                if not secrets.compare_digest(_read_frame(connection, SECRET_BYTES), self.secret):
                    return
                while True:
                    body = _read_frame(connection, MAX_FRAME)
                    method = METHODS[body[0]]
                    try:
                        reply = bytes([ANSWERED]) + (b"" if method == "ping" else self._answer(method, body[1:]))
                    except Exception as exc:  # told to the driver, which asks again by Ray
                        reply = bytes([FAILED]) + f"{type(exc).__name__}: {exc}".encode()[:1000]
                    _write_frame(connection, reply)
            except (OSError, LineBroken, IndexError):
                return  # the driver closed its end, or sent what no driver sends

    def close(self) -> None:
        self._listener.close()


class Line:
    """The driver's end of one shard's line. Not for two threads at once (the index holds a lock)."""

    def __init__(self, address: tuple[str, int], secret: bytes, timeout: float) -> None:
        try:
            self._connection = socket.create_connection(tuple(address), timeout=timeout)
            self._connection.settimeout(None)  # a search takes as long as it takes, as by Ray
            self._connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            _write_frame(self._connection, secret)
        except OSError as exc:
            raise LineBroken(f"cannot open a line to the shard at {address[0]}:{address[1]}: {exc}") from None

    def ask(self, method: str, request: bytes) -> None:
        """Send a search; :meth:`answer` reads its answer (ask every shard first, then read)."""
        try:
            _write_frame(self._connection, bytes([METHODS.index(method)]) + request)
        except OSError as exc:
            raise LineBroken(str(exc)) from None

    def answer(self) -> bytes:
        try:
            body = _read_frame(self._connection, MAX_FRAME)
        except OSError as exc:
            raise LineBroken(str(exc)) from None
        if body[:1] != bytes([ANSWERED]):
            raise LineFailed(body[1:].decode(errors="replace"))
        return body[1:]

    def close(self) -> None:
        try:
            self._connection.close()
        except OSError:
            pass


def close_lines(lines: list[Line | None]) -> None:
    """Close every open line of ``lines`` and forget it: the next search opens them again."""
    for shard, line in enumerate(lines):
        if line is not None:
            line.close()
            lines[shard] = None
