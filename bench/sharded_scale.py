"""``bench scale --backends sharded``: the sharded back-end beside its inner back-end unsharded.

For each size N and each shard count, in one run: the inner back-end unsharded (built in this
process), then the sharded back-end with 1, 2, 4 ... shards (local Ray actors). Codebooks are
those of ``bench scale`` (bench/codebooks.py, the same world), drawn in blocks so that no
process ever holds a second copy: block ``b`` of ``B`` holds motions ``r * B + b + 1``, and with
``B`` a multiple of every shard count a block lies wholly on shard ``(b + 1) mod shards`` (the
back-end's ``id mod shards`` rule), so each shard draws only its own blocks, inside its actor
(:meth:`~indexes.sharded.ShardedIndex.build_parts`). The data are the same for every shard
count. Answers are checked against a float64 numpy brute force over the unsharded table; the
latencies (medians over every query, repeated) and the ratios to the unsharded back-end are
measured in the same run (the unsharded back-end is built and measured again after the sharded
ones, and the ratios are to the samples of both, since a machine's speed drifts over minutes
and the sharded and unsharded tables do not fit in memory together), and so are a query's round trip to the shards without the scan (a
call that does nothing on every shard at once, :meth:`~indexes.sharded.ShardedIndex.ping`) and
the slowest shard's own search time of each top-k (``last_scan_s``): what a query costs beyond
those two is the wait for a core. Memory: what each shard's index declares and its process's resident
set, and what this (driver) process grew by.
"""

from __future__ import annotations

import functools
import gc
import math
import time

import numpy as np

from bench.codebooks import make_codebooks
from bench.metrics import percentile_ms, same_ranking
from bench.references import hausdorff_to_every_motion, ranking, rss_bytes, squared_norms
from engine.codebook.distances import get_distance
from indexes.registry import backend_class
from indexes.search import SearchStats

BLOCK_MOTIONS = 50_000
"""Motions drawn at once (``make_codebooks``' own chunk): about 200 MB of codewords at D = 48."""
BLOCK_STREAM = 1000
"""Block ``b`` is ``make_codebooks``' stream ``BLOCK_STREAM + b`` (stream 1 is the queries')."""
REPEATS = 3
"""Times each query is asked: the median is over queries and repeats."""
THRESHOLD_HITS = 30
"""Motions inside the radius query's radius (as ``bench scale``)."""
BRUTE_ROWS = 500_000
"""Codewords the float64 brute force converts at once (200 MB): the driver's table is large."""


def block_count(n: int, shard_counts: list[int]) -> int:
    """Blocks for ``n`` motions: enough for ``BLOCK_MOTIONS`` each, a multiple of every shard count."""
    step = math.lcm(*shard_counts)
    return max(step, math.ceil(n / BLOCK_MOTIONS / step) * step)


def block_motions(n: int, blocks: int, block: int) -> np.ndarray:
    """The motion ids of ``block``: ``r * blocks + block + 1`` up to ``n``."""
    return np.arange(block + 1, n + 1, blocks, dtype=np.int64)


def make_part(shard: int, shards: int, *, n: int, blocks: int, dim: int, seed: int) -> tuple:
    """Shard ``shard``'s motions (every block whose ids fall to it), drawn here into one table."""
    mine = [b for b in range(blocks) if (b + 1) % shards == shard % shards]
    parts = [(block_motions(n, blocks, b), b) for b in mine]
    sizes = [make_codebooks_sizes(len(ids), dim, seed, BLOCK_STREAM + b) for ids, b in parts]
    total = int(sum(s.sum() for s in sizes))
    vectors = np.empty((total, dim), dtype=np.float32)
    offsets, ids_out, row = [0], [], 0
    for (ids, b), size in zip(parts, sizes):
        data = make_codebooks(len(ids), dim, seed, stream=BLOCK_STREAM + b)
        vectors[row: row + len(data.vectors)] = data.vectors
        offsets.extend((row + data.offsets[1:]).tolist())
        row += len(data.vectors)
        ids_out.append(ids)
        del data
    return np.concatenate(ids_out), vectors, np.array(offsets, dtype=np.int64)


def make_codebooks_sizes(count: int, dim: int, seed: int, stream: int) -> np.ndarray:
    """The codebook sizes ``make_codebooks(count, dim, seed, stream=stream)`` draws first."""
    return np.random.default_rng([seed, 1, stream]).integers(5, 41, size=count)


def _reference(queries, ids: np.ndarray, vectors: np.ndarray, offsets: np.ndarray) -> list[tuple]:
    """Per query: float64 Hausdorff to every motion (brute force), and the (distance, id) order."""
    norms = squared_norms(vectors, BRUTE_ROWS)
    out = []
    for i in range(queries.n_motions):
        exact = hausdorff_to_every_motion(queries.codebook(i), vectors, offsets, norms, np.float64, BRUTE_ROWS)
        out.append((exact, ranking(exact, ids)))
    return out


def _measure(index, queries, ids: np.ndarray, reference: list[tuple], k: int, earlier: dict | None = None) -> dict:
    """Latencies (medians over every query, repeated) and agreement with the reference. With
    ``earlier`` (a result of this function on the same data), the latencies pool its samples
    with these: the unsharded back-end measured before and after the sharded ones."""
    distance = get_distance("hausdorff")
    topk_s, radius_s, agree, refined, scan_s = [], [], 0, [], []
    for i in range(queries.n_motions):
        q = queries.codebook(i)
        exact, order = reference[i]
        radius = float(exact[order[THRESHOLD_HITS - 1]] + exact[order[THRESHOLD_HITS]]) / 2
        for _ in range(REPEATS):
            stats = SearchStats()
            t = time.perf_counter()
            best = index.top_k(q, k, distance, stats=stats)
            topk_s.append(time.perf_counter() - t)
            if hasattr(index, "last_scan_s"):  # sharded: the slowest shard's own search
                scan_s.append(max(index.last_scan_s))
            t = time.perf_counter()
            near = index.within(q, radius, distance)
            radius_s.append(time.perf_counter() - t)
        refined.append(stats.refined)
        want_top, want_near = order[:k], order[exact[order] <= radius]
        agree += (same_ranking([m.distance for m in best], [m.motion_id for m in best], exact[want_top],
                               ids[want_top], rtol=1e-6)
                  and same_ranking([m.distance for m in near], [m.motion_id for m in near], exact[want_near],
                                   ids[want_near], rtol=1e-6))
    result = {"topk_ms_p50_this": percentile_ms(topk_s, 50), "agreement": agree / queries.n_motions,
              "topk_refined_p50": float(np.median(refined)), "_topk_s": topk_s, "_radius_s": radius_s}
    if earlier is not None:
        topk_s, radius_s = earlier["_topk_s"] + topk_s, earlier["_radius_s"] + radius_s
        result["agreement"] = min(result["agreement"], earlier["agreement"])
    result.update({"topk_ms_p50": percentile_ms(topk_s, 50), "topk_ms_p95": percentile_ms(topk_s, 95),
                   "radius_ms_p50": percentile_ms(radius_s, 50), "radius_ms_p95": percentile_ms(radius_s, 95),
                   **({"topk_shard_scan_ms_p50": percentile_ms(scan_s, 50)} if scan_s else {})})
    return result


def _public(measured: dict) -> dict:
    """A measurement without its raw samples (kept only to pool with a later one)."""
    return {key: value for key, value in measured.items() if not key.startswith("_") and key != "topk_ms_p50_this"}


def _roundtrip_ms(index, calls: int) -> float:
    """Median milliseconds of :meth:`~indexes.sharded.ShardedIndex.ping`: a call to every shard
    at once that does no work, what each query pays before any scan."""
    times = []
    for _ in range(calls):
        started = time.perf_counter()
        index.ping()
        times.append(time.perf_counter() - started)
    return percentile_ms(times, 50)


def _unsharded(n: int, maker, inner: str, query_set, k: int, log, reference=None, earlier=None) -> tuple:
    """Draw the codebooks, build ``inner`` from them in this process and measure it; returns
    ``(row, measurement, motion ids, reference)``. The brute-force reference is computed here
    unless given; ``earlier`` is pooled with this measurement (:func:`_measure`)."""
    from threadpoolctl import threadpool_limits

    gc.collect()
    rss_before = rss_bytes()
    started = time.perf_counter()
    ids, vectors, offsets = maker(0, 1)
    made_s = time.perf_counter() - started
    raw = vectors.nbytes
    log(f"N={n}: {len(vectors)} codewords of {vectors.shape[1]} dims ({raw / 2**30:.2f} GiB) drawn in {made_s:.0f} s")
    with threadpool_limits(limits=1):
        started = time.perf_counter()
        index = backend_class(inner)(vectors.shape[1])
        index.build_arrays(ids, vectors, offsets)  # the index keeps `vectors` as its table: one copy
        build_s = time.perf_counter() - started
        if reference is None:
            reference = _reference(query_set, ids, vectors, offsets)
            log(f"N={n}: brute-force reference of {query_set.n_motions} queries done")
        measured = _measure(index, query_set, ids, reference, k, earlier)
    growth = (rss_bytes() - rss_before) / 2**20
    row = {"n": n, "backend": inner, "shards": 0, "build_s": build_s, "make_s": made_s,
           "memory_mb": index.memory_bytes() / 2**20, "memory_per_shard_mb": index.memory_bytes() / 2**20,
           "rss_per_shard_mb": growth, "driver_rss_growth_mb": growth, "raw_mb": raw / 2**20, **_public(measured)}
    log(f"N={n}: {inner} built in {build_s:.0f} s, top-{k} p50 {measured['topk_ms_p50_this']:.1f} ms,"
        f" agreement {measured['agreement']:.3f}")
    del index, vectors, offsets
    gc.collect()
    return row, measured, ids, reference


def run_sharded_scale(sizes, shard_counts: list[int], *, inner: str = "fastscan", dim: int = 48, queries: int = 10,
                      k: int = 10, seed: int = 0, log=print, after_size=None) -> dict:
    """The measurements of the module docstring; returns the JSON-ready document."""
    from indexes.sharded.cluster import connect
    from indexes.sharded.driver import ShardedIndex

    ray = connect()
    cpus = ray.cluster_resources().get("CPU", 1.0)
    rows: list[dict] = []
    for n in sizes:
        blocks = block_count(n, shard_counts)
        query_set = make_codebooks(queries, dim, seed, stream=1)
        maker = functools.partial(make_part, n=n, blocks=blocks, dim=dim, seed=seed)
        baseline, first, ids, reference = _unsharded(n, maker, inner, query_set, k, log)
        rows.append(baseline)
        sharded_rows = []
        for shards in shard_counts:
            rss_before = rss_bytes()
            started = time.perf_counter()
            sharded = ShardedIndex(dim, inner=inner, shards=shards, shard_cpus=min(1.0, cpus / shards))
            reports = sharded.build_parts(maker)
            wall_s = time.perf_counter() - started
            memory = sharded.shard_memory()
            row = {"n": n, "backend": f"sharded-{shards}", "shards": shards,
                   "build_s": max(r["build_s"] for r in reports), "make_s": max(r["make_s"] for r in reports),
                   "wall_s": wall_s, "memory_mb": sum(m["index_bytes"] for m in memory) / 2**20,
                   "memory_per_shard_mb": max(m["index_bytes"] for m in memory) / 2**20,
                   "rss_per_shard_mb": max(m["rss_bytes"] for m in memory) / 2**20,
                   "driver_rss_growth_mb": (rss_bytes() - rss_before) / 2**20, "raw_mb": baseline["raw_mb"],
                   "shard_cpus": sharded.options["shard_cpus"],
                   **_public(_measure(sharded, query_set, ids, reference, k)),
                   "roundtrip_ms_p50": _roundtrip_ms(sharded, queries * REPEATS)}
            sharded_rows.append(row)
            log(f"N={n}: {shards} shard(s) built in {row['build_s']:.0f} s (wall {wall_s:.0f} s), top-{k} p50"
                f" {row['topk_ms_p50']:.1f} ms (shard scan {row['topk_shard_scan_ms_p50']:.2f} ms, round trip"
                f" {row['roundtrip_ms_p50']:.2f} ms), radius p50 {row['radius_ms_p50']:.1f} ms,"
                f" {row['rss_per_shard_mb']:.0f} MB a shard, agreement {row['agreement']:.3f}")
            sharded.close()
            del sharded
            gc.collect()
        # the unsharded back-end again, after the sharded ones: this machine's speed drifts over
        # minutes, so the ratios are to the samples of both runs, which bracket the sharded ones
        _, after, _, _ = _unsharded(n, maker, inner, query_set, k, log, reference=reference, earlier=first)
        baseline.update({key: after[key] for key in ("topk_ms_p50", "topk_ms_p95", "radius_ms_p50", "radius_ms_p95",
                                                     "agreement")},
                        topk_ms_p50_before=first["topk_ms_p50_this"], topk_ms_p50_after=after["topk_ms_p50_this"])
        for row in sharded_rows:
            row["topk_vs_unsharded"] = row["topk_ms_p50"] / baseline["topk_ms_p50"]
            row["radius_vs_unsharded"] = row["radius_ms_p50"] / baseline["radius_ms_p50"]
            log(f"N={n}: {row['shards']} shard(s) top-{k} {row['topk_vs_unsharded']:.2f}x unsharded"
                f" ({baseline['topk_ms_p50']:.1f} ms: {first['topk_ms_p50_this']:.1f} before,"
                f" {after['topk_ms_p50_this']:.1f} after)")
        rows.extend(sharded_rows)
        del reference, ids
        gc.collect()
        if after_size is not None:
            after_size(_document(sizes, shard_counts, inner, dim, queries, k, cpus, rows))
    return _document(sizes, shard_counts, inner, dim, queries, k, cpus, rows)


def _document(sizes, shard_counts, inner, dim, queries, k, cpus, rows) -> dict:
    from bench.compare import versions

    return {"benchmark": "scale-sharded", "dataset": "synthetic-codebooks", "inner": inner, "dim": dim,
            "queries": queries, "repeats": REPEATS, "k": k, "threshold_hits": THRESHOLD_HITS, "sizes": list(sizes),
            "shards": list(shard_counts), "ray_cpus": cpus, "versions": versions(), "rows": rows}


def plot_sharded(document: dict, path) -> object:
    """Top-k and radius latency against the shard count, one line per size (0 = unsharded)."""
    from bench.report import plot_available

    if not plot_available():
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, key, title in ((axes[0], "topk_ms_p50", f"top-{document['k']}"),
                           (axes[1], "radius_ms_p50", f"radius (~{document['threshold_hits']} hits)")):
        for n in document["sizes"]:
            rows = [r for r in document["rows"] if r["n"] == n]
            base = next(r for r in rows if r["shards"] == 0)
            points = [(r["shards"], r[key]) for r in rows if r["shards"]]
            line, = ax.plot([p[0] for p in points], [p[1] for p in points], "-o", label=f"N={n:,} sharded")
            ax.axhline(base[key], color=line.get_color(), linestyle="--", label=f"N={n:,} {document['inner']} unsharded")
        ax.set_xscale("log", base=2)
        ax.set_xticks(document["shards"], [str(s) for s in document["shards"]])
        ax.set_xlabel(f"shards (local Ray, {document['ray_cpus']:g} CPUs)")
        ax.set_title(f"{title}: median latency per query")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("ms")
    axes[1].legend(fontsize=7)
    fig.savefig(path, bbox_inches="tight", dpi=144)
    plt.close(fig)
    return path


# -- the model (docs/scaling.md): extrapolated from a run's measurements, not measured ----------
def model(document: dict, windows: float = 1e8, machines: int = 32, cores: int = 2,
          memory_gib: float = 24.0) -> dict:
    """Expected top-k latency and memory of ``windows`` codebooks on ``machines`` machines of
    ``cores`` cores (one shard a core), from a run of :func:`run_sharded_scale`. A MODEL, with
    its inputs: bytes a codebook from the largest measured shards; the inner back-end's scan
    time as ``a + b * motions`` fitted to its unsharded rows; how much slower a shard's scan is
    while every core of its machine scans (the 2-shard rows' slowest shard scan against the
    fitted scan of N/2, median over sizes: the cores share the machine's memory); a query's
    fixed cost (merge, Python) as the median of sharded-1 minus unsharded at the same N; the
    driver's cost of each further shard as the slope of the round trip without a scan against
    the shard count; memory as lines fitted to the shards' index bytes and resident sets
    against the codebooks they hold."""
    rows = document["rows"]
    inner = sorted((r for r in rows if r["shards"] == 0), key=lambda r: r["n"])
    sizes = np.array([r["n"] for r in inner], dtype=float)
    scan = np.array([r["topk_ms_p50"] for r in inner])
    slope, intercept = np.polyfit(sizes, scan, 1) if len(sizes) > 1 else (scan[0] / sizes[0], 0.0)

    def scan_ms(motions: float) -> float:
        return float(intercept + slope * motions)

    by = {(r["n"], r["shards"]): r for r in rows}
    fixed = float(np.median([by[(n, 1)]["topk_ms_p50"] - by[(n, 0)]["topk_ms_p50"] for n in sizes if (n, 1) in by]))
    shared = [by[(n, cores)]["topk_shard_scan_ms_p50"] / scan_ms(n / cores) for n in sizes if (n, cores) in by]
    slowdown = float(max(1.0, np.median(shared))) if shared else 1.0
    sharded = [r for r in rows if r["shards"]]
    trips = [(r["shards"], r["roundtrip_ms_p50"]) for r in sharded]
    per_shard = float(max(0.0, np.polyfit(*zip(*trips), 1)[0])) if len({s for s, _ in trips}) > 1 else 0.0
    held = np.array([r["n"] / r["shards"] for r in sharded])
    index_fit = np.polyfit(held, [r["memory_per_shard_mb"] * 2**20 for r in sharded], 1)
    rss_fit = np.polyfit(held, [r["rss_per_shard_mb"] * 2**20 for r in sharded], 1)  # slope: a codebook; intercept: a process
    shards = machines * cores
    per_shard_windows = windows / shards
    latency = scan_ms(per_shard_windows) * slowdown + fixed + (shards - 1) * per_shard
    per_codebook, rss_per_codebook = float(index_fit[0]), float(rss_fit[0])
    return {"model": True, "note": "extrapolated from the measured rows, not measured", "windows": windows,
            "machines": machines, "cores_per_machine": cores, "shards": shards, "windows_per_shard": per_shard_windows,
            "scan_ms_fit": {"intercept_ms": float(intercept), "ms_per_million": float(slope * 1e6)},
            "fixed_ms_per_query": fixed, "driver_ms_per_further_shard": per_shard,
            "scan_slowdown_all_cores_busy": slowdown,
            "index_bytes_per_codebook": per_codebook, "rss_bytes_per_codebook": rss_per_codebook,
            "topk_ms": latency, "scan_ms_per_shard": scan_ms(per_shard_windows) * slowdown,
            "shard_process_bytes": float(rss_fit[1]),
            "index_gib_per_machine": per_codebook * windows / machines / 2**30,
            "rss_gib_per_machine": (rss_per_codebook * windows / machines + cores * float(rss_fit[1])) / 2**30,
            "fits_in_gib": memory_gib}


if __name__ == "__main__":  # python -m bench.sharded_scale RESULTS.json: the model beside the results
    import json
    import sys
    from pathlib import Path

    results = Path(sys.argv[1])
    modelled = model(json.loads(results.read_text()))
    (results.parent / "model.json").write_text(json.dumps(modelled, indent=2) + "\n")
    print(json.dumps(modelled, indent=2))
