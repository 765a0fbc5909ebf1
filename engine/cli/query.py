"""``biped query DB``: the motions nearest to one query motion (a FILE, --id or --synthetic),
a batch of query files in one table, a segment query (windows of the stored motions, each hit
with its time range), and the --show picture of a query and its hits.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable

from engine import progress
from engine.cli.output import print_csv, print_json, print_table
from engine.cli.parser import (common_options, database_command, feature_options, refuse_file_flags,
                               time_range_options)
from engine.database import MotionDatabase
from engine.database.query import QueryRequest
from engine.settings.query import k_from_text, per_motion_from_text, radius_from_text
from engine.errors import MotionError


def define_parsers(commands) -> None:
    from engine.synthetic import KINDS

    query = database_command(commands, "query", help="find the motions nearest to a query motion")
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
    feature_options(query)
    output = query.add_mutually_exclusive_group()
    output.add_argument("--json", action="store_true", help="print the hits as JSON")
    output.add_argument("--csv", action="store_true", help="print the hits as CSV (a header row, then one row a hit)")
    common_options(query)


def _segment_options(parser: argparse.ArgumentParser) -> None:
    """The flags of a segment query (docs/segments.md)."""
    parser.add_argument("--segments", action="store_true",
                        help="search inside the stored motions: hits are windows with a time range")
    time_range_options(parser, "with --segments: query with the keyframes")
    parser.add_argument("--per-motion", type=_query_option(per_motion_from_text), metavar="N",
                        help="with --segments: hits one motion may give, none overlapping (default 1)")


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


def check_flags(args: argparse.Namespace) -> None:
    """One query source, and file flags only with a FILE: refused before any work."""
    given = [bool(args.file), args.id is not None, args.synthetic is not None]
    if not any(given):
        raise MotionError("one of the arguments --id --synthetic is required (or give a motion FILE)")
    if sum(given) > 1:
        raise MotionError("give one query: a motion FILE, --id or --synthetic")
    refuse_file_flags(args, bool(args.file), "--id and --synthetic query with motions already keyframed")


def run(db: MotionDatabase, args: argparse.Namespace) -> int:
    asked = _asked(args)
    if asked.segments:
        return _segment_query(db, args, asked)
    batch = _query_files(args)
    if batch is not None:
        return _batch_query(db, args, batch)
    result, picture = _answer(db, args, asked)
    staged = any(h.stage for h in result.hits)  # which stage of the cascade ranked each hit
    if args.json:
        print_json(result.to_dict())
    elif args.csv:
        print_csv(["rank", "id", "name", "label", "distance"] + (["stage"] if staged else []),
                  [[i + 1, h.id, h.name, h.label, repr(h.distance)] + ([h.stage] if h.stage else [])
                   for i, h in enumerate(result.hits)])
    else:
        rows = [[str(i + 1), str(h.id), h.name, h.label, f"{h.distance:.3f}"] for i, h in enumerate(result.hits)]
        if staged:
            rows = [row + [h.stage] for row, h in zip(rows, result.hits)]
            print_table(["rank", "id", "name", "label", "distance", "stage"], rows)
        else:
            print_table(["rank", "id", "name", "label", "distance"], rows)
        within = f" within {_shown_radius(db, _asked_radius(db, args), result.radius)}" if result.radius is not None else ""
        print(f"{len(result.hits)} hit(s){within} in {result.elapsed_ms:.2f} ms ({result.backend}, {_ranked_by(db)})")
    _say_picture(args, picture)
    return 0


def _segment_query(db: MotionDatabase, args: argparse.Namespace, asked: QueryRequest) -> int:
    """``biped query DB FILE --segments``: windows of stored motions, each hit with its time range."""
    if _query_files(args) is not None:
        raise MotionError("--segments queries with one motion: give one FILE, --id or --synthetic")
    result, picture = _answer(db, args, asked)
    if args.json:
        print_json(result.to_dict())
    elif args.csv:
        print_csv(["rank", "id", "name", "label", "start_s", "end_s", "distance"],
                  [[i + 1, h.id, h.name, h.label, repr(h.start_s), repr(h.end_s), repr(h.distance)]
                   for i, h in enumerate(result.hits)])
    else:
        print_table(["rank", "id", "name", "label", "from s", "to s", "distance"],
                    [[str(i + 1), str(h.id), h.name, h.label, f"{h.start_s:.2f}", f"{h.end_s:.2f}", f"{h.distance:.3f}"]
                     for i, h in enumerate(result.hits)])
        within = f" within {result.radius:g}" if result.radius is not None else ""
        print(f"{len(result.hits)} segment hit(s){within} for {result.query_start_s:.2f}-{result.query_end_s:.2f} s"
              f" of the query in {result.elapsed_ms:.2f} ms ({result.backend}, {_ranked_by(db)})")
    _say_picture(args, picture)
    return 0


def _answer(db: MotionDatabase, args: argparse.Namespace, asked: QueryRequest):
    """The result of a query with one motion, and its --show picture (None without --show)."""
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
    return result, picture


def _say_picture(args: argparse.Namespace, picture) -> None:
    """The line that names the --show picture: on stderr under --json, so stdout stays one document."""
    if picture is not None:
        print(f"wrote {picture.path} ({picture.width_px}x{picture.height_px} px)",
              file=sys.stderr if args.json else sys.stdout)


def _query_motion(db: MotionDatabase, args: argparse.Namespace):
    """The query motion of a FILE (cut by the database's recipe) or of --synthetic."""
    if args.file:
        return db.load_file(args.file[0], amc_fps=args.amc_fps)[0]
    from engine.synthetic import generate

    return generate(args.synthetic, args.seed)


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
        raise MotionError("no motion files found in " + " ".join(args.file))
    return paths


def _batch_query(db: MotionDatabase, args: argparse.Namespace, paths: list) -> int:
    """``biped query DB FOLDER_OR_GLOB``: one query a file, one table with the query file as a column."""
    from engine.store import shown_text

    if args.show:
        raise MotionError("--show draws one query: give one motion FILE")
    results = []
    with progress.progress(len(paths), "querying") as bar:
        for path in paths:
            results.append((shown_text(str(path)), db.query_file(path, k=args.k, radius=args.radius,
                                                                 amc_fps=args.amc_fps)))
            bar.update(1)
    if args.json:
        print_json({"queries": [{"file": f, **r.to_dict()} for f, r in results], "backend": db.settings.backend})
        return 0
    header = ["query", "rank", "id", "name", "label", "distance"]
    if args.csv:
        print_csv(header, [[f, i + 1, h.id, h.name, h.label, repr(h.distance)] for f, r in results
                           for i, h in enumerate(r.hits)])
        return 0
    print_table(header, [[f, str(i + 1), str(h.id), h.name, h.label, f"{h.distance:.3f}"]
                         for f, r in results for i, h in enumerate(r.hits)])
    total = sum(r.elapsed_ms for _, r in results)
    print(f"{sum(len(r.hits) for _, r in results)} hit(s) for {len(results)} query file(s) in {total:.2f} ms"
          f" ({db.settings.backend}, {_ranked_by(db)})")
    return 0


def _query_sheet(db: MotionDatabase, args: argparse.Namespace, motion, result):
    """The --show picture: the query and its first hits (at most 10), each with its distance;
    with --segments each hit is drawn over its window, with its time range."""
    from engine.render import SheetRow, StickMotion, save_query_sheet
    from engine.store import shown_text

    spec = db.feature() if db.feature().kind == "canonical" else None  # the query drawn like its hits
    query = StickMotion.from_stored(db.get(args.id)) if motion is None else StickMotion.from_motion(motion, spec)
    shown = result.hits[:10]
    if args.segments:
        query = query.between(result.query_start_s, result.query_end_s)
        rows = [SheetRow(rank, hit.id, hit.distance, StickMotion.from_stored(db.get(hit.id)).between(hit.start_s, hit.end_s),
                         (hit.start_s, hit.end_s)) for rank, hit in enumerate(shown, start=1)]
        how = (f"segments {result.query_start_s:.2f}-{result.query_end_s:.2f} s, "
               + (f"within {result.radius:g}" if result.radius is not None else f"top {len(result.hits)}"))
        segment = (result.query_start_s, result.query_end_s)
    else:
        rows = [SheetRow(rank, hit.id, hit.distance, StickMotion.from_stored(db.get(hit.id)))
                for rank, hit in enumerate(shown, start=1)]
        how = (f"within {_shown_radius(db, _asked_radius(db, args), result.radius)}" if result.radius is not None
               else f"top {len(result.hits)}")
        segment = None
    caption = f"query {shown_text(query.name or 'motion')}: {how} by {db.distance.name} distance ({result.backend})"
    return save_query_sheet(query, rows, args.show, caption=caption, total_hits=len(result.hits),
                            query_id=args.id, query_segment=segment)


def _asked(args: argparse.Namespace) -> QueryRequest:
    """The query the flags ask for, checked by :class:`~engine.database.query.QueryRequest`
    (``--from``/``--to``/``--per-motion`` go only with ``--segments``)."""
    return QueryRequest(k=args.k, radius=args.radius, segments=args.segments, start_s=args.from_s, end_s=args.to_s,
                        per_motion=args.per_motion, include_self=args.include_self)


def _asked_radius(db: MotionDatabase, args: argparse.Namespace) -> float | str | None:
    """The radius of a query: --radius, else the config's (``search.radius`` given in a file)."""
    return args.radius if args.radius is not None else db.settings.radius


def _shown_radius(db: MotionDatabase, asked: float | str, used: float) -> str:
    """The radius of a query as the user should read it: 'auto' says what it stands for."""
    if asked == "auto":
        return f"{used:.4g} (auto: the closest {db.settings.radius_quantile:.0%} of pairs)"
    return f"{used:g}"


def _ranked_by(db: MotionDatabase) -> str:
    """What ranked the hits, in words: the configured distance, and the re-rank when on."""
    cascade = db.settings.cascade
    if cascade.candidates > 0:
        return f"{db.settings.distance}, first {cascade.candidates} re-ranked by {' + '.join(cascade.fusion)}"
    return db.settings.distance
