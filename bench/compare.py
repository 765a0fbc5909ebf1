"""``bench compare``: every back-end on one data set, the way the paper evaluates.

Each repetition quantizes every motion with its own quantizer seed and stores them in a real
(in-memory SQLite) motion database; then, for every back-end, the index is built from the
database's codebooks and every motion queries the others (leave-one-out): a top-k query, a
threshold query, and a full ranking for mean average precision. Every answer is compared
with a float64 brute force over the stored codebooks. Latencies are medians and 95th
percentiles over all queries of all repetitions, measured side by side in one run.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from contextlib import closing
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from bench.datasets import database_file, load_motions
from bench.metrics import average_precision, percentile_ms, precision_at, same_ranking
from bench.report import failure_status, library_versions, plot_latency_bars, publish
from engine import progress
from engine.settings import Settings, load_settings
from engine.database import MotionDatabase, stored_preset
from engine.database.index_cache import backend, index_errors
from engine.codebook.distances import get_distance
from engine.errors import BackendUnavailableError, MotionError
from engine.settings.presets import PRESETS
from indexes import available_backends
from indexes.search import brute_force


@dataclass
class CompareConfig:
    """What ``bench compare`` runs: data set, repetitions and query parameters."""

    dataset: str = "30motions"
    repeats: int = 100
    k: int = 5
    radius: float | str = 15.0
    radius_quantile: float = 0.05
    distance: str = "hausdorff"
    backends: list[str] = field(default_factory=available_backends)
    settings: Settings = field(default_factory=Settings)


@dataclass
class _Tally:
    build_s: list[float] = field(default_factory=list)
    topk_s: list[float] = field(default_factory=list)
    radius_s: list[float] = field(default_factory=list)
    agree: int = 0
    queries: int = 0
    retrieved: int = 0
    relevant_retrieved: int = 0
    relevant: int = 0
    auto_retrieved: int = 0
    auto_relevant_retrieved: int = 0
    auto_radius: list[float] = field(default_factory=list)
    precision_k: list[float] = field(default_factory=list)
    ap: list[float] = field(default_factory=list)


def versions() -> dict[str, str]:
    """Versions of Python and of the libraries behind the back-ends."""
    return library_versions("scipy", "rtree", "faiss")


def run_compare(config: CompareConfig) -> dict:
    """Run the comparison; returns the JSON-ready result document. ``config.dataset`` is a
    data set name, or the path of a motion database file (:func:`run_compare_database`)."""
    database = database_file(config.dataset)
    if database is not None:
        return run_compare_database(config, database)
    motions = load_motions(config.dataset)
    distance = get_distance(config.distance)
    classes = [backend_class_or_reason(name) for name in config.backends]
    usable = [(name, cls) for name, cls in zip(config.backends, classes) if not isinstance(cls, str)]
    skipped = [{"backend": name, "reason": cls} for name, cls in zip(config.backends, classes) if isinstance(cls, str)]
    tallies = {name: _Tally() for name, _ in usable}
    codeword_counts = []
    labels = [m.label for m in motions]
    with progress.progress(config.repeats * max(len(usable), 1), "compare") as bar:
        for repeat in range(config.repeats):
            settings = replace(config.settings, quantizer=replace(config.settings.quantizer, seed=repeat),
                               distance=config.distance, radius_quantile=config.radius_quantile)
            with MotionDatabase.open(":memory:", settings) as db:
                ids = db.add_many(motions)
                codebooks = dict(db.store.codebooks())
                auto = db.calibrated_radius()
            codeword_counts.append(sum(len(c) for c in codebooks.values()))
            label_of = dict(zip(ids, labels))
            reference = {q: brute_force(codebooks, codebooks[q], distance, frozenset({q})) for q in ids}
            for name, cls in usable:
                _run_backend(cls, codebooks, ids, label_of, reference, distance, config, auto, tallies[name])
                bar.update(1)
    rows = _rows(usable, tallies)
    return {
        "dataset": config.dataset, "motions": len(motions), "classes": dict(Counter(labels)),
        "codewords_per_repeat": float(np.mean(codeword_counts)) if codeword_counts else 0.0,
        "dof": int(motions[0].skeleton.dof), "queries_per_repeat": len(motions), "repeats": config.repeats,
        "k": config.k, "radius": config.radius, "radius_quantile": config.radius_quantile, "distance": config.distance,
        "preset": config.settings.preset, "feature": config.settings.feature.to_dict(),
        "quantizer": config.settings.quantizer.to_dict() | {"seed": "0..repeats-1"},
        "database": None, "versions": versions(), "rows": rows, "skipped": skipped,
    }


def run_compare_database(config: CompareConfig, path: Path) -> dict:
    """The comparison on a user's database file: the back-ends are built from its stored
    codebooks (read, never written: no index file is saved beside it) and every stored motion
    queries the others, as on a data set. The codebooks are the stored ones, so a repetition
    repeats the same queries (more latency samples); relevance is label equality, as stored.
    The calibrated threshold is the ``radius_quantile`` of the pair distances of the stored
    codebooks."""
    from engine.database.calibration import check_quantile, pair_distances
    from engine.store import open_store

    with closing(open_store(path)) as store:
        stored = store.rows()
        codebooks = dict(store.codebooks())
        first = store.get(stored[0].id).record if stored else None
    ids = [row.id for row in stored if row.id in codebooks]
    if len(ids) < 2:
        raise MotionError(f"{path}: bench compare needs at least 2 stored motions, the database has {len(ids)}")
    label_of = {row.id: row.label for row in stored if row.id in codebooks}
    distance = get_distance(config.distance)
    classes = [backend_class_or_reason(name) for name in config.backends]
    usable = [(name, cls) for name, cls in zip(config.backends, classes) if not isinstance(cls, str)]
    skipped = [{"backend": name, "reason": cls} for name, cls in zip(config.backends, classes) if isinstance(cls, str)]
    tallies = {name: _Tally() for name, _ in usable}
    pairs = pair_distances(ids, codebooks.__getitem__, distance, str(path))
    auto = float(np.quantile(pairs, check_quantile(config.radius_quantile), method="inverted_cdf"))
    reference = {q: brute_force(codebooks, codebooks[q], distance, frozenset({q})) for q in ids}
    with progress.progress(config.repeats * max(len(usable), 1), "compare") as bar:
        for _ in range(config.repeats):
            for name, cls in usable:
                _run_backend(cls, codebooks, ids, label_of, reference, distance, config, auto, tallies[name])
                bar.update(1)
    return {
        "dataset": str(path), "motions": len(ids), "classes": dict(Counter(label_of.values())),
        "codewords_per_repeat": float(sum(len(c) for c in codebooks.values())),
        "dof": int(first.skeleton.dof), "queries_per_repeat": len(ids), "repeats": config.repeats,
        "k": config.k, "radius": config.radius, "radius_quantile": config.radius_quantile, "distance": config.distance,
        "preset": stored_preset(path) or config.settings.preset, "feature": first.feature, "quantizer": first.quantizer,
        "database": str(path), "versions": versions(), "rows": _rows(usable, tallies), "skipped": skipped,
    }


def backend_class_or_reason(name: str):
    """The back-end's class, or the reason it cannot be used (a string)."""
    try:
        return backend(name)
    except BackendUnavailableError as exc:
        return str(exc)


def _run_backend(cls, codebooks, ids, label_of, reference, distance, config: CompareConfig, auto: float,
                 tally: _Tally) -> None:
    """Every motion queries the others on one back-end: top-k, threshold (``config.radius``,
    or ``auto`` when that is "auto"), the calibrated threshold ``auto``, and a full ranking."""
    radius = auto if config.radius == "auto" else config.radius
    dim = next(iter(codebooks.values())).shape[1]
    started = time.perf_counter()
    with index_errors():
        index = cls(dim, **(config.settings.backend_options if cls.name == config.settings.backend else {}))
    index.build(list(codebooks.items()))
    tally.build_s.append(time.perf_counter() - started)
    everyone = len(ids) - 1
    for q in ids:
        query, exclude = codebooks[q], frozenset({q})
        started = time.perf_counter()
        best = index.top_k(query, config.k, distance, exclude)
        tally.topk_s.append(time.perf_counter() - started)
        started = time.perf_counter()
        near = index.within(query, radius, distance, exclude)
        tally.radius_s.append(time.perf_counter() - started)
        calibrated = near if radius == auto else index.within(query, auto, distance, exclude)
        ranking = index.top_k(query, everyone, distance, exclude) if everyone else []
        expected = reference[q]
        expected_near = [m for m in expected if m.distance <= radius]
        expected_calibrated = [m for m in expected if m.distance <= auto]
        tally.queries += 1
        tally.agree += all(same_ranking([m.distance for m in got], [m.motion_id for m in got],
                                        [m.distance for m in want], [m.motion_id for m in want])
                           for got, want in ((best, expected[: config.k]), (near, expected_near),
                                             (calibrated, expected_calibrated), (ranking, expected)))
        relevant = [label_of[m] == label_of[q] for m in ids if m != q]
        tally.relevant += sum(relevant)
        tally.retrieved += len(near)
        tally.relevant_retrieved += sum(label_of[m.motion_id] == label_of[q] for m in near)
        tally.auto_retrieved += len(calibrated)
        tally.auto_relevant_retrieved += sum(label_of[m.motion_id] == label_of[q] for m in calibrated)
        tally.auto_radius.append(auto)
        ranked = [label_of[m.motion_id] == label_of[q] for m in ranking]
        tally.precision_k.append(precision_at(ranked, config.k))
        tally.ap.append(average_precision(ranked, sum(relevant)))


def _rows(usable, tallies: dict[str, _Tally]) -> list[dict]:
    rows = []
    baseline = None
    for name, cls in usable:
        t = tallies[name]
        row = {
            "backend": name, "exact": cls.capabilities.exact,
            "build_ms_p50": percentile_ms(t.build_s, 50),
            "topk_ms_p50": percentile_ms(t.topk_s, 50), "topk_ms_p95": percentile_ms(t.topk_s, 95),
            "radius_ms_p50": percentile_ms(t.radius_s, 50), "radius_ms_p95": percentile_ms(t.radius_s, 95),
            "agreement": t.agree / t.queries if t.queries else float("nan"),
            "precision_at_radius": t.relevant_retrieved / t.retrieved if t.retrieved else float("nan"),
            "recall_at_radius": t.relevant_retrieved / t.relevant if t.relevant else float("nan"),
            "retrieved_per_query": t.retrieved / t.queries if t.queries else float("nan"),
            "auto_radius_p50": float(np.median(t.auto_radius)) if t.auto_radius else float("nan"),
            "auto_retrieved_per_query": t.auto_retrieved / t.queries if t.queries else float("nan"),
            "precision_at_auto": t.auto_relevant_retrieved / t.auto_retrieved if t.auto_retrieved else float("nan"),
            "recall_at_auto": t.auto_relevant_retrieved / t.relevant if t.relevant else float("nan"),
            "precision_at_k": float(np.mean(t.precision_k)) if t.precision_k else float("nan"),
            "map": float(np.nanmean(t.ap)) if t.ap else float("nan"),
            "queries": t.queries,
        }
        if name == "fastscan":
            baseline = row
        rows.append(row)
    for row in rows:
        row["speedup_vs_fastscan"] = (baseline["topk_ms_p50"] / row["topk_ms_p50"]) if baseline else float("nan")
    return rows


# -- command line ----------------------------------------------------------------------------
COMPARE_COLUMNS = [
    ("backend", "backend", ""), ("exact", "exact", ""), ("build_ms_p50", "build ms", ".3f"),
    ("topk_ms_p50", "top-k p50 ms", ".3f"), ("topk_ms_p95", "p95", ".3f"),
    ("radius_ms_p50", "thr p50 ms", ".3f"), ("radius_ms_p95", "p95", ".3f"),
    ("speedup_vs_fastscan", "speed-up", ".2f"), ("agreement", "agree", ".3f"),
    ("retrieved_per_query", "hits@thr", ".1f"), ("precision_at_radius", "P@thr", ".3f"),
    ("recall_at_radius", "R@thr", ".3f"), ("auto_retrieved_per_query", "hits@auto", ".1f"),
    ("precision_at_auto", "P@auto", ".3f"), ("recall_at_auto", "R@auto", ".3f"),
    ("precision_at_k", "P@k", ".3f"), ("map", "mAP", ".3f"),
]



def add_arguments(compare: argparse.ArgumentParser) -> None:
    """The flags of ``bench compare``."""
    compare.add_argument("--db", default="30motions", metavar="DATASET|FILE",
                         help="data set name (default 30motions), or the path of a motion database file:"
                              " the back-ends compared on its stored codebooks")
    compare.add_argument("--repeats", type=int,
                         help="quantizer seeds to repeat over (default 100); on a database file, repetitions"
                              " of the same queries (default 1)")
    compare.add_argument("-k", type=int, default=5, help="k of the top-k query and of P@k (default 5)")
    compare.add_argument("--radius", type=float, help="threshold of the threshold query (default from config: 15)")
    compare.add_argument("--radius-quantile", type=float, metavar="Q",
                         help="share of pairs of stored motions within the calibrated threshold (default from config: 0.05)")
    compare.add_argument("--preset", choices=PRESETS,
                         help="settings bundle: paper (default; a database file: the one it was created with) or mocap")
    compare.add_argument("--distance", help="hausdorff or modified_hausdorff (default from config)")
    compare.add_argument("--backends", help=f"comma-separated (default all: {','.join(available_backends())})")
    compare.add_argument("--config", metavar="FILE", help="TOML settings (quantizer parameters and more)")
    compare.add_argument("--out", type=Path,
                         help="results folder (default results/compare-DATASET; a database file: compare-its name without suffix)")
    compare.add_argument("--json", action="store_true", help="print only the JSON document")


def _radius_text(document: dict) -> str:
    radius = document["radius"]
    calibrated = f"auto = the closest {document['radius_quantile']:.0%} of pairs"
    return calibrated if radius == "auto" else f"{radius:g} (and {calibrated})"


def command(args: argparse.Namespace) -> int:
    """Run ``bench compare`` from parsed flags; returns the exit code."""
    database = database_file(args.db)
    repeats = (1 if database is not None else 100) if args.repeats is None else args.repeats
    if repeats < 1 or args.k < 1:
        raise MotionError("--repeats and -k must be at least 1")
    preset = args.preset or (stored_preset(database) if database is not None else None)
    settings = load_settings(args.config, distance=args.distance, preset=preset,
                             radius_quantile=args.radius_quantile)
    backends = args.backends.split(",") if args.backends else available_backends()
    config = CompareConfig(dataset=args.db, repeats=repeats, k=args.k,
                           radius=settings.radius if args.radius is None else args.radius,
                           radius_quantile=settings.radius_quantile, distance=settings.distance,
                           backends=backends, settings=settings)
    document = run_compare(config)
    folder = args.out or Path("results") / f"compare-{database.stem if database is not None else args.db}"
    v = document["versions"]
    source = "database" if document["database"] else "dataset"
    publish(document, folder, as_json=args.json, tables=[(COMPARE_COLUMNS, document["rows"])],
            header=f"{source} {document['dataset']}: {document['motions']} motions {document['classes']},"
            f" {document['codewords_per_repeat']:.0f} codewords, {document['dof']} DOF,"
            f" {document['queries_per_repeat']} queries x {document['repeats']} repetitions,"
            f" preset {document['preset']}, k={document['k']}, radius={_radius_text(document)}, {document['distance']};"
            f" " + ", ".join(f"{key} {value}" for key, value in v.items()),
            notes=tuple(f"skipped {skip['backend']}: {skip['reason']}" for skip in document["skipped"]),
            plot=lambda out: plot_latency_bars(document["rows"], out / "latency.png",
                                               f"{args.db}: latency per query ({document['repeats']} repetitions)"))
    return failure_status((r["backend"] for r in document["rows"] if r["exact"] and r["agreement"] < 1.0),
                          "exact back-end(s) disagreed with brute force")
