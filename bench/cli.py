"""The ``bench`` command: ``bench compare`` (and, later, more benchmarks).

Prints a header line and a table to stdout, writes JSON, CSV and a plot into a results
folder and prints its path; ``--json`` prints only the JSON document. Exits 1 when an exact
back-end disagreed with brute force, 2 on bad usage or configuration.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

from bench.compare import CompareConfig, run_compare
from bench.report import PLOT_HINT, format_table, plot_latency_bars, write_results
from engine.cli import run_guarded
from engine.config import load_settings
from engine.errors import MotionError
from indexes import available_backends

COMPARE_COLUMNS = [
    ("backend", "backend", ""), ("exact", "exact", ""), ("build_ms_p50", "build ms", ".3f"),
    ("topk_ms_p50", "top-k p50 ms", ".3f"), ("topk_ms_p95", "p95", ".3f"),
    ("radius_ms_p50", "thr p50 ms", ".3f"), ("radius_ms_p95", "p95", ".3f"),
    ("speedup_vs_fastscan", "speed-up", ".2f"), ("agreement", "agree", ".3f"),
    ("retrieved_per_query", "hits@thr", ".1f"), ("precision_at_radius", "P@thr", ".3f"),
    ("recall_at_radius", "R@thr", ".3f"), ("precision_at_k", "P@k", ".3f"), ("map", "mAP", ".3f"),
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bench", description="Benchmarks of the motion retrieval engine.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    compare = commands.add_parser("compare", help="all back-ends side by side on one data set")
    compare.add_argument("--db", default="30motions", metavar="DATASET", help="data set name (default 30motions)")
    compare.add_argument("--repeats", type=int, default=100, help="quantizer seeds to repeat over (default 100)")
    compare.add_argument("-k", type=int, default=5, help="k of the top-k query and of P@k (default 5)")
    compare.add_argument("--radius", type=float, help="threshold of the threshold query (default from config: 15)")
    compare.add_argument("--distance", help="hausdorff or modified_hausdorff (default from config)")
    compare.add_argument("--backends", help=f"comma-separated (default all: {','.join(available_backends())})")
    compare.add_argument("--config", metavar="FILE", help="TOML settings (quantizer parameters and more)")
    compare.add_argument("--out", type=Path, help="results folder (default results/compare-DATASET)")
    compare.add_argument("--json", action="store_true", help="print only the JSON document")
    compare.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_guarded("bench", args.quiet, lambda: _compare(args))


def _compare(args: argparse.Namespace) -> int:
    if args.repeats < 1 or args.k < 1:
        raise MotionError("--repeats and -k must be at least 1")
    settings = load_settings(args.config, distance=args.distance)
    backends = args.backends.split(",") if args.backends else available_backends()
    config = CompareConfig(dataset=args.db, repeats=args.repeats, k=args.k,
                           radius=settings.radius if args.radius is None else args.radius,
                           distance=settings.distance, backends=backends, settings=settings)
    document = run_compare(config)
    folder = args.out or Path("results") / f"compare-{args.db}"
    written = write_results(document, folder)
    plot = plot_latency_bars(document["rows"], folder / "latency.png",
                             f"{args.db}: latency per query ({document['repeats']} repetitions)")
    if plot:
        written.append(plot)
    if args.json:
        print(json.dumps(document))
    else:
        v = document["versions"]
        print(f"dataset {document['dataset']}: {document['motions']} motions {document['classes']},"
              f" {document['codewords_per_repeat']:.0f} codewords, {document['dof']} DOF,"
              f" {document['queries_per_repeat']} queries x {document['repeats']} repetitions,"
              f" k={document['k']}, radius={document['radius']:g}, {document['distance']};"
              f" " + ", ".join(f"{key} {value}" for key, value in v.items()))
        print(format_table(COMPARE_COLUMNS, document["rows"]))
        for skip in document["skipped"]:
            print(f"skipped {skip['backend']}: {skip['reason']}")
        if not plot:
            print(PLOT_HINT)
        print(f"results written to {folder}/ ({', '.join(p.name for p in written)})")
    failed = [r["backend"] for r in document["rows"] if r["exact"] and r["agreement"] < 1.0]
    if failed:
        print(f"bench: error: exact back-end(s) {', '.join(failed)} disagreed with brute force", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
