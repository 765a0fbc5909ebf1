"""Motion-file readers and writers.

Every reader returns what the file says, before any feature extraction: BVH files become a
:class:`Clip` directly; Milkshape 3D ASCII files become a :class:`MilkshapeModel` (bones, rest
poses, keys), which :func:`sample_pose` samples at any time and :func:`milkshape_to_clip`
turns into a :class:`Clip`. All problems with a file are a
:class:`~engine.errors.FormatError` whose message names the file and the line.

>>> from engine.formats import read_clip            # doctest: +SKIP
>>> clip = read_clip("dataset-1_walk_normal_001.bvh")  # doctest: +SKIP
"""

from __future__ import annotations

import os
from pathlib import Path

from engine.errors import FormatError
from engine.formats.bvh import read_bvh, write_bvh
from engine.formats.clip import DEFAULT_MAX_BYTES, Clip, default_channel_layout
from engine.formats.milkshape import (
    MilkshapeBone,
    MilkshapeModel,
    SampledPose,
    clip_to_milkshape,
    keyframe_times,
    matrices_to_euler_deg,
    milkshape_rotation_matrices,
    milkshape_to_clip,
    read_milkshape,
    sample_pose,
    write_milkshape,
)

#: File name suffix -> what reads it, for :func:`read_clip`.
READERS = {".bvh": "BVH", ".txt": "Milkshape 3D ASCII"}


def read_clip(path: str | os.PathLike, *, max_bytes: int = DEFAULT_MAX_BYTES) -> Clip:
    """Read any supported motion file into a :class:`Clip`, choosing the reader by suffix
    (``.bvh``: BVH; ``.txt``: Milkshape 3D ASCII sampled at every frame at 30 fps)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".bvh":
        return read_bvh(path, max_bytes=max_bytes)
    if suffix == ".txt":
        return milkshape_to_clip(read_milkshape(path, max_bytes=max_bytes))
    known = ", ".join(f"{s} ({name})" for s, name in READERS.items())
    raise FormatError(f"{Path(path).name}: unknown motion file type {suffix or '(no suffix)'!r}; known: {known}")


__all__ = [
    "Clip", "DEFAULT_MAX_BYTES", "MilkshapeBone", "MilkshapeModel", "READERS", "SampledPose",
    "clip_to_milkshape", "default_channel_layout", "keyframe_times", "matrices_to_euler_deg",
    "milkshape_rotation_matrices", "milkshape_to_clip", "read_bvh", "read_clip", "read_milkshape",
    "sample_pose", "write_bvh", "write_milkshape",
]
