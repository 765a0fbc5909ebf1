"""``bench accuracy``: leave-one-out content retrieval on a folder of labelled motion files.

Every file of the folder (``.bvh`` and ``.txt``; the format is told by content) is read,
labelled by ``--label-pattern`` (first group, searched in the file name) and grouped by
``--group-pattern`` (e.g. the performer's style), cut into keyframes and turned into state
vectors of each feature kind asked for. Then every motion queries all the others, by

* the paper's codebook method, through a real (in-memory SQLite) :class:`MotionDatabase`:
  quantize the query, search the stored codebooks, one row per codebook distance;
* DTW on the keyframe sequences (:mod:`bench.baselines`, dtaidistance's C kernel);
* the mean pose (mean and std of the state vectors, Euclidean).

Metrics over the queries whose label has at least one other member: P@1, P@5, P@10 and mAP
(relevant = same label), and cross-group mAP: the query's own group is removed from the
ranking and relevant = same label in another group (a near-duplicate take of the same style
cannot help). Latency per query is the median: for codebooks quantizing the query plus a
top-10 search; for DTW and the mean pose, computing the query's distances to all others
(which a top-10 needs). A folder named ``synthetic:N`` renders N synthetic clips to BVH at
30 fps first (docs/real-files.md) and labels them by kind.
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import re
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from bench.baselines import BASELINES, dtw_unavailable
from bench.metrics import average_precision, percentile_ms, precision_at
from bench.report import format_table, write_results
from engine import progress
from engine.config import Settings, load_settings
from engine.database import MotionDatabase
from engine.errors import ConfigError, MotionError
from engine.features import EXPMAP_REFERENCES, FEATURE_KINDS, FeatureSpec, state_vectors
from engine.ingest import MOTION_SUFFIXES, compile_pattern, failure_line, motion_from_clip, read_motion_file
from engine.keyframes import KEYFRAME_RULES
from engine.motion import Motion

log = logging.getLogger(__name__)

SYNTHETIC_PREFIX = "synthetic:"
SYNTHETIC_LABEL_PATTERN = r"synthetic_([^_]+)_"


@dataclass
class AccuracyConfig:
    """What ``bench accuracy`` runs."""

    data: str
    label_pattern: str
    group_pattern: str | None = None
    features: list[str] = field(default_factory=lambda: ["angles"])
    distances: list[str] = field(default_factory=lambda: ["hausdorff", "modified_hausdorff"])
    baselines: list[str] = field(default_factory=lambda: list(BASELINES))
    settings: Settings = field(default_factory=Settings)
    out: Path | None = None
    expmap_reference: str | None = None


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
    from engine.skeleton import Joint, Skeleton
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


def _data_folder(config: AccuracyConfig) -> tuple[Path, str]:
    """The folder to read and its display name (rendering ``synthetic:N`` first)."""
    if config.data.startswith(SYNTHETIC_PREFIX):
        text = config.data[len(SYNTHETIC_PREFIX):]
        if not text.isdigit() or int(text) < 2:
            raise ConfigError(f"--data {config.data!r}: expected synthetic:N with N >= 2 (e.g. synthetic:200)")
        folder = (config.out or Path("results") / f"accuracy-synthetic-{text}") / "data"
        if not folder.is_dir() or len(list(folder.glob("*.bvh"))) != int(text):
            if folder.is_dir():
                for old in folder.glob("synthetic_*.bvh"):
                    old.unlink()
            render_synthetic(folder, int(text))
        return folder, f"synthetic-{text}"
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

class _Scores:
    def __init__(self) -> None:
        self.p1: list[float] = []
        self.p5: list[float] = []
        self.p10: list[float] = []
        self.ap: list[float] = []
        self.cross_ap: list[float] = []
        self.latency_s: list[float] = []

    def add(self, order: np.ndarray, query: int, labels: np.ndarray, groups: np.ndarray, has_groups: bool) -> None:
        """``order``: the other motions' indices, nearest first."""
        relevant = labels[order] == labels[query]
        total = int(relevant.sum())
        if total == 0:
            return
        self.p1.append(precision_at(relevant, 1))
        self.p5.append(precision_at(relevant, 5))
        self.p10.append(precision_at(relevant, 10))
        self.ap.append(average_precision(relevant, total))
        if has_groups:
            keep = groups[order] != groups[query]
            cross = relevant[keep]
            if cross.sum():
                self.cross_ap.append(average_precision(cross, int(cross.sum())))

    def row(self) -> dict:
        mean = lambda values: float(np.mean(values)) if values else float("nan")  # noqa: E731
        return {"p_at_1": mean(self.p1), "p_at_5": mean(self.p5), "p_at_10": mean(self.p10), "map": mean(self.ap),
                "cross_group_map": mean(self.cross_ap), "queries": len(self.ap), "cross_group_queries": len(self.cross_ap),
                "latency_ms_p50": percentile_ms(self.latency_s, 50), "latency_ms_p95": percentile_ms(self.latency_s, 95)}


def _ranking(distances: np.ndarray, query: int) -> np.ndarray:
    """Indices of all motions but ``query``, by (distance, index)."""
    others = np.delete(np.arange(len(distances)), query)
    return others[np.lexsort((others, distances[others]))]


# -- the run -------------------------------------------------------------------------------------

def _motions(items: list[_Item], settings: Settings) -> list[Motion]:
    return [motion_from_clip(item.clip, keyframes=settings.keyframes, feature=settings.feature,
                             key_times_s=item.key_times_s, key_rotations_deg=item.key_rotations_deg,
                             name=item.name, label=item.label, source=item.path)
            for item in items]


def _run_codebooks(motions: list[Motion], settings: Settings, distances: list[str], labels, groups, has_groups):
    rows = []
    started = time.perf_counter()
    db = MotionDatabase.open(":memory:", settings)
    try:
        ids = db.add_many(motions)
        build_s = time.perf_counter() - started
        feature = db.feature()  # with a fitted expmap reference, the one the database fitted
        stored = {row.id: row for row in db.list()}
        codewords = np.array([stored[i].n_codewords for i in ids], dtype=np.float64)
        position = {motion_id: k for k, motion_id in enumerate(ids)}
        views = {name: db if name == settings.distance else MotionDatabase(db.store, replace(settings, distance=name))
                 for name in distances}
        scores = {name: _Scores() for name in distances}
        others = len(ids) - 1
        with progress.progress(len(ids), f"{settings.feature.kind}: codebooks") as bar:
            for k, (motion_id, motion) in enumerate(zip(ids, motions)):
                exclude = frozenset({motion_id})
                begin = time.perf_counter()
                book = db.codebook(motion)
                quantize_s = time.perf_counter() - begin
                for name, view in views.items():
                    begin = time.perf_counter()
                    view.search_codebook(book.codewords, k=10, exclude=exclude)
                    scores[name].latency_s.append(quantize_s + time.perf_counter() - begin)
                    ranked = view.search_codebook(book.codewords, k=others, exclude=exclude) if others else []
                    order = np.array([position[m.motion_id] for m in ranked], dtype=np.int64)
                    scores[name].add(order, k, labels, groups, has_groups)
                bar.update(1)
        quantizer = settings.quantizer.to_dict()
        for name in distances:
            rows.append({"method": f"codebook {settings.quantizer.method} + {name}", "kind": "codebook",
                         **scores[name].row(), "codewords_mean": float(codewords.mean()),
                         "codewords_min": int(codewords.min()), "codewords_max": int(codewords.max()),
                         "build_s": build_s, "quantizer": json.dumps(quantizer, sort_keys=True), "distance": name})
    finally:
        db.close()
    return rows, feature


def _run_baseline(name: str, sequences: list[np.ndarray], labels, groups, has_groups) -> dict:
    cls = BASELINES[name]
    started = time.perf_counter()
    method = cls(sequences)
    build_s = time.perf_counter() - started
    scores = _Scores()
    with progress.progress(len(sequences), name) as bar:
        for k, query in enumerate(sequences):
            begin = time.perf_counter()
            distances = method.distances(query)
            scores.latency_s.append(time.perf_counter() - begin)
            scores.add(_ranking(distances, k), k, labels, groups, has_groups)
            bar.update(1)
    return {"method": cls.description, "kind": name, **scores.row(), "codewords_mean": None, "codewords_min": None,
            "codewords_max": None, "build_s": build_s, "quantizer": "", "distance": ""}


def versions() -> dict[str, str]:
    found = {"python": platform.python_version(), "numpy": np.__version__}
    for module in ("scipy", "dtaidistance"):
        try:
            found[module] = __import__(module).__version__
        except (ImportError, AttributeError):
            found[module] = "missing"
    return found


def run_accuracy(config: AccuracyConfig) -> dict:
    """Run the benchmark; returns the JSON-ready document (rows: one per method and feature)."""
    started = time.perf_counter()
    folder, dataset = _data_folder(config)
    label_pattern = config.label_pattern
    if label_pattern is None:
        if not config.data.startswith(SYNTHETIC_PREFIX):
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
    groups = np.array([item.group for item in items])
    has_groups = groups_re is not None
    unavailable = {name: reason for name in config.baselines
                   for reason in [dtw_unavailable() if name == "dtw" else None] if reason}
    rows, per_feature = [], {}
    for kind in config.features:
        feature_started = time.perf_counter()
        params = dict(config.settings.feature.params) if kind == config.settings.feature.kind else {}
        if kind == "expmap" and config.expmap_reference:
            params["reference"] = config.expmap_reference
        settings = replace(config.settings, feature=FeatureSpec(kind, params))
        motions = _motions(items, settings)
        feature_rows, feature = _run_codebooks(motions, settings, config.distances, labels, groups, has_groups)
        sequences = [state_vectors(m, feature) for m in motions]
        for name in config.baselines:
            if name not in unavailable:
                feature_rows.append(_run_baseline(name, sequences, labels, groups, has_groups))
        keyframes = np.array([m.n_keyframes for m in motions])
        for row in feature_rows:
            row["feature"] = kind
        rows += feature_rows
        per_feature[kind] = {"feature": feature.to_dict(), "dimension": int(sequences[0].shape[1]),
                             "keyframes_mean": float(keyframes.mean()), "keyframes_min": int(keyframes.min()),
                             "keyframes_max": int(keyframes.max()), "seconds": time.perf_counter() - feature_started}
    return {
        "dataset": dataset, "folder": str(folder), "motions": len(items), "labels": dict(Counter(labels.tolist())),
        "groups": dict(Counter(groups.tolist())) if has_groups else {}, "label_pattern": label_pattern,
        "group_pattern": config.group_pattern, "keyframes": config.settings.keyframes.to_dict(),
        "quantizer": config.settings.quantizer.to_dict(), "backend": config.settings.backend,
        "features": per_feature, "skipped": skipped,
        "skipped_methods": [{"method": n, "reason": r} for n, r in unavailable.items()],
        "versions": versions(), "read_s": read_s, "total_s": time.perf_counter() - started, "rows": rows,
    }


# -- command line ----------------------------------------------------------------------------

ACCURACY_COLUMNS = [
    ("method", "method", ""), ("p_at_1", "P@1", ".3f"), ("p_at_5", "P@5", ".3f"), ("p_at_10", "P@10", ".3f"),
    ("map", "mAP", ".3f"), ("cross_group_map", "cross-group mAP", ".3f"),
    ("latency_ms_p50", "ms/query p50", ".2f"), ("codewords_mean", "codewords/motion", ".1f"),
]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``bench accuracy``."""
    parser.add_argument("--data", required=True, metavar="DIR",
                        help="folder of labelled motion files (or synthetic:N to render N synthetic clips)")
    parser.add_argument("--label-pattern", metavar="REGEX",
                        help="label = first group of REGEX in the file name, e.g. 'dataset-1_([^_]+)_'")
    parser.add_argument("--group-pattern", metavar="REGEX",
                        help="group (e.g. style) = first group of REGEX; enables cross-group mAP")
    parser.add_argument("--feature", default=None,
                        help=f"feature kind(s), comma-separated: {', '.join(FEATURE_KINDS)} (default from config: angles)")
    parser.add_argument("--expmap-reference", choices=EXPMAP_REFERENCES,
                        help="reference pose of expmap: identity (default) or first-motion (fitted on the first file)")
    parser.add_argument("--step", type=float, metavar="SECONDS", help="seconds between keyframes")
    parser.add_argument("--keyframes", choices=KEYFRAME_RULES, help="keyframe rule (default fixed)")
    parser.add_argument("--quantizer", metavar="METHOD", help="enhanced-lbg (default), lbg, lbg-split")
    parser.add_argument("--size", type=int, help="codebook size of lbg / lbg-split")
    parser.add_argument("--target-distortion", type=float, metavar="S", help="S of enhanced LBG (paper: 4)")
    parser.add_argument("--distance", help="codebook distance(s), comma-separated (default hausdorff,modified_hausdorff)")
    parser.add_argument("--baselines", default=",".join(BASELINES),
                        help=f"comma-separated, or 'none' (default {','.join(BASELINES)})")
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


def command(args: argparse.Namespace) -> int:
    """Run ``bench accuracy`` from parsed flags; returns the exit code."""
    from engine.distances import DISTANCES

    settings = load_settings(args.config, method=args.quantizer, size=args.size,
                             target_distortion=args.target_distortion)
    if args.step is not None or args.keyframes is not None:
        settings = replace(settings, keyframes=replace(
            settings.keyframes, **({"step_s": args.step} if args.step is not None else {}),
            **({"rule": args.keyframes} if args.keyframes else {})))
    features = _split(args.feature, FEATURE_KINDS, "feature kind") or [settings.feature.kind]
    distances = _split(args.distance, sorted(DISTANCES), "distance") or ["hausdorff", "modified_hausdorff"]
    settings = replace(settings, distance=distances[0])
    baselines = [] if args.baselines.strip() == "none" else _split(args.baselines, list(BASELINES), "baseline")
    config = AccuracyConfig(data=args.data, label_pattern=args.label_pattern, group_pattern=args.group_pattern,
                            features=features, distances=distances, baselines=baselines, settings=settings,
                            out=args.out, expmap_reference=args.expmap_reference)
    document = run_accuracy(config)
    folder = args.out or Path("results") / f"accuracy-{document['dataset']}"
    written = write_results(document, folder)
    if args.json:
        print(json.dumps(document))
        return 0
    v = document["versions"]
    print(f"dataset {document['dataset']}: {document['motions']} motions, {len(document['labels'])} labels"
          + (f", {len(document['groups'])} groups" if document["groups"] else "")
          + f"; keyframes {document['keyframes']['rule']} step {document['keyframes']['step_s']:.4g} s;"
          f" quantizer {settings.quantizer.method}"
          + (f" S={settings.quantizer.target_distortion:g} T={settings.quantizer.improvement_threshold:g}"
             if settings.quantizer.method == "enhanced-lbg" else f" size={settings.quantizer.size}")
          + f"; {document['total_s']:.1f} s; " + ", ".join(f"{k} {val}" for k, val in v.items()))
    for kind, info in document["features"].items():
        print()
        print(f"feature {kind} ({info['dimension']} dims, {info['keyframes_mean']:.1f} keyframes per motion,"
              f" {info['seconds']:.1f} s)")
        print(format_table(ACCURACY_COLUMNS, [r for r in document["rows"] if r["feature"] == kind]))
    for skip in document["skipped_methods"]:
        print(f"skipped {skip['method']}: {skip['reason']}")
    if document["skipped"]:
        print(f"skipped {len(document['skipped'])} file(s) (see results.json)")
    print(f"results written to {folder}/ ({', '.join(p.name for p in written)})")
    return 0
