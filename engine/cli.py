"""The ``biped`` command: create, fill, query and inspect a motion database.

Tables go to stdout, errors and progress to stderr. Exit codes: 0 success, 1 a run that
failed (e.g. the database is busy), 2 bad usage, configuration or input. ``--json`` prints
one JSON document instead of a table.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import Callable, Sequence

from engine import progress
from engine.settings import load_settings
from engine.database import MotionDatabase
from engine.database.query import QueryRequest
from engine.settings.query import k_from_text, per_motion_from_text, radius_from_text
from engine.errors import DuplicateMotionError, MotionError
from engine.settings.presets import PRESETS
from engine.threads import limited


class Parser(argparse.ArgumentParser):
    """argparse with our error line: ``PROG: error: ...`` and exit code 2, no usage block
    (issue 15). ``PROG`` is the command's first word (``biped``), for every sub-command."""

    def error(self, message: str):  # type: ignore[override]
        prog = (self.prog or "biped").split()[0]
        sys.stderr.write(f"{prog}: error: {message}\n")
        sys.exit(2)


def _positive_int(text: str) -> int:
    """A --workers: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def _query_option(parse: Callable[[str], object]) -> Callable[[str], object]:
    """An argparse type for a query option: ``parse`` (:mod:`engine.database.query`), its
    error in argparse's words (the flag named first)."""
    def convert(text: str) -> object:
        try:
            return parse(text)
        except MotionError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    convert.__name__ = parse.__name__
    return convert


_DB_HELP = "a database file, or a PostgreSQL database: postgresql://USER@HOST:PORT/DATABASE"


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML settings file (default: $BIPED_CONFIG)")
    parser.add_argument("--backend", metavar="NAME", help="codeword search back-end (default: fastscan)")
    parser.add_argument("--preset", choices=PRESETS,
                        help="settings bundle: paper or mocap (default: the database's own, else paper)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _features(parser: argparse.ArgumentParser) -> None:
    from engine.settings.feature import FEATURE_KINDS
    from engine.settings.keyframes import KEYFRAME_RULES

    parser.add_argument("--feature", choices=FEATURE_KINDS,
                        help="feature kind (default: the database's own, else from config: angles)")
    parser.add_argument("--keyframes", choices=KEYFRAME_RULES, help="keyframe rule for dense files (default fixed)")
    parser.add_argument("--step", type=float, metavar="SECONDS", help="seconds between keyframes of dense files")
    _rig_options(parser)


def _rig_options(parser: argparse.ArgumentParser) -> None:
    """--joint-map and --amc-fps: rigs and ASF/AMC files (docs/rigs.md)."""
    parser.add_argument("--joint-map", metavar="FILE",
                        help="TOML file mapping body points to joints, for a rig names and topology miss")
    parser.add_argument("--amc-fps", type=float, metavar="FPS",
                        help="frame rate of AMC motions, which do not say (default 120, CMU's)")


def _time_range(parser: argparse.ArgumentParser, what: str) -> None:
    """--from and --to: a stretch of a motion, in seconds on its own clock (issue 16)."""
    parser.add_argument("--from", dest="from_s", type=float, metavar="S", help=f"{what} from this time (seconds)")
    parser.add_argument("--to", dest="to_s", type=float, metavar="S", help=f"{what} up to this time (seconds)")


def _segment_options(parser: argparse.ArgumentParser) -> None:
    """The flags of a segment query (issue 16, docs/segments.md)."""
    parser.add_argument("--segments", action="store_true",
                        help="search inside the stored motions: hits are windows with a time range")
    _time_range(parser, "with --segments: query with the keyframes")
    parser.add_argument("--per-motion", type=_query_option(per_motion_from_text), metavar="N",
                        help="with --segments: hits one motion may give, none overlapping (default 1)")


def _parallel(parser: argparse.ArgumentParser) -> None:
    """--workers and --ray: where the files of `biped add` are read and quantized (issue 18)."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int, metavar="N",
                       help="local worker processes that read and quantize the files (default: every core;"
                            " 1: all in this process)")
    where.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                       help="read and quantize the files as Ray tasks: a local Ray started for the run, or the"
                            " cluster at ADDRESS (auto, HOST:PORT or ray://HOST:PORT)")


def build_parser() -> argparse.ArgumentParser:
    from engine.synthetic import KINDS

    parser = Parser(prog="biped", description="Retrieve biped motion clips by example.")
    parser.add_argument("--version", action="version", version=f"biped {_version()}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    init = commands.add_parser("init", help="create an empty motion database")
    init.add_argument("db", metavar="DB", help=_DB_HELP)
    _common(init)

    add = commands.add_parser("add", help="add motion files (BVH, Milkshape 3D ASCII) or generated clips",
                              description="Add motion files to a database, one transaction per file. A file"
                              " that fails is reported on stderr as 'FILE: reason' and the others go on; a"
                              " file whose bytes are already stored is skipped. Exit code 0 when no file"
                              " failed, 1 when some did.")
    add.add_argument("db", metavar="DB", help=_DB_HELP)
    add.add_argument("files", nargs="*", metavar="FILE",
                     help="motion files (the format is told by content), folders (their .bvh and .txt"
                          " files) or quoted glob patterns")
    add.add_argument("--synthetic", metavar="KIND", choices=KINDS,
                     help=f"instead of files, generate clips of this kind ({', '.join(KINDS)})")
    add.add_argument("--count", type=int, default=1, help="how many generated clips (default 1)")
    add.add_argument("--seed", type=int, default=0, help="seed of the first generated clip (default 0)")
    labels = add.add_mutually_exclusive_group()
    labels.add_argument("--label", help="label to store (default: the kind; none for files)")
    labels.add_argument("--label-pattern", metavar="REGEX",
                        help="label = first group of REGEX searched in each file's name (no match: that file fails)")
    _features(add)
    add.add_argument("--keep-files", action="store_true", default=None,
                     help="keep each file's bytes in the database, so it can be handed out later"
                          " (default from config: [store] keep_files)")
    _parallel(add)
    add.add_argument("--json", action="store_true", help="print the result as JSON")
    _common(add)

    query = commands.add_parser("query", help="find the motions nearest to a query motion")
    query.add_argument("db", metavar="DB", help=_DB_HELP)
    query.add_argument("file", nargs="*", metavar="FILE",
                       help="query with a motion file (BVH, Milkshape 3D ASCII, AMC); several files, a folder or a"
                            " quoted glob pattern: one query each, one table")
    source = query.add_mutually_exclusive_group()
    source.add_argument("--id", type=int, help="query with a stored motion")
    source.add_argument("--synthetic", metavar="KIND", choices=KINDS, help="query with a generated clip")
    query.add_argument("--seed", type=int, default=0, help="seed of the generated query clip")
    how = query.add_mutually_exclusive_group()
    how.add_argument("-k", type=_query_option(k_from_text), help="return the k nearest (default from config: 10)")
    how.add_argument("--radius", type=_query_option(radius_from_text), metavar="R",
                     help="return every motion within this distance, or 'auto' (calibrated to the database)")
    query.add_argument("--distance", help="hausdorff, modified_hausdorff, emd or centroid")
    query.add_argument("--include-self", action="store_true", help="with --id, keep the query motion in the hits")
    query.add_argument("--show", metavar="PATH",
                       help="also write a PNG of the query and its hits side by side, with their distances")
    _segment_options(query)
    _features(query)
    output = query.add_mutually_exclusive_group()
    output.add_argument("--json", action="store_true", help="print the hits as JSON")
    output.add_argument("--csv", action="store_true", help="print the hits as CSV (a header row, then one row a hit)")
    _common(query)

    render = commands.add_parser("render", help="draw a motion as a stick figure (PNG strip of keyframes, or GIF)",
                                 description="Draw a stored motion (DB ID), a motion file (FILE) or a generated"
                                 " clip (--synthetic KIND) as a stick figure, side view, on a ground line, at one"
                                 " scale: a PNG strip of its keyframes, or an animated GIF with --gif.")
    render.add_argument("source", nargs="?", metavar="DB|FILE", help="a database (then give ID) or a motion file")
    render.add_argument("id", nargs="?", type=int, metavar="ID", help="id of the stored motion to draw")
    render.add_argument("--synthetic", metavar="KIND", choices=KINDS, help="draw a generated clip instead")
    render.add_argument("--seed", type=int, default=0, help="seed of the generated clip (default 0)")
    render.add_argument("--out", required=True, metavar="PATH", help="picture to write (PNG; GIF with --gif)")
    render.add_argument("--gif", action="store_true", help="an animated GIF instead of a strip (implied by --out X.gif)")
    render.add_argument("--frames", type=int, default=12, help="keyframes in the strip, evenly chosen (default 12)")
    render.add_argument("--fps", type=float, default=15.0, help="GIF frames per second (default 15)")
    render.add_argument("--names", action="store_true", help="write the joint names (off by default)")
    from engine.settings.keyframes import KEYFRAME_RULES

    render.add_argument("--keyframes", choices=KEYFRAME_RULES, help="keyframe rule for a dense FILE (default fixed)")
    render.add_argument("--step", type=float, metavar="SECONDS", help="seconds between keyframes of a dense FILE")
    render.add_argument("--json", action="store_true", help="print what was written as JSON")
    _time_range(render, "draw")
    render.add_argument("--config", metavar="FILE", help="TOML settings file (default: $BIPED_CONFIG)")
    render.add_argument("--quiet", action="store_true", help="no progress bars")

    windows = commands.add_parser(
        "windows", help="cut the windows of segment search for every stored motion that has none",
        description="Turn on segment search (docs/segments.md): every stored motion that has no windows is"
        " cut into overlapping windows, each with its own codebook, in one transaction; later adds window"
        " their motions too. The window spec comes from --window/--hop, else [segments] in the config, else"
        " the defaults (2 s windows every 0.5 s); a database that has windows keeps its spec.")
    windows.add_argument("db", metavar="DB", help=_DB_HELP)
    windows.add_argument("--window", type=float, metavar="SECONDS", help="window length (default 2.0)")
    windows.add_argument("--hop", type=float, metavar="SECONDS", help="seconds between window starts (default 0.5)")
    windows.add_argument("--json", action="store_true", help="print the result as JSON")
    _common(windows)

    listing = commands.add_parser("list", help="list the stored motions")
    listing.add_argument("db", metavar="DB", help=_DB_HELP)
    listing.add_argument("--label", help="only the motions with this label")
    shown = listing.add_mutually_exclusive_group()
    shown.add_argument("--json", action="store_true")
    shown.add_argument("--csv", action="store_true", help="CSV: a header row, then one row a motion")
    _common(listing)

    info = commands.add_parser("info", help="counts, layout and settings of a database")
    info.add_argument("db", metavar="DB", help=_DB_HELP)
    info.add_argument("--json", action="store_true")
    _common(info)

    remove = commands.add_parser("remove", help="delete a motion")
    remove.add_argument("db", metavar="DB", help=_DB_HELP)
    remove.add_argument("id", type=int, metavar="ID")
    _common(remove)

    rig = commands.add_parser("rig", help="show how a motion file's joints map onto the canonical body")
    rig.add_argument("file", metavar="FILE", help="a motion file (BVH, Milkshape 3D ASCII or AMC)")
    rig.add_argument("--joint-map", metavar="FILE", help="TOML file mapping body points to joints")
    rig.add_argument("--json", action="store_true", help="print the mapping as JSON")
    rig.add_argument("--quiet", action="store_true", help="no progress bars")

    _serve_parser(commands)

    check = commands.add_parser(
        "check", help="check a database and its index files; --repair fixes what it can",
        description="Run the store's integrity check (SQLite's, or PostgreSQL's schema and constraints) and"
        " the database's own consistency checks (whole"
        " motions, no orphan rows, array shapes and dtypes, codebook parameters, index files current and"
        " equal to the database by content) and report problems and notes. --repair quantizes broken"
        " codebooks again, removes motions that cannot be made whole and orphan rows, rebuilds index"
        " files, and checks again. Exit code 0 when no problem is left, 1 when some is (notes, such as a"
        " stale index that the next open rebuilds, do not count), 2 when DB is not a motion database.")
    check.add_argument("db", metavar="DB", help=_DB_HELP)
    check.add_argument("--repair", action="store_true", help="fix what can be fixed, saying what was done")
    check.add_argument("--dry-run", action="store_true",
                       help="with --repair: print what the repair would do, and change nothing")
    check.add_argument("--json", action="store_true", help="print the report as JSON")
    _common(check)
    return parser


def _serve_parser(commands) -> None:
    """``biped serve`` (issue 17): the HTTP API and web page (docs/server.md)."""
    serve = commands.add_parser("serve", help="serve the database as an HTTP JSON API and a web page",
                                description="Serve DB over HTTP: the JSON API under /api and the web page at /."
                                " Binds 127.0.0.1 by default; adding and removing need the bearer token of"
                                " --token-file or $BIPED_TOKEN; another host than loopback needs a token, which"
                                " reads then need too. Stops on Ctrl-C (SIGINT) or SIGTERM.")
    serve.add_argument("db", metavar="DB", help=_DB_HELP)
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    serve.add_argument("--port", type=int, default=8000, help="TCP port (default 8000; 0: a free one, printed)")
    serve.add_argument("--token-file", metavar="FILE", help="file whose first line is the bearer token"
                       " (default: $BIPED_TOKEN)")
    serve.add_argument("--read-token", action="store_true", help="reads need the token too (always off loopback)")
    serve.add_argument("--max-upload-mb", type=float, metavar="MB",
                       help="largest request body in MiB (default 64)")
    serve.add_argument("--amc-fps", type=float, metavar="FPS",
                       help="frame rate of uploaded AMC motions, which do not say (default 120, CMU's)")
    _common(serve)


def _serve(db: MotionDatabase, args: argparse.Namespace) -> int:
    from engine.limits import bounded
    from engine.serve.server import ServeOptions, serve
    from engine.serve.uploads import DEFAULT_MAX_UPLOAD_BYTES

    port = bounded("--port", args.port, low=0, high=65535, integer=True)
    upload = DEFAULT_MAX_UPLOAD_BYTES if args.max_upload_mb is None else \
        int(bounded("--max-upload-mb", args.max_upload_mb, low=0, high=4096, low_open=True) * 2**20)
    amc_fps = None if args.amc_fps is None else bounded("--amc-fps", args.amc_fps, low=0, high=1e6, low_open=True)
    return serve(db, ServeOptions(host=args.host, port=port, token_file=args.token_file, read_token=args.read_token,
                                  max_upload_bytes=max(upload, 1), amc_fps=amc_fps))


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("biped-retrieval")
    except PackageNotFoundError:
        return "unknown"


def show_warnings(prog: str) -> None:
    """Print library warnings (e.g. an index rebuilt) as one line each on stderr."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"{prog}: note: %(message)s"))
    for name in ("engine", "indexes", "bench"):
        logger = logging.getLogger(name)
        if not logger.handlers:
            logger.addHandler(handler)
            logger.setLevel(logging.WARNING)


def run_guarded(prog: str, quiet: bool, action: Callable[[], int]) -> int:
    """Run a command body the way every command line of ours does: library warnings as notes,
    progress unless quiet, and a :class:`MotionError` as one line on stderr with its exit code."""
    progress.set_quiet(quiet)
    show_warnings(prog)
    try:
        return action()
    except MotionError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `biped list DB | head`: the reader left; stop quietly, as SIGPIPE would
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_guarded("biped", args.quiet, limited(lambda: _run(args)))


_FILE_FLAGS = (("keyframes", "--keyframes"), ("step", "--step"), ("amc_fps", "--amc-fps"), ("joint_map", "--joint-map"))


def _file_flags_only(args: argparse.Namespace, files: bool, what: str) -> None:
    """Flags that change how a motion file is read mean nothing without one: refused (issue 15)."""
    given = [flag for dest, flag in _FILE_FLAGS if getattr(args, dest, None) is not None]
    if given and not files:
        raise _usage(f"{', '.join(given)} {'is' if len(given) == 1 else 'are'} for motion files; {what}")


def _check_sources(args: argparse.Namespace) -> None:
    if args.command == "query":
        given = [bool(args.file), args.id is not None, args.synthetic is not None]
        if not any(given):
            raise _usage("one of the arguments --id --synthetic is required (or give a motion FILE)")
        if sum(given) > 1:
            raise _usage("give one query: a motion FILE, --id or --synthetic")
    if args.command == "add" and bool(args.files) == bool(args.synthetic):
        raise _usage("give motion FILEs or --synthetic KIND" + (", not both" if args.files else ""))
    if args.command == "add":
        _file_flags_only(args, bool(args.files), "generated clips come with their keyframes")
        if args.keep_files and not args.files:
            raise _usage("--keep-files is for motion files; generated clips have no file to keep")
        given = [flag for flag, value in (("--workers", args.workers), ("--ray", args.ray)) if value is not None]
        if given and not args.files:  # issue 18: a flag takes effect or is refused
            raise _usage(f"{given[0]} is for motion files; generated clips are made in this process")
        if args.ray is not None:
            from engine.ingest.pools import check_ray_address

            check_ray_address(args.ray)
    if args.command == "query":
        _file_flags_only(args, bool(args.file), "--id and --synthetic query with motions already keyframed")


def _run(args: argparse.Namespace) -> int:
    if args.command == "render":
        return _render(args)
    if args.command == "rig":  # a file only: no database, no settings
        return _rig(args)
    _check_sources(args)
    stored_preset = _stored_preset(args)
    settings = load_settings(args.config, backend=args.backend, preset=args.preset, database_preset=stored_preset)
    if args.command == "init":
        with MotionDatabase.open(args.db, load_settings(settings=settings, **_feature_overrides(args)), create=True) as db:
            print(f"created {db.store.path}")  # a server URL without its password
        return 0
    if args.command == "check":  # works on the file itself: no session, no index built first
        return _check(args, load_settings(settings=settings, **_feature_overrides(args)))
    with MotionDatabase.open(args.db, settings) as db:
        # the database's recipe under the flags: a flag or config key that asks for another is refused
        db.settings = load_settings(settings=settings, database_preset=stored_preset,
                                    recorded=_database_recipe(db), **_feature_overrides(args))
        db.check_recipe()
        return _COMMANDS[args.command](db, args)


def _rig(args: argparse.Namespace) -> int:
    """``biped rig FILE``: how the file's joints map onto the canonical body, point by point."""
    from engine.body.canonical import POINTS, describe_rig, load_joint_map
    from engine.ingest import read_motion_file

    skeleton = read_motion_file(args.file).clip.skeleton
    found = {"file": str(args.file), **describe_rig(skeleton, load_joint_map(args.joint_map))}
    if args.json:
        print(json.dumps(found))
        return 0
    print(f"{args.file}: {found['joints']} joints, body size {found['body_size']:.4g} (file units: leg length)")
    width = max(len(p) for p in POINTS)
    for point in POINTS:
        entry = found["points"][point]
        print(f"  {point:{width}}  {entry['joint']}  ({entry['how']})")
    if found["passed_through"]:
        print(f"  passed through: {', '.join(found['passed_through'])}")
    return 0


def _stored_preset(args: argparse.Namespace) -> str | None:
    """The preset an existing database (a file or a server URL) was created with (None for init
    or a missing file: opening it later says what is wrong)."""
    from pathlib import Path

    from engine.database import stored_preset

    from engine.store import is_server_location

    if args.command == "init" or args.db == ":memory:" or not (is_server_location(args.db) or Path(args.db).is_file()):
        return None
    return stored_preset(args.db)


def _shown_radius(db: MotionDatabase, asked: float | str, used: float) -> str:
    """The radius of a query as the user should read it: 'auto' says what it stands for."""
    if asked == "auto":
        return f"{used:.4g} (auto: the closest {db.settings.radius_quantile:.0%} of pairs)"
    return f"{used:g}"


def _asked_radius(db: MotionDatabase, args: argparse.Namespace) -> float | str | None:
    """The radius of a query: --radius, else the config's (``search.radius`` given in a file)."""
    return args.radius if args.radius is not None else db.settings.radius


def _asked(args: argparse.Namespace) -> QueryRequest:
    """The query the flags ask for, checked by :class:`~engine.database.query.QueryRequest`
    (``--from``/``--to``/``--per-motion`` go only with ``--segments``)."""
    return QueryRequest(k=args.k, radius=args.radius, segments=args.segments, start_s=args.from_s, end_s=args.to_s,
                        per_motion=args.per_motion, include_self=args.include_self)


def _feature_overrides(args: argparse.Namespace) -> dict:
    """The recipe and store flags of a command, as :func:`engine.settings.load_settings` takes them."""
    return {"feature": getattr(args, "feature", None), "distance": getattr(args, "distance", None),
            "joint_map": getattr(args, "joint_map", None), "keep_files": getattr(args, "keep_files", None) or None,
            "keyframe_rule": getattr(args, "keyframes", None), "keyframe_step_s": getattr(args, "step", None)}


def _database_recipe(db: MotionDatabase) -> dict | None:
    """The recipe the database records; a database stored before recipes were recorded gives
    the feature its layout holds."""
    recorded = db.recipe()
    if recorded is None and db.layout is not None:
        return {"feature": db.layout.feature}
    return recorded


def _add(db: MotionDatabase, args: argparse.Namespace) -> int:
    if args.files:
        return _add_files(db, args)
    from engine.synthetic import generate

    if args.label_pattern is not None:
        raise _usage("--label-pattern is for files; generated clips take --label")
    if args.count < 1:
        raise _usage(f"--count must be at least 1, got {args.count}")
    motions = [generate(args.synthetic, args.seed + i) for i in range(args.count)]
    if args.label is not None:
        motions = [_relabel(m, args.label) for m in motions]
    for attempt in range(len(motions) + 1):  # a round that meets a duplicate leaves it out after: bounded
        fresh = [m for m in motions if db.find(m) is None]
        try:
            with progress.progress(len(fresh), "quantizing") as bar:
                ids = db.add_many(fresh, progress=bar.update)
            break
        except DuplicateMotionError:  # another writer stored one of them since the look-up: look again
            if attempt == len(motions):
                raise
    result = {"added": len(ids), "skipped_duplicates": len(motions) - len(fresh), "ids": ids}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"added {len(ids)} motion(s), skipped {result['skipped_duplicates']} duplicate(s)"
              + (f": ids {ids[0]}..{ids[-1]}" if ids else ""))
    return 0


def _add_files(db: MotionDatabase, args: argparse.Namespace) -> int:
    from engine.database.writes import ingest_files
    from engine.ingest import compile_pattern, expand_paths_found

    pattern = compile_pattern(args.label_pattern) if args.label_pattern is not None else None
    found = expand_paths_found(args.files)
    paths = [p for p, _ in found]
    if not paths:
        raise _usage("no motion files found in " + " ".join(args.files))

    def failed(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    from contextlib import nullcontext

    from engine.database.writes import IngestInterrupted
    from engine.ingest.pools import RayPool, default_workers

    pool = RayPool(args.ray) if args.ray is not None else nullcontext()  # issue 18: Ray only when asked for
    try:
        with pool, progress.progress(len(paths), "adding") as bar:
            report = ingest_files(db, paths, label=args.label, label_pattern=pattern, progress=bar.update,
                                  on_failure=failed, amc_fps=args.amc_fps, found_in_folder=[p for p, f in found if f],
                                  workers=args.workers or default_workers(), pool=pool if args.ray is not None else None)
    except IngestInterrupted as stop:  # Ctrl-C: what was committed stays, the rest is not started
        ids = stop.report.ids
        print(f"biped: interrupted: kept the {len(ids)} motion(s) added" + (f" (ids {ids[0]}..{ids[-1]})" if ids else "")
              + f"; {stop.not_added} file(s) not added", file=sys.stderr)
        return 130
    for line in report.notes():  # issue 15: each duplicate named, non-motion files of a folder counted
        print(f"biped: note: {line}", file=sys.stderr)
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        ids = report.ids
        print(report.summary() + (f" (ids {ids[0]}..{ids[-1]})" if ids else ""))
    return 1 if report.failed else 0


def _query_files(args: argparse.Namespace) -> list | None:
    """The files of a batch query (several files, a folder or a glob pattern), else None."""
    from glob import has_magic
    from pathlib import Path

    from engine.ingest import expand_paths

    if not args.file or (len(args.file) == 1 and not Path(args.file[0]).is_dir()
                         and (Path(args.file[0]).exists() or not has_magic(args.file[0]))):
        return None
    paths = expand_paths(args.file)
    if not paths:
        raise _usage("no motion files found in " + " ".join(args.file))
    return paths


def _batch_query(db: MotionDatabase, args: argparse.Namespace, paths: list) -> int:
    """``biped query DB FOLDER_OR_GLOB``: one query a file, one table with the query file as a column."""
    from engine.store import shown_text

    if args.show:
        raise _usage("--show draws one query: give one motion FILE")
    results = []
    with progress.progress(len(paths), "querying") as bar:
        for path in paths:
            results.append((shown_text(str(path)), db.query_file(path, k=args.k, radius=args.radius,
                                                                 amc_fps=args.amc_fps)))
            bar.update(1)
    if args.json:
        print(json.dumps({"queries": [{"file": f, **r.to_dict()} for f, r in results], "backend": db.settings.backend}))
        return 0
    rows = [[f, str(i + 1), str(h.id), h.name, h.label, f"{h.distance:.3f}"]
            for f, r in results for i, h in enumerate(r.hits)]
    header = ["query", "rank", "id", "name", "label", "distance"]
    if args.csv:
        _csv(header, [[f, i + 1, h.id, h.name, h.label, repr(h.distance)] for f, r in results
                      for i, h in enumerate(r.hits)])
        return 0
    _table(header, rows)
    total = sum(r.elapsed_ms for _, r in results)
    print(f"{sum(len(r.hits) for _, r in results)} hit(s) for {len(results)} query file(s) in {total:.2f} ms"
          f" ({db.settings.backend}, {_ranked_by(db)})")
    return 0


def _query(db: MotionDatabase, args: argparse.Namespace) -> int:
    asked = _asked(args)
    if asked.segments:
        return _segment_query(db, args, asked)
    batch = _query_files(args)
    if batch is not None:
        return _batch_query(db, args, batch)
    if args.show:
        from engine.render import require_matplotlib

        require_matplotlib()  # before the work, not after it
    motion = None
    if args.id is not None:
        result = db.answer(asked, motion_id=args.id)
    else:
        motion = _query_motion(db, args)
        result = db.answer(asked, motion=motion)
    picture = _query_sheet(db, args, motion, result) if args.show else None
    if args.json:
        print(json.dumps(result.to_dict()))
    elif args.csv:
        _csv(["rank", "id", "name", "label", "distance"] + (["stage"] if any(h.stage for h in result.hits) else []),
             [[i + 1, h.id, h.name, h.label, repr(h.distance)] + ([h.stage] if h.stage else [])
              for i, h in enumerate(result.hits)])
    else:
        rows = [[str(i + 1), str(h.id), h.name, h.label, f"{h.distance:.3f}"] for i, h in enumerate(result.hits)]
        if any(h.stage for h in result.hits):  # issue 13: which stage of the cascade ranked each hit
            rows = [row + [h.stage] for row, h in zip(rows, result.hits)]
            _table(["rank", "id", "name", "label", "distance", "stage"], rows)
        else:
            _table(["rank", "id", "name", "label", "distance"], rows)
        within = f" within {_shown_radius(db, _asked_radius(db, args), result.radius)}" if result.radius is not None else ""
        print(f"{len(result.hits)} hit(s){within} in {result.elapsed_ms:.2f} ms ({result.backend}, {_ranked_by(db)})")
    if picture is not None:
        print(f"wrote {picture.path} ({picture.width_px}x{picture.height_px} px)",
              file=sys.stderr if args.json else sys.stdout)
    return 0


def _query_motion(db: MotionDatabase, args: argparse.Namespace):
    """The query motion of a FILE (cut by the database's recipe) or of --synthetic."""
    if args.file:
        return db.load_file(args.file[0], amc_fps=args.amc_fps)[0]
    from engine.synthetic import generate

    return generate(args.synthetic, args.seed)


def _segment_query(db: MotionDatabase, args: argparse.Namespace, asked: QueryRequest) -> int:
    """``biped query DB FILE --segments``: windows of stored motions, each hit with its time range."""
    if _query_files(args) is not None:
        raise _usage("--segments queries with one motion: give one FILE, --id or --synthetic")
    if args.show:
        from engine.render import require_matplotlib

        require_matplotlib()
    motion = None
    if args.id is not None:
        result = db.answer(asked, motion_id=args.id)
    else:
        motion = _query_motion(db, args)
        result = db.answer(asked, motion=motion)
    picture = _query_sheet(db, args, motion, result) if args.show else None
    if args.json:
        print(json.dumps(result.to_dict()))
    elif args.csv:
        _csv(["rank", "id", "name", "label", "start_s", "end_s", "distance"],
             [[i + 1, h.id, h.name, h.label, repr(h.start_s), repr(h.end_s), repr(h.distance)]
              for i, h in enumerate(result.hits)])
    else:
        _table(["rank", "id", "name", "label", "from s", "to s", "distance"],
               [[str(i + 1), str(h.id), h.name, h.label, f"{h.start_s:.2f}", f"{h.end_s:.2f}", f"{h.distance:.3f}"]
                for i, h in enumerate(result.hits)])
        within = f" within {result.radius:g}" if result.radius is not None else ""
        print(f"{len(result.hits)} segment hit(s){within} for {result.query_start_s:.2f}-{result.query_end_s:.2f} s"
              f" of the query in {result.elapsed_ms:.2f} ms ({result.backend}, {_ranked_by(db)})")
    if picture is not None:
        print(f"wrote {picture.path} ({picture.width_px}x{picture.height_px} px)",
              file=sys.stderr if args.json else sys.stdout)
    return 0


def _windows(db: MotionDatabase, args: argparse.Namespace) -> int:
    """``biped windows DB``: cut the windows of every stored motion that has none."""
    from dataclasses import replace

    overrides = {key: value for key, value in (("window_s", args.window), ("hop_s", args.hop)) if value is not None}
    db.settings = replace(db.settings, segments=replace(db.settings.segments, windows=True, **overrides))
    made = db.make_windows()
    spec = db.segments.recorded()
    result = {"windows_made": made, "windows": db.store.window_count(), "window_s": spec.window_s if spec else None,
              "hop_s": spec.hop_s if spec else None}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"made {made} window(s); {result['windows']} in all, {spec.window_s:g} s every {spec.hop_s:g} s"
              if spec else "no motions to window")
    return 0


def _query_sheet(db: MotionDatabase, args: argparse.Namespace, motion, result):
    """The --show picture: the query and its first hits (at most 10), each with its distance."""
    from engine.render import SheetRow, StickMotion, save_query_sheet

    spec = db.feature() if db.feature().kind == "canonical" else None  # the query drawn like its hits
    query = StickMotion.from_stored(db.get(args.id)) if motion is None else StickMotion.from_motion(motion, spec)
    shown = result.hits[:10]
    if getattr(args, "segments", False):  # issue 16: each hit drawn over its segment, with its time range
        query = query.between(result.query_start_s, result.query_end_s)
        rows = [SheetRow(rank, hit.id, hit.distance, StickMotion.from_stored(db.get(hit.id)).between(hit.start_s, hit.end_s),
                         (hit.start_s, hit.end_s)) for rank, hit in enumerate(shown, start=1)]
    else:
        rows = [SheetRow(rank, hit.id, hit.distance, StickMotion.from_stored(db.get(hit.id)))
                for rank, hit in enumerate(shown, start=1)]
    how = f"within {_shown_radius(db, _asked_radius(db, args), result.radius)}" if result.radius is not None else f"top {len(result.hits)}"
    if getattr(args, "segments", False):
        how = (f"segments {result.query_start_s:.2f}-{result.query_end_s:.2f} s, "
               + (f"within {result.radius:g}" if result.radius is not None else f"top {len(result.hits)}"))
    from engine.store import shown_text

    caption = f"query {shown_text(query.name or 'motion')}: {how} by {db.distance.name} distance ({result.backend})"
    segment = (result.query_start_s, result.query_end_s) if getattr(args, "segments", False) else None
    return save_query_sheet(query, rows, args.show, caption=caption, total_hits=len(result.hits),
                            query_id=args.id, query_segment=segment)


def _render(args: argparse.Namespace) -> int:
    """``biped render``: a stored motion, a file or a generated clip as a stick figure."""
    from pathlib import Path

    from engine.render import StickMotion, require_matplotlib, save_gif, save_strip

    if args.synthetic is not None and args.source is not None:
        raise _usage("give one motion: DB ID, a motion FILE or --synthetic KIND")
    if args.synthetic is None and args.source is None:
        raise _usage("give the motion to draw: DB ID, a motion FILE or --synthetic KIND")
    _file_flags_only(args, args.synthetic is None and args.id is None, "a stored or generated motion is drawn at its"
                     " own keyframes")
    require_matplotlib()
    settings = load_settings(args.config, **_feature_overrides(args))  # a bad config is refused whatever is drawn
    if args.synthetic is not None:
        from engine.synthetic import generate

        stick = StickMotion.from_motion(generate(args.synthetic, args.seed))
    elif args.id is not None:
        from engine.database import read_stored

        stick = StickMotion.from_stored(read_stored(args.source, args.id))  # the stored vectors: no index is built
    else:
        from engine.ingest import load_motion

        from engine.store import is_server_location, shown_location

        if is_server_location(args.source):
            raise _usage(f"{shown_location(args.source)} is a database: give the ID of the motion to draw")
        source = Path(args.source)
        if source.is_file() and source.open("rb").read(16) == b"SQLite format 3\x00":
            raise _usage(f"{source} is a database: give the ID of the motion to draw (biped list {source})")
        stick = StickMotion.from_motion(load_motion(source, keyframes=settings.keyframes)[0])
    stick = stick.between(args.from_s, args.to_s)  # issue 16: a stretch of the motion
    if args.gif or Path(args.out).suffix.lower() == ".gif":
        picture = save_gif(stick, args.out, fps=args.fps, names=args.names)
    else:
        picture = save_strip(stick, args.out, frames=args.frames, names=args.names)
    if args.json:
        print(json.dumps(picture.to_dict()))
    else:
        from engine.store import shown_text

        print(f"wrote {shown_text(str(picture.path))} ({picture.format}, {picture.width_px}x{picture.height_px} px,"
              f" {picture.frames} {'frames' if picture.format == 'gif' else 'keyframes'}"
              f" of {shown_text(stick.name or 'motion')})")
    return 0


def _list(db: MotionDatabase, args: argparse.Namespace) -> int:
    from engine.store import shown_text

    rows = db.list()
    if args.label is not None:
        rows = [r for r in rows if r.label == args.label]
    if args.csv:
        _csv(["id", "name", "label", "keyframes", "codewords", "file", "added_at"],
             [[r.id, r.name, r.label, r.n_keyframes, r.n_codewords, shown_text(r.file), r.added_at] for r in rows])
        return 0
    if args.json:  # a file name that is not UTF-8 is shown with \xNN escapes, as in the table
        print(json.dumps([{**r.__dict__, "file": shown_text(r.file)} for r in rows]))
        return 0
    _table(["id", "name", "label", "keyframes", "codewords", "file"],
           [[str(r.id), r.name, r.label, str(r.n_keyframes), str(r.n_codewords), shown_text(r.file)] for r in rows])
    return 0


def _info(db: MotionDatabase, args: argparse.Namespace) -> int:
    info = db.info()
    if args.json:
        print(json.dumps(info))
        return 0
    for key, value in info.items():
        print(f"{key:12} {json.dumps(value) if isinstance(value, (dict, list)) else value}")
    return 0


def _remove(db: MotionDatabase, args: argparse.Namespace) -> int:
    db.remove(args.id)
    print(f"removed motion {args.id}")
    return 0


def _check(args: argparse.Namespace, settings) -> int:
    from engine.database import check_database

    if args.dry_run and not args.repair:
        raise _usage("--dry-run goes with --repair: biped check DB --repair --dry-run")
    report = check_database(args.db, repair=args.repair, settings=settings,
                            backends=(args.backend,) if args.backend else (), dry_run=args.dry_run)
    if args.json:
        print(json.dumps(report.to_dict()))
        return 0 if report.healthy else 1
    integrity = "ok" if report.integrity == ["ok"] else "FAILED"
    print(f"{report.path}: {report.motions} motion(s), {report.codewords} codeword(s), generation {report.generation};"
          f" {report.system} integrity check {integrity}")
    for finding in report.findings:
        print(f"{finding.severity}: {finding.message}")
    for action in report.actions:
        print(f"{'repair (dry run)' if report.dry_run else 'repair'}: {action}")
    if report.dry_run:
        print("dry run: nothing was changed")
    elif args.repair:
        for finding in report.problems:
            print(f"still a problem: {finding.message}")
    problems = len(report.problems)
    if not problems:
        print("healthy" + (" after repair" if args.repair and report.actions else ""))
    else:
        print(f"{problems} problem(s)" + ("" if args.repair else f"; to fix what can be fixed: biped check {report.path} --repair"))
    return 0 if report.healthy else 1


_COMMANDS = {"add": _add, "query": _query, "list": _list, "info": _info, "remove": _remove, "windows": _windows, "serve": _serve}


def _ranked_by(db: MotionDatabase) -> str:
    """What ranked the hits, in words: the configured distance, and the re-rank when on."""
    cascade = db.settings.cascade
    if cascade.candidates > 0:
        return f"{db.settings.distance}, first {cascade.candidates} re-ranked by {' + '.join(cascade.fusion)}"
    return db.settings.distance


def _relabel(motion, label: str):
    from dataclasses import replace

    return replace(motion, label=label)


def _usage(message: str) -> MotionError:
    return MotionError(message)


def _csv(header: list[str], rows: list[list]) -> None:
    import csv

    writer = csv.writer(sys.stdout, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)


def _table(header: list[str], rows: list[list[str]]) -> None:
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)).rstrip())
    for row in rows:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())


if __name__ == "__main__":
    sys.exit(main())
