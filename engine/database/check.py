"""Consistency check and repair of a motion database (what ``biped check`` runs).

:func:`check_database` reads the file in one snapshot and reports :class:`Finding` s:

* **integrity** — the store's own check: SQLite's ``PRAGMA integrity_check`` (pages, b-trees,
  table indexes); on PostgreSQL the schema's tables and constraints, and b-trees by
  ``amcheck`` where installed (:meth:`engine.store.postgres.PostgresSnapshot.integrity`);
* **whole motions** — every ``animation`` row has its skeleton, its ``codebook`` row and its
  codewords numbered 0..n-1; no ``codebook``, ``representation``, ``rig`` or ``source`` row belongs to a
  motion that does not exist (orphans, which outside SQL with foreign keys off can leave);
* **shapes and dtypes** — keyframe times float64 (n,) strictly increasing, state vectors
  float64 (n, D) with D the layout's dimension, codewords float32 (D,), the index sequence
  int32 (n,) with values in 0..n_codewords-1; every value finite;
* **codebook parameters** — the quantizer JSON makes valid parameters, the stored distortion
  is the one the stored codewords give the stored state vectors, and every keyframe's
  codeword is a nearest one (what every quantizer guarantees when it stores a codebook);
* **meta** — database id, generation counter, and the layout (skeleton, feature, dimension)
  every motion must share;
* **index files** kept beside the database (``DB.<backend>.index``) — readable (magic, version,
  SHA-256), current (same database id and generation), and equal *by content* to the
  database: the same motions with exactly the same codewords. The content comparison is
  what catches edits made by outside SQL, which do not bump the generation and so leave a
  saved index that looks current.

Severity: a *problem* is something the program would not notice or cannot work around
(a broken motion, an orphan, an index that looks current but is wrong); a *note* is a state
the program already handles (a stale or corrupt index file is rebuilt when the database is
next opened; a temporary file left by a killed save is ignored).

``repair=True`` fixes what it can in one write transaction (``BEGIN IMMEDIATE``): a motion
whose state vectors are sound but whose codebook is broken or missing is quantized again
(with its stored parameters when they are valid: the codebook comes back bit for bit, as
quantizing is deterministic); a motion whose own data is broken (times, state vectors,
skeleton, feature) cannot be made whole and is removed with its codebook; orphan rows are
deleted; a missing layout or generation is restored. Then every index file that is not
current and equal to the database is rebuilt, leftover temporary files are removed, and the
check runs again: :attr:`CheckReport.remaining` is what is still wrong (SQLite-level
corruption is never "repaired" here: restore a backup or use ``sqlite3 DB .recover``).

Every read goes through the store: one consistent :class:`~engine.store.protocol.Snapshot`
(``store.snapshot()``, or ``store.repair()`` under the repair's write lock) with typed
accessors, and every write through the store's ``repair_*`` methods. What an index file
holds is read by :func:`engine.database.index_cache.read_saved`.
"""

from __future__ import annotations

import json
import os
import re
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from engine.body.skeleton import Skeleton
from engine.codebook.quantize import quantize
from engine.database.encoding import MAX_ABS_STATE
from engine.database.index_cache import (index_file, index_files, leftover_files, read_saved, saved_indexes,
                                         saved_leftovers)
from engine.errors import ConfigError, IndexFileError, MotionError, NotADatabaseError
from engine.features import state_dimension
from engine.settings import FeatureSpec, QuantizerParams, Settings
from engine.store import (WINDOW_DIGEST_KEY, MotionStore, Snapshot, SnapshotReadError, is_server_location,
                          open_store, pack_array, shown_location, unpack_array)

__all__ = ["CheckReport", "Finding", "check_database", "index_files", "leftover_files"]

PROBLEM = "problem"
NOTE = "note"

#: A temporary index file younger than this may belong to a save in progress: left alone.
LEFTOVER_AGE_S = 10.0

_DISTORTION_RTOL = 1e-6
_LAYOUT_KEYS = {"skeleton", "layout_hash", "dof", "feature", "dimension"}
_CANNOT_MEND = ("nothing changed in the database: SQLite reports corruption, which a check cannot mend"
                " (restore a backup, or salvage with: sqlite3 DB .recover)")


@dataclass(frozen=True)
class Finding:
    """One thing the check found: its severity, kind, a one-line message, and what it is about."""

    severity: str
    kind: str
    message: str
    motion_id: int | None = None
    path: str | None = None

    def to_dict(self) -> dict:
        return {"severity": self.severity, "kind": self.kind, "message": self.message,
                "motion_id": self.motion_id, "path": self.path}


@dataclass
class CheckReport:
    """What :func:`check_database` found, what a repair did, and what is still wrong."""

    path: str
    system: str = "SQLite"
    """The database system checked ("SQLite", "PostgreSQL")."""
    motions: int = 0
    codewords: int = 0
    generation: int | None = None
    integrity: list[str] = field(default_factory=list)
    findings: list[Finding] = field(default_factory=list)
    actions: list[str] = field(default_factory=list)
    remaining: list[Finding] = field(default_factory=list)
    repaired: bool = False
    dry_run: bool = False
    backup: str | None = None           # the copy a repair wrote before deleting anything
    database_changed: bool = False      # the repair wrote (or, in a dry run, would write) to the database

    @property
    def problems(self) -> list[Finding]:
        """Problems still present (after the repair, when one ran)."""
        return [f for f in self.remaining if f.severity == PROBLEM]

    @property
    def healthy(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict:
        return {"path": self.path, "healthy": self.healthy, "repaired": self.repaired, "dry_run": self.dry_run,
                "backup": self.backup, "motions": self.motions,
                "codewords": self.codewords, "generation": self.generation, "integrity": self.integrity,
                "findings": [f.to_dict() for f in self.findings], "actions": list(self.actions),
                "remaining": [f.to_dict() for f in self.remaining]}


# -- the scan of one snapshot ------------------------------------------------------------------
@dataclass
class _Scan:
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
    orphan_windows: list[int] = field(default_factory=list)  # issue 16: windows of missing motions
    window_digest: object = None               # issue 16: what a current window index file was saved for
    system: str = "SQLite"
    codebooks: dict[int, np.ndarray] = field(default_factory=dict)  # what an index built now would hold
    recipe: QuantizerParams | None = None      # issue 15: the quantizer of the database's recorded recipe

    def problem(self, kind: str, message: str, motion_id: int | None = None) -> None:
        self.findings.append(Finding(PROBLEM, kind, message, motion_id))

    @property
    def integrity_ok(self) -> bool:
        return self.integrity == ["ok"]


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


def _scan(db: Snapshot) -> _Scan:
    """Every check of the module docstring on one snapshot of the store."""
    scan = _Scan(system=getattr(db, "system", "SQLite"))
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
        scan.recipe = _recipe_quantizer(db, scan)
        _scan_motions(db, scan)
        _scan_orphans(db, scan)
    except SnapshotReadError as exc:
        scan.problem("integrity", f"the database cannot be read to the end: {exc}")
    return scan


def _scan_meta(db: Snapshot, scan: _Scan) -> None:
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


def _scan_motions(db: Snapshot, scan: _Scan) -> None:
    rows = db.motions()
    scan.motions = len(rows)
    meta_hash = scan.layout.get("layout_hash") if scan.layout else None
    parsed = []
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
            scan.problem("motion", f"{what} cannot be made whole: {broken}; --repair removes it", motion_id)
            scan.remove[motion_id] = name
            continue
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


def _decide_layout(scan: _Scan, parsed: list) -> tuple[str, str] | None:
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


def _recipe_quantizer(db: Snapshot, scan: _Scan) -> QuantizerParams | None:
    """The quantizer of the recorded recipe (issue 15; None when none is recorded). A recipe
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


def _scan_codebook(db: Snapshot, scan: _Scan, motion_id: int, what: str, state: np.ndarray) -> None:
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
        if scan.recipe is not None and params.to_dict() != scan.recipe.to_dict():  # issue 15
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


def _scan_orphans(db: Snapshot, scan: _Scan) -> None:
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
    for motion_id, count in db.orphan_windows():  # issue 16
        scan.orphan_windows.append(int(motion_id))
        scan.problem("orphan", f"{count} window row(s) belong to motion {motion_id}, which does not exist", motion_id)
    scan.window_digest = db.meta().get(WINDOW_DIGEST_KEY)


# -- index files ------------------------------------------------------------------------------
@dataclass(frozen=True)
class _IndexState:
    backend: str
    path: Path
    current: bool           # current token and equal to the database by content
    finding: Finding | None
    options: dict


def _check_index(backend: str, file: Path, scan: _Scan) -> _IndexState:
    shown = file.name

    def state(severity: str | None, message: str = "", options: dict | None = None) -> _IndexState:
        finding = None if severity is None else Finding(severity, "index", message, path=str(file))
        return _IndexState(backend, file, severity is None, finding, options or {})

    try:
        saved = read_saved(file)
    except IndexFileError as exc:
        return state(NOTE, f"{exc}; it is rebuilt when the database is next opened")
    database_id, saved_generation, options = saved.database_id, saved.generation, saved.options
    if database_id != scan.database_id:
        return state(NOTE, f"{shown} belongs to another database (id {database_id[:12] or '?'}..., this one is"
                           f" {(scan.database_id or '?')[:12]}...); it is rebuilt when the database is next opened",
                     options)
    if saved_generation != str(scan.generation):
        return state(NOTE, f"{shown} is stale (saved at generation {saved_generation}, the database is at"
                           f" {scan.generation}); it is rebuilt when the database is next opened", options)
    if saved.backend != backend:
        return state(NOTE, f"{shown} holds a {saved.backend!r} index; it is rebuilt when the database"
                           " is next opened", options)
    if any(f.severity == PROBLEM for f in scan.findings):
        return state(NOTE, f"{shown} was not compared with the database, which has problems of its own", options)
    mismatch = _compare_index(saved.vectors, saved.ids, scan.codebooks)
    if mismatch:
        return state(PROBLEM, f"{shown} looks current (generation {saved_generation}) but {mismatch}: the"
                              " database was edited outside this program; --repair rebuilds it", options)
    return state(None, options=options)


def _window_indexes(store: MotionStore) -> list[Path]:
    """The saved window index files (issue 16: ``DB.<backend>.window-index``)."""
    from engine.segments.index import WINDOW_INDEX_SUFFIX

    return [f for f in store.sidecar_files(f"*{WINDOW_INDEX_SUFFIX}").values() if f.is_file()]


def _check_window_index(file: Path, scan: _Scan) -> Finding | None:
    """What is wrong with a window index file (None: current). Stale or unreadable is a note
    (the next segment query rebuilds it); current by token but not by content is a problem."""
    try:
        saved = read_saved(file)
    except IndexFileError as exc:
        return Finding(NOTE, "index", f"{exc}; it is rebuilt at the next segment query", path=str(file))
    if saved.database_id != scan.database_id or saved.generation != str(scan.generation):
        return Finding(NOTE, "index", f"{file.name} is stale (saved at generation {saved.generation or '?'}, the database"
                                      f" is at {scan.generation}); it is rebuilt at the next segment query", path=str(file))
    if saved.content != scan.window_digest:
        return Finding(PROBLEM, "index", f"{file.name} looks current (generation {saved.generation}) but was saved for"
                                         " other windows: the database was edited outside this program; --repair"
                                         " removes it", path=str(file))
    return None


def _compare_index(vectors: np.ndarray | None, ids: np.ndarray | None, codebooks: dict[int, np.ndarray]) -> str:
    """How an index file's codeword table differs from the database's codebooks ("" when it
    does not). The search structures saved beside it come from the same in-memory index in
    the same checksummed file, and a loaded index that lacks them rebuilds them from this table."""
    from indexes.table import codeword_ids, split_codeword_ids

    expected_rows = sum(len(c) for c in codebooks.values())
    if vectors is None or ids is None or vectors.ndim != 2 or ids.shape != (len(vectors),):
        return "its codeword table is malformed"
    motions, _ = split_codeword_ids(ids)
    held = set(np.unique(motions).tolist())
    missing, extra = sorted(set(codebooks) - held), sorted(held - set(codebooks))
    if missing:
        return f"it lacks motion(s) {missing[:5]}"
    if extra:
        return f"it holds motion(s) {extra[:5]} that the database does not"
    if len(ids) != expected_rows:
        return f"it holds {len(ids)} codewords, the database {expected_rows}"
    dims = {c.shape[1] for c in codebooks.values()}
    if codebooks and dims != {vectors.shape[1]}:
        return f"its codewords have {vectors.shape[1]} numbers, the database's {sorted(dims)}"
    order = sorted(codebooks)
    want_ids = np.concatenate([codeword_ids(m, len(codebooks[m])) for m in order]) if order else ids[:0]
    want = np.concatenate([codebooks[m] for m in order]) if order else vectors[:0]
    position = np.argsort(ids, kind="stable")
    if not np.array_equal(ids[position], want_ids):
        return "its codewords are numbered differently from the database's"
    differs = np.flatnonzero(np.any(vectors[position] != want, axis=1)) if len(want) else []
    if len(differs):
        return f"its codewords of motion {int(split_codeword_ids(want_ids[differs[:1]])[0][0])} differ from the database's"
    return ""


# -- the entry point --------------------------------------------------------------------------
def check_database(path: str | os.PathLike, *, repair: bool = False, settings: Settings | None = None,
                   backends: tuple[str, ...] = (), dry_run: bool = False) -> CheckReport:
    """Check the database at ``path`` (and its index files); with ``repair``, fix what can be
    fixed and check again.

    Parameters
    ----------
    path
        A database file or server URL. A missing one, or one that is not a motion database,
        raises the error :func:`~engine.store.open_store` raises; nothing is created or changed then.
    repair
        Fix what the module docstring lists, saying what was done in
        :attr:`CheckReport.actions`.
    settings
        Quantizer parameters for a motion whose own are lost, back-end options for rebuilt
        indexes (default: :class:`Settings`).
    backends
        Back-ends whose index file should exist; a repair builds any that is missing.
    dry_run
        With ``repair``: say in :attr:`CheckReport.actions` what the repair would do, and
        change nothing (no file is written, removed or created).

    Returns
    -------
    CheckReport
        ``healthy`` is true when no problem is left (notes may remain).
    """
    settings = settings or Settings()
    if str(path) == ":memory:":
        raise MotionError("biped check needs a database file; an in-memory database has nothing to check")
    path = str(path) if is_server_location(path) else Path(path)
    store = open_store(path)  # refuses what is not a motion database, changing nothing
    report = CheckReport(shown_location(path))
    try:
        first = _snapshot_scan(store)
        if repair and dry_run:
            report.dry_run = True
            _fill(report, first, store)
            _repair_database(store, first, settings, report, write=False)
            _predict_files(store, first, backends, report)
        elif repair and first.integrity_ok:
            with store.repair() as snapshot:
                scan = _scan(snapshot)  # again, under the write lock: the state the repair acts on
                _fill(report, scan, store)
                _repair_database(store, scan, settings, report, write=True)
            report.repaired = True
        else:
            _fill(report, first, store)
            if repair:  # never write to a file SQLite calls corrupt
                report.actions.append(_CANNOT_MEND)
        if not report.repaired:
            report.remaining = list(report.findings)
            return report
        _repair_files(store, path, settings, backends, report)
    finally:
        store.close()
    again = check_database(path, settings=settings)
    report.remaining = again.findings
    report.system = again.system
    report.motions, report.codewords, report.generation = again.motions, again.codewords, again.generation
    return report


def _snapshot_scan(store: MotionStore) -> _Scan:
    """The scan of one consistent snapshot, read apart from any writer (it never blocks one
    and cannot change the store)."""
    with store.snapshot() as snapshot:
        return _scan(snapshot)  # reports what it cannot read as findings


def _fill(report: CheckReport, scan: _Scan, store: MotionStore) -> None:
    report.system = scan.system
    report.motions, report.codewords, report.generation = scan.motions, scan.codewords, scan.generation
    report.integrity = scan.integrity
    report.findings = list(scan.findings)
    for backend, file in saved_indexes(store).items():
        finding = _check_index(backend, file, scan).finding
        if finding is not None:
            report.findings.append(finding)
    for file in _window_indexes(store):  # issue 16
        finding = _check_window_index(file, scan)
        if finding is not None:
            report.findings.append(finding)
    now = time.time()
    for file in saved_leftovers(store):
        young = now - file.stat().st_mtime < LEFTOVER_AGE_S
        report.findings.append(Finding(NOTE, "leftover", f"{file.name} is left from an interrupted index save"
                                       + (" (or one in progress)" if young else "; --repair removes it"),
                                       path=str(file)))


def _saved_tokens(store: MotionStore) -> list[tuple[str, int]]:
    """(database id, generation) of every readable index file beside the database."""
    tokens = []
    for file in saved_indexes(store).values():
        try:
            saved = read_saved(file)
        except IndexFileError:
            continue
        database_id, generation = saved.database_id, saved.generation
        if re.fullmatch(r"[0-9a-f]{32}", database_id) and generation.isdigit():
            tokens.append((database_id, int(generation)))
    return tokens


def _backup_path(store: MotionStore) -> Path:
    """A name for a backup beside the database that no file has: ``DB.backup-YYYYmmddTHHMMSS``
    (``-2``, ``-3``... when taken in the same second)."""
    stamp = time.strftime("%Y%m%dT%H%M%S")
    candidate, n = store.sidecar_path(f"backup-{stamp}"), 1
    while candidate.exists():
        n += 1
        candidate = store.sidecar_path(f"backup-{stamp}-{n}")
    return candidate


def _write_backup(store: MotionStore) -> Path:
    while True:
        target = _backup_path(store)
        try:  # claim the name: two repairs in the same second never share a file
            os.close(os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            break
        except FileExistsError:
            continue
    try:
        store.repair_backup(target)
    except BaseException:
        target.unlink(missing_ok=True)
        raise
    return target


def _repair_database(store: MotionStore, scan: _Scan, settings: Settings, report: CheckReport, *,
                     write: bool) -> None:
    """Apply the fixes of one scan inside its write transaction (``write`` false: a dry run,
    which says the same and writes nothing)."""
    if not scan.integrity_ok:
        report.actions.append(_CANNOT_MEND)
        return
    if scan.refuse:
        report.actions.append(f"nothing was removed or changed: cannot decide the database layout ({scan.refuse})")
        return
    changed = False
    if scan.remove or scan.orphan_codebooks or scan.orphan_codewords or scan.orphan_rigs or scan.orphan_sources \
            or scan.orphan_windows:
        # before anything is deleted: a copy of the state the repair acts on
        target = _write_backup(store) if write else _backup_path(store)
        report.backup = str(target)
        report.actions.append(f"wrote a backup of the database to {target} before deleting anything")
    if scan.layout_fix is not None:
        if write:
            store.repair_set_meta("layout", json.dumps(scan.layout_fix, sort_keys=True))
        report.actions.append(f"restored the meta layout from the motions ({scan.layout_fix['skeleton']!r},"
                              f" {scan.layout_fix['dimension']} numbers per state vector)")
        changed = True
    for key in scan.meta_delete:
        if write:
            store.repair_delete_meta(key)
        report.actions.append(f"removed the unreadable meta {key} (no motion is left to restore it from)")
        changed = True
    for skeleton_id, layout_hash in sorted(scan.skeleton_fix.items()):
        if write:
            store.repair_skeleton_hash(skeleton_id, layout_hash)
        report.actions.append(f"recomputed the layout hash of skeleton row {skeleton_id} from its definition")
        changed = True
    tokens = _saved_tokens(store)
    if scan.database_id is None:
        ids = {database_id for database_id, _ in tokens}
        if len(ids) == 1:  # the saved indexes remember it
            (new_id,) = ids
            report.actions.append("restored the database id from the saved index file(s)")
        else:
            new_id = uuid.uuid4().hex
            report.actions.append("gave the database a new id")
        if write:
            store.repair_set_meta("database_id", new_id)
        changed = True
    for motion_id, name in scan.remove.items():
        if write:
            store.repair_remove_motion(motion_id)
        report.actions.append(f"removed motion {motion_id} ({name!r}), which could not be made whole")
        changed = True
    for motion_id, (what, params) in scan.requantize.items():
        used = params or settings.quantizer
        book = quantize(scan.states[motion_id], used)
        if write:
            store.repair_replace_codebook(motion_id, quantizer=book.params.to_dict(), codewords=book.codewords,
                                          index_sequence=book.assignment, distortion=float(book.distortion))
        report.actions.append(f"quantized {what} again ({len(book.codewords)} codewords, "
                              + ("its stored parameters)" if params else "the configured parameters: its own were lost)"))
        changed = True
    for motion_id in sorted(set(scan.orphan_codebooks) | set(scan.orphan_codewords) | set(scan.orphan_rigs)
                            | set(scan.orphan_sources) | set(scan.orphan_windows)):
        if write:
            store.repair_remove_orphans(motion_id)
        report.actions.append(f"deleted the orphan rows of missing motion {motion_id}")
        changed = True
    if scan.generation is None:
        # past every generation a saved index of this database was written at: each is stale
        generation = 1 + max([g for database_id, g in tokens] + [0])
        if write:
            store.repair_set_meta("generation", str(generation))
        report.actions.append(f"reset the generation counter to {generation} (every saved index is now stale)")
    elif changed and write:
        store.repair_bump_generation()
    report.database_changed = changed or scan.generation is None


def _predict_files(store: MotionStore, scan: _Scan, backends: tuple[str, ...], report: CheckReport) -> None:
    """What :func:`_repair_files` would do after the database repair of ``scan`` (a dry run)."""
    from indexes.registry import available_backends

    now = time.time()
    for file in saved_leftovers(store):
        if now - file.stat().st_mtime >= LEFTOVER_AGE_S:
            report.actions.append(f"removed {file.name}, left from an interrupted index save")
    if not scan.integrity_ok or scan.refuse or scan.kept:
        report.actions.append("no index rebuilt: the database still has problems")
        return
    empty = scan.motions - len(scan.remove) - len(scan.kept) <= 0
    states = {b: _check_index(b, f, scan) for b, f in saved_indexes(store).items()}
    for backend in dict.fromkeys(list(states) + list(backends)):
        state = states.get(backend)
        if state is not None and state.current and not report.database_changed:
            continue
        file = state.path if state else index_file(store, backend)
        if backend not in available_backends():
            report.actions.append(f"left {file.name}: no back-end is named {backend!r}")
        elif empty:
            report.actions.append((f"removed {file.name}: " if state else f"did not build {file.name}: ")
                                  + "the database is empty, so there is no index to keep")
        else:
            report.actions.append(f"{'rebuilt' if state else 'built'} {file.name} from the database")


def _repair_files(store: MotionStore, path: Path | str, settings: Settings, backends: tuple[str, ...],
                  report: CheckReport) -> None:
    """Rebuild every index file that is not current and equal to the database (and any of
    ``backends`` that is missing); remove old leftovers of interrupted saves."""
    from indexes.registry import available_backends

    now = time.time()
    for file in saved_leftovers(store):
        if now - file.stat().st_mtime >= LEFTOVER_AGE_S:
            file.unlink(missing_ok=True)
            report.actions.append(f"removed {file.name}, left from an interrupted index save")
    scan = _snapshot_scan(store)
    for file in _window_indexes(store):  # issue 16: a window index not current is rebuilt at its first use
        if _check_window_index(file, scan) is not None or report.database_changed:
            file.unlink(missing_ok=True)
            report.actions.append(f"removed {file.name}; the window index is rebuilt from the database at the next"
                                  " segment query")
    if any(f.severity == PROBLEM for f in scan.findings):
        report.actions.append("no index rebuilt: the database still has problems")
        return
    states = {b: _check_index(b, f, scan) for b, f in saved_indexes(store).items()}
    for backend in dict.fromkeys(list(states) + list(backends)):
        state = states.get(backend)
        if state is not None and state.current:
            continue
        file = state.path if state else index_file(store, backend)
        if backend not in available_backends():
            report.actions.append(f"left {file.name}: no back-end is named {backend!r}")
            continue
        file.unlink(missing_ok=True)
        options = state.options if state else (settings.backend_options if backend == settings.backend else {})
        report.actions.append(_rebuild_index(path, replace(settings, backend=backend), options, file.name,
                                             existed=state is not None))


def _rebuild_index(path: Path | str, settings: Settings, options: dict, shown: str, *, existed: bool) -> str:
    """Build one back-end's index from the database and save it; what happened, in words."""
    from engine.database.api import MotionDatabase

    for attempt in (options, {}):
        try:
            with MotionDatabase.open(path, replace(settings, backend_options=dict(attempt))) as db:
                if db.index is None:
                    return (f"removed {shown}: " if existed else f"did not build {shown}: ") + \
                        "the database is empty, so there is no index to keep"
                db.save_index()
        except ConfigError:
            if attempt:
                continue
            raise
        except MotionError as exc:
            return f"removed {shown} but could not rebuild it: {exc}"
        return f"{'rebuilt' if existed else 'built'} {shown} from the database" + (
            "" if attempt == options else " (with default options: the saved ones are not valid)")
    return f"removed {shown}"
