"""``bench accuracy``: leave-one-out content retrieval on a folder of labelled motion files.

Every file of the folder (``.bvh`` and ``.txt``; the format is told by content) is read,
labelled by ``--label-pattern`` (first group, searched in the file name) and grouped by
``--group-pattern`` (e.g. the performer's style), cut into keyframes and turned into state
vectors. Then every motion queries all the others, by

* codebook *variants*: a feature, keyframe rule, quantizer and distance (a preset, or the
  flags, or with ``--levers`` the motion-capture preset with one lever changed at a time),
  through a real (in-memory SQLite) :class:`MotionDatabase`: quantize the query, search the
  stored codebooks exactly; optionally re-rank the first candidates by DTW over the
  codeword sequences; the occupancy-weighted distance (no index path) by an exact scan;
* DTW on the keyframe sequences (:mod:`bench.baselines`, dtaidistance's C kernel);
* the mean pose (mean and std of the state vectors, Euclidean).

Metrics over the queries whose label has at least one other member: P@1, P@5, P@10 and mAP
(relevant = same label); cross-group mAP (the query's own group removed from the ranking,
relevant = same label in another group: a near-duplicate take of the same style cannot
help), also on each half of the groups (a seeded split, so that a choice made on one half
can be confirmed on the other); precision and recall at the calibrated threshold (the
distance under which the closest ``--radius-quantile`` of all pairs fall, each method its
own). Latency per query is the median, from the query's state vectors (which every method
needs; their own cost is reported beside, ``features_ms_p50``): for codebooks quantizing the
query plus an exact top-10 search (plus the re-ranking); for DTW and the mean pose, the
query's distances to all others (which a top-10 needs); ``time / DTW`` divides by the DTW
row's median measured in the same run. BLAS runs on ``--threads`` threads (default 1: one query, one thread).
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from bench.baselines import BASELINES, DTWBaseline, dtw_unavailable
from bench.metrics import average_precision, percentile_ms, precision_at
from bench.report import format_table, library_versions, strict_json, write_results
from engine import progress
from engine.database.cascade import active as cascade_active
from engine.settings import FeatureSpec, Settings, load_settings
from engine.database import MotionDatabase
from engine.codebook.distances import DISTANCES, occupancy, weighted_modified_hausdorff
from engine.errors import ConfigError, MotionError
from engine.features import state_vectors
from engine.settings.feature import EXPMAP_REFERENCES, FEATURE_KINDS
from engine.formats.detect import MOTION_SUFFIXES
from engine.ingest import compile_pattern, failure_line, motion_from_clip, read_motion_file
from engine.settings.keyframes import KEYFRAME_RULES
from engine.motion import Motion
from engine.settings.presets import PRESETS
from engine.codebook.quantize import quantize
from engine.settings.quantizer import TARGET_UNITS

log = logging.getLogger(__name__)

WEIGHTED = "weighted_modified_hausdorff"
CODEBOOK_DISTANCES = (*sorted(DISTANCES), WEIGHTED)
SCALINGS = ("none", "standardize")
HALF_SPLIT_SEED = 2026


@dataclass(frozen=True)
class Variant:
    """One codebook method: settings (feature, keyframes, quantizer), a distance, the
    per-column scaling, and how many first candidates to re-rank by codeword-sequence DTW."""

    name: str
    settings: Settings
    distance: str
    scaling: str = "none"
    rerank: int = 0


@dataclass
class AccuracyConfig:
    """What ``bench accuracy`` runs."""

    data: str
    label_pattern: str | None
    group_pattern: str | None = None
    variants: list[Variant] = field(default_factory=list)
    baselines: list[str] = field(default_factory=lambda: list(BASELINES))
    baseline_features: list[FeatureSpec] = field(default_factory=list)
    out: Path | None = None
    radius_quantile: float = 0.05
    threads: int = 1


SYNTHETIC_PREFIX = "synthetic:"
SYNTHETIC_LABEL_PATTERN = r"synthetic_([^_]+)_"


@dataclass
class _Item:
    path: str
    name: str
    label: str
    group: str
    clip: object
    key_times_s: object = None
    key_rotations_deg: object = None


# -- data --------------------------------------------------------------------------------------

def render_synthetic(folder: Path, count: int, *, seed: int = 12345, fps: float = 30.0) -> list[Path]:
    """Write ``count`` synthetic clips (:func:`engine.synthetic.generate_many`) as dense BVH
    files at ``fps``: the keyframed angles interpolated by PCHIP, the hips given a random
    heading that drifts (up to 40 degrees a second) and a translation along it, so that
    heading and translation removal are exercised. Names: ``synthetic_{kind}_{name}.bvh``."""
    from scipy.interpolate import PchipInterpolator

    from engine.formats import Clip, write_bvh
    from engine.body.skeleton import Joint, Skeleton
    from engine.synthetic import generate_many

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    paths = []
    for motion in generate_many(count, seed):
        times = np.arange(0.0, motion.duration_s + 1e-9, 1.0 / fps)
        if motion.n_keyframes == 1:
            angles = np.repeat(motion.angles_deg, len(times), axis=0)
        else:
            angles = PchipInterpolator(motion.times_s - motion.times_s[0], motion.angles_deg, axis=0)(times)
        joints = list(motion.skeleton.joints)
        hips = joints[0]
        joints[0] = Joint(hips.name, None, "Y" + hips.axes, hips.offset)
        skeleton = Skeleton("synthetic-biped-bvh", tuple(joints))
        heading = rng.uniform(-180, 180) + rng.uniform(-40, 40) * times
        speed_cm = 100.0 * float(motion.meta.get("speed_mps", 0.0))
        theta = np.radians(heading)
        step = speed_cm / fps
        root = np.column_stack([np.cumsum(step * np.sin(theta)), np.full(len(times), 95.0),
                                np.cumsum(step * np.cos(theta))]) + rng.uniform(-500, 500, 3) * [1, 0, 1]
        clip = Clip(skeleton=skeleton, frame_time_s=1.0 / fps,
                    rotations_deg=np.column_stack([heading, angles]), root_positions=root,
                    name=motion.name)
        path = folder / f"synthetic_{motion.label}_{motion.name}.bvh"
        write_bvh(clip, path)
        paths.append(path)
    return paths


TRAVEL_PREFIX = "synthetic-travel:"


def render_travel(folder: Path, count: int, *, seed: int = 13, fps: float = 30.0) -> list[Path]:
    """Write ``count`` clips of the travel set (:data:`engine.synthetic.TRAVEL_SET_KINDS`:
    contents that differ by direction of travel, turning and acting side) as dense BVH: the
    hips get a Y channel with a random heading plus the clip's own heading, and the clip's own
    pelvis trajectory turned by that heading and moved to a random place (no random drift: a
    drift would be a turn)."""
    from scipy.interpolate import PchipInterpolator

    from engine.formats import Clip, write_bvh
    from engine.body.skeleton import Joint, Skeleton
    from engine.synthetic import TRAVEL_SET_KINDS, generate_many

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    paths = []
    for motion in generate_many(count, seed, kinds=TRAVEL_SET_KINDS):
        times = np.arange(0.0, motion.duration_s + 1e-9, 1.0 / fps)
        key = motion.times_s - motion.times_s[0]
        if motion.n_keyframes == 1:
            angles = np.repeat(motion.angles_deg, len(times), axis=0)
            pelvis = np.repeat(motion.pelvis_positions, len(times), axis=0)
            own = np.repeat(motion.heading_deg, len(times))
        else:
            angles = PchipInterpolator(key, motion.angles_deg, axis=0)(times)
            pelvis = PchipInterpolator(key, motion.pelvis_positions, axis=0)(times)
            own = PchipInterpolator(key, motion.heading_deg)(times)
        joints = list(motion.skeleton.joints)
        hips = joints[0]
        joints[0] = Joint(hips.name, None, "Y" + hips.axes, hips.offset)
        skeleton = Skeleton("synthetic-biped-bvh", tuple(joints))
        offset = rng.uniform(-180, 180)
        theta = np.radians(offset)
        c, s_ = np.cos(theta), np.sin(theta)
        root = np.column_stack([c * pelvis[:, 0] + s_ * pelvis[:, 2], pelvis[:, 1],
                                -s_ * pelvis[:, 0] + c * pelvis[:, 2]]) + rng.uniform(-500, 500, 3) * [1, 0, 1]
        clip = Clip(skeleton=skeleton, frame_time_s=1.0 / fps, rotations_deg=np.column_stack([offset + own, angles]),
                    root_positions=root, name=motion.name)
        path = folder / f"synthetic_{motion.label}_{motion.name}.bvh"
        write_bvh(clip, path)
        paths.append(path)
    return paths


def _data_folder(config: AccuracyConfig) -> tuple[Path, str]:
    """The folder to read and its display name (rendering ``synthetic:N`` first)."""
    # synthetic-travel:N renders the travel set the same way
    for prefix, render, name in ((TRAVEL_PREFIX, render_travel, "synthetic-travel"),
                                 (SYNTHETIC_PREFIX, render_synthetic, "synthetic")):
        if not config.data.startswith(prefix):
            continue
        text = config.data[len(prefix):]
        if not text.isdigit() or int(text) < 2:
            raise ConfigError(f"--data {config.data!r}: expected {name}:N with N >= 2 (e.g. {name}:200)")
        folder = (config.out or Path("results") / f"accuracy-{name}-{text}") / "data"
        if not folder.is_dir() or len(list(folder.glob("*.bvh"))) != int(text):
            if folder.is_dir():
                for old in folder.glob("synthetic_*.bvh"):
                    old.unlink()
            render(folder, int(text))
        return folder, f"{name}-{text}"
    folder = Path(config.data)
    if not folder.is_dir():
        raise ConfigError(f"--data {config.data}: not a folder")
    resolved = folder.resolve()
    # a folder called just "data" is named after its parent too (bandai-namco-1-data)
    name = f"{resolved.parent.name}-{resolved.name}" if resolved.name.lower() == "data" and resolved.parent.name else resolved.name
    return folder, name


def load_items(folder: Path, label_pattern: re.Pattern, group_pattern: re.Pattern | None) -> tuple[list[_Item], list[dict]]:
    """Read every motion file of ``folder``; returns the items and the skipped files (with
    reasons: unreadable, or a name the patterns do not match)."""
    items, skipped = [], []
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in MOTION_SUFFIXES)
    with progress.progress(len(files), "reading") as bar:
        for path in files:
            bar.update(1)
            label_match = label_pattern.search(path.name)
            group_match = group_pattern.search(path.name) if group_pattern else None
            if label_match is None or label_match.group(1) is None:
                skipped.append({"file": str(path), "reason": "name does not match the label pattern"})
                continue
            if group_pattern is not None and (group_match is None or group_match.group(1) is None):
                skipped.append({"file": str(path), "reason": "name does not match the group pattern"})
                continue
            try:
                loaded = read_motion_file(path)
            except MotionError as exc:
                skipped.append({"file": str(path), "reason": failure_line(path, exc)})
                continue
            items.append(_Item(str(path), path.stem, label_match.group(1),
                               group_match.group(1) if group_match else "", loaded.clip,
                               loaded.key_times_s, loaded.key_rotations_deg))
    return items, skipped


# -- metrics -----------------------------------------------------------------------------------

@dataclass
class MethodResult:
    """What one method produced: every query's ranking of the others (nearest first), the
    full distance matrix (for the calibrated threshold) and per-query latencies."""

    orders: list[np.ndarray]
    distances: np.ndarray
    latency_s: list[float]


def ranking(distances: np.ndarray, query: int) -> np.ndarray:
    """Indices of all motions but ``query``, by (distance, index)."""
    others = np.delete(np.arange(len(distances)), query)
    return others[np.lexsort((others, distances[others]))]


def half_masks(groups: np.ndarray, seed: int = HALF_SPLIT_SEED) -> tuple[np.ndarray, np.ndarray]:
    """Two halves of the motions by group: the sorted group names shuffled with ``seed``,
    the first half of them in A. Empty masks without groups."""
    names = sorted(set(groups.tolist()))
    if len(names) < 2:
        empty = np.zeros(len(groups), dtype=bool)
        return empty, empty
    np.random.default_rng(seed).shuffle(names)
    first = np.isin(groups, names[: len(names) // 2])
    return first, ~first


def retrieval_scores(result: MethodResult, labels: np.ndarray, groups: np.ndarray | None,
                     quantile: float) -> dict:
    """P@1/5/10, mAP, cross-group mAP (all, half A, half B), and precision/recall at the
    calibrated threshold, over the queries whose label has another member."""
    n = len(labels)
    p1, p5, p10, ap, cross, calibrated_p, calibrated_r, hits = [], [], [], [], [], [], [], []
    halves = half_masks(groups) if groups is not None else None
    cross_half = ([], [])
    pairs = result.distances[~np.eye(n, dtype=bool)]
    radius = float(np.quantile(pairs, quantile, method="inverted_cdf")) if len(pairs) else float("nan")
    for query, order in enumerate(result.orders):
        relevant = labels[order] == labels[query]
        total = int(relevant.sum())
        if total == 0:
            continue
        p1.append(precision_at(relevant, 1))
        p5.append(precision_at(relevant, 5))
        p10.append(precision_at(relevant, 10))
        ap.append(average_precision(relevant, total))
        retrieved = result.distances[query, order] <= radius
        hits.append(int(retrieved.sum()))
        calibrated_r.append(float((relevant & retrieved).sum() / total))
        if retrieved.any():
            calibrated_p.append(float((relevant & retrieved).sum() / retrieved.sum()))
        if groups is None:
            continue
        other_group = groups[order] != groups[query]
        if relevant[other_group].any():
            cross.append(average_precision(relevant[other_group], int(relevant[other_group].sum())))
        for half, found in zip(halves, cross_half):
            if half[query]:
                keep = other_group & half[order]
                if relevant[keep].any():
                    found.append(average_precision(relevant[keep], int(relevant[keep].sum())))
    mean = lambda values: float(np.mean(values)) if values else float("nan")  # noqa: E731
    content = content_half_scores(result, labels, groups) if groups is not None else (float("nan"), float("nan"))
    return {"cross_group_map_content_a": content[0], "cross_group_map_content_b": content[1], "p_at_1": mean(p1), "p_at_5": mean(p5), "p_at_10": mean(p10), "map": mean(ap),
            "cross_group_map": mean(cross), "cross_group_map_half_a": mean(cross_half[0]),
            "cross_group_map_half_b": mean(cross_half[1]), "queries": len(ap), "cross_group_queries": len(cross),
            "calibrated_radius": radius, "hits_at_calibrated": mean(hits),
            "precision_at_calibrated": mean(calibrated_p), "recall_at_calibrated": mean(calibrated_r),
            "latency_ms_p50": percentile_ms(result.latency_s, 50), "latency_ms_p95": percentile_ms(result.latency_s, 95)}


CONTENT_SPLIT_SEED = 7


def content_halves(labels: np.ndarray, seed: int = CONTENT_SPLIT_SEED) -> tuple[np.ndarray, np.ndarray]:
    """Two halves of the motions by content label (the sorted labels shuffled with ``seed``):
    a choice made on the contents of one half is confirmed on the others."""
    names = sorted(set(labels.tolist()))
    np.random.default_rng(seed).shuffle(names)
    first = np.isin(labels, names[: len(names) // 2])
    return first, ~first


def content_half_scores(result: MethodResult, labels: np.ndarray, groups: np.ndarray) -> tuple[float, float]:
    """Cross-group mAP inside each content half: queries and ranked motions of that half only."""
    out = []
    for half in content_halves(labels):
        scores = []
        for query, order in enumerate(result.orders):
            if not half[query]:
                continue
            keep = order[half[order] & (groups[order] != groups[query])]
            relevant = labels[keep] == labels[query]
            if relevant.any():
                scores.append(average_precision(relevant, int(relevant.sum())))
        out.append(float(np.mean(scores)) if scores else float("nan"))
    return out[0], out[1]


PROTOCOL = """Protocol against over-fitting (docs/quality.md): a setting is kept only if it helps on the
synthetic travel set (bench accuracy --data synthetic-travel:N) AND on both halves of two splits
of the shared set: by style (half A / half B) and by content (content A / content B: choose on
one half of the contents, confirm on the other). Constants come from reasons (a physical time,
the body size), not from a grid on the shared clips."""


# -- the methods -----------------------------------------------------------------------------

def _motions(items: list[_Item], settings: Settings) -> list[Motion]:
    return [motion_from_clip(item.clip, keyframes=settings.keyframes, feature=settings.feature,
                             key_times_s=item.key_times_s, key_rotations_deg=item.key_rotations_deg,
                             name=item.name, label=item.label, source=item.path)
            for item in items]


def standardized(feature: FeatureSpec, motions: list[Motion]) -> FeatureSpec:
    """``feature`` with column weights that give every state-vector column unit spread over
    all keyframes of ``motions`` (a constant column keeps weight 1)."""
    vectors = np.concatenate([state_vectors(m, feature) for m in motions])
    spread = vectors.std(axis=0)
    weights = np.where(spread > 0, 1.0 / np.where(spread > 0, spread, 1.0), 1.0)
    return FeatureSpec(feature.kind, {**feature.params, "column_weights": [float(w) for w in weights]})


def _sequence_dtw():
    from dtaidistance import dtw_ndim

    return dtw_ndim.distance_fast


def run_codebook_variant(variant: Variant, motions: list[Motion]) -> tuple[MethodResult, dict]:
    """Every motion queries the others by ``variant``; returns the result and a summary of
    the codebooks (sizes, build time, the feature the database used)."""
    settings = variant.settings
    if variant.scaling == "standardize":
        settings = replace(settings, feature=standardized(settings.feature, motions))
    distance = "modified_hausdorff" if variant.distance == WEIGHTED else variant.distance
    settings = replace(settings, distance=distance)
    n = len(motions)
    distances = np.full((n, n), np.inf)
    np.fill_diagonal(distances, 0.0)
    orders, latency = [], []
    started = time.perf_counter()
    db = MotionDatabase.open(":memory:", settings)
    try:
        ids = db.add_many(motions)
        build_s = time.perf_counter() - started
        position = {motion_id: k for k, motion_id in enumerate(ids)}
        books = [db.codebook(m) for m in motions]
        weights = [occupancy(b.assignment, b.size) for b in books]
        sequences = [np.ascontiguousarray(b.codewords[b.assignment], dtype=np.float64) for b in books]
        dtw = _sequence_dtw() if variant.rerank else None
        feature = db.feature()
        features_s: list[float] = []
        product = cascade_active(settings)  # the cascade / EMD go through engine.database.cascade
        if product and n > 1:
            db.cascade.medians()  # cached per database, like the calibrated radius: not per query
        with progress.progress(n, variant.name) as bar:
            for k, (motion_id, motion) in enumerate(zip(ids, motions)):
                exclude = frozenset({motion_id})
                begin = time.perf_counter()
                vectors = state_vectors(motion, feature)
                features_s.append(time.perf_counter() - begin)
                begin = time.perf_counter()
                book = quantize(vectors, settings.quantizer)
                if product:
                    weights_q = occupancy(book.assignment, book.size)
                    db.cascade.search(vectors, book.codewords, weights_q, k=10, radius=None, exclude=exclude)
                    latency.append(time.perf_counter() - begin)
                    ranked = db.cascade.search(vectors, book.codewords, weights_q, k=n - 1, radius=None,
                                               exclude=exclude) if n > 1 else []
                    order = np.array([position[m.motion_id] for m in ranked], dtype=np.int64)
                    # the threshold columns measure the final distance (what a radius query returns),
                    # to every motion, not only the re-ranked head
                    final = db.cascade.brute_force(vectors, book.codewords, weights_q, exclude)
                    distances[k, [position[m.motion_id] for m in final]] = [m.distance for m in final]
                    orders.append(order)
                    bar.update(1)
                    continue
                if variant.distance == WEIGHTED:
                    row = np.array([weighted_modified_hausdorff(book.codewords, books[j].codewords,
                                                                weights[k], weights[j]) if j != k else np.inf
                                    for j in range(n)])
                    latency.append(time.perf_counter() - begin)
                    distances[k, np.arange(n) != k] = row[np.arange(n) != k]
                    orders.append(ranking(distances[k], k))
                    bar.update(1)
                    continue
                first = db.search_codebook(book.codewords, k=max(10, variant.rerank), exclude=exclude)
                if variant.rerank:
                    head = [position[m.motion_id] for m in first[: variant.rerank]]
                    order_dtw = [dtw(sequences[k], sequences[j]) for j in head]
                latency.append(time.perf_counter() - begin)
                ranked = db.search_codebook(book.codewords, k=n - 1, exclude=exclude) if n > 1 else []
                order = np.array([position[m.motion_id] for m in ranked], dtype=np.int64)
                distances[k, order] = [m.distance for m in ranked]
                if variant.rerank:
                    head = order[: variant.rerank]
                    rank_of = np.lexsort((np.arange(len(head)), order_dtw))
                    order = np.concatenate([head[rank_of], order[variant.rerank:]])
                orders.append(order)
                bar.update(1)
        sizes = np.array([row.n_codewords for row in db.list()], dtype=np.float64)
        summary = {"codewords_mean": float(sizes.mean()), "codewords_min": int(sizes.min()),
                   "codewords_max": int(sizes.max()), "build_s": build_s, "feature": db.feature().to_dict(),
                   "quantizer": settings.quantizer.to_dict(), "features_ms_p50": percentile_ms(features_s, 50)}
    finally:
        db.close()
    return MethodResult(orders, distances, latency), summary


def run_baseline(name: str, sequences: list[np.ndarray], label: str) -> MethodResult:
    """Every sequence queries the others by baseline ``name``."""
    method = BASELINES[name](sequences)
    n = len(sequences)
    distances = np.zeros((n, n))
    latency = []
    with progress.progress(n, label) as bar:
        for k, query in enumerate(sequences):
            begin = time.perf_counter()
            distances[k] = method.distances(query)
            latency.append(time.perf_counter() - begin)
            bar.update(1)
    return MethodResult([ranking(distances[k], k) for k in range(n)], distances, latency)


def feature_label(spec: FeatureSpec) -> str:
    """A short name of a feature spec for tables, e.g. ``positions+v0.5``."""
    params = spec.params
    text = spec.kind
    if params.get("velocity_horizon_s"):
        text += f"+v{params['velocity_horizon_s']:g}"
    if params.get("trajectory_weight"):
        text += f"+traj{params['trajectory_horizon_s']:g}"
    if params.get("column_weights"):
        text += "+scaled"
    if spec.kind == "expmap" and params.get("reference") != "identity":
        text += "+ref"
    return text


def run_accuracy(config: AccuracyConfig) -> dict:
    """Run the benchmark; returns the JSON-ready document (one row per method)."""
    from threadpoolctl import threadpool_limits

    started = time.perf_counter()
    folder, dataset = _data_folder(config)
    label_pattern = config.label_pattern
    if label_pattern is None:
        if not config.data.startswith((SYNTHETIC_PREFIX, TRAVEL_PREFIX)):
            raise ConfigError("--label-pattern is required (e.g. 'dataset-1_([^_]+)_')")
        label_pattern = SYNTHETIC_LABEL_PATTERN
    labels_re = compile_pattern(label_pattern, "--label-pattern")
    groups_re = compile_pattern(config.group_pattern, "--group-pattern") if config.group_pattern else None
    items, skipped = load_items(folder, labels_re, groups_re)
    for skip in skipped:
        log.warning("skipped %s: %s", skip["file"], skip["reason"])
    if len(items) < 2:
        raise ConfigError(f"{folder}: {len(items)} usable motion file(s); leave-one-out needs at least 2")
    read_s = time.perf_counter() - started
    labels = np.array([item.label for item in items])
    groups = np.array([item.group for item in items]) if groups_re is not None else None
    unavailable = {name: reason for name in config.baselines
                   for reason in [dtw_unavailable() if name == "dtw" else None] if reason}
    motions_by_keyframes: dict = {}

    def motions_for(settings: Settings) -> list[Motion]:
        key = json.dumps([settings.keyframes.to_dict(), settings.feature.kind])
        if key not in motions_by_keyframes:
            motions_by_keyframes[key] = _motions(items, settings)
        return motions_by_keyframes[key]

    rows = []
    with threadpool_limits(limits=config.threads):
        for variant in config.variants:
            result, summary = run_codebook_variant(variant, motions_for(variant.settings))
            rows.append({"method": variant.name, "kind": "codebook", "feature": feature_label(FeatureSpec.from_dict(summary["feature"])),
                         "preset": variant.settings.preset, "distance": variant.distance, "scaling": variant.scaling,
                         "rerank": variant.rerank, "keyframe_step_s": variant.settings.keyframes.step_s,
                         **retrieval_scores(result, labels, groups, config.radius_quantile),
                         **{k: v for k, v in summary.items() if k not in ("feature", "quantizer")},
                         "quantizer": json.dumps(summary["quantizer"], sort_keys=True)})
        base = config.variants[0].settings if config.variants else Settings()
        for feature in config.baseline_features:
            settings = replace(base, feature=feature)
            motions = motions_for(settings)
            sequences, features_s = [], []
            for motion in motions:
                begin = time.perf_counter()
                sequences.append(state_vectors(motion, feature))
                features_s.append(time.perf_counter() - begin)
            for name in config.baselines:
                if name in unavailable:
                    continue
                result = run_baseline(name, sequences, f"{name} {feature_label(feature)}")
                rows.append({"method": f"{BASELINES[name].description} [{feature_label(feature)}]", "kind": name,
                             "feature": feature_label(feature), "preset": "", "distance": "", "scaling": "none",
                             "rerank": 0, "keyframe_step_s": settings.keyframes.step_s,
                             **retrieval_scores(result, labels, groups, config.radius_quantile),
                             "codewords_mean": None, "codewords_min": None, "codewords_max": None,
                             "build_s": None, "features_ms_p50": percentile_ms(features_s, 50), "quantizer": ""})
    dtw_rows = [r for r in rows if r["kind"] == "dtw"]
    reference = dtw_rows[0]["latency_ms_p50"] if dtw_rows else float("nan")
    for row in rows:
        row["time_vs_dtw"] = row["latency_ms_p50"] / reference if dtw_rows else float("nan")
        if dtw_rows:
            row["cross_group_map_vs_dtw"] = row["cross_group_map"] - dtw_rows[0]["cross_group_map"]
    keyframes = np.array([m.n_keyframes for m in next(iter(motions_by_keyframes.values()))])
    halves = half_masks(groups) if groups is not None else None
    return {
        "dataset": dataset, "folder": str(folder), "motions": len(items), "labels": dict(Counter(labels.tolist())),
        "groups": dict(Counter(groups.tolist())) if groups is not None else {}, "label_pattern": label_pattern,
        "group_pattern": config.group_pattern,
        "group_halves": ({"seed": HALF_SPLIT_SEED, "a": sorted(set(groups[halves[0]].tolist())),
                          "b": sorted(set(groups[halves[1]].tolist()))} if groups is not None else None),
        "keyframes_mean": float(keyframes.mean()), "radius_quantile": config.radius_quantile,
        "threads": config.threads, "skipped": skipped,
        "skipped_methods": [{"method": n, "reason": r} for n, r in unavailable.items()],
        "versions": library_versions("scipy", "dtaidistance"), "read_s": read_s,
        "total_s": time.perf_counter() - started, "rows": rows,
    }


# -- command line ----------------------------------------------------------------------------

ACCURACY_COLUMNS = [
    ("method", "method", ""), ("feature", "feature", ""), ("p_at_1", "P@1", ".3f"), ("p_at_5", "P@5", ".3f"),
    ("map", "mAP", ".3f"), ("cross_group_map", "cross mAP", ".3f"), ("cross_group_map_half_a", "half A", ".3f"),
    ("cross_group_map_half_b", "half B", ".3f"), ("cross_group_map_content_a", "content A", ".3f"),
    ("cross_group_map_content_b", "content B", ".3f"), ("hits_at_calibrated", "hits@cal", ".1f"),
    ("precision_at_calibrated", "P@cal", ".3f"), ("recall_at_calibrated", "R@cal", ".3f"),
    ("latency_ms_p50", "ms/query", ".2f"), ("time_vs_dtw", "time/DTW", ".3f"), ("features_ms_p50", "features ms", ".2f"),
    ("codewords_mean", "codewords", ".1f"),
]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``bench accuracy``."""
    parser.add_argument("--data", required=True, metavar="DIR",
                        help="folder of labelled motion files (or synthetic:N to render N synthetic clips)")
    parser.add_argument("--label-pattern", metavar="REGEX",
                        help="label = first group of REGEX in the file name, e.g. 'dataset-1_([^_]+)_'")
    parser.add_argument("--group-pattern", metavar="REGEX",
                        help="group (e.g. style) = first group of REGEX; enables cross-group mAP")
    parser.add_argument("--preset", metavar="NAMES",
                        help=f"comma-separated presets to measure, each a row ({', '.join(PRESETS)})")
    parser.add_argument("--levers", action="store_true",
                        help="the mocap preset, then each lever changed alone, then the paper preset")
    parser.add_argument("--feature", default=None,
                        help=f"feature kind(s), comma-separated: {', '.join(FEATURE_KINDS)} (default from config: angles)")
    parser.add_argument("--velocity", type=float, metavar="SECONDS",
                        help="append velocities times this horizon to the state vectors (0: none)")
    parser.add_argument("--scaling", choices=SCALINGS, help="per-column scaling of the state vectors (default none)")
    parser.add_argument("--expmap-reference", choices=EXPMAP_REFERENCES,
                        help="reference pose of expmap: identity (default) or first-motion (fitted on the first file)")
    parser.add_argument("--step", type=float, metavar="SECONDS", help="seconds between keyframes")
    parser.add_argument("--keyframes", choices=KEYFRAME_RULES, help="keyframe rule (default fixed)")
    parser.add_argument("--quantizer", metavar="METHOD", help="enhanced-lbg (default), lbg, lbg-split")
    parser.add_argument("--size", type=int, help="codebook size of lbg / lbg-split")
    parser.add_argument("--target-distortion", type=float, metavar="S", help="S of enhanced LBG (paper: 4)")
    parser.add_argument("--target-unit", choices=TARGET_UNITS, help="S in the features' units (absolute) or a share of the spread")
    parser.add_argument("--distance", help=f"codebook distance(s), comma-separated: {', '.join(CODEBOOK_DISTANCES)}"
                                           " (default hausdorff,modified_hausdorff)")
    parser.add_argument("--rerank", type=int, default=0, metavar="N",
                        help="re-rank the first N hits by DTW over the codeword sequences (default 0: off)")
    parser.add_argument("--baselines", default=",".join(BASELINES),
                        help=f"comma-separated, or 'none' (default {','.join(BASELINES)})")
    parser.add_argument("--radius-quantile", type=float, metavar="Q",
                        help="calibrated threshold: the distance under which this share of pairs falls (default 0.05)")
    parser.add_argument("--threads", type=int, default=1, help="BLAS threads (default 1)")
    parser.add_argument("--config", metavar="FILE", help="TOML settings (quantizer, features, keyframes, back-end)")
    parser.add_argument("--out", type=Path, help="results folder (default results/accuracy-DIRNAME)")
    parser.add_argument("--json", action="store_true", help="print only the JSON document")


def _split(text: str | None, valid, what: str) -> list[str] | None:
    if text is None:
        return None
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in valid]
    if bad or not names:
        raise ConfigError(f"unknown {what} {', '.join(bad) or repr(text)}; valid: {', '.join(valid)}")
    return names


def _lever_flags(args: argparse.Namespace) -> dict:
    """The lever flags of the command line, as :func:`engine.settings.load_settings` takes them."""
    return {"method": args.quantizer, "size": args.size, "target_distortion": args.target_distortion,
            "target_unit": args.target_unit, "keyframe_step_s": args.step, "keyframe_rule": args.keyframes,
            "velocity_horizon_s": args.velocity, "expmap_reference": args.expmap_reference or None}


def _with_kind(settings: Settings, kind: str, args: argparse.Namespace) -> Settings:
    """``settings`` in feature kind ``kind``, keeping the parameters every kind takes."""
    if kind == settings.feature.kind:
        return settings
    common = {k: v for k, v in settings.feature.params.items() if k == "velocity_horizon_s"}
    if kind == "expmap" and args.expmap_reference:
        common["reference"] = args.expmap_reference
    return replace(settings, feature=FeatureSpec(kind, common))


def lever_variants(mocap: Settings, paper: Settings, capture: Settings | None = None) -> list[Variant]:
    """The motion-capture preset, then one lever changed at a time, then the paper preset."""
    def feature(**params) -> FeatureSpec:
        return FeatureSpec(mocap.feature.kind, {**mocap.feature.params, **params})

    def quantizer(**changes) -> Settings:
        return replace(mocap, quantizer=replace(mocap.quantizer, **changes))

    keep = {"velocity_horizon_s": mocap.feature.params["velocity_horizon_s"]}
    capture = capture or load_settings(None, preset="capture", env={})
    return [
        Variant("mocap preset", mocap, mocap.distance),
        Variant("feature angles", replace(mocap, feature=FeatureSpec("angles", keep)), mocap.distance),
        Variant("feature expmap", replace(mocap, feature=FeatureSpec("expmap", keep)), mocap.distance),
        Variant("velocities off", replace(mocap, feature=feature(velocity_horizon_s=0.0)), mocap.distance),
        Variant("velocity horizon 0.25 s", replace(mocap, feature=feature(velocity_horizon_s=0.25)), mocap.distance),
        Variant("velocity horizon 1 s", replace(mocap, feature=feature(velocity_horizon_s=1.0)), mocap.distance),
        Variant("keyframe step 1/6 s", replace(mocap, keyframes=replace(mocap.keyframes, step_s=1 / 6)), mocap.distance),
        Variant("keyframe step 1/3 s", replace(mocap, keyframes=replace(mocap.keyframes, step_s=1 / 3)), mocap.distance),
        Variant("scaling standardize", mocap, mocap.distance, scaling="standardize"),
        Variant("quantizer lbg 8", quantizer(size=8), mocap.distance),
        Variant("quantizer lbg 32", quantizer(size=32), mocap.distance),
        Variant("quantizer enhanced-lbg S=0.25 spread",
                quantizer(method="enhanced-lbg", target_distortion=0.25, target_unit="spread"), mocap.distance),
        Variant("quantizer enhanced-lbg S=4 absolute", quantizer(method="enhanced-lbg", target_distortion=4.0,
                                                                 target_unit="absolute"), mocap.distance),
        Variant("distance hausdorff", mocap, "hausdorff"),
        Variant("distance weighted modified hausdorff", mocap, WEIGHTED),
        Variant("re-rank top 20 by sequence DTW", mocap, mocap.distance, rerank=20),
        Variant("capture preset", capture, capture.distance),
        Variant("paper preset", paper, paper.distance),
    ]


def variants_from_args(args: argparse.Namespace) -> tuple[list[Variant], list[FeatureSpec]]:
    """The codebook variants and the baselines' features that the flags ask for."""
    distances = _split(args.distance, CODEBOOK_DISTANCES, "distance")
    if args.rerank < 0:
        raise ConfigError(f"--rerank must be >= 0, got {args.rerank}")
    if args.levers:
        mocap = load_settings(args.config, preset="mocap", **_lever_flags(args))
        paper = load_settings(None, preset="paper", env={})
        return lever_variants(mocap, paper), [FeatureSpec("positions"), mocap.feature]
    scaling = args.scaling or "none"
    if args.preset:
        variants = []
        for name in _split(args.preset, list(PRESETS), "preset"):
            settings = load_settings(args.config, preset=name, **_lever_flags(args))
            for distance in distances or [settings.distance]:
                variants.append(Variant(f"{name} preset" + (f", {distance}" if distances else ""), settings, distance,
                                        scaling, args.rerank))
    else:
        base = load_settings(args.config, **_lever_flags(args))
        kinds = _split(args.feature, FEATURE_KINDS, "feature kind") or [base.feature.kind]
        variants = [Variant(f"{base.quantizer.method} + {distance}", _with_kind(base, kind, args), distance, scaling,
                            args.rerank)
                    for kind in kinds for distance in distances or ["hausdorff", "modified_hausdorff"]]
    # the baselines on each variant's feature, and on it without velocities (their own form)
    features: list[FeatureSpec] = []
    for variant in variants:
        spec = variant.settings.feature
        plain = FeatureSpec(spec.kind, {**spec.params, "velocity_horizon_s": 0.0})
        bare = FeatureSpec(spec.kind, {**{k: v for k, v in spec.params.items() if not k.startswith("trajectory_")},
                                       "velocity_horizon_s": 0.0})  # the pose alone first
        for candidate in (bare, plain, spec):
            if candidate.resolved and candidate not in features:
                features.append(candidate)
    return variants, features


def command(args: argparse.Namespace) -> int:
    """Run ``bench accuracy`` from parsed flags; returns the exit code."""
    if args.threads < 1:
        raise ConfigError(f"--threads must be at least 1, got {args.threads}")
    variants, features = variants_from_args(args)
    baselines = [] if args.baselines.strip() == "none" else _split(args.baselines, list(BASELINES), "baseline")
    quantile = args.radius_quantile if args.radius_quantile is not None else variants[0].settings.radius_quantile
    if not 0 < quantile < 1:
        raise ConfigError(f"--radius-quantile must be between 0 and 1, got {quantile}")
    config = AccuracyConfig(data=args.data, label_pattern=args.label_pattern, group_pattern=args.group_pattern,
                            variants=variants, baselines=baselines, baseline_features=features, out=args.out,
                            radius_quantile=quantile, threads=args.threads)
    document = run_accuracy(config)
    document["variants"] = [{"name": v.name, "preset": v.settings.preset, "distance": v.distance,
                             "scaling": v.scaling, "rerank": v.rerank, "feature": v.settings.feature.to_dict(),
                             "keyframes": v.settings.keyframes.to_dict(), "quantizer": v.settings.quantizer.to_dict()}
                            for v in variants]
    folder = args.out or Path("results") / f"accuracy-{document['dataset']}"
    written = write_results(document, folder)
    if args.json:
        print(strict_json(document))
        return 0
    v = document["versions"]
    print(f"dataset {document['dataset']}: {document['motions']} motions, {len(document['labels'])} labels"
          + (f", {len(document['groups'])} groups" if document["groups"] else "")
          + f"; {document['keyframes_mean']:.1f} keyframes per motion; calibrated threshold: the closest"
          f" {quantile:.0%} of pairs; {document['threads']} thread(s); {document['total_s']:.1f} s; "
          + ", ".join(f"{k} {val}" for k, val in v.items()))
    if document["group_halves"]:
        halves = document["group_halves"]
        print(f"half A groups: {', '.join(halves['a'])}; half B: {', '.join(halves['b'])}")
    print(format_table(ACCURACY_COLUMNS, document["rows"]))
    print(PROTOCOL)
    for skip in document["skipped_methods"]:
        print(f"skipped {skip['method']}: {skip['reason']}")
    if document["skipped"]:
        print(f"skipped {len(document['skipped'])} file(s) (see results.json)")
    print(f"results written to {folder}/ ({', '.join(p.name for p in written)})")
    return 0
