"""A motion's keyframes and state vectors made again from its source file, when the stored ones
are damaged but the file (on disk at its recorded path, or its bytes kept in the database)
still has the motion's SHA-256: read and encoded through the database's recipe, exactly as
the add that stored it did."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine.body.skeleton import Skeleton
from engine.errors import MotionError
from engine.features import state_dimension, state_vectors
from engine.ingest import motion_from_clip, read_motion_file
from engine.settings import FeatureSpec, KeyframeSpec
from engine.store import Snapshot


@dataclass(frozen=True)
class Rebuilt:
    """What a motion is rebuilt from and into."""

    source: str                 # the file's path, as recorded
    kept: bool                  # read from the bytes kept in the database (else from disk)
    times_s: np.ndarray
    state_vectors: np.ndarray


def rebuild_from_source(db: Snapshot, motion_id: int, feature: dict, skeleton: Skeleton,
                        keyframes: dict | None) -> Rebuilt | str:
    """The motion rebuilt from its source file, or why it cannot be (a short reason)."""
    path, content_hash, data = db.source_of(motion_id)
    kept = data is not None and hashlib.sha256(data).hexdigest() == content_hash
    if FeatureSpec.from_dict(feature).kind == "canonical":
        return "its rig-free feature needs the joint map it was added with"
    if not kept:
        data = None
        if not path or not Path(path).is_file():
            return "its source file is not kept and is not at its recorded path"
    try:
        loaded = read_motion_file(path or "kept", data=data)
        if loaded.sha256 != content_hash:
            return f"its source file {path} has changed since it was added"
        spec = FeatureSpec.from_dict(feature)
        motion = motion_from_clip(loaded.clip, keyframes=KeyframeSpec(**keyframes) if keyframes else None,
                                  feature=spec, key_times_s=loaded.key_times_s,
                                  key_rotations_deg=loaded.key_rotations_deg)
        if motion.skeleton.layout_hash != skeleton.layout_hash:
            return f"its source file {path} gives another skeleton layout"
        vectors = state_vectors(motion, spec)
    except (MotionError, OSError, ValueError, TypeError) as exc:
        return f"its source file {path} cannot be encoded again ({exc})"
    if vectors.shape[1] != state_dimension(spec, skeleton) or not np.all(np.isfinite(vectors)):
        return f"its source file {path} does not give the database's state vectors"
    return Rebuilt(path, kept, np.asarray(motion.times_s, dtype=np.float64), np.asarray(vectors, dtype=np.float64))
