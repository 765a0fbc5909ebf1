"""Motion-file readers and writers.

Every reader takes a file's bytes and name (``parse_bvh(data, name)``; ``read_bvh(path)`` is
the convenience that reads the bytes first) and returns what the file says, before any
feature extraction: BVH files become a :class:`Clip` directly; Milkshape 3D ASCII files become
a :class:`MilkshapeModel` (bones, rest poses, keys), which :func:`sample_pose` samples at any
time and :func:`milkshape_to_clip` turns into a :class:`Clip`; an ASF/AMC motion (an ``.amc``
with the ``.asf`` beside it) is read by :func:`engine.formats.asfamc.read_asfamc`. The format of a file is told
by its content, once (:mod:`engine.formats.detect`). All problems with a file are a
:class:`~engine.errors.FormatError` whose message names the file and the line.

>>> from engine.formats import read_clip            # doctest: +SKIP
>>> clip = read_clip("dataset-1_walk_normal_001.bvh")  # doctest: +SKIP
"""

from __future__ import annotations

import os
from pathlib import Path

from engine.errors import FormatError
from engine.formats.bvh import parse_bvh, read_bvh, write_bvh
from engine.formats.clip import Clip, default_channel_layout
from engine.formats.detect import FORMATS, MOTION_SUFFIXES, detect_format
from engine.formats.files import DEFAULT_MAX_BYTES, label_and_stem, read_limited
from engine.formats.milkshape import (
    MilkshapeBone,
    MilkshapeModel,
    SampledPose,
    clip_to_milkshape,
    keyframe_times,
    milkshape_rotation_matrices,
    milkshape_to_clip,
    parse_milkshape,
    read_milkshape,
    sample_pose,
    write_milkshape,
)


def parse_clip(data: bytes, name: str = "", *, source: str = "") -> Clip:
    """A motion file's bytes as a :class:`Clip`, the format told by the content
    (:func:`detect_format`); a Milkshape file is sampled at every frame at 30 fps. ``name``
    is the file's name, for messages."""
    label, _ = label_and_stem(name)
    kind = detect_format(data, label)
    if kind == "bvh":
        return parse_bvh(data, name, source=source)
    if kind in ("asf", "amc"):
        raise FormatError(f"{label}: an ASF/AMC motion is two files; read the .amc by its path"
                          " (read_clip, engine.formats.asfamc.read_asfamc), which finds its .asf")
    return milkshape_to_clip(parse_milkshape(data, name, source=source))


def read_clip(path: str | os.PathLike, *, max_bytes: int = DEFAULT_MAX_BYTES) -> Clip:
    """Read a motion file (suffix ``.bvh``, ``.txt`` or ``.amc``) into a :class:`Clip`; its
    content tells BVH from Milkshape 3D ASCII (see :func:`parse_clip`) and from AMC (read with
    the ``.asf`` beside it)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MOTION_SUFFIXES:
        known = ", ".join(f"{s} ({name})" for s, name in MOTION_SUFFIXES.items())
        raise FormatError(f"{path.name}: unknown motion file type {suffix or '(no suffix)'!r}; known: {known}")
    data = read_limited(path, max_bytes)
    if detect_format(data, path.name) == "amc":
        from engine.formats.asfamc import read_asfamc
        return read_asfamc(path, data=data, max_bytes=max_bytes)
    return parse_clip(data, path.name, source=str(path))


__all__ = [
    "Clip", "DEFAULT_MAX_BYTES", "FORMATS", "MOTION_SUFFIXES", "MilkshapeBone", "MilkshapeModel", "SampledPose",
    "clip_to_milkshape", "default_channel_layout", "detect_format", "keyframe_times",
    "milkshape_rotation_matrices", "milkshape_to_clip", "parse_bvh", "parse_clip", "parse_milkshape", "read_bvh",
    "read_clip", "read_milkshape", "sample_pose", "write_bvh", "write_milkshape",
]
