"""The body: skeletons, rotation math, forward kinematics, and what features need of a rig.

* :mod:`engine.body.rotations` — every rotation conversion, through scipy.spatial.transform.
* :mod:`engine.body.skeleton` — :class:`Joint`, :class:`Skeleton`, :func:`default_biped`.
* :mod:`engine.body.kinematics` — the one forward kinematics.
* :mod:`engine.body.rig` — :class:`Body` (pelvis, root chain, forward axis) and the
  heading-free pelvis.
* :mod:`engine.body.canonical` — the canonical body any humanoid rig maps onto (:func:`map_rig`),
  the rig-free ``canonical`` feature's positions, user joint maps (docs/rigs.md).
"""

from engine.body.canonical import (
    FEATURE_POINTS,
    POINTS,
    Rig,
    canonical_positions,
    canonical_skeleton,
    load_joint_map,
    map_rig,
    rig_sides,
    split_name,
    with_joint_map,
)
from engine.body.kinematics import forward_kinematics, local_rotations
from engine.body.rig import UP_AXIS, Body, body_of, heading_free_pelvis, pose_rotations
from engine.body.rotations import (
    axis_rotation,
    continuous_rotation_vectors,
    euler_deg,
    interpolate_rotations,
    joint_rotations,
    matrices_to_euler_deg,
    rotation_exp,
    rotation_log,
)
from engine.body.skeleton import AXES, Joint, Skeleton, default_biped

__all__ = [
    "AXES", "Body", "FEATURE_POINTS", "Joint", "POINTS", "Rig", "Skeleton", "UP_AXIS", "axis_rotation", "body_of",
    "canonical_positions", "canonical_skeleton", "continuous_rotation_vectors", "default_biped",
    "load_joint_map", "map_rig", "rig_sides", "split_name", "with_joint_map", "euler_deg", "forward_kinematics", "heading_free_pelvis", "interpolate_rotations",
    "joint_rotations", "local_rotations", "matrices_to_euler_deg", "pose_rotations", "rotation_exp",
    "rotation_log",
]
