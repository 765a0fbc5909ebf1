"""The feature kinds: state vectors of a motion (``angles``, ``expmap``, ``positions``,
``canonical``), and
the velocities every kind may append. See :mod:`engine.features` for what each kind computes.
"""

from __future__ import annotations

import numpy as np

from engine.body.canonical import canonical_vectors
from engine.body.rig import body_of, heading_free_pelvis, pose_rotations
from engine.body.rotations import continuous_rotation_vectors, euler_deg, rotation_log
from engine.errors import ConfigError, InvalidMotionError
from engine.features import trajectory
from engine.features.positions import pelvis_relative_positions
from engine.features.spec import reference_rotations
from engine.motion import Motion
from engine.settings.feature import FeatureSpec


# -- the kinds ------------------------------------------------------------------------------------

def state_vectors(motion: Motion, spec: FeatureSpec | None = None) -> np.ndarray:
    """One state vector per keyframe, shape (keyframes, ``state_dimension(spec, skeleton)``), float64.

    Examples
    --------
    >>> from engine.synthetic import generate
    >>> walk = generate("walk", 1)
    >>> state_vectors(walk, FeatureSpec("positions")).shape == (walk.n_keyframes, 3 * 20)
    True
    """
    spec = spec or FeatureSpec()
    if not isinstance(motion, Motion):
        raise InvalidMotionError(f"state vectors need an engine.motion.Motion, got {type(motion).__name__}")
    if spec.kind == "angles":
        vectors = _angles(motion)
    elif spec.kind == "expmap":
        vectors = _expmap(motion, spec.params["reference"])
    elif spec.kind == "canonical":
        vectors = canonical_vectors(motion, spec.params["scale"])
    else:
        vectors = pelvis_relative_positions(motion, spec.params["scale"])
    if spec.params["velocity_horizon_s"]:
        vectors = with_velocities(vectors, motion.times_s, spec.params["velocity_horizon_s"])
    if trajectory.enabled(spec.params):  # the pelvis' travel (engine/features/trajectory.py)
        vectors = np.hstack([vectors, trajectory.trajectory_block(motion, spec.kind, spec.params)])
    weights = spec.params["column_weights"]
    if weights:
        if len(weights) != vectors.shape[1]:
            raise ConfigError(f"feature parameter column_weights has {len(weights)} values but the"
                              f" {spec.kind} state vectors of {motion.skeleton.name!r} have {vectors.shape[1]} columns")
        vectors = vectors * np.asarray(weights)
    return np.ascontiguousarray(vectors, dtype=np.float64)


def with_velocities(vectors: np.ndarray, times_s: np.ndarray, horizon_s: float) -> np.ndarray:
    """``vectors`` with each column's rate of change times ``horizon_s`` appended: how far the
    coordinate moves in that time, in the pose's own units. A pose set forgets the order of
    its keyframes; the velocities keep the direction of travel (walking forward and backward
    pass through the same poses). Central differences over the keyframe times (one-sided at
    the ends); a single keyframe has velocity zero."""
    vectors = np.asarray(vectors, dtype=np.float64)
    if len(vectors) < 2:
        return np.hstack([vectors, np.zeros_like(vectors)])
    rates = np.gradient(vectors, np.asarray(times_s, dtype=np.float64), axis=0)
    return np.hstack([vectors, horizon_s * rates])


def _angles(motion: Motion) -> np.ndarray:
    skeleton = motion.skeleton
    body = body_of(skeleton)
    angles = np.array(motion.angles_deg, dtype=np.float64)
    if body.remove_heading or len(body.chain) > 1:
        pelvis = skeleton.joints[body.pelvis]
        columns = skeleton.dof_slice(pelvis.name)
        if pelvis.dof:
            angles[:, columns] = euler_deg(heading_free_pelvis(skeleton, motion.angles_deg), pelvis.axes)
    angles = angles[:, body.angle_columns]
    return unwrap_degrees(angles)


def _expmap(motion: Motion, reference) -> np.ndarray:
    body = body_of(motion.skeleton)
    inverse = reference_rotations(motion, reference)
    local = pose_rotations(motion.skeleton, motion.angles_deg)[:, list(body.rotating)]
    if inverse is not None:
        local = inverse[None] @ local
    vectors = continuous_rotation_vectors(rotation_log(local))
    return np.degrees(vectors).reshape(motion.n_keyframes, -1)


def unwrap_degrees(angles_deg: np.ndarray) -> np.ndarray:
    """Unwrap each column along time (a step of more than 180 degrees is taken the short
    way round), then shift each column by whole turns so that its mean lies in [-180, 180]."""
    values = np.array(angles_deg, dtype=np.float64, copy=True)
    if values.shape[0] > 1:
        steps = np.diff(values, axis=0)
        turns = np.round(steps / 360.0)
        if np.any(turns):
            values[1:] -= 360.0 * np.cumsum(turns, axis=0)
    shift = np.round(values.mean(axis=0) / 360.0)
    if np.any(shift):
        values -= 360.0 * shift
    return values
