"""Forward kinematics: from joint angles to local rotations, world rotations and positions.

The one place where a skeleton's tree is walked: :meth:`Skeleton.forward_kinematics
<engine.body.skeleton.Skeleton.forward_kinematics>`, the ``positions`` feature kind, the
heading-free pelvis and the stick figures all call :func:`forward_kinematics`. It works on
arrays (axes, parent indices, offsets), so it needs nothing of the skeleton class.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from engine.body.rotations import joint_rotations


def local_rotations(axes: Sequence[str], angles_deg: np.ndarray) -> np.ndarray:
    """Rotation of every joint relative to its parent, shape (frames, joints, 3, 3), from
    angles (frames, DOF) whose columns are the joints' axes in order (joint by joint): each
    joint's rotation is the product of its axis rotations in channel order. Joints with the
    same axes are computed together."""
    angles = np.asarray(angles_deg, dtype=np.float64)
    frames = angles.shape[0]
    rotations = np.broadcast_to(np.eye(3), (frames, len(axes), 3, 3)).copy()
    starts = np.cumsum([0] + [len(a) for a in axes])
    for letters in sorted(set(axes) - {""}):
        joints = np.array([j for j, a in enumerate(axes) if a == letters])
        columns = starts[joints][:, None] + np.arange(len(letters))       # (joints, dof)
        rotations[:, joints] = joint_rotations(letters, angles[:, columns])
    return rotations


def forward_kinematics(local: np.ndarray, parents: Sequence[int], offsets: np.ndarray, *,
                       start: int = 0, joints: Iterable[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (frames, joints, 3, 3) and positions (frames, joints, 3) of a tree.

    Joint ``start`` sits at the origin with its local rotation as its world rotation; then
    each joint of ``joints`` (default: every joint after ``start``; parents must come before
    their children) is placed at its parent's position plus the parent's world rotation
    applied to its offset, and turned by the parent's world rotation times its own. Joints
    not reached are NaN.
    """
    local = np.asarray(local, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.float64)
    frames, count = local.shape[:2]
    world = np.full_like(local, np.nan)
    positions = np.full((frames, count, 3), np.nan)
    world[:, start] = local[:, start]
    positions[:, start] = 0.0
    for j in (range(start + 1, count) if joints is None else joints):
        parent = int(parents[j])
        positions[:, j] = positions[:, parent] + world[:, parent] @ offsets[j]
        world[:, j] = world[:, parent] @ local[:, j]
    return world, positions
