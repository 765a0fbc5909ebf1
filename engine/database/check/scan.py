"""The scan of one snapshot of a store: integrity, whole motions, shapes and dtypes, codebook
parameters, meta, and the layout every motion must share (what is decided when it is
missing or damaged). What it finds is a list of findings and what a repair would change."""

from __future__ import annotations

import json
import re
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from engine.body.skeleton import Skeleton
from engine.settings import FeatureSpec, QuantizerParams
from engine.settings.recipe import RECIPE_KEY, parse as parse_recipe
from engine.database.check.rebuild import Rebuilt, rebuild_from_source
from engine.database.check.report import PROBLEM, Finding
from engine.ingest.encoding import MAX_ABS_STATE
from engine.errors import ConfigError, MotionError, NotADatabaseError
from engine.features import state_dimension
from engine.store.text import read_text
from engine.store import WINDOW_DIGEST_KEY, MotionStore, Snapshot, SnapshotReadError, pack_array, unpack_array

_DISTORTION_RTOL = 1e-6
#: SQLite's integrity messages about an index whose table is sound.
_INDEX_DAMAGE = re.compile(r"(row \d+ missing from|wrong # of entries in|non-unique entry in) index \w+")
_SHOWN_TEXT = 60  # characters of a damaged text value a finding shows: a line stays readable
_LAYOUT_KEYS = {"skeleton", "layout_hash", "dof", "feature", "dimension"}


@dataclass
class Scan:
    findings: list[Finding] = field(default_factory=list)
    integrity: list[str] = field(default_factory=list)
    motions: int = 0
    codewords: int = 0
    database_id: str | None = None
    generation: int | None = None
    layout: dict | None = None
    layout_fix: dict | None = None            # a layout to store (it was missing or damaged)
    layout_error: str | None = None           # why the stored layout is unreadable (None: fine or missing)
    meta_delete: list[str] = field(default_factory=list)   # meta keys to remove
    skeleton_fix: dict[int, str] = field(default_factory=dict)  # skeleton row -> the layout hash its definition gives
    kept: list[int] = field(default_factory=list)           # motions with a problem the repair cannot mend
    refuse: str | None = None                 # why the repair must change nothing (the layout is undecidable)
    states: dict[int, np.ndarray] = field(default_factory=dict)  # state vectors of the motions to quantize again
    remove: dict[int, str] = field(default_factory=dict)        # motion id -> name
    requantize: dict[int, tuple[str, QuantizerParams | None]] = field(default_factory=dict)
    orphan_codebooks: list[int] = field(default_factory=list)
    orphan_codewords: list[int] = field(default_factory=list)
    orphan_rigs: list[int] = field(default_factory=list)
    orphan_sources: list[int] = field(default_factory=list)
    orphan_windows: list[int] = field(default_factory=list)  # windows of missing motions
    window_digest: object = None               # what a current window index file was saved for
    system: str = "SQLite"
    codebooks: dict[int, np.ndarray] = field(default_factory=dict)  # what an index built now would hold
    recipe: QuantizerParams | None = None      # the quantizer of the database's recorded recipe
    rebuild: dict[int, tuple[str, Rebuilt]] = field(default_factory=dict)  # motions remade from their source file
    text_fix: dict[tuple[int, str], str | bytes] = field(default_factory=dict)  # (motion, column) -> value to store

    def problem(self, kind: str, message: str, motion_id: int | None = None) -> None:
        self.findings.append(Finding(PROBLEM, kind, message, motion_id))

    @property
    def integrity_ok(self) -> bool:
        return self.integrity == ["ok"]

    @property
    def only_indexes_damaged(self) -> bool:
        """Whether every integrity message is about a table index (its entries, not its table)
        and every row read is sound: the index disagrees with a sound table, and rebuilding the
        indexes from their tables (REINDEX) mends that without loss. (A row garbled in place,
        an overflow page of random bytes, also makes its index disagree: that is not mended.)"""
        return not self.integrity_ok and bool(self.integrity) and all(
            _INDEX_DAMAGE.fullmatch(message) for message in self.integrity) and all(
            finding.kind == "integrity" for finding in self.findings if finding.severity == PROBLEM)


class _Broken(Exception):
    """A part of one motion that is not sound (its message says how)."""


def _array(blob: object, what: str, dtype: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """A stored array of the given dtype and shape (None: any length), finite, or _Broken."""
    if not isinstance(blob, bytes):
        raise _Broken(f"{what} is not an array blob")
    try:
        array = unpack_array(blob)
    except NotADatabaseError as exc:
        raise _Broken(f"{what} is a malformed array ({str(exc).split('(', 1)[-1].rstrip(')')})") from None
    if array.dtype != np.dtype(dtype):
        raise _Broken(f"{what} has dtype {array.dtype}, expected {np.dtype(dtype)}")
    if len(array.shape) != len(shape) or any(n is not None and n != m for n, m in zip(shape, array.shape)) \
            or 0 in array.shape:
        shown = tuple("any" if n is None else n for n in shape)
        raise _Broken(f"{what} has shape {array.shape}, expected {shown}".replace("'", ""))
    if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        raise _Broken(f"{what} holds NaN or infinite values")
    return array


def _parse(make, what: str):
    """``make()``, or a _Broken naming ``what`` when the stored text does not make one."""
    try:
        return make()
    except (ValueError, TypeError, AttributeError, KeyError, MotionError) as exc:
        return _Broken(f"its {what} is not valid ({exc})")


def _codewords(blobs: list[tuple[int, bytes]], dim: int) -> np.ndarray:
    """The codewords of one motion, float32 (n, dim): one comparison of each blob with the
    header every well-formed codeword has, then a single read of the payloads."""
    header = pack_array(np.zeros(dim, dtype=np.float32))[: -4 * dim]
    size = len(header) + 4 * dim
    if all(isinstance(b, bytes) and len(b) == size and b.startswith(header) for _, b in blobs):
        codewords = np.frombuffer(b"".join(b[len(header):] for _, b in blobs), dtype="<f4").reshape(len(blobs), dim)
        if np.all(np.isfinite(codewords)):
            return codewords
    return np.stack([_array(b, f"codeword {n}", "<f4", (dim,)) for n, b in blobs])  # says which and why


def scan_snapshot(db: Snapshot) -> Scan:
    """Every check of the module docstring on one snapshot of the store."""
    scan = Scan(system=getattr(db, "system", "SQLite"))
    try:
        scan.integrity = db.integrity(20)
    except SnapshotReadError as exc:
        scan.integrity = [str(exc)]
    if not scan.integrity_ok:
        shown = 5
        for message in scan.integrity[:shown]:
            scan.problem("integrity", f"{scan.system} integrity check: {message}")
        if len(scan.integrity) > shown:
            scan.problem("integrity", f"{scan.system} integrity check: {len(scan.integrity) - shown} more message(s)")
    try:
        _scan_meta(db, scan)
        _scan_text(db, scan)
        scan.recipe = _recipe_quantizer(db, scan)
        _scan_motions(db, scan)
        _scan_orphans(db, scan)
    except SnapshotReadError as exc:
        scan.problem("integrity", f"the database cannot be read to the end: {exc}")
    return scan


def _scan_meta(db: Snapshot, scan: Scan) -> None:
    meta = db.meta()
    database_id = meta.get("database_id")
    if isinstance(database_id, str) and re.fullmatch(r"[0-9a-f]{32}", database_id):
        scan.database_id = database_id
    else:
        scan.problem("meta", f"meta database_id is {database_id!r}, not a 32-digit hex id")
    try:
        scan.generation = int(meta.get("generation"))
        if scan.generation < 0:
            raise ValueError
    except (TypeError, ValueError):
        scan.generation = None
        scan.problem("meta", f"meta generation is {meta.get('generation')!r}, not a count of writes;"
                             " saved indexes cannot tell whether they are stale")
    if "layout" in meta:
        try:
            layout = json.loads(meta["layout"])
            if not isinstance(layout, dict) or not _LAYOUT_KEYS <= set(layout):
                raise ValueError(f"it needs the fields {', '.join(sorted(_LAYOUT_KEYS))}")
            FeatureSpec.from_dict(layout["feature"])
            if not isinstance(layout["dimension"], int) or layout["dimension"] < 1:
                raise ValueError(f"dimension {layout['dimension']!r}")
            scan.layout = layout
        except (ValueError, TypeError, AttributeError, ConfigError) as exc:
            scan.layout_error = f"meta layout is not valid ({exc})"


def _scan_text(db: Snapshot, scan: Scan) -> None:
    """Text values that are not UTF-8 (a flipped byte, outside SQL): each read as shown (the
    reads never fail on them) and mended as stored. A source path keeps its very bytes (stored
    as a path that is not UTF-8 is); any other column keeps the shown text, its ``\\xNN``
    escapes marking the bytes that were not text."""
    for motion_id, column, data in db.damaged_text():
        shown = read_text(data)
        said = shown if len(shown) <= _SHOWN_TEXT else shown[:_SHOWN_TEXT] + "..."
        if column == "file_animation":
            scan.text_fix[(motion_id, column)] = data
            how = "--repair keeps its bytes as a source path that is not UTF-8"
        else:
            scan.text_fix[(motion_id, column)] = shown
            how = "--repair stores it as the shown text"
        scan.problem("text", f"motion {motion_id}: its {column} is not valid UTF-8 text ('{said}'); {how}", motion_id)


def _scan_motions(db: Snapshot, scan: Scan) -> None:
    rows = db.motions()
    scan.motions = len(rows)
    meta_hash = scan.layout.get("layout_hash") if scan.layout else None
    parsed = []
    recipe = parse_recipe(db.meta().get(RECIPE_KEY))
    keyframes = recipe.get("keyframes") if recipe else None  # what a rebuild from a source file selects by
    skeletons: dict[object, Skeleton | _Broken] = {}  # motions share a few definitions: parse each once
    features: dict[object, dict | _Broken] = {}
    for row in rows:
        motion_id, name, feature, n_keyframes = row.id, row.name, row.feature, row.n_keyframes
        times, vectors = row.keyframe_times, row.state_vectors
        definition, layout_hash, skeleton_id = row.skeleton_definition, row.skeleton_layout_hash, row.skeleton_id
        what = f"motion {motion_id} ({name!r})"
        try:
            if definition is None:
                raise _Broken("its skeleton row is missing")
            if definition not in skeletons:
                skeletons[definition] = _parse(lambda: Skeleton.from_dict(json.loads(definition)), "skeleton definition")
                skeleton = skeletons[definition]
                if not isinstance(skeleton, _Broken) and skeleton.layout_hash != layout_hash:
                    if layout_hash is not None and layout_hash == meta_hash:
                        # the stored hash and the meta layout agree: the definition is what changed
                        skeletons[definition] = _Broken("its skeleton definition is not valid (it no longer gives"
                                                        f" the layout hash {layout_hash!r} stored with it and in meta)")
                    else:  # the hash is derived from the definition: a damaged copy is recomputed
                        scan.skeleton_fix[int(skeleton_id)] = skeleton.layout_hash
                        scan.problem("skeleton", f"skeleton row {skeleton_id} ({skeleton.name!r}) stores the layout hash"
                                                 f" {layout_hash!r}, but its definition gives {skeleton.layout_hash!r};"
                                                 " --repair recomputes it from the definition")
            skeleton = skeletons[definition]
            if isinstance(skeleton, _Broken):
                # a skeleton row is shared: a motion is never removed for it (the repair cannot
                # rebuild a definition, but the motion's own rows may be intact)
                scan.problem("motion", f"{what} cannot be made whole: {skeleton}; --repair keeps it (a skeleton"
                                       " definition cannot be rebuilt: restore the skeleton row from a backup)",
                             motion_id)
                scan.kept.append(motion_id)
                continue
        except _Broken as broken:
            scan.problem("motion", f"{what} cannot be made whole: {broken}; --repair keeps it (restore the skeleton"
                                   " row from a backup)", motion_id)
            scan.kept.append(motion_id)
            continue
        try:
            if feature not in features:
                features[feature] = _parse(lambda: FeatureSpec.from_dict(json.loads(feature)).to_dict(), "feature")
            feature_dict = features[feature]
            if isinstance(feature_dict, _Broken):
                raise feature_dict
            if not isinstance(n_keyframes, int) or n_keyframes < 1:
                raise _Broken(f"n_keyframes is {n_keyframes!r}")
            times_s = _array(times, "keyframe times", "<f8", (n_keyframes,))
            if np.any(np.diff(times_s) <= 0):
                raise _Broken("keyframe times do not increase")
            state = _array(vectors, "state vectors", "<f8", (n_keyframes, None))
            huge = np.abs(state) > MAX_ABS_STATE
            if huge.any():
                row, col = map(int, np.argwhere(huge)[0])
                raise _Broken(f"its state vectors hold {state[row, col]:g} at keyframe {row}, column {col}: beyond"
                              f" ±{MAX_ABS_STATE:g}, the range a stored state vector must stay in")
            width = _parse(lambda: state_dimension(FeatureSpec.from_dict(feature_dict), skeleton), "feature")
            if isinstance(width, _Broken):
                raise width
            if state.shape[1] != width:
                raise _Broken(f"its state vectors have {state.shape[1]} numbers, but its skeleton and feature give"
                              f" {width}")
        except _Broken as broken:
            known = features.get(feature)
            rebuilt = rebuild_from_source(db, motion_id, known, skeleton, keyframes) if isinstance(known, dict) \
                else "its feature is not known"
            if isinstance(rebuilt, str):
                scan.problem("motion", f"{what} cannot be made whole: {broken}, and {rebuilt}; --repair removes it",
                             motion_id)
                scan.remove[motion_id] = name
                continue
            scan.problem("motion", f"{what}: {broken}; its source file {rebuilt.source}"
                                   f"{' (kept in the database)' if rebuilt.kept else ''} has the same SHA-256:"
                                   " --repair rebuilds it from the file", motion_id)
            scan.rebuild[motion_id] = (what, rebuilt)
            feature_dict, state = known, rebuilt.state_vectors
        parsed.append((motion_id, name, skeleton, feature_dict, state))

    chosen = _decide_layout(scan, parsed)
    for motion_id, name, skeleton, feature_dict, state in parsed:
        what = f"motion {motion_id} ({name!r})"
        if chosen is not None and _signature(skeleton, feature_dict) != chosen:
            scan.problem("motion", f"{what} cannot be made whole: its skeleton or feature differs from the database"
                                   " layout, which the other motions share; --repair removes it", motion_id)
            scan.remove[motion_id] = name
            continue
        _scan_codebook(db, scan, motion_id, what, state)


#: The skeleton part of the signature of the rig-free feature ``canonical``: its motions share
#: the feature alone, whatever their rigs (docs/rigs.md).
_ANY_RIG = "any rig"


def _signature(skeleton: Skeleton, feature: dict) -> tuple[str, str]:
    rig = _ANY_RIG if feature.get("kind") == "canonical" else skeleton.layout_hash
    return rig, json.dumps(feature, sort_keys=True)


def _decide_layout(scan: Scan, parsed: list) -> tuple[str, str] | None:
    """The layout signature the database's motions are held to (None when it cannot be
    decided: ``scan.refuse`` says why). The meta layout counts as one witness: when all or a
    clear majority (two thirds) of the sound motions agree with each other and not with it, it
    is the meta that is damaged, and ``scan.layout_fix`` holds the layout made from them."""
    meta = scan.layout
    if not parsed:
        if scan.layout_error is not None and not scan.kept:
            # no motion is left to say what the layout is: the next add records a new one
            scan.meta_delete.append("layout")
            scan.problem("meta", f"{scan.layout_error}, and no sound motion says what it should be;"
                                 " --repair removes it (the next add records the layout again)")
        elif scan.layout_error is not None:
            scan.problem("meta", f"{scan.layout_error}; --repair cannot restore it while the motions' skeleton"
                                 " definitions are broken")
        return None
    groups = Counter(_signature(s, f) for _, _, s, f, _ in parsed)
    (top, top_n), total = groups.most_common(1)[0], len(parsed)
    meta_sig = None
    if meta is not None:
        meta_feature = _parse(lambda: json.dumps(FeatureSpec.from_dict(meta["feature"]).to_dict(), sort_keys=True),
                              "feature")
        rig_free = isinstance(meta["feature"], dict) and meta["feature"].get("kind") == "canonical"
        meta_sig = (_ANY_RIG if rig_free else meta["layout_hash"], meta_feature)
    if meta_sig in groups and groups[meta_sig] >= top_n:
        chosen = meta_sig
    elif meta_sig in groups:
        scan.refuse = (f"the meta layout agrees with {groups[meta_sig]} motion(s), but {top_n} of the {total} sound"
                       " motions share another layout")
    elif 2 * (total - top_n) <= top_n:
        chosen = top
    else:
        scan.refuse = (f"the {total} sound motions do not agree on a layout (the largest group holds {top_n}), and"
                       + (" the meta layout matches none of them" if meta is not None else " the meta layout is "
                          + ("missing" if scan.layout_error is None else "unreadable")))
    if scan.refuse:
        scan.problem("meta", f"cannot decide the database layout: {scan.refuse}; --repair changes nothing"
                             " (restore a backup, or remove the motions that do not belong with biped remove)")
        return None
    members = [(m, s, f, v) for m, _, s, f, v in parsed if _signature(s, f) == chosen]
    names = [s.name for _, s, _, _ in members]
    name = meta["skeleton"] if meta is not None and meta.get("skeleton") in names else names[0]
    skeleton = next(s for _, s, _, _ in members if s.name == name)
    expected = {"skeleton": name, "layout_hash": skeleton.layout_hash, "dof": skeleton.dof, "feature": members[0][2],
                "dimension": int(members[0][3].shape[1])}
    if meta is not None and all(meta.get(key) == expected[key] for key in ("skeleton", "layout_hash", "dof", "dimension")) \
            and meta_sig == chosen:
        return chosen
    agree = "all" if len(members) == total else f"{len(members)} of the {total}"
    if meta is None:
        said = ("is missing" if scan.layout_error is None else f"is unreadable ({scan.layout_error})")
        scan.problem("meta", f"meta layout {said} although the database holds motions; {agree} sound motions"
                             " share one layout, so --repair restores it from the motions")
    else:
        differs = [f"{key} {meta.get(key)!r} (the motions: {expected[key]!r})" for key in ("skeleton", "layout_hash",
                   "dof", "dimension") if meta.get(key) != expected[key]]
        if meta_sig[1] != chosen[1]:
            differs.append(f"feature {json.dumps(meta.get('feature'), sort_keys=True)}")
        scan.problem("meta", f"meta layout says {', '.join(differs)}; {agree} sound motions agree with each other,"
                             " so the meta is what is damaged: --repair restores it from the motions")
    scan.layout_fix = {**{k: v for k, v in (meta or {}).items() if k not in expected}, **expected}
    return chosen


def _recipe_quantizer(db: Snapshot, scan: Scan) -> QuantizerParams | None:
    """The quantizer of the recorded recipe (None when none is recorded). A recipe
    that cannot be read is a problem: the codebooks cannot be checked against it."""
    from engine.settings.recipe import RECIPE_KEY, parse

    text = db.meta().get(RECIPE_KEY)
    if text is None:
        return None
    found = parse(text if isinstance(text, str) else None)
    try:
        return QuantizerParams.from_dict(dict(found["quantizer"])) if found else None
    except (TypeError, ValueError, MotionError):
        found = None
    finally:
        if found is None:
            scan.problem("meta", f"the recorded codebook recipe is not readable ({str(text)[:60]!r})")
    return None


def _scan_codebook(db: Snapshot, scan: Scan, motion_id: int, what: str, state: np.ndarray) -> None:
    row = db.codebook(motion_id)
    blobs = db.codeword_blobs(motion_id)
    params = None
    try:
        if row is None:
            raise _Broken("its codebook row is missing")
        quantizer, n_codewords, distortion, sequence = row.quantizer, row.n_codewords, row.distortion, row.index_sequence
        try:
            params = QuantizerParams.from_dict(json.loads(quantizer))
        except (ValueError, TypeError, AttributeError, MotionError) as exc:
            raise _Broken(f"its quantizer parameters are not valid ({exc})") from None
        if not blobs:
            raise _Broken("it has no codewords")
        if not isinstance(n_codewords, int) or [n for n, _ in blobs] != list(range(n_codewords)):
            raise _Broken(f"its codewords are numbered {[n for n, _ in blobs][:8]} but the codebook says"
                          f" {n_codewords!r}")
        dim = state.shape[1]
        codewords = _codewords(blobs, dim)
        assignment = _array(sequence, "index sequence", "<i4", (state.shape[0],))
        if assignment.min() < 0 or assignment.max() >= n_codewords:
            raise _Broken(f"its index sequence names codewords outside 0..{n_codewords - 1}")
        if not isinstance(distortion, (int, float)) or not np.isfinite(distortion) or distortion < 0:
            raise _Broken(f"its distortion is {distortion!r}")
        _check_quantization(state, codewords, assignment, float(distortion), params)
        if scan.recipe is not None and params.to_dict() != scan.recipe.to_dict():
            shown = {k: v for k, v in params.to_dict().items() if scan.recipe.to_dict()[k] != v}
            wanted = {k: scan.recipe.to_dict()[k] for k in shown}
            params = scan.recipe  # quantized again by the recipe
            raise _Broken(f"its codebook was made with quantizer {json.dumps(shown)}, not the database's"
                          f" recipe {json.dumps(wanted)}")
    except _Broken as broken:
        if blobs or row is not None:
            scan.problem("codebook", f"{what}: {broken}; --repair quantizes its state vectors again", motion_id)
        else:
            scan.problem("incomplete", f"{what} is incomplete: {broken} and no codewords; --repair quantizes"
                                       " its state vectors again", motion_id)
        scan.requantize[motion_id] = (what, params)
        scan.states[motion_id] = state
        return
    scan.codewords += len(codewords)
    scan.codebooks[motion_id] = codewords


def _check_quantization(state: np.ndarray, codewords: np.ndarray, assignment: np.ndarray,
                        distortion: float, params: QuantizerParams) -> None:
    """The index sequence names a nearest codeword of every keyframe and the stored distortion
    is what those codewords give (mean distance, or mean squared distance for ``mse``)."""
    stored = codewords.astype(np.float64)
    diff = state[:, None, :] - stored[None, :, :]
    distances = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    assigned = distances[np.arange(len(state)), assignment]
    nearest = distances.min(axis=1)
    slack = 1e-9 * (1.0 + nearest)
    if np.any(assigned > nearest + slack):
        frame = int(np.argmax(assigned - nearest))
        raise _Broken(f"keyframe {frame} is assigned codeword {int(assignment[frame])}, which is not its nearest")
    measured = float(np.mean(nearest ** 2) if params.distortion == "mse" else np.mean(nearest))
    if not np.isclose(measured, distortion, rtol=_DISTORTION_RTOL, atol=1e-9):
        raise _Broken(f"its stored distortion {distortion:.6g} is not the {measured:.6g} its codewords give")


def _scan_orphans(db: Snapshot, scan: Scan) -> None:
    for motion_id in db.orphan_codebooks():
        scan.orphan_codebooks.append(int(motion_id))
        scan.problem("orphan", f"a codebook row belongs to motion {motion_id}, which does not exist", motion_id)
    for motion_id, count in db.orphan_codewords():
        scan.orphan_codewords.append(int(motion_id))
        scan.problem("orphan", f"{count} codeword row(s) belong to motion {motion_id}, which does not exist",
                     motion_id)
    for motion_id in db.orphan_rigs():
        scan.orphan_rigs.append(int(motion_id))
        scan.problem("orphan", f"a rig row belongs to motion {motion_id}, which does not exist", motion_id)
    for motion_id in db.orphan_sources():
        scan.orphan_sources.append(int(motion_id))
        scan.problem("orphan", f"a kept source file belongs to motion {motion_id}, which does not exist", motion_id)
    for motion_id, count in db.orphan_windows():
        scan.orphan_windows.append(int(motion_id))
        scan.problem("orphan", f"{count} window row(s) belong to motion {motion_id}, which does not exist", motion_id)
    scan.window_digest = db.meta().get(WINDOW_DIGEST_KEY)


def snapshot_scan(store: MotionStore) -> Scan:
    """The scan of one consistent snapshot, read apart from any writer (it never blocks one
    and cannot change the store)."""
    with store.snapshot() as snapshot:
        return scan_snapshot(snapshot)  # reports what it cannot read as findings
