"""``bench segments``: segment search inside long takes, with planted ground truth, then at scale.

**Planted segments.** Long takes are chained from source clips: each source contributes one
stretch of ``window_s`` seconds (a clip shorter than that is looped, as a cyclic movement
repeats), resampled onto the keyframe step of the database, with a linear blend of
``blend_s`` seconds at every seam; where each stretch sits in its take is recorded. Two
sources: the synthetic kinds of ``engine/synthetic.py`` and, when ``--data`` names a folder,
labelled real clips (the Bandai Namco files of ``../shared/data``, their content by
``--label-pattern``). Each seam blends over ``blend_s`` plus a random share of a hop, so the
planted stretches start anywhere relative to the window grid. The takes go into a database that keeps windows; every query is a
stretch of ``window_s`` seconds of *another* clip of a planted content (another seed, or
another actor style for the real clips), never one that went into a take. Measured per
query (``query_segments``, one hit per take): whether the top hit's window is centred in a
planted stretch of the query's content (top-1 content accuracy), its time error (the
distance between the hit's start and that stretch's start: half a hop is what the window grid
allows), P@k over the first ``k`` hits by the same rule, and latency; and the size of the
window index.

**Scale.** Window codebooks made directly (quantizing a million windows would measure the
quantizer): synthetic takes are chains of the synthetic codebooks of ``bench scale``
(:mod:`bench.codebooks`), each take's codewords one stream, and a window is a stretch of 4 to 12
consecutive codewords starting every 2, so neighbouring windows share most of their
codewords, as overlapping windows of one take do. Every back-end builds its index from them
and answers the same top-k and threshold queries (fresh windows of other takes), checked
against a float64 numpy brute force over all window codebooks, with the float32 numpy brute
force timed in the same run: the measuring of ``bench scale`` (:mod:`bench.scale`), reused
(its ``_measure`` and ``_too_slow``, whose rows and skip rule are the same here).
"""

from __future__ import annotations

import argparse
import gc
import re
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bench.codebooks import CodebookSet, make_codebooks
from bench.compare import backend_class_or_reason, versions
from bench.metrics import percentile_ms
from bench.report import failure_status, plot_available, progress_log, publish, write_results
from bench.scale import THRESHOLD_HITS, ScaleConfig, _measure, _too_slow, parse_sizes, references
from engine import progress
from engine.codebook.distances import get_distance
from engine.errors import MotionError
from engine.motion import Motion
from indexes import available_backends

BLEND_S = 0.2
"""Shortest seam blend: about the transition a motion editor leaves between two clips (each
seam adds a random share of a hop, so planted stretches do not start on the window grid)."""
SEGMENTS_PER_TAKE = 8
"""Planted stretches per take: a take of about 18 s, long beside a 2 s window."""
DEFAULT_SIZES = (10_000, 100_000, 1_000_000)
WINDOW_CODEWORDS = (4, 12)
"""Codewords of one synthetic window, inclusive: what 12-24 keyframes of a 2 s window quantize to."""
WINDOW_HOP_CODEWORDS = 2
"""Codewords between the starts of neighbouring synthetic windows (a 2 s window every 0.5 s
shares three quarters of its keyframes with the next)."""
SEGMENTS_PER_SCALE_TAKE = 16
"""Synthetic codebooks chained into one scale take."""
SCALE_BUDGET_S = 900.0
"""Time a back-end may take at one size (estimated from the size before) before it is skipped."""


# -- takes ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Source:
    """One stretch to plant or to query with: its content label and its motion."""

    label: str
    motion: Motion


@dataclass(frozen=True)
class Planted:
    """Where a planted stretch sits: in take ``take`` (its database id), from ``start_s`` to ``end_s``."""

    take: int
    label: str
    start_s: float
    end_s: float


def _unwrapped(angles_deg: np.ndarray) -> np.ndarray:
    return np.rad2deg(np.unwrap(np.deg2rad(angles_deg), axis=0))


def stretch(motion: Motion, length_s: float, step_s: float, offset_s: float = 0.0) -> np.ndarray:
    """The poses of ``motion`` every ``step_s`` over ``length_s`` seconds from ``offset_s``
    (looped when the motion is shorter: a cycle repeats), angles unwrapped and interpolated."""
    times = np.asarray(motion.times_s) - motion.times_s[0]
    angles = _unwrapped(motion.angles_deg)
    period = float(times[-1]) + (float(np.median(np.diff(times))) if len(times) > 1 else step_s)
    grid = offset_s + step_s * np.arange(int(round(length_s / step_s)) + 1)
    phase = np.mod(grid, period) if period > 0 else np.zeros_like(grid)
    # a loop closes from the last pose back to the first over one keyframe gap
    knots = np.r_[times, period]
    values = np.vstack([angles, angles[:1] + np.round((angles[-1:] - angles[:1]) / 360.0) * 360.0])
    return np.stack([np.interp(phase, knots, values[:, c]) for c in range(values.shape[1])], axis=1)


def chain(pieces: list[np.ndarray], step_s: float, blends_s: list[float]) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """Poses of pieces chained with linear blends between them (``blends_s[i]`` seconds before
    piece ``i + 1``), and where each piece sits (start and end time)."""
    parts, spans, frame = [], [], 0
    for number, piece in enumerate(pieces):
        if number:
            blend = max(1, int(round(blends_s[number - 1] / step_s)))
            previous, following = parts[-1][-1], piece[0]
            turn = following - previous
            turn -= 360.0 * np.round(turn / 360.0)  # the short way round
            weights = np.arange(1, blend + 1)[:, None] / (blend + 1)
            parts.append(previous + weights * turn)
            frame += blend
        parts.append(piece)
        spans.append((frame * step_s, (frame + len(piece) - 1) * step_s))
        frame += len(piece)
    return np.vstack(parts), spans


def take_motion(sources: list[Source], number: int, step_s: float, window_s: float, blends_s: list[float],
                offsets: list[float]) -> tuple[Motion, list[tuple[str, float, float]]]:
    """One take chained from ``sources`` (each cut at its offset), and its planted stretches."""
    pieces = [stretch(s.motion, window_s, step_s, o) for s, o in zip(sources, offsets)]
    poses, spans = chain(pieces, step_s, blends_s)
    skeleton = sources[0].motion.skeleton
    motion = Motion(skeleton=skeleton, times_s=step_s * np.arange(len(poses)), angles_deg=poses,
                    name=f"take-{number:03d}", label="take", source=f"bench:take:{number}")
    return motion, [(s.label, a, b) for s, (a, b) in zip(sources, spans)]


def query_motion(source: Source, window_s: float, step_s: float, offset_s: float) -> Motion:
    """A query: ``window_s`` seconds of a clip, on the database's keyframe step."""
    poses = stretch(source.motion, window_s, step_s, offset_s)
    return Motion(skeleton=source.motion.skeleton, times_s=step_s * np.arange(len(poses)), angles_deg=poses,
                  name=source.motion.name, label=source.label)


# -- the planted sources ------------------------------------------------------------------------
def synthetic_sources(takes: int, seed: int) -> tuple[list[Source], list[Source]]:
    """Clips of the paper's synthetic kinds (walk, run, jump, kick): those to plant (``takes *
    SEGMENTS_PER_TAKE``) and, with other seeds, one query clip per planted stretch. The travel
    kinds (walking back or sideways, turning) are left out: they differ from a walk
    by where the body goes, which the paper's joint-angle feature leaves out by design."""
    from engine.synthetic import KINDS, generate

    kinds = KINDS
    rng = np.random.default_rng([seed, 16])
    count = takes * SEGMENTS_PER_TAKE
    labels = [kinds[i] for i in rng.integers(0, len(kinds), size=count)]
    planted = [Source(k, generate(k, 10_000 + seed * 1000 + i)) for i, k in enumerate(labels)]
    queries = [Source(k, generate(k, 50_000 + seed * 1000 + i)) for i, k in enumerate(labels)]
    return planted, queries


def real_sources(folder: Path, pattern: str, step_s: float) -> tuple[list[Source], list[Source]]:
    """Labelled clips of a folder: per content, half its clips (the first styles by name) to
    plant and the other half to query with; clips shorter than a window are looped."""
    from engine.settings import FeatureSpec, KeyframeSpec
    from engine.ingest import load_motion

    regex = re.compile(pattern)
    by_label: dict[str, list[Path]] = {}
    for path in sorted(folder.glob("*.bvh")):
        found = regex.search(path.name)
        if found:
            by_label.setdefault(found.group(1), []).append(path)
    if not by_label:
        raise MotionError(f"no .bvh file in {folder} has a label by {pattern!r}")
    planted, queries = [], []
    with progress.progress(sum(len(v) for v in by_label.values()), "reading clips") as bar:
        for label, paths in sorted(by_label.items()):
            half = max(1, len(paths) // 2)
            for number, path in enumerate(paths):
                motion, _ = load_motion(path, keyframes=KeyframeSpec(step_s=step_s), feature=FeatureSpec("angles"),
                                        label=label)
                (planted if number < half else queries).append(Source(label, motion))
                bar.update(1)
    return planted, queries


# -- the planted benchmark ---------------------------------------------------------------------
@dataclass
class PlantedConfig:
    """What the planted part runs."""

    takes: int = 12
    window_s: float = 2.0
    hop_s: float = 0.5
    blend_s: float = BLEND_S
    k: int = 5
    seed: int = 0
    backend: str = "fastscan"
    preset: str = "paper"


def _middle(motion: Motion, window_s: float) -> float:
    """Where a window of ``window_s`` starts to sit in the middle of ``motion`` (0 when it is shorter)."""
    return max(0.0, (motion.duration_s - window_s) / 2)


def run_planted(name: str, planted: list[Source], queries: list[Source], config: PlantedConfig, log=print) -> dict:
    """Plant ``planted`` in takes, query with ``queries``; returns the row of measurements."""
    from engine.settings import SegmentSettings, Settings
    from engine.database import MotionDatabase

    settings = replace(Settings(preset=config.preset).with_preset(), backend=config.backend,
                       segments=SegmentSettings(windows=True, window_s=config.window_s, hop_s=config.hop_s))
    step_s = settings.keyframes.step_s
    rng = np.random.default_rng([config.seed, 17])
    order = rng.permutation(len(planted))
    takes, truth = [], []
    for number in range(0, len(order), SEGMENTS_PER_TAKE):
        chosen = [planted[i] for i in order[number: number + SEGMENTS_PER_TAKE]]
        offsets = [_middle(s.motion, config.window_s) for s in chosen]
        # each seam blends over blend_s plus up to a hop more, so the planted stretches start
        # anywhere on the window grid, not on it
        blends = (config.blend_s + rng.uniform(0, config.hop_s, size=len(chosen))).tolist()
        motion, spans = take_motion(chosen, len(takes), step_s, config.window_s, blends, offsets)
        takes.append(motion)
        truth.append(spans)
    started = time.perf_counter()
    with MotionDatabase.open(":memory:", settings) as db:
        with progress.progress(len(takes), f"windowing {name} takes") as bar:
            ids = db.add_many(takes, progress=bar.update)
        build_s = time.perf_counter() - started
        stretches = [Planted(take_id, label, a, b) for take_id, spans in zip(ids, truth) for label, a, b in spans]
        by_take: dict[int, list[Planted]] = {}
        for item in stretches:
            by_take.setdefault(item.take, []).append(item)
        contents = {s.label for s in stretches}
        usable = [q for q in queries if q.label in contents]
        log(f"{name}: {len(takes)} takes of {len(takes[0].times_s) * step_s:.0f} s, {db.store.window_count()} windows,"
            f" {len(usable)} queries")
        correct, errors, precisions, latencies = 0, [], [], []
        with progress.progress(len(usable), f"querying {name}") as bar:
            for source in usable:
                query = query_motion(source, config.window_s, step_s, _middle(source.motion, config.window_s))
                began = time.perf_counter()
                result = db.query_segments(query, k=config.k)
                latencies.append(time.perf_counter() - began)
                judged = [_judge(hit, by_take, source.label) for hit in result.hits]
                if judged and judged[0] is not None:
                    correct += 1
                    errors.append(abs(result.hits[0].start_s - judged[0].start_s))
                precisions.append(sum(j is not None for j in judged) / config.k)
                bar.update(1)
        index = db.segments.cache.index
        row = {"dataset": name, "preset": config.preset, "backend": config.backend, "takes": len(takes), "planted": len(stretches),
               "contents": len(contents), "windows": db.store.window_count(), "queries": len(usable),
               "top1_content_accuracy": correct / len(usable) if usable else float("nan"),
               "median_time_error_s": float(np.median(errors)) if errors else float("nan"),
               "half_hop_s": config.hop_s / 2, f"p_at_{config.k}": float(np.mean(precisions)) if precisions else float("nan"),
               "query_ms_p50": percentile_ms(latencies, 50), "query_ms_p95": percentile_ms(latencies, 95),
               "window_index_mb": index.memory_bytes() / 2**20 if index is not None else 0.0,
               "window_codewords": len(index) if index is not None else 0, "ingest_s": build_s}
    log(f"{name}: top-1 content {row['top1_content_accuracy']:.3f}, median time error {row['median_time_error_s']:.3f} s"
        f" (half a hop {config.hop_s / 2:.3f} s), P@{config.k} {row[f'p_at_{config.k}']:.3f}, {row['query_ms_p50']:.2f} ms")
    return row


def _judge(hit, by_take: dict[int, list[Planted]], label: str) -> Planted | None:
    """The planted stretch of ``label`` the hit's window is centred in (None: another content,
    or a seam)."""
    centre = (hit.start_s + hit.end_s) / 2
    for item in by_take.get(hit.id, []):
        if item.label == label and item.start_s <= centre <= item.end_s:
            return item
    return None


# -- the scale benchmark -----------------------------------------------------------------------
def window_codebooks(n_windows: int, dim: int, seed: int, stream: int = 0) -> CodebookSet:
    """``n_windows`` synthetic window codebooks (see the module docstring); ``labels`` holds
    the take of each window, windows of one take being consecutive."""
    low, high = WINDOW_CODEWORDS
    mean_stream = 22  # codewords of one synthetic codebook, on average (bench/codebooks.py)
    take_windows = SEGMENTS_PER_SCALE_TAKE * mean_stream // WINDOW_HOP_CODEWORDS
    n_takes = -(-n_windows // max(1, take_windows - high))
    books = make_codebooks(n_takes * SEGMENTS_PER_SCALE_TAKE, dim, seed, stream=stream)
    rng = np.random.default_rng([seed, 18, stream])
    starts, sizes, takes = [], [], []
    for take in range(n_takes):
        first = int(books.offsets[take * SEGMENTS_PER_SCALE_TAKE])
        last = int(books.offsets[(take + 1) * SEGMENTS_PER_SCALE_TAKE])
        begin = np.arange(first, last - high + 1, WINDOW_HOP_CODEWORDS)
        starts.append(begin)
        sizes.append(rng.integers(low, high + 1, size=len(begin)))
        takes.append(np.full(len(begin), take))
        if sum(len(s) for s in starts) >= n_windows:
            break
    starts = np.concatenate(starts)[:n_windows]
    sizes = np.concatenate(sizes)[:n_windows]
    takes = np.concatenate(takes)[:n_windows]
    offsets = np.zeros(len(starts) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    rows = np.repeat(starts - offsets[:-1], sizes) + np.arange(int(offsets[-1]))
    return CodebookSet(np.ascontiguousarray(books.vectors[rows]), offsets, takes)


def backend_variant(spec: str):
    """The class of back-end ``spec`` (``NAME`` or ``NAME:option=value:...``, e.g.
    ``fastscan:group_size=128``: the back-end with other options, measured as its own row), or
    the reason it cannot be used (a string)."""
    name, *options = spec.split(":")
    cls = backend_class_or_reason(name)
    if isinstance(cls, str) or not options:
        return cls
    values = {}
    for option in options:
        key, _, text = option.partition("=")
        try:
            values[key] = int(text)
        except ValueError:
            try:
                values[key] = float(text)
            except ValueError:
                raise MotionError(f"--backends {spec!r}: option {option!r} is not KEY=NUMBER") from None
    try:
        cls(2, **values)
    except (TypeError, ValueError) as exc:
        raise MotionError(f"--backends {spec!r}: {exc}") from None

    def __init__(self, dim: int, **given) -> None:
        cls.__init__(self, dim, **{**values, **given})

    return type(cls.__name__, (cls,), {"__init__": __init__, "name": spec})


def run_scale(config: ScaleConfig, log=print, after_size=None) -> list[dict]:
    """Every back-end on ``config.sizes`` windows (one thread); rows as ``bench scale`` makes them."""
    from threadpoolctl import threadpool_limits

    distance = get_distance("hausdorff")
    rows, last = [], {}
    classes = {name: backend_variant(name) for name in config.backends}
    with threadpool_limits(limits=1):
        for n in config.sizes:
            started = time.perf_counter()
            data = window_codebooks(n, config.dim, config.seed)
            queries = window_codebooks(config.queries, config.dim, config.seed, stream=1)
            pick = np.random.default_rng([config.seed, 19]).permutation(queries.n_motions)[: config.queries]
            queries = CodebookSet(np.concatenate([queries.codebook(int(i)) for i in pick]),
                                  np.r_[0, np.cumsum([len(queries.codebook(int(i))) for i in pick])], queries.labels[pick])
            log(f"N={n} windows: {len(data.vectors)} codewords generated in {time.perf_counter() - started:.1f} s")
            reference, brute_s = references(data, queries)
            brute_p50 = percentile_ms(brute_s, 50)
            rows.append({"n": n, "backend": "numpy-brute-force", "exact": True, "build_s": 0.0,
                         "memory_ratio": 1.0, "topk_ms_p50": brute_p50, "radius_ms_p50": brute_p50,
                         "agreement": 1.0, "raw_codeword_mb": data.vectors.nbytes / 2**20})
            for name, cls in classes.items():
                if isinstance(cls, str):
                    log(f"skipped {name}: {cls}")
                    continue
                reason = _too_slow(last.get(name), n, config)
                if reason:
                    log(f"N={n}: skipped {name}: {reason}")
                    rows.append({"n": n, "backend": name, "skipped": reason})
                    continue
                row = _measure(cls, data, queries, reference, distance, config, brute_p50)
                row["raw_codeword_mb"] = data.vectors.nbytes / 2**20
                row["build_windows_per_s"] = n / row["build_s"] if row["build_s"] else float("nan")
                rows.append(row)
                last[name] = row
                log(f"N={n}: {name} built in {row['build_s']:.1f} s, top-{config.k} p50 {row['topk_ms_p50']:.2f} ms,"
                    f" radius p50 {row['radius_ms_p50']:.2f} ms, memory {row['memory_ratio']:.2f}x raw,"
                    f" agreement {row['agreement']:.3f}")
            del data, reference
            gc.collect()
            if after_size is not None:
                after_size(rows)
    return rows


# -- the document and its plot -----------------------------------------------------------------
def document(planted: list[dict], scale: list[dict], planted_config: PlantedConfig,
             scale_config: ScaleConfig | None) -> dict:
    return {"benchmark": "segments", "window_s": planted_config.window_s, "hop_s": planted_config.hop_s,
            "blend_s": planted_config.blend_s, "k": planted_config.k, "takes": planted_config.takes,
            "segments_per_take": SEGMENTS_PER_TAKE, "threshold_hits": THRESHOLD_HITS,
            "scale": None if scale_config is None else {"sizes": list(scale_config.sizes), "dim": scale_config.dim,
                                                        "queries": scale_config.queries, "k": scale_config.k,
                                                        "window_codewords": list(WINDOW_CODEWORDS),
                                                        "window_hop_codewords": WINDOW_HOP_CODEWORDS},
            "versions": versions(), "planted": planted, "rows": scale}


def plot(doc: dict, path: Path) -> Path | None:
    """Top-k and threshold latency against the number of windows, one line per back-end."""
    rows = [r for r in doc["rows"] if "topk_ms_p50" in r]
    if not plot_available() or not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    names = sorted({r["backend"] for r in rows}, key=lambda b: (b != "numpy-brute-force", b))
    for ax, key, title in ((axes[0], "topk_ms_p50", f"top-{doc['scale']['k']}"),
                           (axes[1], "radius_ms_p50", f"threshold (~{doc['threshold_hits']} windows)")):
        for name in names:
            points = sorted((r["n"], r[key]) for r in rows if r["backend"] == name)
            ax.plot([p[0] for p in points], [p[1] for p in points], "k--x" if name == "numpy-brute-force" else "-o",
                    label=name, markersize=4)
        ax.axhline(10.0, color="#c62828", linewidth=0.8, linestyle=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("windows in the index")
        ax.set_title(f"{title}: median latency per query")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("ms (one thread)")
    axes[1].legend(fontsize=8)
    fig.savefig(path, bbox_inches="tight", dpi=144)
    plt.close(fig)
    return path


# -- command line -------------------------------------------------------------------------------
PLANTED_COLUMNS = [
    ("dataset", "data", ""), ("preset", "preset", ""), ("takes", "takes", ""), ("contents", "contents", ""), ("windows", "windows", ""),
    ("queries", "queries", ""), ("top1_content_accuracy", "top-1", ".3f"), ("median_time_error_s", "time err s", ".3f"),
    ("half_hop_s", "hop/2 s", ".3f"), ("p_at_k", "P@k", ".3f"), ("query_ms_p50", "p50 ms", ".2f"),
    ("query_ms_p95", "p95 ms", ".2f"), ("window_index_mb", "index MB", ".2f"),
]
SCALE_COLUMNS = [
    ("n", "windows", ""), ("backend", "backend", ""), ("build_s", "build s", ".1f"),
    ("build_windows_per_s", "windows/s", ".0f"), ("memory_ratio", "mem/raw", ".2f"), ("topk_ms_p50", "top-k p50 ms", ".2f"),
    ("topk_ms_p95", "p95", ".2f"), ("radius_ms_p50", "thr p50 ms", ".2f"), ("agreement", "agree", ".3f"),
    ("topk_refined_p50", "refined", ".0f"),
]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``bench segments``."""
    parser.add_argument("--data", type=Path, help="also plant real clips: a folder of labelled .bvh files")
    parser.add_argument("--label-pattern", default=r"dataset-1_([^_]+)_",
                        help="the content of a --data file: the first group of this regex in its name")
    from engine.settings.presets import PRESETS

    parser.add_argument("--preset", choices=PRESETS, default="paper",
                        help="settings of the planted part's database (default paper)")
    parser.add_argument("--takes", type=int, default=12, help="synthetic takes of 8 planted stretches (default 12)")
    parser.add_argument("--window", type=float, default=2.0, help="window_s of the planted part (default 2.0)")
    parser.add_argument("--hop", type=float, default=0.5, help="hop_s of the planted part (default 0.5)")
    parser.add_argument("-k", type=int, default=5, help="k of P@k in the planted part, and of the scale top-k x2 (default 5)")
    parser.add_argument("--sizes", default="",
                        help="comma-separated window counts of the scale part (default: no scale part;"
                             " the full run: 10000,100000,1000000)")
    parser.add_argument("--backends", help="scale part back-ends, comma-separated, each NAME or NAME:OPTION=VALUE:..."
                                           f" (default all: {','.join(available_backends())})")
    parser.add_argument("--queries", type=int, default=20, help="queries per size in the scale part (default 20)")
    parser.add_argument("--out", type=Path, default=Path("results") / "segments", help="results folder")
    parser.add_argument("--json", action="store_true", help="print only the JSON document")


def command(args: argparse.Namespace) -> int:
    """Run ``bench segments`` from parsed flags; returns the exit code."""
    sizes = parse_sizes(args.sizes)
    if (sizes and min(sizes) < 1) or args.takes < 1 or args.k < 1 or args.queries < 1:
        raise MotionError("--sizes, --takes, -k and --queries must be positive")
    if args.data is not None and not args.data.is_dir():
        raise MotionError(f"--data {args.data} is not a folder")
    backends = args.backends.split(",") if args.backends else available_backends()
    if sizes:
        for spec in backends:  # a bad option is refused before anything runs
            backend_variant(spec)
    log = progress_log(args.json)
    config = PlantedConfig(takes=args.takes, window_s=args.window, hop_s=args.hop, k=args.k, preset=args.preset)
    planted = [run_planted("synthetic", *synthetic_sources(config.takes, config.seed), config, log)]
    if args.data is not None:
        from engine.settings import Settings

        step_s = Settings(preset=config.preset).with_preset().keyframes.step_s
        real_planted, real_queries = real_sources(args.data, args.label_pattern, step_s)
        takes = max(1, len(real_planted) // SEGMENTS_PER_TAKE)
        planted.append(run_planted(args.data.name if args.data.name != "data" else args.data.parent.name,
                                   real_planted, real_queries, replace(config, takes=takes), log))
    for row in planted:
        row["p_at_k"] = row[f"p_at_{config.k}"]
    scale_config = None
    rows: list[dict] = []
    if sizes:
        scale_config = ScaleConfig(sizes=sizes, queries=args.queries, k=2 * args.k, backends=backends, budget_s=SCALE_BUDGET_S)
        rows = run_scale(scale_config, log,
                         after_size=lambda partial: write_results(document(planted, partial, config, scale_config), args.out))
    doc = document(planted, rows, config, scale_config)
    tables = [(PLANTED_COLUMNS, planted)] + ([(SCALE_COLUMNS, [r for r in rows if "topk_ms_p50" in r])] if rows else [])
    publish(doc, args.out, as_json=args.json, tables=tables, also=(({"rows": planted}, args.out / "planted"),),
            header=f"bench segments: windows of {config.window_s:g} s every {config.hop_s:g} s, blends of"
            f" {config.blend_s:g} s, {SEGMENTS_PER_TAKE} planted stretches a take; "
            + ", ".join(f"{k} {v}" for k, v in doc["versions"].items()),
            plot=(lambda folder: plot(doc, folder / "latency-vs-windows.png")) if sizes else None)
    return failure_status((r["backend"] for r in rows if r.get("exact") and r.get("agreement", 1.0) < 1.0),
                          "exact back-end(s) disagreed with brute force")
