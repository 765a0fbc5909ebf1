"""``bench stores``: the SQLite and PostgreSQL stores side by side on the same motions.

What differs between the stores is the store, not the search: the same records (state vectors
and codebooks, computed once, before any clock starts) are written to a SQLite file and to a
PostgreSQL database, one transaction a motion as ``biped add`` writes a file, and the same
queries are asked of both through :class:`~engine.database.MotionDatabase` (whose index is in
memory either way: the store's share of a query is reading its generation, to see whether
another process wrote, and the names of the hits). Measured, each a median over ``--repeats``
fresh runs in one process, the two stores alternating:

* **add** — motions stored per second (``store.add`` per motion: one write transaction each);
* **open** — opening the database and building its index from the store (no saved index): the
  read of every codebook;
* **query** — ``query_id`` top-10 latency, p50 and p95 over the queries.

The PostgreSQL server is a throwaway cluster on loopback (:mod:`bench.postgres_cluster`, with
``fsync`` on: every commit is made durable, as SQLite's are) unless ``--url`` names an empty
database. Both stores must give the same hits (ids and distances):
the run exits 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.report import format_table, library_versions, strict_json, write_results
from engine import progress
from engine.settings import FeatureSpec, Settings
from engine.database import MotionDatabase
from engine.ingest import encoding
from engine.errors import ConfigError
from engine.store import open_store, shown_location
from engine.synthetic import generate_many

K = 10
COLUMNS = [("store", "store", "s"), ("adds_per_s", "adds/s", ".1f"), ("open_ms", "open+build ms", ".1f"),
           ("query_p50_ms", "query p50 ms", ".3f"), ("query_p95_ms", "query p95 ms", ".3f")]


def _records(motions: list) -> tuple[list, object]:
    feature = FeatureSpec()
    records = [encoding.record_of(m, None, feature, Settings()) for m in motions]
    return records, encoding.layout_of(motions[0], feature)


def _one_run(location: str, records: list, layout, query_ids: list[int], create) -> dict:
    """Store every record (one transaction each), reopen (index built from the store), query."""
    create(location)
    store = open_store(location, create=True)
    try:
        started = time.perf_counter()
        for record in records:
            store.add(record, layout=layout)
        add_s = time.perf_counter() - started
    finally:
        store.close()
    started = time.perf_counter()
    db = MotionDatabase.open(location)
    open_ms = 1e3 * (time.perf_counter() - started)
    try:
        latencies, answers = [], []
        for motion_id in query_ids:
            started = time.perf_counter()
            hits = db.query_id(motion_id, k=K).hits
            latencies.append(1e3 * (time.perf_counter() - started))
            answers.append([(h.id, h.distance) for h in hits])
    finally:
        db.store.close()  # no index file saved: every run builds its own
    return {"adds_per_s": len(records) / add_s, "open_ms": open_ms, "latencies": latencies, "answers": answers}


def run_stores(motions: int, queries: int, repeats: int, url: str | None, seed: int = 0) -> dict:
    """Both stores, ``repeats`` fresh runs each (alternating), on ``motions`` synthetic clips."""
    from bench.postgres_cluster import PostgresCluster, postgres_binaries

    clips = generate_many(motions, seed=seed)
    with progress.progress(None, f"quantizing {motions} motions (once, for both stores)"):
        records, layout = _records(clips)
    rng = np.random.default_rng(seed)
    query_ids = sorted(int(i) + 1 for i in rng.choice(motions, size=min(queries, motions), replace=False))
    cluster = None
    if url is None:
        binaries = postgres_binaries()
        if binaries is None:
            raise ConfigError("bench stores needs PostgreSQL's initdb and pg_ctl (on PATH or in"
                              " /usr/lib/postgresql/*/bin), or --url of an empty database")
        cluster = PostgresCluster(binaries, durable=True)
        cluster.start()
    folder = Path(tempfile.mkdtemp(prefix="bench-stores-"))
    os.environ.setdefault("BIPED_CACHE_DIR", str(folder / "cache"))
    runs: dict[str, list[dict]] = {"sqlite": [], "postgres": []}
    try:
        for repeat in range(repeats):
            for name in runs:
                if name == "sqlite":
                    location = str(folder / f"run-{repeat}.db")
                    runs[name].append(_one_run(location, records, layout, query_ids, lambda _: None))
                elif cluster is not None:
                    location = cluster.create_database()
                    runs[name].append(_one_run(location, records, layout, query_ids, lambda _: None))
                    cluster.drop_database(location)
                else:
                    runs[name].append(_one_run(url, records, layout, query_ids, _emptied))
    finally:
        if cluster is not None:
            cluster.stop()
        import shutil

        shutil.rmtree(folder, ignore_errors=True)
    agree = all(_same(a["answers"], b["answers"]) for a in runs["sqlite"] for b in runs["postgres"])
    rows = []
    for name, done in runs.items():
        latencies = [np.array(run["latencies"]) for run in done]
        rows.append({"store": name, "adds_per_s": float(np.median([r["adds_per_s"] for r in done])),
                     "open_ms": float(np.median([r["open_ms"] for r in done])),
                     "query_p50_ms": float(np.median([np.percentile(x, 50) for x in latencies])),
                     "query_p95_ms": float(np.median([np.percentile(x, 95) for x in latencies]))})
    sqlite, postgres = rows
    ratios = {key: postgres[key] / sqlite[key] for key in ("adds_per_s", "open_ms", "query_p50_ms", "query_p95_ms")}
    return {"motions": motions, "queries": len(query_ids), "repeats": repeats, "k": K,
            "server": "throwaway local cluster (loopback, fsync on)" if url is None else shown_location(url),
            "same_hits": agree, "postgres_over_sqlite": ratios, "rows": rows,
            "versions": library_versions("psycopg") | {"sqlite": __import__("sqlite3").sqlite_version}}


def _emptied(url: str) -> None:
    """Drop the motion tables of a database named by ``--url`` (it must hold nothing else)."""
    import psycopg

    with psycopg.connect(url, autocommit=True) as db:
        db.execute("DROP TABLE IF EXISTS source, rig, representation, codebook, animation, skeleton, meta,"
                   " biped_schema")


def _same(a: list, b: list) -> bool:
    return len(a) == len(b) and all([i for i, _ in x] == [i for i, _ in y]
                                    and np.allclose([d for _, d in x], [d for _, d in y], rtol=1e-12, atol=0)
                                    for x, y in zip(a, b))


def plot(document: dict, path: Path) -> Path | None:
    """Two panels: adds per second, and query p50 with p95 whiskers, per store."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    rows = document["rows"]
    names = [row["store"] for row in rows]
    figure, (adds, queries) = plt.subplots(1, 2, figsize=(8, 3.2))
    bars = adds.bar(names, [row["adds_per_s"] for row in rows], color=["#4c72b0", "#dd8452"])
    adds.bar_label(bars, fmt="%.0f")
    adds.set_ylabel("motions stored per second")
    p50 = [row["query_p50_ms"] for row in rows]
    p95 = [row["query_p95_ms"] for row in rows]
    bars = queries.bar(names, p50, yerr=[[0] * len(rows), [h - m for h, m in zip(p95, p50)]], capsize=6,
                       color=["#4c72b0", "#dd8452"])
    queries.bar_label(bars, fmt="%.2f", label_type="center")
    queries.set_ylabel(f"top-{document['k']} query ms (p50, whisker p95)")
    figure.suptitle(f"{document['motions']} motions, {document['queries']} queries, median of {document['repeats']} runs")
    figure.tight_layout()
    figure.savefig(path, bbox_inches="tight", dpi=144)
    plt.close(figure)
    return path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--motions", type=int, default=500, help="synthetic motions stored (default 500)")
    parser.add_argument("--queries", type=int, default=100, help="stored motions queried by id (default 100)")
    parser.add_argument("--repeats", type=int, default=3, help="fresh runs of each store (default 3)")
    parser.add_argument("--url", help="an empty PostgreSQL database to use instead of a throwaway local cluster")
    parser.add_argument("--out", type=Path, default=Path("results") / "stores", help="results folder")
    parser.add_argument("--json", action="store_true", help="print only the JSON document")


def command(args: argparse.Namespace) -> int:
    if args.motions < 2 or args.queries < 1 or args.repeats < 1:
        raise ConfigError("--motions must be at least 2, --queries and --repeats at least 1")
    document = run_stores(args.motions, args.queries, args.repeats, args.url)
    paths = write_results(document, args.out)
    picture = plot(document, args.out / "stores.png")
    if args.json:
        print(strict_json(document))
        return 0 if document["same_hits"] else 1
    print(f"{document['motions']} motions, {document['queries']} top-{K} queries, median of {document['repeats']}"
          f" runs; PostgreSQL: {document['server']}; same hits on both stores: {document['same_hits']}")
    print(format_table(COLUMNS, document["rows"]))
    ratios = document["postgres_over_sqlite"]
    print(f"PostgreSQL / SQLite: adds/s x{ratios['adds_per_s']:.2f}, open x{ratios['open_ms']:.2f},"
          f" query p50 x{ratios['query_p50_ms']:.2f}")
    print(f"results written to {paths[0].parent}/ (results.json, results.csv" + (", stores.png)" if picture else ")"))
    return 0 if document["same_hits"] else 1
