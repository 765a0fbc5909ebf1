"""The ``bench`` command: one sub-command per benchmark module.

Each benchmark module (``bench/compare.py``, ...) provides ``add_arguments(parser)`` and
``command(args) -> int``. Every benchmark prints a header and a table to stdout, writes JSON,
CSV and a plot into a results folder and prints its path; ``--json`` prints only the JSON
document. Exit codes: 0 success, 1 a failed check (an exact back-end that disagreed with brute
force), 2 bad usage or configuration. Every benchmark runs on one BLAS thread unless
``$BIPED_THREADS`` says otherwise (:mod:`engine.threads`; ``scale`` and ``accuracy`` also take
``--threads``).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from engine.cli.parser import Parser
from engine.cli.running import run_guarded
from engine.threads import limited

# sub-command -> (module, help)
BENCHMARKS = {
    "compare": ("bench.compare", "all back-ends side by side on one data set"),
    "accuracy": ("bench.accuracy", "leave-one-out retrieval on a folder of labelled files, with DTW and mean-pose baselines"),
    "scale": ("bench.scale", "the back-ends as the database grows to a million motions"),
    "cascade": ("bench.cascade", "a preset's cascade against full and lower-bounded DTW scans on synthetic clips"),
    "stores": ("bench.stores", "add throughput and query latency, SQLite against PostgreSQL on the same motions"),
    "segments": ("bench.segments", "segment search in long takes: planted ground truth, then a million windows"),
    "ingest": ("bench.ingest", "clips per second of the file ingest: serial, local processes and Ray"),
    "serve": ("bench.serve", "biped serve under concurrent queries, a writer, and SIGKILL during writes"),
    "memory": ("bench.memory", "peak memory of reading BVH, AMC and Milkshape files against their size"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="bench", description="Benchmarks of the motion retrieval engine.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in BENCHMARKS.items():
        sub = commands.add_parser(name, help=help_text)
        importlib.import_module(module).add_arguments(sub)
        sub.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    module = importlib.import_module(BENCHMARKS[args.command][0])
    return run_guarded("bench", args.quiet, lambda: limited(module.command)(args))


if __name__ == "__main__":
    sys.exit(main())
