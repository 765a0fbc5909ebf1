"""``biped add DB``: motion files (read and quantized by local processes or Ray, one
transaction a file, each failure one line) or generated clips, each stored once.
"""

from __future__ import annotations

import argparse
import sys

from engine import progress
from engine.cli.output import print_json
from engine.cli.parser import common_options, database_command, one_line, feature_options, refuse_file_flags
from engine.database import MotionDatabase
from engine.errors import DuplicateMotionError, MotionError

_DESCRIPTION = one_line("""
Add motion files to a database, one transaction per file. A file that fails is reported on stderr as
'FILE: reason' and the others go on; a file whose bytes are already stored is skipped. Exit code 0
when no file failed, 1 when some did.
""")


def define_parsers(commands) -> None:
    from engine.synthetic import KINDS

    add = database_command(commands, "add", help="add motion files (BVH, Milkshape 3D ASCII) or generated clips",
                           description=_DESCRIPTION)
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
    feature_options(add)
    add.add_argument("--keep-files", action="store_true", default=None,
                     help="keep each file's bytes in the database, so it can be handed out later"
                          " (default from config: [store] keep_files)")
    _parallel_options(add)
    add.add_argument("--json", action="store_true", help="print the result as JSON")
    common_options(add)


def _parallel_options(parser: argparse.ArgumentParser) -> None:
    """--workers and --ray: where the files of `biped add` are read and quantized."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int, metavar="N",
                       help="local worker processes that read and quantize the files (default: every core;"
                            " 1: all in this process)")
    where.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                       help="read and quantize the files as Ray tasks: a local Ray started for the run, or the"
                            " cluster at ADDRESS (auto, HOST:PORT or ray://HOST:PORT)")


def _positive_int(text: str) -> int:
    """A --workers: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def check_flags(args: argparse.Namespace) -> None:
    """Files or --synthetic, and the flags that go with them: refused before any work."""
    if bool(args.files) == bool(args.synthetic):
        raise MotionError("give motion FILEs or --synthetic KIND" + (", not both" if args.files else ""))
    refuse_file_flags(args, bool(args.files), "generated clips come with their keyframes")
    if args.keep_files and not args.files:
        raise MotionError("--keep-files is for motion files; generated clips have no file to keep")
    given = [flag for flag, value in (("--workers", args.workers), ("--ray", args.ray)) if value is not None]
    if given and not args.files:  # a flag takes effect or is refused
        raise MotionError(f"{given[0]} is for motion files; generated clips are made in this process")
    if args.ray is not None:
        from engine.ingest.pools import check_ray_address

        check_ray_address(args.ray)


def run(db: MotionDatabase, args: argparse.Namespace) -> int:
    if args.files:
        return _add_files(db, args)
    return _add_generated(db, args)


def _add_generated(db: MotionDatabase, args: argparse.Namespace) -> int:
    """``biped add DB --synthetic KIND``: generated clips, the ones already stored skipped."""
    from dataclasses import replace

    from engine.synthetic import generate

    if args.label_pattern is not None:
        raise MotionError("--label-pattern is for files; generated clips take --label")
    if args.count < 1:
        raise MotionError(f"--count must be at least 1, got {args.count}")
    motions = [generate(args.synthetic, args.seed + i) for i in range(args.count)]
    if args.label is not None:
        motions = [replace(m, label=args.label) for m in motions]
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
        print_json(result)
    else:
        print(f"added {len(ids)} motion(s), skipped {result['skipped_duplicates']} duplicate(s)"
              + (f": ids {ids[0]}..{ids[-1]}" if ids else ""))
    return 0


def _add_files(db: MotionDatabase, args: argparse.Namespace) -> int:
    """``biped add DB FILE...``: each file in its own transaction; exit code 1 when one failed."""
    from contextlib import nullcontext

    from engine.database.writes import IngestInterrupted, ingest_files
    from engine.ingest import compile_pattern, expand_paths_found
    from engine.ingest.pools import RayPool, default_workers

    pattern = compile_pattern(args.label_pattern) if args.label_pattern is not None else None
    found = expand_paths_found(args.files)
    paths = [p for p, _ in found]
    if not paths:
        raise MotionError("no motion files found in " + " ".join(args.files))

    def failed(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    pool = RayPool(args.ray) if args.ray is not None else nullcontext()  # Ray is imported only when asked for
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
    for line in report.notes():  # each duplicate named, the non-motion files of a folder counted
        print(f"biped: note: {line}", file=sys.stderr)
    if args.json:
        print_json(report.to_dict())
    else:
        ids = report.ids
        print(report.summary() + (f" (ids {ids[0]}..{ids[-1]})" if ids else ""))
    return 1 if report.failed else 0
