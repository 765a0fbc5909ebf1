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
from engine.config import load_settings
from engine.database import MotionDatabase
from engine.errors import MotionError


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML settings file (default: $BIPED_CONFIG)")
    parser.add_argument("--backend", metavar="NAME", help="codeword search back-end (default: fastscan)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _features(parser: argparse.ArgumentParser) -> None:
    from engine.features import FEATURE_KINDS
    from engine.keyframes import KEYFRAME_RULES

    parser.add_argument("--feature", choices=FEATURE_KINDS,
                        help="feature kind (default: the database's own, else from config: angles)")
    parser.add_argument("--keyframes", choices=KEYFRAME_RULES, help="keyframe rule for dense files (default fixed)")
    parser.add_argument("--step", type=float, metavar="SECONDS", help="seconds between keyframes of dense files")


def build_parser() -> argparse.ArgumentParser:
    from engine.synthetic import KINDS

    parser = argparse.ArgumentParser(prog="biped", description="Retrieve biped motion clips by example.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    init = commands.add_parser("init", help="create an empty motion database")
    init.add_argument("db", metavar="DB")
    _common(init)

    add = commands.add_parser("add", help="add motion files (BVH, Milkshape 3D ASCII) or generated clips",
                              description="Add motion files to a database, one transaction per file. A file"
                              " that fails is reported on stderr as 'FILE: reason' and the others go on; a"
                              " file whose bytes are already stored is skipped. Exit code 0 when no file"
                              " failed, 1 when some did.")
    add.add_argument("db", metavar="DB")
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
    add.add_argument("--json", action="store_true", help="print the result as JSON")
    _common(add)

    query = commands.add_parser("query", help="find the motions nearest to a query motion")
    query.add_argument("db", metavar="DB")
    query.add_argument("file", nargs="?", metavar="FILE", help="query with a motion file (BVH or Milkshape 3D ASCII)")
    source = query.add_mutually_exclusive_group()
    source.add_argument("--id", type=int, help="query with a stored motion")
    source.add_argument("--synthetic", metavar="KIND", choices=KINDS, help="query with a generated clip")
    query.add_argument("--seed", type=int, default=0, help="seed of the generated query clip")
    how = query.add_mutually_exclusive_group()
    how.add_argument("-k", type=int, help="return the k nearest (default from config: 10)")
    how.add_argument("--radius", type=float, help="return every motion within this distance")
    query.add_argument("--distance", help="hausdorff or modified_hausdorff")
    query.add_argument("--include-self", action="store_true", help="with --id, keep the query motion in the hits")
    _features(query)
    query.add_argument("--json", action="store_true", help="print the result as JSON")
    _common(query)

    listing = commands.add_parser("list", help="list the stored motions")
    listing.add_argument("db", metavar="DB")
    listing.add_argument("--json", action="store_true")
    _common(listing)

    info = commands.add_parser("info", help="counts, layout and settings of a database")
    info.add_argument("db", metavar="DB")
    info.add_argument("--json", action="store_true")
    _common(info)

    remove = commands.add_parser("remove", help="delete a motion")
    remove.add_argument("db", metavar="DB")
    remove.add_argument("id", type=int, metavar="ID")
    _common(remove)
    return parser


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


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_guarded("biped", args.quiet, lambda: _run(args))


def _check_sources(args: argparse.Namespace) -> None:
    if args.command == "query":
        given = [args.file is not None, args.id is not None, args.synthetic is not None]
        if not any(given):
            raise _usage("one of the arguments --id --synthetic is required (or give a motion FILE)")
        if sum(given) > 1:
            raise _usage("give one query: a motion FILE, --id or --synthetic")
    if args.command == "add" and bool(args.files) == bool(args.synthetic):
        raise _usage("give motion FILEs or --synthetic KIND" + (", not both" if args.files else ""))


def _run(args: argparse.Namespace) -> int:
    _check_sources(args)
    settings = load_settings(args.config, backend=args.backend, distance=getattr(args, "distance", None))
    settings = _feature_overrides(settings, args)
    if args.command == "init":
        MotionDatabase.open(args.db, settings, create=True).close()
        print(f"created {args.db}")
        return 0
    with MotionDatabase.open(args.db, settings) as db:
        _adopt_database_feature(db, args)
        return _COMMANDS[args.command](db, args)


def _feature_overrides(settings, args: argparse.Namespace):
    from dataclasses import replace

    from engine.features import FeatureSpec

    if getattr(args, "feature", None) and args.feature != settings.feature.kind:
        settings = replace(settings, feature=FeatureSpec(args.feature))
    changes = {}
    if getattr(args, "keyframes", None):
        changes["rule"] = args.keyframes
    if getattr(args, "step", None) is not None:
        changes["step_s"] = args.step
    if changes:
        settings = replace(settings, keyframes=replace(settings.keyframes, **changes))
    return settings


def _adopt_database_feature(db: MotionDatabase, args: argparse.Namespace) -> None:
    """Without --feature, work in the feature the database already holds (its layout says);
    with it, a different one is an error at the first add or query."""
    from dataclasses import replace

    from engine.features import FeatureSpec

    layout = db.store.layout()
    if layout is None or getattr(args, "feature", None):
        return
    stored = FeatureSpec.from_dict(layout["feature"])
    if stored != db.settings.feature:
        db.settings = replace(db.settings, feature=stored)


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
    fresh = [m for m in motions if db.find(m) is None]
    with progress.progress(len(fresh), "quantizing") as bar:
        ids = db.add_many(fresh, progress=bar.update)
    result = {"added": len(ids), "skipped_duplicates": len(motions) - len(fresh), "ids": ids}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"added {len(ids)} motion(s), skipped {result['skipped_duplicates']} duplicate(s)"
              + (f": ids {ids[0]}..{ids[-1]}" if ids else ""))
    return 0


def _add_files(db: MotionDatabase, args: argparse.Namespace) -> int:
    from engine.ingest import compile_pattern, expand_paths, ingest_files

    pattern = compile_pattern(args.label_pattern) if args.label_pattern is not None else None
    paths = expand_paths(args.files)
    if not paths:
        raise _usage("no motion files found in " + " ".join(args.files))

    def failed(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    with progress.progress(len(paths), "adding") as bar:
        report = ingest_files(db, paths, label=args.label, label_pattern=pattern, progress=bar.update,
                              on_failure=failed)
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        ids = report.ids
        print(report.summary() + (f" (ids {ids[0]}..{ids[-1]})" if ids else ""))
    return 1 if report.failed else 0


def _query(db: MotionDatabase, args: argparse.Namespace) -> int:
    if args.id is not None:
        result = db.query_id(args.id, k=args.k, radius=args.radius, include_self=args.include_self)
    elif args.file is not None:
        from engine.ingest import load_motion

        motion, _ = load_motion(args.file, keyframes=db.settings.keyframes, feature=db.feature())
        result = db.query(motion, k=args.k, radius=args.radius)
    else:
        from engine.synthetic import generate

        result = db.query(generate(args.synthetic, args.seed), k=args.k, radius=args.radius)
    if args.json:
        print(json.dumps(result.to_dict()))
        return 0
    rows = [[str(i + 1), str(h.id), h.name, h.label, f"{h.distance:.3f}"] for i, h in enumerate(result.hits)]
    _table(["rank", "id", "name", "label", "distance"], rows)
    print(f"{len(result.hits)} hit(s) in {result.elapsed_ms:.2f} ms ({result.backend}, {db.distance.name})")
    return 0


def _list(db: MotionDatabase, args: argparse.Namespace) -> int:
    rows = db.list()
    if args.json:
        print(json.dumps([r.__dict__ for r in rows]))
        return 0
    _table(["id", "name", "label", "keyframes", "codewords", "file"],
           [[str(r.id), r.name, r.label, str(r.n_keyframes), str(r.n_codewords), r.file] for r in rows])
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


_COMMANDS = {"add": _add, "query": _query, "list": _list, "info": _info, "remove": _remove}


def _relabel(motion, label: str):
    from dataclasses import replace

    return replace(motion, label=label)


def _usage(message: str) -> MotionError:
    return MotionError(message)


def _table(header: list[str], rows: list[list[str]]) -> None:
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)).rstrip())
    for row in rows:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())


if __name__ == "__main__":
    sys.exit(main())
