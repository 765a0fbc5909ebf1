"""``bench scale``: the back-ends side by side as the database grows, up to a million motions.

For each size N, synthetic codebooks (bench/codebooks.py) are generated once and every
back-end builds its index from them. The same queries (fresh codebooks from the same
generator) go to every back-end: a top-10 query and a threshold query whose radius is set per
query so that about 30 motions fall inside it. Every answer is checked against a float64
numpy brute force; the float32 numpy brute force (one matrix product against all codewords,
then per-motion reductions) is timed in the same run, and speed-ups are ratios of medians
from that one run. A back-end whose extrapolated cost at the next N exceeds the time budget
is skipped with the reason printed.
"""

from __future__ import annotations

import argparse
import gc
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bench.codebooks import LATENT, SMALLEST, make_codebooks
from bench.compare import backend_class_or_reason, versions
from bench.metrics import percentile_ms, same_ranking
from bench.references import hausdorff_to_every_motion, ranking, rss_bytes, squared_norms
from bench.report import failure_status, plot_available, progress_log, publish, write_results
from engine.codebook.distances import get_distance
from engine.errors import MotionError
from indexes import available_backends
from indexes.search import SearchStats

DEFAULT_SIZES = (30, 1_000, 10_000, 100_000, 1_000_000)
THRESHOLD_HITS = 30


@dataclass
class ScaleConfig:
    """What ``bench scale`` runs."""

    sizes: tuple[int, ...] = DEFAULT_SIZES
    dim: int = 48
    queries: int = 20
    k: int = 10
    backends: list[str] = field(default_factory=lambda: unsharded_backends())
    budget_s: float = 600.0
    threads: int = 1
    seed: int = 0
    latent: int = LATENT        # the synthetic codebooks' spectrum (bench/codebooks.py); no flag yet
    smallest: float = SMALLEST


def unsharded_backends() -> list[str]:
    """Every back-end but ``sharded``, which ``--backends sharded`` measures in a run of its own
    (bench/sharded_scale.py): beside its inner back-end, at sizes no process can hold twice."""
    return [name for name in available_backends() if name != "sharded"]


def references(data, queries) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[float]]:
    """Per query: the float64 brute-force distance to every stored codebook and their order
    (by distance, then id), and the time the float32 brute force took (what speed-ups are
    measured against)."""
    norms = squared_norms(data.vectors)
    reference, brute_s = [], []
    for i in range(queries.n_motions):
        q = queries.codebook(i)
        t = time.perf_counter()
        hausdorff_to_every_motion(q, data.vectors, data.offsets, norms, np.float32)
        brute_s.append(time.perf_counter() - t)
        exact = hausdorff_to_every_motion(q, data.vectors, data.offsets, norms, np.float64)
        reference.append((exact, ranking(exact, np.arange(data.n_motions))))
    return reference, brute_s


def run_scale(config: ScaleConfig, log=print, after_size=None) -> dict:
    """Run the scaling benchmark; returns the JSON-ready document. ``after_size(document)`` is
    called with the results so far after every size, so a long run that is stopped keeps them."""
    from threadpoolctl import threadpool_limits

    distance = get_distance("hausdorff")
    rows: list[dict] = []
    skipped: list[dict] = []
    last: dict[str, dict] = {}
    classes = {name: backend_class_or_reason(name) for name in config.backends}
    for name, cls in classes.items():
        if isinstance(cls, str):
            skipped.append({"backend": name, "n": None, "reason": cls})
            log(f"skipped {name}: {cls}")
    with threadpool_limits(limits=config.threads):
        for n in config.sizes:
            started = time.perf_counter()
            world = dict(seed=config.seed, latent=config.latent, smallest=config.smallest)
            data = make_codebooks(n, config.dim, **world)
            queries = make_codebooks(config.queries, config.dim, stream=1, **world)
            log(f"N={n}: {len(data.vectors)} codewords of {config.dim} dims generated in {time.perf_counter() - started:.1f} s")
            reference, brute_s = references(data, queries)
            brute_p50 = percentile_ms(brute_s, 50)
            rows.append({"n": n, "backend": "numpy-brute-force", "exact": True, "build_s": 0.0,
                         "memory_mb": data.vectors.nbytes / 2**20, "memory_ratio": 1.0,
                         "topk_ms_p50": brute_p50, "topk_ms_p95": percentile_ms(brute_s, 95),
                         "radius_ms_p50": brute_p50, "radius_ms_p95": percentile_ms(brute_s, 95),
                         "speedup_topk": 1.0, "speedup_radius": 1.0, "agreement": 1.0, "recall": 1.0})
            for name, cls in classes.items():
                if isinstance(cls, str):
                    continue
                reason = _too_slow(last.get(name), n, config)
                if reason:
                    skipped.append({"backend": name, "n": n, "reason": reason})
                    log(f"N={n}: skipped {name}: {reason}")
                    continue
                row = _measure(cls, data, queries, reference, distance, config, brute_p50)
                rows.append(row)
                last[name] = row
                log(f"N={n}: {name} built in {row['build_s']:.2f} s, top-{config.k} p50 {row['topk_ms_p50']:.2f} ms"
                    f" ({row['speedup_topk']:.1f}x brute force), agreement {row['agreement']:.3f}")
            del data, reference
            gc.collect()
            if after_size is not None:
                after_size(_document(config, rows, skipped))
    return _document(config, rows, skipped)


def _document(config: ScaleConfig, rows: list[dict], skipped: list[dict]) -> dict:
    return {"benchmark": "scale", "dataset": "synthetic-codebooks", "latent": config.latent,
            "smallest_singular_value": config.smallest, "dim": config.dim, "queries": config.queries,
            "k": config.k, "threshold_hits": THRESHOLD_HITS, "threads": config.threads, "sizes": list(config.sizes),
            "budget_s": config.budget_s, "versions": versions(), "rows": rows, "skipped": skipped}


def _too_slow(previous: dict | None, n: int, config: ScaleConfig) -> str | None:
    """Why a back-end is skipped at size n, extrapolating linearly from its last size."""
    if previous is None:
        return None
    growth = n / previous["n"]
    estimate = growth * (previous["build_s"] + config.queries * (previous["topk_ms_p50"] + previous["radius_ms_p50"]) / 1e3)
    if estimate > config.budget_s:
        return (f"estimated {estimate:.0f} s at N={n} (from {previous['build_s']:.1f} s build and"
                f" {previous['topk_ms_p50']:.0f} ms per query at N={previous['n']}) exceeds the {config.budget_s:.0f} s budget")
    return None


def threshold_radius(exact: np.ndarray, order: np.ndarray) -> float:
    """The radius of the threshold query: halfway between the 30th distance and the next one
    that differs from it (to a relative 1e-6), so no motion sits on the boundary even where
    distances tie (overlapping windows often share the pair of codewords that decides it)."""
    if len(order) <= THRESHOLD_HITS:
        return float(exact.max()) * 1.01
    boundary = float(exact[order[THRESHOLD_HITS - 1]])
    later = exact[order[THRESHOLD_HITS:]]
    beyond = later[later > boundary * (1 + 1e-6)]
    return (boundary + float(beyond[0])) / 2 if len(beyond) else float(exact.max()) * 1.01


def _measure(cls, data, queries, reference, distance, config: ScaleConfig, brute_p50: float) -> dict:
    gc.collect()
    rss_before = rss_bytes()
    started = time.perf_counter()
    index = cls(config.dim)
    index.build(data.items())
    build_s = time.perf_counter() - started
    memory = index.memory_bytes()  # what the index declares (numpy arrays it holds)
    rss_growth = rss_bytes() - rss_before  # what the process grew by (includes library internals)
    topk_s, radius_s, agree, found, work = [], [], 0, 0, []
    for i in range(queries.n_motions):
        q = queries.codebook(i)
        exact, order = reference[i]
        stats = SearchStats()
        t = time.perf_counter()
        best = index.top_k(q, config.k, distance, stats=stats)
        topk_s.append(time.perf_counter() - t)
        work.append((stats.candidates, stats.refined))
        radius = threshold_radius(exact, order)
        t = time.perf_counter()
        near = index.within(q, radius, distance)
        radius_s.append(time.perf_counter() - t)
        want_top = order[: config.k]
        want_near = order[exact[order] <= radius]
        following = order[config.k: config.k + 64]  # a run of equal distances the cut at k may split
        tied = following[np.isclose(exact[following], exact[want_top[-1]], rtol=1e-6, atol=0)] if len(want_top) \
            else following[:0]
        ok_top = same_ranking([m.distance for m in best], [m.motion_id for m in best], exact[want_top], want_top + 1,
                              rtol=1e-6, tied_after=tied + 1)
        ok_near = same_ranking([m.distance for m in near], [m.motion_id for m in near], exact[want_near], want_near + 1, rtol=1e-6)
        agree += ok_top and ok_near
        found += len({m.motion_id for m in best} & set((want_top + 1).tolist()))
    row = {"n": data.n_motions, "backend": cls.name, "exact": cls.capabilities.exact, "build_s": build_s,
           "build_codewords_per_s": len(data.vectors) / build_s if build_s else float("nan"),
           "memory_mb": memory / 2**20, "memory_ratio": memory / data.vectors.nbytes,
           "rss_growth_mb": rss_growth / 2**20, "rss_ratio": rss_growth / data.vectors.nbytes,
           "topk_ms_p50": percentile_ms(topk_s, 50), "topk_ms_p95": percentile_ms(topk_s, 95),
           "radius_ms_p50": percentile_ms(radius_s, 50), "radius_ms_p95": percentile_ms(radius_s, 95),
           "agreement": agree / queries.n_motions, "recall": found / (queries.n_motions * min(config.k, data.n_motions)),
           "topk_candidates_p50": float(np.median([c for c, _ in work])),
           "topk_refined_p50": float(np.median([r for _, r in work]))}
    row["speedup_topk"] = brute_p50 / row["topk_ms_p50"]
    row["speedup_radius"] = brute_p50 / row["radius_ms_p50"]
    del index
    return row


def plot_scale(document: dict, path: Path) -> Path | None:
    """Log-log plot of top-10 and threshold latency against N, one line per back-end."""
    if not plot_available():
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    names = sorted({r["backend"] for r in document["rows"]}, key=lambda b: (b != "numpy-brute-force", b))
    for ax, key, title in ((axes[0], "topk_ms_p50", f"top-{document['k']}"),
                           (axes[1], "radius_ms_p50", f"threshold (~{document['threshold_hits']} hits)")):
        for name in names:
            points = sorted((r["n"], r[key]) for r in document["rows"] if r["backend"] == name)
            style = "k--x" if name == "numpy-brute-force" else "-o"
            ax.plot([p[0] for p in points], [p[1] for p in points], style, label=name, markersize=4)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("motions in the database (N)")
        ax.set_title(f"{title}: median latency per query")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("ms (one thread)" if document["threads"] == 1 else f"ms ({document['threads']} threads)")
    axes[1].legend(fontsize=8)
    fig.savefig(path, bbox_inches="tight", dpi=144)
    plt.close(fig)
    return path


# -- command line ----------------------------------------------------------------------------
SCALE_COLUMNS = [
    ("n", "N", ""), ("backend", "backend", ""), ("exact", "exact", ""), ("build_s", "build s", ".2f"),
    ("build_codewords_per_s", "build cw/s", ".0f"),
    ("memory_ratio", "mem/raw", ".2f"), ("rss_ratio", "rss/raw", ".2f"), ("topk_ms_p50", "top-k p50 ms", ".2f"), ("topk_ms_p95", "p95", ".2f"),
    ("radius_ms_p50", "thr p50 ms", ".2f"), ("radius_ms_p95", "p95", ".2f"),
    ("speedup_topk", "top-k x", ".1f"), ("speedup_radius", "thr x", ".1f"), ("agreement", "agree", ".3f"),
    ("recall", "recall@k", ".3f"), ("topk_refined_p50", "refined", ".0f"),
]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``bench scale``."""
    parser.add_argument("--sizes", default=",".join(str(s) for s in DEFAULT_SIZES),
                        help="comma-separated database sizes (default 30,...,1000000)")
    parser.add_argument("--dim", type=int, default=48, help="codeword dimension (default 48)")
    parser.add_argument("--queries", type=int, default=20, help="queries per size (default 20)")
    parser.add_argument("-k", type=int, default=10, help="k of the top-k query (default 10)")
    parser.add_argument("--backends", help=f"comma-separated (default all: {','.join(unsharded_backends())});"
                        " 'sharded' alone runs the sharded back-end beside its inner one")
    parser.add_argument("--shards", default="1,2,4", help="with --backends sharded: shard counts (default 1,2,4)")
    parser.add_argument("--inner", default="fastscan", help="with --backends sharded: the inner back-end (default fastscan)")
    parser.add_argument("--budget-s", type=float, default=600.0,
                        help="skip a back-end whose estimated time at a size exceeds this (default 600)")
    parser.add_argument("--threads", type=int, default=1, help="BLAS/OpenMP threads per query (default 1)")
    parser.add_argument("--out", type=Path, default=Path("results") / "scale", help="results folder")
    parser.add_argument("--json", action="store_true", help="print only the JSON document")


def parse_sizes(text: str) -> tuple[int, ...]:
    """``--sizes``: comma-separated integers, sorted (MotionError otherwise)."""
    try:
        return tuple(sorted(int(s) for s in text.split(",") if s))
    except ValueError:
        raise MotionError(f"--sizes must be comma-separated integers, got {text!r}") from None


def command(args: argparse.Namespace) -> int:
    """Run ``bench scale`` from parsed flags; returns the exit code."""
    sizes = parse_sizes(args.sizes)
    if not sizes or min(sizes) < 1 or args.queries < 1 or args.k < 1 or args.dim < 1 or args.threads < 1:
        raise MotionError("--sizes, --queries, -k, --dim and --threads must be positive")
    backends = args.backends.split(",") if args.backends else unsharded_backends()
    if "sharded" in backends:
        return _sharded_command(args, sizes, backends)
    config = ScaleConfig(sizes=sizes, dim=args.dim, queries=args.queries, k=args.k, backends=backends,
                         budget_s=args.budget_s, threads=args.threads)
    document = run_scale(config, log=progress_log(args.json), after_size=lambda partial: write_results(partial, args.out))
    publish(document, args.out, as_json=args.json, tables=[(SCALE_COLUMNS, document["rows"])],
            header=f"bench scale: synthetic codebooks, D={config.dim}, {config.queries} queries per size, top-{config.k}"
            f" and threshold (~{THRESHOLD_HITS} hits), {config.threads} thread(s); "
            + ", ".join(f"{k} {v}" for k, v in document["versions"].items()),
            plot=lambda folder: plot_scale(document, folder / "latency-vs-n.png"))
    return failure_status((r["backend"] for r in document["rows"] if r["exact"] and r["agreement"] < 1.0),
                          "exact back-end(s) disagreed with brute force")


def _sharded_command(args: argparse.Namespace, sizes: tuple[int, ...], backends: list[str]) -> int:
    """``bench scale --backends sharded``: bench/sharded_scale.py's run, written and printed."""
    from bench.sharded_scale import plot_sharded, run_sharded_scale

    if backends != ["sharded"]:
        raise MotionError("--backends sharded runs alone (beside its inner back-end, --inner); got"
                          f" {','.join(backends)}")
    try:
        shards = sorted({int(s) for s in args.shards.split(",") if s})
    except ValueError:
        raise MotionError(f"--shards must be comma-separated integers, got {args.shards!r}") from None
    if not shards or min(shards) < 1 or args.threads != 1:
        raise MotionError("--shards must be positive, and --threads 1 (each shard searches on one thread)")
    if min(sizes) <= THRESHOLD_HITS:
        raise MotionError(f"--sizes must exceed {THRESHOLD_HITS} with --backends sharded (the radius query's hits)")
    document = run_sharded_scale(sizes, shards, inner=args.inner, dim=args.dim, queries=args.queries, k=args.k,
                                 log=progress_log(args.json), after_size=lambda partial: write_results(partial, args.out))
    publish(document, args.out, as_json=args.json, tables=[(SHARDED_COLUMNS, document["rows"])],
            header=f"bench scale --backends sharded: synthetic codebooks, D={args.dim}, {args.queries} queries,"
            f" inner {args.inner}, local Ray of {document['ray_cpus']:g} CPUs",
            plot=lambda folder: plot_sharded(document, folder / "sharded-latency.png"))
    return failure_status((r["backend"] for r in document["rows"] if r["agreement"] < 1.0),
                          "the sharded or inner back-end disagreed with brute force")


SHARDED_COLUMNS = [
    ("n", "N", ""), ("backend", "backend", ""), ("build_s", "build s", ".1f"), ("make_s", "draw s", ".1f"),
    ("memory_per_shard_mb", "MB/shard", ".0f"), ("rss_per_shard_mb", "RSS MB/shard", ".0f"),
    ("driver_rss_growth_mb", "driver +MB", ".0f"), ("topk_ms_p50", "top-k p50 ms", ".2f"),
    ("topk_ms_p50_before", "before", ".2f"), ("topk_ms_p50_after", "after", ".2f"),
    ("radius_ms_p50", "radius p50 ms", ".2f"), ("topk_shard_scan_ms_p50", "shard scan ms", ".2f"),
    ("roundtrip_ms_p50", "round trip ms", ".2f"), ("topk_vs_unsharded", "top-k x", ".2f"),
    ("radius_vs_unsharded", "radius x", ".2f"), ("agreement", "agree", ".3f"),
]
