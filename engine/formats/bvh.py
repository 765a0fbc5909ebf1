"""BVH (Biovision Hierarchy) motion files: reader and writer.

A BVH file is a HIERARCHY of joints (ROOT, nested JOINTs and End Sites, each with an OFFSET
and, except End Sites, a CHANNELS line naming any of X/Y/Z position and X/Y/Z rotation in any
order) followed by a MOTION block: ``Frames:``, ``Frame Time:`` and one line of numbers per
frame, the channels of every joint in declaration order. Rotations are in degrees and compose
in the order listed (``Zrotation Xrotation Yrotation`` is R = Rz Rx Ry). See
``shared/formats/bvh.md``.

The reader is tolerant on layout (tabs, runs of spaces, CRLF, blank lines, any capitalisation
of keywords and channel names, names with spaces, colons and dots: the rest of the line after
``ROOT``/``JOINT`` is the name) and strict on content: every problem is a
:class:`~engine.errors.FormatError` whose message starts with ``"FILE line N:"``. The MOTION
block is parsed by numpy's C reader in chunks straight into the clip's arrays, allocated
once from ``Frames:`` (so that long captures read quickly and in memory about the size of
their values); only a chunk the C reader refuses is read line by line, to say where and why.

Tolerances: the writer prints OFFSETs and the frame time exactly (shortest round-trip text)
and frame values with ``digits=10`` significant digits, so reading a written file back gives
every value within a relative 5e-10 (exactly, for values that had at most 10 significant
digits, as files written by exporters do).
"""

from __future__ import annotations

import io
import os
import warnings
from dataclasses import dataclass, field

import numpy as np

from engine.errors import FormatError, MotionError
from engine.body.skeleton import Joint, Skeleton
from engine.formats.clip import (
    CHANNELS,
    MAX_ABS_VALUE,
    MAX_JOINTS,
    FRAME_TIME_S,
    POSITION_CHANNELS,
    ROTATION_CHANNELS,
    Clip,
    format_exact,
)
from engine.formats.files import DEFAULT_MAX_BYTES, label_and_stem, load_source, replace_file
from engine.formats.text import LineReader, NumberError, cut, parse_float, parse_int, parse_number, shown

_CHANNEL_BY_LOWER = {c.lower(): c for c in CHANNELS}
_WRITE_CHUNK_ROWS = 4096


@dataclass
class _JointEntry:
    name: str
    parent: int
    line: int
    offset: tuple[float, float, float] | None = None
    channels: tuple[str, ...] | None = None
    end_site: tuple[float, float, float] | None = None
    children: list[int] = field(default_factory=list)


def _parse_channels(lines: LineReader, line: int, fields: list[str], joint: _JointEntry) -> tuple[str, ...]:
    if not fields:
        raise lines.error(line, f"CHANNELS of joint {joint.name!r} needs a count")
    try:
        count = parse_int(fields[0])
    except ValueError:
        raise lines.error(line, f"CHANNELS count {shown(fields[0])} is not a whole number") from None
    names = fields[1:]
    if count < 0 or count != len(names):
        raise lines.error(line, f"CHANNELS declares {count} channels but lists {len(names)}")
    channels = []
    for name in names:
        canonical = _CHANNEL_BY_LOWER.get(name.lower())
        if canonical is None:
            raise lines.error(line, f"unknown channel {shown(name)} in joint {joint.name!r};"
                                    f" valid: {', '.join(CHANNELS)}")
        if canonical in channels:
            raise lines.error(line, f"channel {canonical} is listed twice in joint {joint.name!r}")
        channels.append(canonical)
    return tuple(channels)


def _parse_hierarchy(lines: LineReader) -> list[_JointEntry]:
    line, text = lines.next("HIERARCHY")
    if text.upper() != "HIERARCHY":
        raise lines.error(line, f"expected HIERARCHY, found {shown(text)}; this is not a BVH file")
    line, text = lines.next("ROOT")
    fields = text.split(None, 1)
    if fields[0].upper() != "ROOT":
        raise lines.error(line, f"expected ROOT, found {shown(text)}")

    joints: list[_JointEntry] = []
    first_line: dict[str, int] = {}

    def open_joint(name: str, parent: int, line: int) -> None:
        if not name:
            raise lines.error(line, "ROOT/JOINT without a name")
        if len(joints) >= MAX_JOINTS:
            raise lines.error(line, f"more than {MAX_JOINTS} joints; this reader accepts at most {MAX_JOINTS}")
        if name in first_line:
            raise lines.error(line, f"joint name {name!r} is repeated (first on line {first_line[name]});"
                                    " joint names must be unique")
        first_line[name] = line
        if parent >= 0:
            joints[parent].children.append(len(joints))
        joints.append(_JointEntry(name, parent, line))
        expect_open(name)

    def expect_open(what: str) -> None:
        line, text = lines.next(f"'{{' opening {what!r}")
        if text != "{":
            raise lines.error(line, f"expected '{{' to open {what!r}, found {shown(text)}")

    open_joint(fields[1].strip() if len(fields) > 1 else "", -1, line)
    # The stack holds the open blocks: a joint index, or ("end", joint index, line) for an End Site.
    stack: list = [0]
    while stack:
        top = stack[-1]
        in_end_site = isinstance(top, tuple)
        owner = joints[top[1]] if in_end_site else joints[top]
        what = f"End Site of {owner.name!r}" if in_end_site else f"joint {owner.name!r}"
        line, text = lines.next(f"'}}' closing {what}")
        fields = text.split()
        keyword = fields[0].upper()
        if text == "}":
            stack.pop()
            if in_end_site:
                if owner.end_site is None:
                    raise lines.error(line, f"{what} (line {top[2]}) has no OFFSET")
            else:
                if owner.offset is None:
                    raise lines.error(line, f"{what} (line {owner.line}) has no OFFSET")
                if owner.channels is None:
                    raise lines.error(line, f"{what} (line {owner.line}) has no CHANNELS line")
        elif keyword == "OFFSET":
            offset = tuple(lines.numbers_in(line, fields[1:], f"OFFSET of {what}", 3))
            if (owner.end_site if in_end_site else owner.offset) is not None:
                raise lines.error(line, f"a second OFFSET in {what}")
            if in_end_site:
                owner.end_site = offset
            else:
                owner.offset = offset
        elif keyword == "CHANNELS":
            if in_end_site:
                raise lines.error(line, f"{what} has CHANNELS; an End Site carries no motion data")
            if owner.channels is not None:
                raise lines.error(line, f"a second CHANNELS line in {what}")
            owner.channels = _parse_channels(lines, line, fields[1:], owner)
        elif keyword == "JOINT" and not in_end_site:
            open_joint(text.split(None, 1)[1].strip() if len(fields) > 1 else "", top, line)
            stack.append(len(joints) - 1)
        elif keyword == "END" and len(fields) == 2 and fields[1].upper() == "SITE" and not in_end_site:
            if owner.end_site is not None:
                raise lines.error(line, f"joint {owner.name!r} has a second End Site")
            expect_open(f"End Site of {owner.name}")
            stack.append(("end", top, line))
        elif keyword == "MOTION":
            raise lines.error(line, f"MOTION before the '}}' that closes {what}: a brace is missing")
        elif keyword == "ROOT":
            raise lines.error(line, f"ROOT inside {what}: a '}}' is missing")
        else:
            raise lines.error(line, f"unexpected {shown(text)} in {what}")
    return joints


def _parse_motion_header(lines: LineReader) -> tuple[int, float, int]:
    line, text = lines.next("MOTION")
    keyword = text.split()[0].upper()
    if keyword == "ROOT":
        raise lines.error(line, "a second ROOT; only one skeleton per file is supported")
    if text.upper() != "MOTION":
        raise lines.error(line, f"expected MOTION after the hierarchy, found {shown(text)}")
    frames = frame_time = None
    frames_line = 0
    while frames is None or frame_time is None:
        line, text = lines.next("'Frames:' and 'Frame Time:'")
        key, colon, value = text.partition(":")
        key = " ".join(key.split()).lower()
        value = value.strip()
        if colon and key == "frames" and frames is None:
            try:
                frames = parse_int(value)
            except ValueError:
                raise lines.error(line, f"Frames: {shown(value)} is not a whole number") from None
            if frames <= 0:
                raise lines.error(line, f"Frames: {frames}; a clip needs at least one frame")
            frames_line = line
        elif colon and key == "frame time" and frame_time is None:
            try:
                frame_time = parse_float(value)
            except ValueError:
                raise lines.error(line, f"Frame Time: {shown(value)} is not a number") from None
            low, high = FRAME_TIME_S
            if not low <= frame_time <= high:  # NaN fails too
                raise lines.error(line, f"Frame Time: {cut(value)}; expected a positive number of seconds"
                                        f" from {low:g} to {high:g} (a physical frame time)")
        else:
            missing = "Frames:" if frames is None else "Frame Time:"
            raise lines.error(line, f"expected {missing!r}, found {shown(text)}")
    return frames, frame_time, frames_line


#: Bytes of MOTION data read at once: numpy's C reader reads each chunk into rows that go
#: straight into the clip's arrays, so reading costs the memory of one chunk beyond them.
_CHUNK_BYTES = 1 << 20


def _read_motion_data(lines: LineReader, frames: int, frames_line: int, n_channels: int, store) -> None:
    """Read the MOTION data, ``frames`` rows of ``n_channels`` values, passing each run of
    rows to ``store(first_frame, rows)``; raise the FormatError naming the first bad line.

    The data is cut at line breaks into chunks of about :data:`_CHUNK_BYTES`; each is read by
    numpy's C reader and counted (lines and frames) without a Python loop, and a chunk that
    does not read cleanly (a bad number, a wrong count, too many frames) is read line by line,
    which names the line or, when every line is fine, gives its rows. A carriage return is
    read as a space (CRLF and CR CR LF line ends), as the line-by-line reader does."""
    data, base = lines.data, lines.pos
    size = len(data) - base
    line, found = lines.line, 0
    start = 0
    while start < size:
        stop = min(start + _CHUNK_BYTES, size)
        if stop < size:
            newline = data.find(b"\n", base + stop)
            stop = size if newline < 0 else newline - base + 1
        chunk = memoryview(data)[base + start: base + stop]
        if b"\r" in chunk:
            chunk = bytes(chunk).replace(b"\r", b" ")
        values = _load_values(chunk)
        clean = (values is not None and _in_range(values) and found + len(values) <= frames
                 and (len(values) == 0 or values.shape[1] == n_channels))
        if clean:  # lines as pieces between line breaks: the last chunk has one after its last break
            line += data.count(b"\n", base + start, base + stop) + (stop >= size)
            if len(values):
                store(found, values)
            found += len(values)
        else:
            line, found = _read_lines(lines, bytes(chunk), line, found, frames, frames_line, n_channels,
                                      last=stop >= size, store=store)
        start = stop
    if found < frames:
        if size and data.endswith(b"\n"):
            line -= 1  # the empty piece after the last line break is not a line
        raise lines.error(max(line, 1), f"the file ends after {found} of {frames} frames (declared on line {frames_line}):"
                                f" expected {frames * n_channels} values, found {found * n_channels}")


def _load_values(block) -> np.ndarray | None:
    """The numbers of ``block`` (bytes-like) as rows by numpy's C reader, or None if it fails."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return np.loadtxt(io.BytesIO(block), dtype=np.float64, comments=None, ndmin=2, encoding="latin-1")
    except ValueError:
        return None


def _in_range(values: np.ndarray) -> bool:
    return bool(values.size == 0 or (np.isfinite(values).all() and np.abs(values).max() <= MAX_ABS_VALUE))


def _read_lines(lines: LineReader, chunk: bytes, line: int, found: int, frames: int, frames_line: int,
                n_channels: int, last: bool, store) -> tuple[int, int]:
    """Read ``chunk`` line by line (its first line is number ``line + 1``, ``found`` frames
    before it); raise the error of its first bad line, else store its rows and return the
    updated counts."""
    pieces = chunk.split(b"\n")
    if not last:
        pieces = pieces[:-1]  # a middle chunk ends with its line break
    first, rows = found, []
    for raw in pieces:
        line += 1
        tokens = raw.split()
        if not tokens:
            continue
        found += 1
        if found > frames:
            raise lines.error(line, f"more frame lines than the {frames} declared by 'Frames:' on line {frames_line}")
        if len(tokens) != n_channels:
            raise lines.error(line, f"expected {n_channels} values per frame, found {len(tokens)}")
        row = []
        for k, token in enumerate(tokens):
            text = token.decode("latin-1")
            try:
                row.append(parse_number(text, underscores=False))
            except NumberError as exc:
                if exc.problem == "syntax":
                    raise lines.error(line, f"value {k + 1} of frame {found}, {shown(text)}, is not a number") from None
                if exc.problem == "not finite":
                    raise lines.error(line, f"value {k + 1} of frame {found} is {cut(text)}; values must be finite") from None
                raise lines.error(line, f"value {k + 1} of frame {found} is {cut(text)}; values must be within"
                                        f" ±{MAX_ABS_VALUE:g}") from None
        rows.append(row)
    if rows:
        store(first, np.array(rows, dtype=np.float64))
    return line, found


def read_bvh(path_or_text: str | os.PathLike | bytes, *, max_bytes: int = DEFAULT_MAX_BYTES) -> Clip:
    """Read a BVH file into a :class:`~engine.formats.clip.Clip`.

    Parameters
    ----------
    path_or_text
        A path, or the file's text itself (a ``str`` with a line break, or ``bytes``).
    max_bytes
        Files larger than this are refused from their size alone, before any reading,
        so that a stray multi-gigabyte file cannot exhaust memory.

    Returns
    -------
    Clip
        Joints in file order with their rotation channels as axes, the frame time, rotation
        angles (degrees, as in the file), root translation, other joints' position channels,
        the channel layout and End Sites, so :func:`write_bvh` can reproduce the file.

    Raises
    ------
    FormatError
        For anything that is not a well-formed BVH file; the message names the file and line
        (``"walk.bvh line 212: expected 132 values per frame, found 131"``).
    """
    data, name, source = load_source(path_or_text, max_bytes)
    return parse_bvh(data, name, source=source)


def parse_bvh(data: bytes, name: str = "", *, source: str = "") -> Clip:
    """A BVH file's bytes as a :class:`~engine.formats.clip.Clip` (see :func:`read_bvh`).
    ``name`` is the file's name, used in messages (``"<text>"`` when empty) and, without its
    suffix, as the clip's name; ``source`` is kept as the clip's source."""
    label, name = label_and_stem(name)
    lines = LineReader(data, label, "BVH")
    entries = _parse_hierarchy(lines)
    frames, frame_time, frames_line = _parse_motion_header(lines)
    n_channels = sum(len(e.channels) for e in entries)
    if n_channels == 0:
        raise lines.error(frames_line, "no joint has any channel, so there is no motion data")
    if not any(c in ROTATION_CHANNELS for e in entries for c in e.channels):
        raise lines.error(entries[0].line, "no joint has a rotation channel, so the clip has no degrees of freedom")
    # Each file column goes straight to its place in the clip: a rotation column, or an axis
    # of the root's or another joint's translation.
    rotation_columns: list[int] = []
    targets: list[tuple[int, np.ndarray, int]] = []
    positions: dict[str, np.ndarray] = {}
    column = 0
    for index, entry in enumerate(entries):
        for channel in entry.channels:
            if channel in ROTATION_CHANNELS:
                rotation_columns.append(column)
            else:
                targets.append((column, entry.name, POSITION_CHANNELS.index(channel)))
            column += 1
    if frames <= data.count(b"\n", lines.pos) + 1:  # else the file ends early: an error, nothing to keep
        rotations = np.empty((frames, len(rotation_columns)))
        root_positions = np.zeros((frames, 3))
        for _, joint, _ in targets:
            if joint != entries[0].name:
                positions.setdefault(joint, np.zeros((frames, 3)))
    else:
        rotations = root_positions = None
    root_name = entries[0].name

    def store(first: int, rows: np.ndarray) -> None:
        if rotations is None:
            return
        end = first + len(rows)
        rotations[first:end] = rows[:, rotation_columns]
        for column, joint, axis in targets:
            (root_positions if joint == root_name else positions[joint])[first:end, axis] = rows[:, column]

    _read_motion_data(lines, frames, frames_line, n_channels, store)
    joints = tuple(
        Joint(e.name, None if e.parent < 0 else entries[e.parent].name,
              "".join(c[0] for c in e.channels if c in ROTATION_CHANNELS), e.offset)
        for e in entries)
    try:
        skeleton = Skeleton(name or entries[0].name, joints)
        return Clip(skeleton=skeleton, frame_time_s=frame_time, rotations_deg=rotations,
                    root_positions=root_positions, positions_channels=positions,
                    channel_layout=tuple(e.channels for e in entries),
                    end_sites={e.name: e.end_site for e in entries if e.end_site is not None},
                    name=name, source=source, adopt_arrays=True)
    except MotionError as exc:
        raise FormatError(f"{label} line {entries[0].line}: {exc}") from None


def _check_name(name: str, path: str | os.PathLike) -> None:
    if not name or name != name.strip() or any(c in name for c in "\r\n\x00"):
        raise FormatError(f"{os.fspath(path)}: joint name {name!r} cannot be written to BVH"
                          " (it must be non-empty, on one line, without leading or trailing whitespace)")


def _frame_matrix(clip: Clip) -> np.ndarray:
    """All channel values in file order, shape (frames, channels)."""
    skeleton = clip.skeleton
    total = sum(len(channels) for channels in clip.channel_layout)
    matrix = np.empty((clip.n_frames, total))
    column = dof = 0
    for index, (joint, channels) in enumerate(zip(skeleton.joints, clip.channel_layout)):
        for channel in channels:
            if channel in ROTATION_CHANNELS:
                matrix[:, column] = clip.rotations_deg[:, dof + joint.axes.index(channel[0])]
            else:
                source = clip.root_positions if index == 0 else clip.positions_channels[joint.name]
                matrix[:, column] = source[:, POSITION_CHANNELS.index(channel)]
            column += 1
        dof += joint.dof
    return matrix


def write_bvh(clip: Clip, path: str | os.PathLike, *, digits: int = 10) -> None:
    """Write ``clip`` as a standard BVH file (tab indentation, LF line ends).

    The channel layout and End Sites come from the clip, so a clip read from a BVH file is
    written back with the same structure. OFFSETs and the frame time are printed exactly;
    frame values with ``digits`` significant digits (10: relative error at most 5e-10).
    The file is written beside ``path`` and moved into place when complete.

    Raises
    ------
    FormatError
        If a joint name cannot be represented (empty, multi-line, or with leading or
        trailing whitespace, which the format cannot keep).
    """
    if not 1 <= digits <= 17:
        raise ValueError(f"digits must be between 1 and 17, got {digits}")
    skeleton = clip.skeleton
    for joint in skeleton.joints:
        _check_name(joint.name, path)
    parents = skeleton.parent_indices
    header = ["HIERARCHY"]
    open_joints: list[int] = []

    def close(index: int) -> None:
        depth = len(open_joints)
        end_site = clip.end_sites.get(skeleton.joints[index].name)
        if end_site is not None:
            pad = "\t" * depth
            header.extend([f"{pad}End Site", f"{pad}{{",
                           f"{pad}\tOFFSET {' '.join(format_exact(v) for v in end_site)}", f"{pad}}}"])
        header.append("\t" * (depth - 1) + "}")

    for index, (joint, channels) in enumerate(zip(skeleton.joints, clip.channel_layout)):
        while open_joints and open_joints[-1] != parents[index]:
            close(open_joints[-1])
            open_joints.pop()
        pad = "\t" * len(open_joints)
        header.append(f"{pad}{'ROOT' if index == 0 else 'JOINT'} {joint.name}")
        header.append(f"{pad}{{")
        header.append(f"{pad}\tOFFSET {' '.join(format_exact(v) for v in joint.offset)}")
        header.append(f"{pad}\tCHANNELS {len(channels)}{''.join(' ' + c for c in channels)}")
        open_joints.append(index)
    while open_joints:
        close(open_joints[-1])
        open_joints.pop()
    header += ["MOTION", f"Frames: {clip.n_frames}", f"Frame Time: {format_exact(clip.frame_time_s)}"]

    matrix = _frame_matrix(clip)
    row_format = " ".join([f"%.{digits}g"] * matrix.shape[1]) + "\n"

    def write(handle) -> None:
        handle.write("\n".join(header) + "\n")
        for start in range(0, matrix.shape[0], _WRITE_CHUNK_ROWS):
            rows = matrix[start:start + _WRITE_CHUNK_ROWS].tolist()
            handle.write("".join([row_format % tuple(row) for row in rows]))

    replace_file(path, write)
