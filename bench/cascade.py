"""``bench cascade``: the cascade of a preset against DTW scans on a large synthetic collection.

The target: where a full DTW scan is what the preset replaces (at least
10,000 clips), the preset's per-query latency must be at most 1/100 of it. Three ways to find
the 10 nearest clips of a query that is not stored:

``cascade``     ``MotionDatabase.query`` of the preset (state vectors, codebook, the exact first
                stage through the index, the re-rank), as ``biped query`` runs it;
``dtw-scan``    DTW (dtaidistance's C kernel, no window) from the query to every stored clip, on
                the same state vectors, then the 10 smallest;
``dtw-lb``      the same answer, exactly, with the UCR suite's two cheap devices: LB_Kim (the
                warping path joins the first keyframes and the last ones, so DTW^2 is at least
                the sum of those two squared distances; one vectorized pass over all clips)
                orders the clips and stops the scan once the next bound exceeds the k-th best,
                and every DTW is abandoned early past the k-th best (``max_dist``).

Latencies are medians over the queries (each query measured once per method, after one
warm-up query). ``dtw-lb`` is checked to give the full scan's ids; the label precision of the
first 10 hits of each method is reported beside the times.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bench.report import format_table, library_versions, strict_json, write_results
from engine import progress
from engine.settings import load_settings
from engine.database import MotionDatabase
from engine.errors import ConfigError
from engine.codebook.distances import occupancy
from engine.codebook.quantize import quantize
from engine.features import state_vectors
from engine.synthetic import TRAVEL_SET_KINDS, generate_many

K = 10
COLUMNS = [("method", "method", ""), ("latency_ms_p50", "ms/query", ".2f"), ("latency_ms_p95", "p95 ms", ".2f"),
           ("vs_dtw_scan", "time/DTW scan", ".4f"), ("precision_at_10", "label P@10", ".3f"),
           ("dtw_computed", "DTWs per query", ".0f")]


def _dtw(window: int | None = None):
    from dtaidistance import dtw_cc
    from dtaidistance.dtw import DTWSettings

    options = DTWSettings(window=window).c_kwargs()
    bounded = dict(options)

    def distance(a: np.ndarray, b: np.ndarray, max_dist: float = 0.0) -> float:
        if max_dist:
            bounded["max_dist"] = max_dist
            return dtw_cc.distance_ndim(a, b, **bounded)
        return dtw_cc.distance_ndim(a, b, **options)
    return distance


def dtw_scan(query: np.ndarray, stored: list[np.ndarray], k: int = K) -> tuple[list[int], int]:
    dtw = _dtw()
    d = np.array([dtw(query, s) for s in stored])
    return [int(i) for i in np.lexsort((np.arange(len(d)), d))[:k]], len(stored)


def dtw_lower_bounded(query: np.ndarray, stored: list[np.ndarray], firsts: np.ndarray, lasts: np.ndarray,
                      k: int = K) -> tuple[list[int], int]:
    """The exact top ``k`` by DTW: LB_Kim order and cut-off, early-abandoned alignments."""
    dtw = _dtw()
    bound = np.sqrt(((firsts - query[0]) ** 2).sum(axis=1) + ((lasts - query[-1]) ** 2).sum(axis=1))
    order = np.argsort(bound, kind="stable")
    best: list[tuple[float, int]] = []
    computed = 0
    for i in order:
        kth = best[-1][0] if len(best) == k else np.inf
        if bound[i] > kth:
            break
        computed += 1
        d = dtw(query, stored[i], max_dist=kth if np.isfinite(kth) else 0.0)
        if d <= kth:
            best = sorted(best + [(d, int(i))])[:k]
    return [i for _, i in best], computed


def run_cascade(clips: int, queries: int, preset: str, seed: int = 1, log=print) -> dict:
    settings = load_settings(None, preset=preset, env={})
    motions = generate_many(clips, seed, kinds=TRAVEL_SET_KINDS)
    probes = generate_many(queries + 1, seed + 7919, kinds=TRAVEL_SET_KINDS)
    labels = np.array([m.label for m in motions])
    started = time.perf_counter()
    with MotionDatabase.open(":memory:", settings, create=True) as db:
        with progress.progress(len(motions), f"storing {len(motions)} clips") as bar:
            for chunk in range(0, len(motions), 500):
                db.add_many(motions[chunk:chunk + 500])
                bar.update(len(motions[chunk:chunk + 500]))
        build_s = time.perf_counter() - started
        db.query(probes[0], k=K)  # warm-up: medians, the centroid index, caches
        state = db.cascade.state()
        stored = [state.vectors[m] for m in sorted(state.vectors)]
        firsts = np.stack([s[0] for s in stored])
        lasts = np.stack([s[-1] for s in stored])
        feature = db.feature()
        position = {m: i for i, m in enumerate(sorted(state.vectors))}
        features: list[float] = []
        rows = {name: {"method": name, "times": [], "precision": [], "computed": []}
                for name in ("cascade", "dtw-scan", "dtw-lb")}
        exact = True
        with progress.progress(queries, "queries") as bar:
            for probe in probes[1:]:
                t0 = time.perf_counter()
                vectors = state_vectors(probe, feature)
                features.append(time.perf_counter() - t0)
                t0 = time.perf_counter()  # what db.query does after the state vectors
                book = quantize(vectors, settings.quantizer)
                found = db.cascade.search(vectors, book.codewords, occupancy(book.assignment, len(book.codewords)),
                                          k=K, radius=None)
                rows["cascade"]["times"].append(time.perf_counter() - t0)
                rows["cascade"]["precision"].append(np.mean([labels[position[m.motion_id]] == probe.label
                                                             for m in found]))
                rows["cascade"]["computed"].append(settings.cascade.candidates)
                for name in ("dtw-scan", "dtw-lb"):
                    t0 = time.perf_counter()
                    if name == "dtw-scan":
                        found, computed = dtw_scan(vectors, stored)
                    else:
                        found, computed = dtw_lower_bounded(vectors, stored, firsts, lasts)
                    rows[name]["times"].append(time.perf_counter() - t0)
                    rows[name]["precision"].append(float(np.mean(labels[found] == probe.label)))
                    rows[name]["computed"].append(computed)
                    if name == "dtw-scan":
                        reference = found
                    elif found != reference:
                        exact = False
                bar.update(1)
    scan_p50 = float(np.median(rows["dtw-scan"]["times"]))
    out = []
    for row in rows.values():
        times = np.array(row["times"])
        out.append({"method": row["method"], "latency_ms_p50": 1e3 * float(np.median(times)),
                    "latency_ms_p95": 1e3 * float(np.percentile(times, 95)),
                    "vs_dtw_scan": float(np.median(times)) / scan_p50,
                    "precision_at_10": float(np.mean(row["precision"])),
                    "dtw_computed": float(np.mean(row["computed"]))})
    return {"benchmark": "cascade", "preset": preset, "clips": clips, "queries": queries, "k": K, "seed": seed,
            "dataset": f"synthetic travel set ({', '.join(TRAVEL_SET_KINDS)})", "build_s": build_s,
            "dtw_lb_exact": exact, "features_ms_p50": 1e3 * float(np.median(features)),
            "note": "every method on the state vectors of the preset's feature; latencies start once the"
            " query's state vectors are computed (features_ms_p50, the same for every method), as in"
            " bench accuracy; the cascade's include its codebook (LBG) and both of its stages",
            "versions": library_versions("scipy", "dtaidistance", "ot"), "rows": out}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--clips", type=int, default=10_000, help="synthetic clips stored (default 10000)")
    parser.add_argument("--queries", type=int, default=20, help="query clips, not stored (default 20)")
    parser.add_argument("--preset", default="capture", help="the preset whose cascade is measured")
    parser.add_argument("--out", type=Path, default=Path("results") / "cascade", help="results folder")
    parser.add_argument("--json", action="store_true", help="print only the JSON document")


def command(args: argparse.Namespace) -> int:
    if args.clips < K + 1 or args.queries < 1:
        raise ConfigError(f"--clips must be more than {K} and --queries at least 1")
    document = run_cascade(args.clips, args.queries, args.preset)
    paths = write_results(document, args.out)
    if args.json:
        print(strict_json(document))
        return 0
    print(f"{document['clips']} synthetic clips, {document['queries']} queries, top {K}, preset {args.preset};"
          f" stored in {document['build_s']:.1f} s; query state vectors {document['features_ms_p50']:.2f} ms;"
          f" dtw-lb exact: {document['dtw_lb_exact']}")
    print(format_table(COLUMNS, document["rows"]))
    print(f"results written to {paths[0].parent}/ (results.json, results.csv)")
    return 0 if document["dtw_lb_exact"] else 1
