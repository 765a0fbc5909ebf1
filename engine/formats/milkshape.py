"""Milkshape 3D ASCII (``.txt``) models: reader, pose sampling, conversion to clips, writer.

The format is line based (see ``shared/formats/milkshape-ascii.md``): ``Frames:``, ``Frame:``,
counted ``Meshes:`` and ``Materials:`` blocks (read past here: only the skeleton matters),
then ``Bones:``, each bone being a quoted name, a quoted parent name (``""`` for a root), a
line ``flags px py pz rx ry rz`` with its rest pose relative to its parent (angles in
radians), and counted position keys (``time x y z``) and rotation keys (``time rx ry rz``,
radians). Key times are frame numbers (30 fps by convention; exported animations start at
frame 1). Optional trailers ``GroupComments:``, ``MaterialComments:``, ``BoneComments:``
(each comment an index line and a text line) and ``ModelComment:`` (text lines) are read past.

The reader is tolerant on layout (blank and ``//`` lines anywhere, tabs and runs of spaces,
quoted names with spaces, sections in any order, parents listed after their children) and
strict on counts; every problem is a :class:`~engine.errors.FormatError` naming file and line.

Conventions chosen (they follow the Milkshape SDK's viewer):

* Euler angles (rx, ry, rz) in radians make R = Rz(rz) @ Ry(ry) @ Rx(rx) (X applied first).
* A key applies on top of the rest pose: the bone's local transform is rest @ key, so its
  local rotation is R_rest @ R_key and its local position p_rest + R_rest @ p_key.
* Between keys positions interpolate linearly and rotations spherically (slerp); outside the
  key range the first or last key holds; a bone without keys keeps its rest pose.
* :func:`milkshape_to_clip` makes each bone a 3-DOF joint, by default with axes ``"ZYX"``
  (R = Rz Ry Rx, Milkshape's own order, so a bone without rest rotation gets exactly its
  key angles, in degrees), offsets = rest positions, and translations = each bone's full
  local position (as BVH position channels are).

Tolerances: the writer prints rest poses exactly and keys with ``digits=10`` significant
digits (relative error at most 5e-10: far below 1e-6 degrees for any angle).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scipy.spatial.transform import Rotation

from engine.body.rotations import interpolate_rotations, joint_rotations, matrices_to_euler_deg
from engine.body.skeleton import Joint, Skeleton
from engine.errors import FormatError, InvalidMotionError, SkeletonError
from engine.formats.clip import MAX_JOINTS, POSITION_CHANNELS, Clip, format_exact
from engine.formats.files import DEFAULT_MAX_BYTES, label_and_stem, load_source, replace_file
from engine.formats.text import LineReader, parse_int, shown

MILKSHAPE_FPS = 30.0
#: Most bone poses (frames x bones) :func:`milkshape_to_clip` samples. A clip keeps 48 bytes
#: per pose (three float64 angles and a translation) and is handed the sampled arrays without
#: a copy, so this keeps a sampled clip to about 100 MB whatever ``Frames:`` claims (BVH needs
#: no such limit: its values are in the file, whose size is capped).
MAX_SAMPLED_POSES = 2_000_000
#: Frames of one bone sampled at once: its rotation matrices (72 bytes a frame), the
#: interpolation's temporaries and their conversion to angles stay within a few MB.
_SAMPLE_CHUNK = 1 << 13
_NO_KEYS = np.zeros((0, 4))
_NO_KEYS.setflags(write=False)


# -- data types -------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class MilkshapeBone:
    """One bone as the file gives it.

    ``position_keys`` and ``rotation_keys`` have shape (keys, 4): a time (frame number)
    then x, y, z, or rx, ry, rz in radians. ``line`` is where the bone's name is in the file
    (0 for bones made in code), used in messages.
    """

    name: str
    parent: str | None
    flags: int = 0
    rest_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rest_rotation_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_keys: np.ndarray = field(default_factory=lambda: _NO_KEYS)
    rotation_keys: np.ndarray = field(default_factory=lambda: _NO_KEYS)
    line: int = field(default=0, compare=False)

    def __post_init__(self) -> None:
        for attribute in ("position_keys", "rotation_keys"):
            keys = getattr(self, attribute)
            keys = np.zeros((0, 4)) if keys is None else np.array(keys, dtype=np.float64, copy=True)
            if keys.size == 0:
                keys = np.zeros((0, 4))
            if keys.ndim != 2 or keys.shape[1] != 4:
                raise FormatError(f"bone {self.name!r}: {attribute} must have shape (keys, 4), got {keys.shape}")
            keys.setflags(write=False)
            object.__setattr__(self, attribute, keys)
        object.__setattr__(self, "rest_position", tuple(float(v) for v in self.rest_position))
        object.__setattr__(self, "rest_rotation_rad", tuple(float(v) for v in self.rest_rotation_rad))
        object.__setattr__(self, "parent", self.parent or None)


@dataclass(frozen=True, eq=False)
class MilkshapeModel:
    """A Milkshape 3D ASCII file's skeleton and animation, bones in file order.

    ``frames`` and ``current_frame`` are the ``Frames:`` and ``Frame:`` values (None when
    absent); ``n_meshes`` and ``n_materials`` count the blocks read past. Construction checks
    that names are unique and every parent exists without cycles.
    """

    bones: tuple[MilkshapeBone, ...]
    frames: int | None = None
    current_frame: int | None = None
    name: str = ""
    source: str = ""
    n_meshes: int = 0
    n_materials: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "bones", tuple(self.bones))
        _check_bones(self.bones, Path(self.source).name if self.source else "<text>")

    @property
    def bone_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bones)

    def bone(self, name: str) -> MilkshapeBone:
        for bone in self.bones:
            if bone.name == name:
                return bone
        raise KeyError(name)


@dataclass(frozen=True, eq=False)
class SampledPose:
    """Every bone's local transform at some times: ``rotations`` (times, bones, 3, 3) and
    ``positions`` (times, bones, 3), bones in model order, ``times`` in frame numbers."""

    bone_names: tuple[str, ...]
    times: np.ndarray
    rotations: np.ndarray
    positions: np.ndarray


def _where(label: str, line: int) -> str:
    return f"{label} line {line}" if line else label


def _check_bones(bones: tuple[MilkshapeBone, ...], label: str) -> None:
    by_name: dict[str, MilkshapeBone] = {}
    for bone in bones:
        if not bone.name:
            raise FormatError(f"{_where(label, bone.line)}: a bone has an empty name")
        if bone.name in by_name:
            first = by_name[bone.name].line
            raise FormatError(f"{_where(label, bone.line)}: bone name {bone.name!r} is repeated"
                              + (f" (first on line {first})" if first else ""))
        by_name[bone.name] = bone
    for bone in bones:
        if bone.parent is not None and bone.parent not in by_name:
            raise FormatError(f"{_where(label, bone.line)}: bone {bone.name!r} names parent {bone.parent!r},"
                              " which is not a bone of this file")
    for kind in ("position_keys", "rotation_keys"):
        for bone in bones:
            keys = getattr(bone, kind)
            if not np.all(np.isfinite(keys)):
                raise FormatError(f"{_where(label, bone.line)}: bone {bone.name!r} has non-finite {kind.replace('_', ' ')}")
            if np.any(np.diff(keys[:, 0]) < 0):
                raise FormatError(f"{_where(label, bone.line)}: {kind.replace('_', ' ')} of bone {bone.name!r}"
                                  " are not in time order")
    finished: set[str] = set()
    for bone in bones:
        chain: list[str] = []
        current: MilkshapeBone | None = bone
        while current is not None and current.name not in finished:
            if current.name in chain:
                cycle = chain[chain.index(current.name):] + [current.name]
                raise FormatError(f"{_where(label, by_name[cycle[0]].line)}: bones {' -> '.join(map(repr, cycle))}"
                                  " form a cycle of parents")
            chain.append(current.name)
            current = by_name[current.parent] if current.parent is not None else None
        finished.update(chain)


# -- reader -----------------------------------------------------------------------------------

_SECTIONS = {name.lower(): name for name in (
    "Frames", "Frame", "Meshes", "Materials", "Bones",
    "GroupComments", "MaterialComments", "BoneComments", "ModelComment")}
_MESH_HEADER = re.compile(r'"(.*)"\s+(\S+)\s+(\S+)')


class _Cursor(LineReader):
    """The file's meaningful lines (not blank, not ``//`` comments) and the grammar of its
    counts, numbers, quoted names and keys."""

    def __init__(self, data: bytes, label: str) -> None:
        super().__init__(data, label, "Milkshape 3D ASCII", comment="//", scan_binary=True)

    def count(self, what: str) -> tuple[int, int]:
        line, text = self.next(what)
        return line, self._int(line, text, what)

    def _int(self, line: int, text: str, what: str) -> int:
        try:
            value = parse_int(text)
        except ValueError:
            raise self.error(line, f"{what}: expected a whole number, found {shown(text)}") from None
        if value < 0:
            raise self.error(line, f"{what} is {value}; it cannot be negative")
        return value

    def numbers(self, what: str, count: int, at_least: bool = False) -> tuple[int, list[float]]:
        line, text = self.next(what)
        return line, self.numbers_in(line, text.split(), what, count, at_least)

    def quoted(self, what: str) -> tuple[int, str]:
        line, text = self.next(what)
        if len(text) < 2 or text[0] != '"' or text[-1] != '"':
            raise self.error(line, f'expected {what} in double quotes, found {shown(text)}')
        return line, text[1:-1]

    def keys(self, what: str, bone: str) -> np.ndarray:
        line, n = self.count(f"number of {what} of bone {bone!r}")
        remaining = self.remaining(n)
        if n > remaining:
            raise self.error(line, f"bone {bone!r} declares {n} {what} but the file has only {remaining} more lines")
        keys = np.empty((n, 4))
        previous, previous_line = -math.inf, 0
        for k in range(n):
            line, values = self.numbers(f"{what} {k + 1} of {n} of bone {bone!r} (time x y z)", 4)
            if values[0] < previous:
                raise self.error(line, f"{what} of bone {bone!r} go back in time: {values[0]:g} after"
                                       f" {previous:g} on line {previous_line}")
            previous, previous_line = values[0], line
            keys[k] = values
        return keys


def _skip_meshes(cursor: _Cursor, count: int) -> None:
    for m in range(count):
        line, text = cursor.next(f"mesh {m + 1} of {count}")
        match = _MESH_HEADER.fullmatch(text)
        if match is None:
            raise cursor.error(line, f'expected a mesh header "<name>" <flags> <material index>, found {shown(text)}')
        for item in match.groups()[1:]:
            try:
                parse_int(item)
            except ValueError:
                raise cursor.error(line, f"mesh {match.group(1)!r}: {shown(item)} is not a whole number") from None
        name = match.group(1)
        for what, fields, at_least in (("vertex", 7, True), ("normal", 3, False), ("triangle", 8, False)):
            _, n = cursor.count(f"number of {what}s of mesh {name!r}")
            for k in range(n):
                cursor.numbers(f"{what} {k + 1} of {n} of mesh {name!r}", fields, at_least)


def _skip_materials(cursor: _Cursor, count: int) -> None:
    for m in range(count):
        _, name = cursor.quoted(f"the name of material {m + 1} of {count}")
        for what, fields in (("ambient", 4), ("diffuse", 4), ("specular", 4), ("emissive", 4),
                             ("shininess", 1), ("transparency", 1)):
            cursor.numbers(f"{what} of material {name!r}", fields)
        cursor.quoted(f"the colour map of material {name!r}")
        cursor.quoted(f"the alpha map of material {name!r}")


def _read_bones(cursor: _Cursor, count: int) -> list[MilkshapeBone]:
    bones = []
    for b in range(count):
        name_line, name = cursor.quoted(f"the name of bone {b + 1} of {count}")
        if not name:
            raise cursor.error(name_line, f"bone {b + 1} has an empty name")
        _, parent = cursor.quoted(f"the parent name of bone {name!r}")
        line, text = cursor.next(f"flags and rest pose of bone {name!r}")
        fields = text.split()
        if len(fields) != 7:
            raise cursor.error(line, f"bone {name!r}: expected '<flags> px py pz rx ry rz', found {len(fields)} fields")
        flags = cursor._int(line, fields[0], f"flags of bone {name!r}")
        rest = cursor.numbers_in(line, fields[1:], f"rest pose of bone {name!r}")
        position_keys = cursor.keys("position keys", name)
        rotation_keys = cursor.keys("rotation keys", name)
        bones.append(MilkshapeBone(name, parent or None, flags, tuple(rest[:3]), tuple(rest[3:]),
                                   position_keys, rotation_keys, line=name_line))
    return bones


def _skip_comments(cursor: _Cursor, section: str, count: int) -> None:
    for k in range(count):
        if section != "ModelComment":
            line, text = cursor.next(f"the index of comment {k + 1} of {count} in {section}")
            cursor._int(line, text, f"index of comment {k + 1} in {section}")
        cursor.next(f"the text of comment {k + 1} of {count} in {section}")


def read_milkshape(path_or_text: str | os.PathLike | bytes, *, max_bytes: int = DEFAULT_MAX_BYTES) -> MilkshapeModel:
    """Read a Milkshape 3D ASCII file's skeleton and animation.

    Parameters
    ----------
    path_or_text
        A path, or the file's text itself (a ``str`` with a line break, or ``bytes``).
    max_bytes
        Files larger than this are refused from their size alone, before reading.

    Returns
    -------
    MilkshapeModel
        Bones in file order with rest poses and keys exactly as written; meshes and
        materials are checked for their counts and skipped.

    Raises
    ------
    FormatError
        For anything that is not a well-formed file (bad counts, truncation, unknown
        parents, cycles, repeated names); the message names the file and line.
    """
    data, name, source = load_source(path_or_text, max_bytes)
    return parse_milkshape(data, name, source=source)


def parse_milkshape(data: bytes, name: str = "", *, source: str = "") -> MilkshapeModel:
    """A Milkshape 3D ASCII file's bytes as a :class:`MilkshapeModel` (see
    :func:`read_milkshape`). ``name`` is the file's name, used in messages (``"<text>"`` when
    empty) and, without its suffix, as the model's name; ``source`` is kept as its source."""
    label, name = label_and_stem(name)
    cursor = _Cursor(data, label)
    seen: dict[str, int] = {}
    values: dict[str, int] = {}
    bones: list[MilkshapeBone] = []
    while cursor.more():
        line, text = cursor.next("a section")
        key, colon, value = text.partition(":")
        section = _SECTIONS.get(key.strip().lower()) if colon else None
        if section is None:
            raise cursor.error(line, f"expected a section such as 'Bones: <count>', found {shown(text)}"
                                     + ("; this is not a Milkshape 3D ASCII file" if not seen else ""))
        if section in seen:
            raise cursor.error(line, f"a second '{section}:' section (the first is on line {seen[section]})")
        seen[section] = line
        count = cursor._int(line, value.strip(), f"'{section}:'")
        values[section] = count
        if section == "Meshes":
            _skip_meshes(cursor, count)
        elif section == "Materials":
            _skip_materials(cursor, count)
        elif section == "Bones":
            if count > MAX_JOINTS:
                raise cursor.error(line, f"'Bones: {count}' is more than the {MAX_JOINTS} bones this reader accepts")
            bones = _read_bones(cursor, count)
        elif section.endswith("Comments") or section == "ModelComment":
            _skip_comments(cursor, section, count)
    if "Bones" not in seen:
        raise cursor.error(cursor.last_line, "the file has no 'Bones:' section")
    return MilkshapeModel(tuple(bones), frames=values.get("Frames"), current_frame=values.get("Frame"),
                          name=name, source=source, n_meshes=values.get("Meshes", 0),
                          n_materials=values.get("Materials", 0))


# -- rotations and sampling -------------------------------------------------------------------

def milkshape_rotation_matrices(angles_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices of Milkshape Euler angles (..., 3) = (rx, ry, rz) radians:
    R = Rz(rz) @ Ry(ry) @ Rx(rx). Shape (..., 3, 3)."""
    return joint_rotations("ZYX", np.asarray(angles_rad, dtype=np.float64)[..., ::-1], degrees=False)


def sample_pose(model: MilkshapeModel, times) -> SampledPose:
    """Every bone's local rotation and position at arbitrary (fractional) times.

    Parameters
    ----------
    model
        A model from :func:`read_milkshape`.
    times
        Frame numbers (the file's key time unit), any values: between keys positions are
        interpolated linearly and rotations by slerp; before the first or after the last key
        that key holds; a bone without keys keeps its rest pose.

    Returns
    -------
    SampledPose
        ``rotations`` R_rest @ R_key, shape (times, bones, 3, 3), and ``positions``
        p_rest + R_rest @ p_key, shape (times, bones, 3), bones in model order.
    """
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    if times.ndim != 1 or not np.all(np.isfinite(times)):
        raise InvalidMotionError("sample_pose needs a 1-D sequence of finite times")
    count = len(model.bones)
    rotations = np.empty((len(times), count, 3, 3))
    positions = np.empty((len(times), count, 3))
    for b, bone in enumerate(model.bones):
        rotations[:, b], positions[:, b] = _sample_bone(bone, _key_rotations(bone), times)
    return SampledPose(model.bone_names, times, rotations, positions)


def _key_rotations(bone: MilkshapeBone) -> Rotation | None:
    """A bone's rotation keys as rotations (None without keys), made once per bone."""
    if not len(bone.rotation_keys):
        return None
    return Rotation.from_matrix(milkshape_rotation_matrices(bone.rotation_keys[:, 1:]))


def _sample_bone(bone: MilkshapeBone, key_rotations: Rotation | None, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One bone's local rotations (times, 3, 3) and positions (times, 3) at ``times``."""
    rest_rotation = milkshape_rotation_matrices(np.array(bone.rest_rotation_rad))
    rest_position = np.array(bone.rest_position)
    if key_rotations is not None:
        rotations = rest_rotation @ interpolate_rotations(bone.rotation_keys[:, 0], key_rotations, times)
    else:
        rotations = np.broadcast_to(rest_rotation, (len(times), 3, 3))
    if len(bone.position_keys):
        keys = bone.position_keys
        moved = np.stack([np.interp(times, keys[:, 0], keys[:, 1 + axis]) for axis in range(3)], axis=-1)
        positions = rest_position + moved @ rest_rotation.T
    else:
        positions = np.broadcast_to(rest_position, (len(times), 3))
    return rotations, positions


def keyframe_times(model: MilkshapeModel) -> np.ndarray:
    """Sorted union of all bones' position and rotation key times (frame numbers): the
    times at which some bone's motion is given rather than interpolated."""
    parts = [bone.position_keys[:, 0] for bone in model.bones] + [bone.rotation_keys[:, 0] for bone in model.bones]
    return np.unique(np.concatenate(parts)) if parts else np.zeros(0)


# -- conversions ------------------------------------------------------------------------------

def _check_samples(model: MilkshapeModel, frames: int, label: str) -> None:
    poses = frames * max(len(model.bones), 1)
    if poses > MAX_SAMPLED_POSES:
        raise FormatError(f"{label}: sampling {frames} frames of {len(model.bones)} bone(s) would make {poses} bone"
                          f" poses, more than the limit of {MAX_SAMPLED_POSES} (is 'Frames:' or a key time wrong?)")


def _default_times(model: MilkshapeModel, label: str = "<text>") -> np.ndarray:
    if model.frames:
        count = model.frames
    else:
        key_times = keyframe_times(model)
        count = max(math.ceil(key_times[-1]) if len(key_times) else 1, 1)
    _check_samples(model, count, label)
    return np.arange(1, count + 1, dtype=np.float64)


def milkshape_to_clip(model: MilkshapeModel, times=None, *, axes: str = "ZYX", fps: float = MILKSHAPE_FPS) -> Clip:
    """Sample a Milkshape model into a :class:`~engine.formats.clip.Clip`.

    Parameters
    ----------
    model
        A model from :func:`read_milkshape`; it must have exactly one root bone.
    times
        Evenly spaced frame numbers to sample; default every frame 1 .. ``Frames:`` (or to
        the last key when the file gives no frame count).
    axes
        The Euler order of every joint (a permutation of ``"XYZ"``); the clip's angles
        satisfy ``Skeleton.local_rotations(angles) == R_rest @ R_key``. The default ``"ZYX"``
        is Milkshape's own order.
    fps
        Frames per second of the key times (the format says 30); sets ``frame_time_s``.

    Returns
    -------
    Clip
        Joints in depth-first order with the rest positions as offsets; ``root_positions``
        and ``positions_channels`` (bones with position keys) hold full local positions.
    """
    label = Path(model.source).name if model.source else "<text>"
    sample_times = _default_times(model, label) if times is None else np.atleast_1d(np.asarray(times, dtype=np.float64))
    _check_samples(model, len(sample_times), label)
    if len(sample_times) > 1:
        steps = np.diff(sample_times)
        if steps[0] <= 0 or not np.allclose(steps, steps[0], rtol=1e-9, atol=1e-9):
            raise InvalidMotionError("milkshape_to_clip needs evenly spaced increasing times (a clip has one frame"
                                     " time); use sample_pose for arbitrary times")
        frame_time = float(steps[0]) / fps
    else:
        frame_time = 1.0 / fps
    try:
        skeleton = Skeleton.from_unordered(model.name or "milkshape",
                                           [Joint(b.name, b.parent, axes, b.rest_position) for b in model.bones])
    except SkeletonError as exc:
        raise FormatError(f"{label}: {exc}") from None
    # Bone by bone, a chunk of times at a time, straight into the clip's arrays: the
    # conversion holds the clip's angles and translations and one chunk's matrices.
    order = [model.bone_names.index(j.name) for j in skeleton.joints]
    frames = len(sample_times)
    angles = np.empty((frames, 3 * len(order)))
    root_positions = np.empty((frames, 3))
    positions = {model.bones[i].name: np.empty((frames, 3)) for i in order[1:] if len(model.bones[i].position_keys)}
    for k, i in enumerate(order):
        bone = model.bones[i]
        key_rotations = _key_rotations(bone)
        target = root_positions if k == 0 else positions.get(bone.name)
        for start in range(0, frames, _SAMPLE_CHUNK):
            stop = min(start + _SAMPLE_CHUNK, frames)
            rotations, moved = _sample_bone(bone, key_rotations, sample_times[start:stop])
            angles[start:stop, 3 * k:3 * k + 3] = matrices_to_euler_deg(rotations, axes)
            if target is not None:
                target[start:stop] = moved
    rotation_channels = tuple(f"{axis}rotation" for axis in axes)
    layout = tuple((POSITION_CHANNELS if k == 0 or j.name in positions else ()) + rotation_channels
                   for k, j in enumerate(skeleton.joints))
    return Clip(skeleton=skeleton, frame_time_s=frame_time, rotations_deg=angles,
                root_positions=root_positions, positions_channels=positions,
                channel_layout=layout, name=model.name, source=model.source, adopt_arrays=True)


def clip_to_milkshape(clip: Clip, *, fps: float | None = None) -> MilkshapeModel:
    """A Milkshape model that replays ``clip``: one bone per joint (rest position = offset,
    no rest rotation), a rotation key per frame and bone, and position keys (translation minus
    offset) for the root when the clip has root position channels (without them the root stays
    at its offset) and for joints with position channels.

    Key times are frame numbers starting at 1: consecutive integers at the clip's own rate
    (``fps=None``), or ``1 + t * fps`` to retime to ``fps`` frames per second (30 is the
    format's convention; the file itself does not store a rate).
    """
    skeleton = clip.skeleton
    frames = clip.n_frames
    if fps is None:
        times = np.arange(1, frames + 1, dtype=np.float64)
    else:
        if not math.isfinite(fps) or fps <= 0:
            raise ValueError(f"fps must be a positive number, got {fps!r}")
        times = 1.0 + clip.times_s * fps
    local = skeleton.local_rotations(clip.rotations_deg)
    angles_rad = np.radians(matrices_to_euler_deg(local, "ZYX")[..., ::-1])  # (rx, ry, rz)
    root_has_positions = any(c in POSITION_CHANNELS for c in clip.channel_layout[0])
    bones = []
    for j, joint in enumerate(skeleton.joints):
        offset = np.array(joint.offset)
        if j == 0:
            translation = clip.root_positions if root_has_positions else None
        else:
            translation = clip.positions_channels.get(joint.name)
        position_keys = _NO_KEYS if translation is None else np.column_stack([times, translation - offset])
        rotation_keys = np.column_stack([times, angles_rad[:, j]])
        bones.append(MilkshapeBone(joint.name, joint.parent, 8, joint.offset, (0.0, 0.0, 0.0),
                                   position_keys, rotation_keys))
    return MilkshapeModel(tuple(bones), frames=int(math.ceil(times[-1] - 1e-9)), current_frame=1,
                          name=clip.name, source=clip.source)


def write_milkshape(clip_or_model: Clip | MilkshapeModel, path: str | os.PathLike, *,
                    fps: float | None = None, digits: int = 10) -> None:
    """Write a clip or a model as a Milkshape 3D ASCII file with no meshes or materials.

    A :class:`~engine.formats.clip.Clip` is converted by :func:`clip_to_milkshape` (``fps``
    as there); a :class:`MilkshapeModel` is written as it is. Rest poses are printed
    exactly, keys with ``digits`` significant digits. The file is written beside ``path``
    and moved into place when complete.
    """
    if not 1 <= digits <= 17:
        raise ValueError(f"digits must be between 1 and 17, got {digits}")
    if isinstance(clip_or_model, Clip):
        model = clip_to_milkshape(clip_or_model, fps=fps)
    elif isinstance(clip_or_model, MilkshapeModel):
        model = clip_or_model
    else:
        raise TypeError(f"write_milkshape needs a Clip or a MilkshapeModel, not {type(clip_or_model).__name__}")
    for bone in model.bones:
        if any(c in bone.name for c in "\r\n\x00"):
            raise FormatError(f"{os.fspath(path)}: bone name {bone.name!r} cannot be written (it must be on one line)")
    key_format = " ".join([f"%.{digits}g"] * 4) + "\n"
    frames = model.frames
    if frames is None:
        key_times = keyframe_times(model)
        frames = int(math.ceil(key_times[-1])) if len(key_times) else 1

    def write(handle) -> None:
        handle.write("// MilkShape 3D ASCII\n\n")
        handle.write(f"Frames: {frames}\nFrame: {model.current_frame or 1}\n\n")
        handle.write("Meshes: 0\n\nMaterials: 0\n\n")
        handle.write(f"Bones: {len(model.bones)}\n")
        for bone in model.bones:
            rest = " ".join(format_exact(v) for v in bone.rest_position + bone.rest_rotation_rad)
            handle.write(f'"{bone.name}"\n"{bone.parent or ""}"\n{bone.flags} {rest}\n')
            for keys in (bone.position_keys, bone.rotation_keys):
                handle.write(f"{len(keys)}\n")
                handle.write("".join([key_format % tuple(row) for row in keys.tolist()]))

    replace_file(path, write)
