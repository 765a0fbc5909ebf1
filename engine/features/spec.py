"""What a feature spec (:class:`~engine.settings.feature.FeatureSpec`) means on a skeleton:
the length and names of its state vectors, and the fitted expmap reference.

See :mod:`engine.features` for what each kind computes.
"""

from __future__ import annotations

import numpy as np

from engine.body.canonical import FEATURE_POINTS
from engine.body.canonical import column_names as canonical_column_names
from engine.body.rig import body_of, pose_rotations
from engine.body.rotations import rotation_exp, rotation_log
from engine.body.skeleton import Skeleton
from engine.errors import ConfigError
from engine.features import trajectory
from engine.motion import Motion
from engine.settings.feature import FeatureSpec


def state_dimension(spec: FeatureSpec, skeleton: Skeleton | int) -> int:
    """Length of a state vector for ``skeleton`` (an int DOF count is accepted for the
    ``angles`` kind of a skeleton whose root is its pelvis)."""
    if isinstance(skeleton, (int, np.integer)):
        if spec.kind != "angles":
            raise ConfigError(f"the dimension of feature kind {spec.kind!r} depends on the skeleton, not only its DOF")
        return int(skeleton)
    if spec.kind == "canonical":  # rig-free: the same for every skeleton
        pose = 3 * len(FEATURE_POINTS)
    elif spec.kind == "angles":
        pose = int(len(body_of(skeleton).angle_columns))
    elif spec.kind == "expmap":
        pose = 3 * len(body_of(skeleton).rotating)
    else:
        pose = 3 * len(body_of(skeleton).below)
    pose = 2 * pose if spec.params["velocity_horizon_s"] else pose
    return pose + (len(trajectory.TRAJECTORY_COLUMNS) if trajectory.enabled(spec.params) else 0)


def state_column_names(spec: FeatureSpec, skeleton: Skeleton) -> list[str]:
    """What each state-vector column means, e.g. ``"Hips.Z"``, ``"Hips.rx"``, ``"Head.y"``."""
    body = body_of(skeleton)
    joints = skeleton.joints
    if spec.kind == "canonical":
        names = canonical_column_names()
    elif spec.kind == "angles":
        names = [skeleton.dof_names[c] for c in body.angle_columns]
    elif spec.kind == "expmap":
        names = [f"{joints[j].name}.r{a}" for j in body.rotating for a in "xyz"]
    else:
        names = [f"{joints[j].name}.{a}" for j in body.below for a in "xyz"]
    if spec.params["velocity_horizon_s"]:
        names += [f"{name}'" for name in names]
    if trajectory.enabled(spec.params):
        names += trajectory.column_names()
    return names


def resolve_feature(spec: FeatureSpec, motion: Motion) -> FeatureSpec:
    """A spec whose expmap reference ``"first-motion"`` is replaced by the fitted one: per
    joint, the mean (chordal L2 mean) of ``motion``'s local rotations, as rotation vectors in
    degrees. Other specs come back unchanged.

    Why: a joint whose rotation lives near 180 degrees (Bandai Namco's thighs, about 170)
    sits on the log map's cut, where equal poses can get rotation vectors 360 degrees apart.
    Measured from a typical pose of the same skeleton, rotations stay far from the cut.
    """
    if spec.resolved:
        return spec
    body = body_of(motion.skeleton)
    local = pose_rotations(motion.skeleton, motion.angles_deg)[:, list(body.rotating)]
    u, _, vt = np.linalg.svd(local.mean(axis=0))
    mean = u @ vt
    flip = np.linalg.det(mean) < 0
    if np.any(flip):
        u[flip, :, -1] *= -1
        mean = u @ vt
    vectors = np.degrees(rotation_log(mean))
    names = [motion.skeleton.joints[j].name for j in body.rotating]
    reference = {name: [round(float(v), 9) for v in vector] for name, vector in zip(names, vectors)}
    return FeatureSpec("expmap", {**spec.params, "reference": reference})


def reference_rotations(motion: Motion, reference) -> np.ndarray | None:
    """Transposed reference rotation of every rotating joint (joints, 3, 3), or None."""
    if reference == "identity":
        return None
    if reference == "first-motion":
        raise ConfigError("expmap reference 'first-motion' is fitted when the first motion is stored;"
                          " compute state vectors through the database or resolve_feature() first")
    body = body_of(motion.skeleton)
    vectors = np.zeros((len(body.rotating), 3))
    for k, j in enumerate(body.rotating):
        name = motion.skeleton.joints[j].name
        if name not in reference:
            raise ConfigError(f"the expmap reference has no joint {name!r}; it was fitted on another skeleton")
        vectors[k] = reference[name]
    return np.swapaxes(rotation_exp(np.radians(vectors)), -1, -2)
