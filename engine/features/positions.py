"""Joint positions relative to the pelvis: the ``positions`` kind's pose, which the
trajectory block also reads (the height of the lowest joint)."""

from __future__ import annotations

import numpy as np

from engine.body.kinematics import forward_kinematics
from engine.body.rig import body_of, pose_rotations
from engine.motion import Motion


def pelvis_relative_positions(motion: Motion, scale: float) -> np.ndarray:
    """Every joint below the pelvis by forward kinematics, relative to the pelvis in its
    heading-free frame, times ``scale``: shape (keyframes, 3 * joints below), x y z per joint."""
    skeleton = motion.skeleton
    body = body_of(skeleton)
    if not body.below:
        return np.zeros((motion.n_keyframes, 0))
    local = pose_rotations(skeleton, motion.angles_deg)
    _, positions = forward_kinematics(local, skeleton.parent_indices, skeleton.offsets,
                                      start=body.pelvis, joints=body.below)
    return positions[:, list(body.below)].reshape(motion.n_keyframes, -1) * scale
