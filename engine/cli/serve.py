"""``biped serve DB``: the HTTP JSON API and web page over one database (docs/server.md). The
flags are bounded here; the server itself lives in :mod:`engine.serve` and is imported only
when this command runs."""

from __future__ import annotations

import argparse

from engine.cli.parser import common_options, database_command, one_line
from engine.database import MotionDatabase

_DESCRIPTION = one_line("""
Serve DB over HTTP: the JSON API under /api and the web page at /. Binds 127.0.0.1 by default;
adding and removing need the bearer token of --token-file or $BIPED_TOKEN; another host than
loopback needs a token, which reads then need too. Stops on Ctrl-C (SIGINT) or SIGTERM.
""")


def define_parsers(commands) -> None:
    serve = database_command(commands, "serve", help="serve the database as an HTTP JSON API and a web page",
                             description=_DESCRIPTION)
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    serve.add_argument("--port", type=int, default=8000, help="TCP port (default 8000; 0: a free one, printed)")
    serve.add_argument("--token-file", metavar="FILE", help="file whose first line is the bearer token"
                       " (default: $BIPED_TOKEN)")
    serve.add_argument("--read-token", action="store_true", help="reads need the token too (always off loopback)")
    serve.add_argument("--max-upload-mb", type=float, metavar="MB",
                       help="largest request body in MiB (default 64)")
    serve.add_argument("--amc-fps", type=float, metavar="FPS",
                       help="frame rate of uploaded AMC motions, which do not say (default 120, CMU's)")
    common_options(serve)


def run(db: MotionDatabase, args: argparse.Namespace) -> int:
    """Serve until Ctrl-C or SIGTERM."""
    from engine.limits import bounded
    from engine.serve.server import ServeOptions, serve
    from engine.serve.uploads import DEFAULT_MAX_UPLOAD_BYTES

    port = bounded("--port", args.port, low=0, high=65535, integer=True)
    upload = DEFAULT_MAX_UPLOAD_BYTES if args.max_upload_mb is None else \
        int(bounded("--max-upload-mb", args.max_upload_mb, low=0, high=4096, low_open=True) * 2**20)
    amc_fps = None if args.amc_fps is None else bounded("--amc-fps", args.amc_fps, low=0, high=1e6, low_open=True)
    return serve(db, ServeOptions(host=args.host, port=port, token_file=args.token_file, read_token=args.read_token,
                                  max_upload_bytes=max(upload, 1), amc_fps=amc_fps))
