"""From motion files to store records: format detection, keyframes, labels, encoding.

* :func:`read_motion_file` reads one file, once, into a :class:`LoadedFile`: the clip, the
  SHA-256 of the file's bytes (the bytes parsed), and the key times when the file gives sparse
  keys (Milkshape). The format is told by the content
  (:func:`engine.formats.detect.detect_format`), whatever the file is called.
* :func:`motion_from_clip` turns a clip into a :class:`~engine.motion.Motion`: the file's
  joints with their rotation channels as DOF (position channels are not DOF), at the
  keyframes chosen by :mod:`engine.features.keyframes` (sparse clips keep their keys).
* :mod:`.encoding` turns motions into what the store keeps (state vectors, codebook, layout,
  content hash) for one state of a database (:class:`~engine.ingest.encoding.EncodingTarget`).
* :func:`encode_file` is one file's work (parse, keyframes, state vectors, codebook), which
  needs no database; :mod:`engine.ingest.pools` runs it in this process, in worker processes
  or on Ray, while :func:`engine.database.writes.ingest_files`, the one writer, commits in
  input order (docs/scaling.md).
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from engine.body.rotations import matrices_to_euler_deg
from engine.body.skeleton import Skeleton
from engine.errors import FormatError, MotionError
from engine.features import state_vectors
from engine.settings import FeatureSpec, KeyframeSpec
from engine.features import trajectory
from engine.features.keyframes import select_keyframes
from engine.formats.asfamc import read_asfamc
from engine.formats.bvh import parse_bvh
from engine.formats.clip import Clip
from engine.formats.detect import MOTION_SUFFIXES, detect_format
from engine.formats.files import DEFAULT_MAX_BYTES, read_limited
from engine.formats.milkshape import keyframe_times, milkshape_to_clip, parse_milkshape, sample_pose
from engine.ingest.encoding import Batch, EncodingTarget, joint_mapped
from engine.motion import Motion

log = logging.getLogger(__name__)


# -- files -------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class LoadedFile:
    """One motion file as read: the dense clip, the format, the SHA-256 of its bytes, and
    the times (seconds from the first frame) of its keys when the file gives sparse keys."""

    clip: Clip
    format: str
    sha256: str
    key_times_s: np.ndarray | None = None
    key_rotations_deg: np.ndarray | None = None


def read_motion_file(path: str | os.PathLike, *, max_bytes: int = DEFAULT_MAX_BYTES,
                     data: bytes | None = None, amc_fps: float | None = None) -> LoadedFile:
    """Read a BVH, Milkshape 3D ASCII or AMC file, the format told by its content. The file is
    read once: the bytes hashed (``sha256``) are the bytes parsed. ``data``: the file's bytes
    when already read. An AMC motion is read with the ``.asf`` beside it
    (:func:`engine.formats.asfamc.find_asf`) at ``amc_fps`` (default 120, CMU's); an ASF
    alone is a skeleton without motion, an error.

    Milkshape files give keys: when some frame between the first and the last key has no
    key, the file is *sparse* and its keys (the union of all bones' key times) are kept as
    the keyframes; otherwise it is dense like BVH and keyframes are selected.
    """
    path = Path(path)
    if data is None:
        data = read_limited(path, max_bytes)
    digest = hashlib.sha256(data).hexdigest()
    kind = detect_format(data, path.name)
    if kind == "bvh":
        return LoadedFile(parse_bvh(data, path.name, source=str(path)), kind, digest)
    if kind == "asf":
        raise FormatError(f"{path.name}: an ASF file is a skeleton without motion; add its .amc motions"
                          " (each finds its .asf beside it)")
    if kind == "amc":
        return LoadedFile(read_asfamc(path, data=data, fps=amc_fps, max_bytes=max_bytes), kind, digest)
    model = parse_milkshape(data, path.name, source=str(path))
    clip = milkshape_to_clip(model)
    keys = keyframe_times(model)
    if len(keys) >= 1 and not (len(keys) >= 2 and np.allclose(np.diff(keys), 1.0)):
        start = float(clip.times_s[0])
        pose = sample_pose(model, keys)
        order = [model.bone_names.index(j.name) for j in clip.skeleton.joints]
        axes = clip.skeleton.joints[0].axes
        angles = matrices_to_euler_deg(pose.rotations[:, order], axes).reshape(len(keys), -1)
        # Milkshape key times are frame numbers from 1 at 30 fps, as milkshape_to_clip reads them
        times = (keys - 1.0) * clip.frame_time_s - start
        return LoadedFile(clip, kind, digest, times, angles)
    return LoadedFile(clip, kind, digest)


# -- clip -> motion ------------------------------------------------------------------------------

def layout_name(skeleton: Skeleton) -> str:
    """A skeleton name made from its layout, so files with the same joints share one."""
    return f"{skeleton.joints[0].name}-{len(skeleton.joints)}j-{skeleton.layout_hash[:8]}"


def motion_from_clip(clip: Clip, *, keyframes: KeyframeSpec | None = None, feature: FeatureSpec | None = None,
                     key_times_s: np.ndarray | None = None, key_rotations_deg: np.ndarray | None = None,
                     name: str | None = None, label: str = "", source: str | None = None) -> Motion:
    """A :class:`~engine.motion.Motion` from a clip.

    Parameters
    ----------
    clip
        What a reader returned. Its skeleton is kept (joints, rotation channels as axes,
        offsets) under a name made from its layout; of the translations only the pelvis'
        world position is kept (``Motion.pelvis_positions``, for the trajectory block: every
        feature kind removes the rest).
    keyframes
        How to pick keyframes from the dense frames (default: fixed step,
        :data:`engine.features.keyframes.DEFAULT_STEP_S`). ``adaptive`` measures pose change in the
        space of ``feature``.
    feature
        The feature kind the motion will be compared in (used by the adaptive rule only).
    key_times_s, key_rotations_deg
        Sparse keys given by the file: they become the keyframes, and no selection is made.
    name, label, source
        Stored with the motion; name and source default to the clip's.
    """
    keyframes = keyframes or KeyframeSpec()
    skeleton = Skeleton(layout_name(clip.skeleton), clip.skeleton.joints)
    meta = {"frames": clip.n_frames, "frame_time_s": clip.frame_time_s}
    common = dict(name=clip.name if name is None else name, label=label,
                  source=clip.source if source is None else source)
    pelvis = trajectory.pelvis_world_positions(clip)  # the pelvis' travel, wherever the chain carries it
    if key_times_s is not None:
        meta["keyframes"] = "file"
        key_times = np.asarray(key_times_s, dtype=np.float64)
        return Motion(skeleton=skeleton, times_s=key_times, angles_deg=key_rotations_deg, meta=meta,
                      pelvis_positions=trajectory.sample_positions(pelvis, clip.times_s, key_times), **common)
    poses = None
    if keyframes.rule == "adaptive" and clip.n_frames > 2:
        dense = Motion(skeleton=skeleton, times_s=clip.times_s, angles_deg=clip.rotations_deg)
        feature = feature or FeatureSpec()
        poses = state_vectors(dense, feature if feature.resolved else FeatureSpec(feature.kind))
    frames = select_keyframes(clip.n_frames, clip.frame_time_s, keyframes, poses)
    meta["keyframes"] = keyframes.to_dict()
    return Motion(skeleton=skeleton, times_s=clip.times_s[frames], angles_deg=clip.rotations_deg[frames],
                  meta=meta, pelvis_positions=pelvis[frames], **common)


def load_motion(path: str | os.PathLike, *, keyframes: KeyframeSpec | None = None,
                feature: FeatureSpec | None = None, label: str = "",
                amc_fps: float | None = None) -> tuple[Motion, str]:
    """Read a file and make its motion; returns the motion and the file's SHA-256."""
    loaded = read_motion_file(path, amc_fps=amc_fps)
    motion = motion_from_clip(loaded.clip, keyframes=keyframes, feature=feature, key_times_s=loaded.key_times_s,
                              key_rotations_deg=loaded.key_rotations_deg, label=label, source=str(path))
    return motion, loaded.sha256


# -- labels and paths ----------------------------------------------------------------------------

def compile_pattern(pattern: str, flag: str = "--label-pattern") -> re.Pattern:
    """A regular expression with at least one group, or a clear error."""
    try:
        compiled = re.compile(pattern)
    except re.error as exc:
        raise MotionError(f"{flag} {pattern!r} is not a valid regular expression: {exc}") from None
    if compiled.groups < 1:
        raise MotionError(f"{flag} {pattern!r} needs a group in parentheses: the label is the first group's match")
    return compiled


def label_from_name(path: str | os.PathLike, pattern: re.Pattern, flag: str = "--label-pattern") -> str:
    """The first group of ``pattern`` searched in the file's name; no match is an error."""
    name = Path(path).name
    match = pattern.search(name)
    if match is None or match.group(1) is None:
        raise FormatError(f"{name}: the file name does not match {flag} {pattern.pattern!r}")
    return match.group(1)


def expand_paths(arguments: Iterable[str | os.PathLike]) -> list[Path]:
    """Files named by the arguments: a file as it is, a folder as its ``.bvh``, ``.txt`` and
    ``.amc`` files (recursively, sorted), a glob pattern that names no file (quoted, so the shell did
    not expand it) as its matches. Order is kept; repeats are dropped."""
    return [path for path, _ in expand_paths_found(arguments)]


def expand_paths_found(arguments: Iterable[str | os.PathLike]) -> list[tuple[Path, bool]]:
    """:func:`expand_paths` with, for each file, whether it was found in a folder (or by a
    glob pattern) rather than named: such a file that is no motion file is skipped, not failed."""
    import glob

    seen: set[str] = set()
    out: list[tuple[Path, bool]] = []

    def take(path: Path, found: bool = False) -> None:
        key = os.path.abspath(path)
        if key not in seen:
            seen.add(key)
            out.append((path, found))

    for argument in arguments:
        path = Path(argument)
        if path.is_dir():
            for found in sorted(p for p in path.rglob("*") if p.is_file() and p.suffix.lower() in MOTION_SUFFIXES):
                take(found, True)
        elif not path.exists() and glob.has_magic(str(argument)):
            matches = sorted(glob.glob(str(argument), recursive=True))
            if not matches:
                take(path)  # reported as missing
            for match in matches:
                take(Path(match), True)
        else:
            take(path)
    return out


def _is_motion(data: bytes, path: str | os.PathLike) -> bool:
    """Whether the content is one of the motion formats (an ASF skeleton counts: it is named)."""
    try:
        detect_format(data, Path(path).name)
    except FormatError:
        return False
    return True


# -- one file's work, wherever it runs ------------------------------------------------------------

def failure_line(path: str | os.PathLike, error: BaseException) -> str:
    """``"PATH line N: reason"`` for a reader's message (which names the file by its base
    name), else ``"PATH: reason"``."""
    from engine.store import shown_text

    text = shown_text(str(error))
    name = shown_text(Path(path).name)
    shown = shown_text(str(path))
    if not isinstance(error, MotionError):  # a failure of ours, not of the file: say what it was
        text = f"internal error ({type(error).__name__}: {text or 'no message'})"
    if text.startswith(name + " line ") or text.startswith(name + ":"):
        return f"{shown}{text[len(name):]}"
    return f"{shown}: {text}"


@dataclass(frozen=True)
class FileWork:
    """What turns one file into a store record, besides the file: the label rule, the
    keyframe rule and the database state the record is encoded for, as it is when the work
    is handed out. A record depends on these and the file's bytes alone (the quantizer's seed
    is the recipe's ``quantizer.seed``), so it is the same whichever process makes it."""

    label: str | None
    pattern: re.Pattern | None
    keyframes: KeyframeSpec
    target: EncodingTarget
    amc_fps: float | None


@dataclass(frozen=True)
class FileTask:
    """One file's work: its path as given, the bytes read (and hashed) by the parent, and
    whether it was found in a folder rather than named."""

    path: str | os.PathLike
    data: bytes
    digest: str
    found: bool
    work: FileWork


@dataclass(frozen=True)
class FileOutcome:
    """What the work on one file gave: a batch to store, a failure line, or "not a motion
    file" (a file found in a folder)."""

    batch: Batch | None = None
    failure: str | None = None
    not_motion: bool = False


def encode_file(task: FileTask) -> FileOutcome:
    """Read, keyframe and quantize one file, wherever it runs (this process, a worker, a Ray
    task). Every error is the file's own failure line (:func:`failure_line`)."""
    work = task.work
    try:
        if task.found and not _is_motion(task.data, task.path):
            return FileOutcome(not_motion=True)
        motion_label = label_from_name(task.path, work.pattern) if work.pattern is not None else (work.label or "")
        loaded = read_motion_file(task.path, data=task.data, amc_fps=work.amc_fps)
        motion = motion_from_clip(loaded.clip, keyframes=work.keyframes, feature=work.target.feature(),
                                  key_times_s=loaded.key_times_s, key_rotations_deg=loaded.key_rotations_deg,
                                  label=motion_label, source=str(task.path))
        return FileOutcome(work.target.encode([joint_mapped(motion, work.target.settings)], [task.digest]))
    except Exception as exc:  # noqa: BLE001 - one file's failure must cost no other file
        return FileOutcome(failure=failure_line(task.path, exc))
