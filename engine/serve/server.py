"""``biped serve``: open the database, bind the socket, run uvicorn until stopped.

One uvicorn process with one event loop; the database calls run in its worker threads
(:mod:`.session`). The socket is bound here, before uvicorn starts, so ``--port 0`` takes a
free port and the line printed on stderr says which (tests and ``bench serve`` read it). On
SIGINT or SIGTERM uvicorn finishes the requests in flight, then the database is closed (its
index saved beside it, so the next start loads instead of rebuilding).
"""

from __future__ import annotations

import signal
import socket
import sys
from dataclasses import dataclass

from engine.errors import ConfigError
from engine.serve.security import Access, load_token
from engine.serve.uploads import DEFAULT_MAX_UPLOAD_BYTES

#: Seconds an idle keep-alive connection is held: a client querying in a loop keeps its
#: connection, one that went away frees it soon (uvicorn's default is 5).
KEEP_ALIVE_S = 30


@dataclass(frozen=True)
class ServeOptions:
    """The flags of ``biped serve``."""

    host: str = "127.0.0.1"
    port: int = 8000
    token_file: str | None = None
    read_token: bool = False
    max_upload_bytes: int = DEFAULT_MAX_UPLOAD_BYTES
    amc_fps: float | None = None


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` (port 0: a free one); ConfigError when it
    cannot be bound."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    # accepted connections inherit it (Linux): a response's headers and body go out as two
    # writes, and Nagle's algorithm would hold the second until the client's delayed ACK
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    try:
        sock.bind((host.strip("[]"), port))
    except OSError as exc:
        sock.close()
        raise ConfigError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.listen(256)
    return sock


def serve(db, options: ServeOptions) -> int:
    """Serve the open database ``db`` (a :class:`~engine.database.MotionDatabase`) until
    stopped; returns the exit code. The caller closes the database."""
    import uvicorn

    from engine.serve.app import create_app
    from engine.serve.context import ServerConfig
    from engine.serve.handling import without_passwords
    from engine.serve.session import SharedDatabase
    from engine.store import shown_text
    from engine.threads import blas_threads

    token = load_token(options.token_file)
    Access.for_bind(options.host, options.port, token, options.read_token)  # refused before binding
    location = without_passwords(shown_text(str(db.store.path)))
    with blas_threads():
        sock = bind(options.host, options.port)
        port = sock.getsockname()[1]
        access = Access.for_bind(options.host, port, token, options.read_token)
        app = create_app(SharedDatabase(db), ServerConfig(access, options.max_upload_bytes, options.amc_fps))
        shown_host = f"[{options.host}]" if ":" in options.host else options.host
        reads = "need the token" if access.read_token else "open"
        writes = "need the token" if token else "refused (no token given)"
        print(f"biped: serving {location} ({len(db)} motions) on http://{shown_host}:{port}/ ; reads {reads},"
              f" writes {writes}", file=sys.stderr, flush=True)
        config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off", server_header=False,
                                timeout_keep_alive=KEEP_ALIVE_S, workers=1)
        # uvicorn finishes the requests in flight on SIGINT/SIGTERM, then raises the signal again
        # for the handler that was there before: these two end the run here, so the caller still
        # closes the database (and saves its index) instead of the process dying on the spot.
        previous = signal.signal(signal.SIGTERM, _stopped)
        try:
            uvicorn.Server(config).run(sockets=[sock])
        except (Stopped, KeyboardInterrupt):
            pass
        finally:
            signal.signal(signal.SIGTERM, previous)
    print("biped: stopped", file=sys.stderr, flush=True)
    return 0


class Stopped(Exception):
    """SIGTERM, after uvicorn's graceful shutdown."""


def _stopped(signum, frame) -> None:
    raise Stopped()
