"""A shard's line for searches (indexes.sharded.line), without Ray: what it carries, what it
refuses, and how a failure reaches the driver. How the sharded back-end falls back to Ray when
a line breaks is in test_sharded.py."""

import socket
import threading

import pytest

from indexes.sharded.line import SECRET_BYTES, Line, LineBroken, LineFailed, LineServer


def echoing(method: str, request: bytes) -> bytes:
    if request == b"fail":
        raise ValueError("this shard cannot answer that")
    return method.encode() + b":" + request


@pytest.fixture
def server():
    line_server = LineServer("127.0.0.1", echoing)
    yield line_server
    line_server.close()


def test_a_line_carries_requests_and_answers_in_order(server):
    line = Line(server.address, server.secret, timeout=5)
    big = bytes(range(256)) * 4096  # a megabyte: frames longer than one read
    for method, request in [("top_k", b"a"), ("within", b""), ("top_k", big)]:
        line.ask(method, request)
        assert line.answer() == method.encode() + b":" + request
    line.close()


def test_two_lines_to_one_shard_are_independent(server):
    first, second = (Line(server.address, server.secret, timeout=5) for _ in range(2))
    first.ask("top_k", b"1")
    second.ask("within", b"2")
    assert second.answer() == b"within:2" and first.answer() == b"top_k:1"


def test_a_ping_is_answered_by_the_line_itself(server):
    line = Line(server.address, server.secret, timeout=5)
    line.ask("ping", b"")
    assert line.answer() == b""


def test_a_failure_in_the_shard_is_told_and_the_line_stays_usable(server):
    line = Line(server.address, server.secret, timeout=5)
    line.ask("top_k", b"fail")
    with pytest.raises(LineFailed, match="ValueError: this shard cannot answer that"):
        line.answer()
    line.ask("top_k", b"next")
    assert line.answer() == b"top_k:next"


def test_a_connection_without_the_secret_is_closed(server):
    line = Line(server.address, bytes(SECRET_BYTES), timeout=5)
    line.ask("top_k", b"x")
    with pytest.raises(LineBroken):
        line.answer()
    stranger = socket.create_connection(server.address, timeout=5)  # not even a frame
    stranger.sendall(b"GET / HTTP/1.0\r\n\r\n")  # read as a length of 1.4 GB: refused, not awaited
    try:
        assert stranger.recv(10) == b""
    except ConnectionResetError:  # closed with the stranger's bytes unread
        pass
    good = Line(server.address, server.secret, timeout=5)  # the server still serves
    good.ask("within", b"y")
    assert good.answer() == b"within:y"


def test_a_line_to_nothing_or_to_a_closed_shard_is_broken(server):
    with socket.socket() as unused:
        unused.bind(("127.0.0.1", 0))
        port = unused.getsockname()[1]
    with pytest.raises(LineBroken, match="cannot open a line to the shard at 127.0.0.1"):
        Line(("127.0.0.1", port), server.secret, timeout=5)
    line = Line(server.address, server.secret, timeout=5)
    line.ask("top_k", b"z")
    assert line.answer() == b"top_k:z"
    line._connection.shutdown(socket.SHUT_RDWR)  # as when the shard's process is gone
    with pytest.raises(LineBroken):
        line.ask("top_k", b"z")
        line.answer()


def test_searches_on_many_lines_at_once_each_get_their_own_answer(server):
    results, errors = {}, []

    def ask_many(name: str) -> None:
        try:
            line = Line(server.address, server.secret, timeout=5)
            results[name] = [(line.ask("top_k", f"{name}{i}".encode()), line.answer())[1] for i in range(50)]
        except Exception as exc:  # reported below: a thread's exception would be lost
            errors.append(exc)

    threads = [threading.Thread(target=ask_many, args=(f"t{n}-",)) for n in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors
    assert results == {f"t{n}-": [f"top_k:t{n}-{i}".encode() for i in range(50)] for n in range(4)}
