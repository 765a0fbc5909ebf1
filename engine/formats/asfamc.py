"""ASF/AMC (Acclaim; CMU's native motion-capture format): reader.

An ``.asf`` file is the skeleton: ``:units`` (``mass``, ``length`` scale, ``angle deg|rad``),
``:root`` (``order`` of its translation and rotation channels, ``axis`` order, ``position``,
``orientation``), ``:bonedata`` (per bone between ``begin``/``end``: ``name``, ``direction``
(a unit vector in the global frame), ``length``, ``axis a b c ORDER`` (the bone's local frame),
``dof`` (any of ``rx ry rz``), ``limits`` (one ``(min max)`` per dof)) and ``:hierarchy``
(``parent child child ...`` lines). An ``.amc`` file is the motion: an optional
``:FULLY-SPECIFIED`` and ``:DEGREES``/``:RADIANS``, then per frame its number on a line and one
line per bone with dof: ``bone v1 v2 ...`` in the order of the bone's dof (the root: its
``order``).

**No frame rate in the file**: CMU records at 120 frames per second, the default
(:data:`DEFAULT_AMC_FPS`); ``fps=`` (``biped add --amc-fps``) overrides it.

**Pairing**: an ``.amc`` needs its ``.asf``; :func:`find_asf` looks in the AMC's folder for,
in this order, ``<stem>.asf``, ``<prefix>.asf`` (the AMC name before its first ``_``: CMU's
``02_01.amc`` -> ``02.asf``), and the only ``.asf`` of the folder.

**Conversion** (:func:`asfamc_to_clip`): one joint per bone, placed at the bone's start (its
parent's end), plus ``root``; rest frames are the global axes, offsets are ``direction x
length / length-scale`` of the parent bone (CMU: inches), leaf ends become End Sites. A bone
rotates by ``C L C^-1`` (C its axis frame, L the product of its dof rotations, the first
listed applied first). When C is the identity the joint keeps the bone's own dof as channels
(``dof rx rz`` -> axes ``"ZX"``, R = Rz Rx); otherwise its rotation is written as three
channels ``"ZYX"`` (the same rotation, as Euler angles). Limits are read and kept in
:class:`AsfBone`, not enforced.

Readers take a file's bytes and name (``read_asf(data, name)``, ``read_amc(data, name, asf)``),
read through :class:`~engine.formats.text.LineReader` (``#`` starts a comment) and
:func:`~engine.formats.text.parse_number`; :func:`read_asfamc` reads both files of a motion
(size-limited, :func:`~engine.formats.files.read_limited`). Detection by content is
:mod:`engine.formats.detect`'s. Errors are :class:`~engine.errors.FormatError` ``"FILE line
N: ..."`` as for BVH; bones are capped at :data:`~engine.limits.MAX_JOINTS`, values at
:data:`~engine.limits.MAX_ABS_VALUE`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.body.rotations import axis_rotation, matrices_to_euler_deg
from engine.body.skeleton import Joint, Skeleton
from engine.errors import FormatError
from engine.formats.clip import MAX_JOINTS, Clip
from engine.formats.files import DEFAULT_MAX_BYTES, label_and_stem, read_limited
from engine.formats.text import LineReader, cut_message, is_ascii_digits, shown

DEFAULT_AMC_FPS = 120.0
"""Frame rate of AMC motions, which do not carry one: CMU records at 120 fps."""

_ROT = {"rx": "X", "ry": "Y", "rz": "Z"}
_TRANS = {"tx", "ty", "tz"}


@dataclass
class AsfBone:
    name: str
    direction: tuple[float, float, float]
    length: float
    axis: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis_order: str = "XYZ"
    dof: tuple[str, ...] = ()
    limits: list[tuple[float, float]] = field(default_factory=list)
    line: int = 0


@dataclass
class AsfSkeleton:
    """What an ASF file says (angles in degrees, lengths as in the file)."""

    name: str
    mass: float = 1.0
    length: float = 1.0
    angle: str = "deg"
    root_order: tuple[str, ...] = ("tx", "ty", "tz", "rx", "ry", "rz")
    root_axis: str = "XYZ"
    root_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    root_orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bones: dict[str, AsfBone] = field(default_factory=dict)
    parents: dict[str, str] = field(default_factory=dict)
    order: list[str] = field(default_factory=list)
    """Bones in depth-first order from the root (root excluded)."""


@dataclass
class AmcMotion:
    degrees: bool
    frames: int
    values: dict[str, np.ndarray]
    """Bone (and ``root``) -> (frames, its dof count), as in the file."""


def _error(message: str) -> FormatError:
    """A reader's error, cut to a readable length whatever file content it quotes."""
    return FormatError(cut_message(message))


#: Most digits of an AMC frame number: ten digits number more frames than a file can hold.
_MAX_FRAME_DIGITS = 10


def _lines(reader: LineReader):
    """``(number, text)`` of every line with something before its ``#`` comment."""
    while reader.more():
        line, text = reader.next("a line")
        text = text.split("#", 1)[0].strip()
        if text:
            yield line, text


def read_asf(data: bytes, name: str = "") -> AsfSkeleton:
    """Parse an ASF skeleton from its bytes; ``name`` (the file's base name) labels errors."""
    label, stem = label_and_stem(name)
    reader = LineReader(data, label, "ASF/AMC", scan_binary=True)

    name = label
    asf = AsfSkeleton(stem or "asf")
    section = None
    bone: AsfBone | None = None
    pending_limits = 0
    children: dict[str, list[str]] = {}
    in_hierarchy = False
    last = 0
    for line, text in _lines(reader):
        last = line
        fields = text.split()
        key = fields[0].lower()
        if pending_limits and (text.startswith("(") or key == "limits"):
            body = text[len("limits"):] if key == "limits" else text
            parts = body.replace("(", " ").replace(")", " ").split()
            lo, hi = (reader.numbers_in(line, parts, f"limits of bone {bone.name!r}", 2))
            bone.limits.append((lo, hi))
            pending_limits -= 1
            continue
        if pending_limits:
            raise _error(f"{name} line {line}: bone {bone.name!r} has {len(bone.dof)} dof but"
                              f" {len(bone.limits)} limits")
        if text.startswith(":"):
            if bone is not None:
                raise _error(f"{name} line {line}: bone {bone.name!r} has no 'end' before {fields[0]}")
            section = key
            if section == ":name" and len(fields) > 1:
                asf.name = " ".join(fields[1:])
            continue
        if section == ":units":
            if key in ("mass", "length"):
                value = reader.numbers_in(line, fields[1:], f"units {key}", 1)[0]
                if not value > 0:
                    raise _error(f"{name} line {line}: units {key} must be positive, got {fields[1]}")
                setattr(asf, key, value)
            elif key == "angle":
                unit = fields[1].lower() if len(fields) > 1 else ""
                if unit not in ("deg", "rad"):
                    raise _error(f"{name} line {line}: units angle must be deg or rad, got {unit!r}")
                asf.angle = unit
            else:
                raise _error(f"{name} line {line}: unknown unit {fields[0]!r}; expected mass, length or angle")
        elif section == ":root":
            if key == "order":
                order = tuple(f.lower() for f in fields[1:])
                if set(order) - set(_ROT) - _TRANS or len(set(order)) != len(order):
                    raise _error(f"{name} line {line}: root order {' '.join(fields[1:])!r}: expected distinct"
                                      " TX TY TZ RX RY RZ")
                asf.root_order = order
            elif key == "axis":
                asf.root_axis = _axis_order(name, line, fields[1] if len(fields) > 1 else "")
            elif key == "position":
                asf.root_position = tuple(reader.numbers_in(line, fields[1:], "root position", 3))
            elif key == "orientation":
                asf.root_orientation = tuple(reader.numbers_in(line, fields[1:], "root orientation", 3))
            else:
                raise _error(f"{name} line {line}: unknown root entry {fields[0]!r}")
        elif section == ":bonedata":
            if key == "begin":
                if bone is not None:
                    raise _error(f"{name} line {line}: 'begin' inside bone {bone.name!r}")
                bone = AsfBone("", (0.0, 0.0, 0.0), 0.0, line=line)
            elif bone is None:
                raise _error(f"{name} line {line}: {fields[0]!r} outside a bone's begin ... end")
            elif key == "end":
                if not bone.name:
                    raise _error(f"{name} line {bone.line}: a bone without a name")
                if bone.name in asf.bones or bone.name == "root":
                    raise _error(f"{name} line {bone.line}: bone name {bone.name!r} is repeated")
                if len(asf.bones) >= MAX_JOINTS:
                    raise _error(f"{name} line {line}: more than {MAX_JOINTS} bones")
                asf.bones[bone.name] = bone
                bone = None
            elif key == "id":
                pass
            elif key == "name":
                bone.name = " ".join(fields[1:])
            elif key == "direction":
                bone.direction = tuple(reader.numbers_in(line, fields[1:], "direction", 3))
            elif key == "length":
                bone.length = reader.numbers_in(line, fields[1:], "length", 1)[0]
            elif key == "axis":
                if len(fields) != 5:
                    raise _error(f"{name} line {line}: axis needs 3 angles and an order, e.g. 'axis 0 0 20 XYZ'")
                bone.axis = tuple(reader.numbers_in(line, fields[1:4], "axis", 3))
                bone.axis_order = _axis_order(name, line, fields[4])
            elif key == "dof":
                dof = tuple(f.lower() for f in fields[1:])
                bad = [d for d in dof if d not in _ROT]
                if bad:
                    raise _error(f"{name} line {line}: dof {bad[0]!r} of bone {bone.name!r} is not supported"
                                      " (rotations rx, ry, rz only)")
                if len(set(dof)) != len(dof):
                    raise _error(f"{name} line {line}: a dof is listed twice in bone {bone.name!r}")
                bone.dof = dof
            elif key == "limits":
                pending_limits = len(bone.dof)
                if not pending_limits:
                    raise _error(f"{name} line {line}: limits for bone {bone.name!r}, which has no dof")
                body = text[len("limits"):].replace("(", " ").replace(")", " ").split()
                bone.limits.append(tuple(reader.numbers_in(line, body, f"limits of bone {bone.name!r}", 2)))
                pending_limits -= 1
            elif key in ("bodymass", "cofmass"):
                pass
            else:
                raise _error(f"{name} line {line}: unknown bone entry {fields[0]!r}")
        elif section == ":hierarchy":
            if key == "begin":
                in_hierarchy = True
            elif key == "end":
                in_hierarchy = False
            elif not in_hierarchy:
                raise _error(f"{name} line {line}: hierarchy lines must be between begin and end")
            else:
                parent = fields[0]
                if parent != "root" and parent not in asf.bones:
                    raise _error(f"{name} line {line}: hierarchy names unknown bone {parent!r}")
                for child in fields[1:]:
                    if child not in asf.bones:
                        raise _error(f"{name} line {line}: hierarchy names unknown bone {child!r}")
                    if child in asf.parents:
                        raise _error(f"{name} line {line}: bone {child!r} has two parents")
                    asf.parents[child] = parent
                    children.setdefault(parent, []).append(child)
        elif section in (":version", ":documentation", ":name"):
            pass
        elif section is None:
            raise _error(f"{name} line {line}: not an ASF skeleton: it starts with {shown(text)}")
        else:
            pass  # unknown sections are read past
    if bone is not None:
        raise _error(f"{name} line {last}: the file ends inside bone {bone.name or '(unnamed)'!r}")
    if not asf.bones:
        raise _error(f"{name} line {max(last, 1)}: no :bonedata bones; this is not an ASF skeleton")
    order: list[str] = []
    stack = list(reversed(children.get("root", [])))
    while stack:
        b = stack.pop()
        order.append(b)
        stack.extend(reversed(children.get(b, [])))
    lost = [b for b in asf.bones if b not in set(order)]
    if lost:
        raise _error(f"{name} line {asf.bones[lost[0]].line}: bone {lost[0]!r} is not reachable from the"
                          " root in :hierarchy")
    asf.order = order
    if asf.angle == "rad":
        for b in asf.bones.values():
            b.axis = tuple(math.degrees(v) for v in b.axis)
            b.limits = [(math.degrees(lo), math.degrees(hi)) for lo, hi in b.limits]
        asf.root_orientation = tuple(math.degrees(v) for v in asf.root_orientation)
    return asf


def _axis_order(label, line, text) -> str:
    order = text.upper()
    if len(order) != 3 or set(order) != set("XYZ"):
        raise _error(f"{label} line {line}: axis order {text!r}: expected a permutation of XYZ")
    return order


def read_amc(data: bytes, name: str, asf: AsfSkeleton) -> AmcMotion:
    """Parse an AMC motion for ``asf`` from its bytes; ``name`` labels errors."""
    name, _ = label_and_stem(name)
    reader = LineReader(data, name, "ASF/AMC", scan_binary=True)
    dof = {b: len(bone.dof) for b, bone in asf.bones.items() if bone.dof}
    dof["root"] = len(asf.root_order)
    # Every frame is its number's line and one line per bone with dof, so the file's lines
    # bound the frames: the arrays are allocated once, and only the rows written are touched.
    capacity = data.count(b"\n") // (len(dof) + 1) + 1
    rows = {b: np.empty((capacity, n)) for b, n in dof.items()}
    count = 0
    degrees = asf.angle == "deg"
    frame = None
    seen: set[str] = set()
    frame_line = 0
    expected = None

    def close(line: int) -> None:
        missing = [b for b in dof if b not in seen]
        if missing:
            raise _error(f"{name} line {frame_line}: frame {frame} has no values for bone(s)"
                              f" {', '.join(missing[:5])}")

    last = 0
    for line, text in _lines(reader):
        last = line
        if text.startswith(":"):
            word = text.split()[0].upper()
            if frame is not None:
                raise _error(f"{name} line {line}: {word} after the first frame")
            if word == ":DEGREES":
                degrees = True
            elif word == ":RADIANS":
                degrees = False
            continue
        fields = text.split()
        if len(fields) == 1 and is_ascii_digits(fields[0]):
            if len(fields[0]) > _MAX_FRAME_DIGITS:
                raise _error(f"{name} line {line}: frame number {shown(fields[0])} has more than"
                             f" {_MAX_FRAME_DIGITS} digits")
            number = int(fields[0])
            if frame is not None:
                close(line)
            if expected is not None and number != expected:
                raise _error(f"{name} line {line}: frame {number} follows frame {frame}; frames must be numbered"
                                  " one after another")
            frame, frame_line, expected, seen = number, line, number + 1, set()
            count += 1
            continue
        if frame is None:
            raise _error(f"{name} line {line}: not an AMC motion: expected a frame number, found {shown(text)}")
        bone = fields[0]
        if bone not in dof:
            if bone in asf.bones:
                raise _error(f"{name} line {line}: bone {bone!r} has no dof in the ASF but has values here")
            raise _error(f"{name} line {line}: unknown bone {bone!r} (not in the ASF skeleton {asf.name!r})")
        if bone in seen:
            raise _error(f"{name} line {line}: bone {bone!r} is given twice in frame {frame}")
        rows[bone][count - 1] = reader.numbers_in(line, fields[1:], f"bone {bone!r}", dof[bone])
        seen.add(bone)
    if frame is None:
        raise _error(f"{name} line {max(last, 1)}: no frames; this AMC motion is empty")
    close(last)
    return AmcMotion(degrees, count, {b: v[:count] for b, v in rows.items()})


def _euler(angles_deg, order: str) -> np.ndarray:
    """Rotation applying ``order``'s axes first to last (R = R_last ... R_first)."""
    r = np.eye(3)
    for value, axis in zip(angles_deg, order):
        r = axis_rotation(axis, [value])[0] @ r
    return r


def _is_identity(c: np.ndarray) -> bool:
    return bool(np.allclose(c, np.eye(3), atol=1e-9))


def asfamc_to_clip(asf: AsfSkeleton, amc: AmcMotion, *, fps: float = DEFAULT_AMC_FPS, name: str = "",
                   source: str = "") -> Clip:
    """The clip of an ASF skeleton and its AMC motion (see the module's conversion notes)."""
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and 0 < fps <= 1e6):
        raise FormatError(f"{name or 'AMC'}: frame rate {fps!r} must be a positive number of frames per second")
    to_deg = 1.0 if amc.degrees else 180.0 / math.pi
    frames = amc.frames
    joints: list[Joint] = []
    root_rot = [d for d in asf.root_order if d in _ROT]
    root_values = amc.values["root"]
    root_c = _euler(asf.root_orientation, asf.root_axis)

    def axes_of(order: list[str], c: np.ndarray) -> str:
        """The joint's axes: its own dof when its axis frame is the identity, else ZYX."""
        if not order:
            return ""
        return "".join(_ROT[d] for d in reversed(order)) if _is_identity(c) else "ZYX"

    def angles(order: list[str], values: np.ndarray, c: np.ndarray, own_axes: bool) -> np.ndarray:
        if own_axes:
            return values[:, ::-1]
        local = np.broadcast_to(np.eye(3), (frames, 3, 3)).copy()
        for k, d in enumerate(order):
            local = axis_rotation(_ROT[d], values[:, k]) @ local
        return matrices_to_euler_deg(c @ local @ c.T, "ZYX")

    # Each bone's angles go straight into their columns of one array: per joint its dof
    # names, its axis frame and its values.
    rot_idx = [asf.root_order.index(d) for d in root_rot]
    parts = [(root_rot, root_c, root_values[:, rot_idx])]
    joints.append(Joint("root", None, axes_of(root_rot, root_c), (0.0, 0.0, 0.0)))
    scale = 1.0 / asf.length
    end_of = {b: np.array(bone.direction) * bone.length * scale for b, bone in asf.bones.items()}
    for b in asf.order:
        bone = asf.bones[b]
        parent = asf.parents[b]
        offset = (0.0, 0.0, 0.0) if parent == "root" else tuple(float(v) for v in end_of[parent])
        c = _euler(bone.axis, bone.axis_order)
        joints.append(Joint(b, parent, axes_of(list(bone.dof), c), offset))
        parts.append((list(bone.dof), c, amc.values.get(b, np.zeros((frames, 0)))))
    rotations = np.empty((frames, sum(len(j.axes) for j in joints)))
    column = 0
    for joint, (order, c, values) in zip(joints, parts):
        width = len(joint.axes)
        if width:
            rotations[:, column:column + width] = angles(order, values * to_deg, c, _is_identity(c))
        column += width
    skeleton = Skeleton(asf.name or "asf", tuple(joints))
    leaves = set(asf.order) - set(asf.parents.values())
    end_sites = {b: tuple(float(v) for v in end_of[b]) for b in leaves}
    trans = np.zeros((frames, 3))
    for k, d in enumerate(asf.root_order):
        if d in _TRANS:
            trans[:, "xyz".index(d[1])] = root_values[:, k] * scale
    return Clip(skeleton=skeleton, frame_time_s=1.0 / fps, rotations_deg=rotations, root_positions=trans,
                end_sites=end_sites, name=name, source=source, adopt_arrays=True)


def find_asf(amc_path: str | Path) -> Path:
    """The ASF skeleton of an AMC motion: in the AMC's folder, ``<stem>.asf``, else
    ``<prefix>.asf`` (the name before the first ``_``), else the only ``.asf`` there."""
    amc = Path(amc_path)
    folder = amc.parent
    asfs = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() == ".asf") if folder.is_dir() else []
    by_stem = {p.stem.lower(): p for p in asfs}
    for stem in (amc.stem, amc.stem.split("_", 1)[0]):
        if stem.lower() in by_stem:
            return by_stem[stem.lower()]
    if len(asfs) == 1:
        return asfs[0]
    prefix = amc.stem.split("_", 1)[0]
    found = f"; the folder has {', '.join(p.name for p in asfs)}" if asfs else "; the folder has none"
    raise FormatError(f"{amc.name}: an AMC motion needs its ASF skeleton: no {amc.stem}.asf or {prefix}.asf beside it,"
                      f" and not exactly one .asf in its folder{found}")


def read_asfamc(amc_path: str | os.PathLike, *, data: bytes | None = None, fps: float | None = None,
                max_bytes: int = DEFAULT_MAX_BYTES) -> Clip:
    """Read an AMC motion with its paired ASF (:func:`find_asf`) into a :class:`Clip`;
    ``data``: the AMC's bytes when already read (the ASF is read here)."""
    amc_path = Path(amc_path)
    asf_path = find_asf(amc_path)
    asf = read_asf(read_limited(asf_path, max_bytes), asf_path.name)
    amc = read_amc(read_limited(amc_path, max_bytes) if data is None else data, amc_path.name, asf)
    return asfamc_to_clip(asf, amc, fps=DEFAULT_AMC_FPS if fps is None else fps, name=amc_path.stem,
                          source=str(amc_path))
