"""Skeletons: joints, their parents, and the rotation axes that make up a pose.

A skeleton fixes the meaning of every number in a state vector: joint by joint in declaration
order, one number per rotation axis of that joint (1 to 3 degrees of freedom), in degrees.
Global position and heading are never part of it: the root joint declares only the axes that
describe posture (pitch and roll for the default biped), not its yaw.

Two skeletons have the same *layout* when names, parents and axes agree; only then can their
state vectors be compared. Offsets (bone vectors, centimetres) do not change the layout: they
are used for forward kinematics (drawing, joint-position features).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from engine.body.kinematics import forward_kinematics, local_rotations
from engine.body.rotations import AXES
from engine.errors import SkeletonError


@dataclass(frozen=True)
class Joint:
    """One joint: its name, its parent's name (None for the root), its rotation axes in the
    order the rotations compose (``"ZXY"`` means R = Rz @ Rx @ Ry), and its offset from the
    parent in the parent's frame."""

    name: str
    parent: str | None
    axes: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def dof(self) -> int:
        return len(self.axes)


@dataclass(frozen=True)
class Skeleton:
    """An ordered tree of joints; parents come before their children.

    Examples
    --------
    >>> arm = Skeleton("arm", (Joint("shoulder", None, "XZ"), Joint("elbow", "shoulder", "X"),
    ...                        Joint("wrist", "elbow", "X")))
    >>> arm.dof, arm.dof_names[:2]
    (4, ['shoulder.X', 'shoulder.Z'])
    """

    name: str
    joints: tuple[Joint, ...]
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "joints", tuple(self.joints))
        if not self.joints:
            raise SkeletonError(f"skeleton {self.name!r} has no joints")
        index: dict[str, int] = {}
        for position, joint in enumerate(self.joints):
            if not joint.name:
                raise SkeletonError(f"skeleton {self.name!r}: joint {position} has an empty name")
            if joint.name in index:
                raise SkeletonError(f"skeleton {self.name!r}: joint name {joint.name!r} is repeated")
            if not 0 <= len(joint.axes) <= 3 or set(joint.axes) - set(AXES) or len(set(joint.axes)) != len(joint.axes):
                raise SkeletonError(
                    f"skeleton {self.name!r}: joint {joint.name!r} has axes {joint.axes!r};"
                    " expected up to three distinct letters of X, Y, Z")
            if len(joint.offset) != 3 or not np.all(np.isfinite(joint.offset)):
                raise SkeletonError(f"skeleton {self.name!r}: joint {joint.name!r} needs a finite 3-vector offset")
            if position == 0:
                if joint.parent is not None:
                    raise SkeletonError(f"skeleton {self.name!r}: the first joint {joint.name!r} must be the root (no parent)")
            elif joint.parent is None:
                raise SkeletonError(f"skeleton {self.name!r}: joint {joint.name!r} has no parent; only the first joint may be a root")
            elif joint.parent not in index:
                raise SkeletonError(
                    f"skeleton {self.name!r}: joint {joint.name!r} names parent {joint.parent!r},"
                    " which is not declared before it")
            index[joint.name] = position
        if self.dof == 0:
            raise SkeletonError(f"skeleton {self.name!r} has no degrees of freedom")
        object.__setattr__(self, "_index", index)

    @classmethod
    def from_unordered(cls, name: str, joints: list[Joint]) -> Skeleton:
        """Build a skeleton from joints listed in any order (children before parents is fine),
        rejecting unknown parents, several roots and cycles."""
        by_name: dict[str, Joint] = {}
        for joint in joints:
            if joint.name in by_name:
                raise SkeletonError(f"skeleton {name!r}: joint name {joint.name!r} is repeated")
            by_name[joint.name] = joint
        roots = [j for j in joints if j.parent is None]
        for joint in joints:
            if joint.parent is not None and joint.parent not in by_name:
                raise SkeletonError(f"skeleton {name!r}: joint {joint.name!r} names unknown parent {joint.parent!r}")
        if len(roots) != 1:
            if not roots:
                raise SkeletonError(f"skeleton {name!r} has no root joint (every joint has a parent: a cycle)")
            raise SkeletonError(f"skeleton {name!r} has {len(roots)} roots: {', '.join(j.name for j in roots)}")
        children: dict[str, list[Joint]] = {}
        for joint in joints:
            if joint.parent is not None:
                children.setdefault(joint.parent, []).append(joint)
        ordered: list[Joint] = []
        stack = [roots[0]]
        while stack:
            joint = stack.pop()
            ordered.append(joint)
            stack.extend(reversed(children.get(joint.name, [])))
        if len(ordered) != len(joints):
            lost = sorted(set(by_name) - {j.name for j in ordered})
            raise SkeletonError(f"skeleton {name!r}: joints {', '.join(lost)} form a cycle (not reachable from the root)")
        return cls(name, tuple(ordered))

    # -- layout -------------------------------------------------------------------------
    @cached_property
    def dof(self) -> int:
        return sum(j.dof for j in self.joints)

    @cached_property
    def dof_names(self) -> list[str]:
        return [f"{j.name}.{axis}" for j in self.joints for axis in j.axes]

    @cached_property
    def parent_indices(self) -> np.ndarray:
        """Index of each joint's parent, -1 for the root."""
        return np.array([-1 if j.parent is None else self._index[j.parent] for j in self.joints], dtype=np.int64)

    @cached_property
    def layout_hash(self) -> str:
        """Digest of names, parents and axes: equal exactly when state vectors are comparable."""
        layout = [[j.name, j.parent, j.axes] for j in self.joints]
        return hashlib.sha256(json.dumps(layout).encode()).hexdigest()[:16]

    def joint_index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise SkeletonError(f"skeleton {self.name!r} has no joint {name!r}") from None

    def dof_slice(self, name: str) -> slice:
        """Columns of the state vector that belong to joint ``name``."""
        start = 0
        for joint in self.joints:
            if joint.name == name:
                return slice(start, start + joint.dof)
            start += joint.dof
        raise SkeletonError(f"skeleton {self.name!r} has no joint {name!r}")

    # -- serialisation ------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"name": self.name,
                "joints": [{"name": j.name, "parent": j.parent, "axes": j.axes, "offset": list(j.offset)}
                           for j in self.joints]}

    @classmethod
    def from_dict(cls, data: dict) -> Skeleton:
        try:
            joints = tuple(Joint(str(j["name"]), j["parent"], str(j["axes"]),
                                 tuple(float(v) for v in j.get("offset", (0.0, 0.0, 0.0))))
                           for j in data["joints"])
            return cls(str(data["name"]), joints)
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, SkeletonError):
                raise
            raise SkeletonError(f"not a valid skeleton definition: {exc}") from None

    # -- kinematics ---------------------------------------------------------------------
    def local_rotations(self, angles_deg: np.ndarray) -> np.ndarray:
        """Rotation matrix of every joint relative to its parent, shape (frames, joints, 3, 3):
        the product of its axis rotations in channel order, for all joints at once."""
        return local_rotations([joint.axes for joint in self.joints], angles_deg)

    @cached_property
    def offsets(self) -> np.ndarray:
        """Every joint's offset from its parent, shape (joints, 3)."""
        offsets = np.array([j.offset for j in self.joints], dtype=np.float64).reshape(-1, 3)
        offsets.setflags(write=False)
        return offsets

    def forward_kinematics(self, angles_deg: np.ndarray) -> np.ndarray:
        """World positions of every joint, root at the origin, shape (frames, joints, 3)."""
        _, positions = forward_kinematics(self.local_rotations(angles_deg), self.parent_indices, self.offsets)
        return positions


def default_biped() -> Skeleton:
    """The default biped: 19 articulated joints and two toe tips, 36 degrees of freedom
    (see docs/skeleton.md).

    Y is up, Z points forward, X to the character's left. Flexion of hips, knees, shoulders
    and elbows is rotation about X. The hips carry pitch and roll only: heading (yaw) and
    translation are global and never part of a pose.
    """
    cm = 1.0
    joints = [
        Joint("hips", None, "XZ"),
        Joint("spine", "hips", "XYZ", (0.0, 12 * cm, 0.0)),
        Joint("chest", "spine", "XYZ", (0.0, 18 * cm, 0.0)),
        Joint("neck", "chest", "XY", (0.0, 20 * cm, 0.0)),
        Joint("head", "neck", "XY", (0.0, 10 * cm, 0.0)),
    ]
    for side, sign in (("l", 1.0), ("r", -1.0)):
        joints += [
            Joint(f"{side}_clavicle", "chest", "Z", (sign * 4 * cm, 16 * cm, 0.0)),
            Joint(f"{side}_upper_arm", f"{side}_clavicle", "XYZ", (sign * 15 * cm, 0.0, 0.0)),
            Joint(f"{side}_forearm", f"{side}_upper_arm", "X", (0.0, -28 * cm, 0.0)),
            Joint(f"{side}_hand", f"{side}_forearm", "X", (0.0, -25 * cm, 0.0)),
        ]
    for side, sign in (("l", 1.0), ("r", -1.0)):
        joints += [
            Joint(f"{side}_thigh", "hips", "XYZ", (sign * 9 * cm, -6 * cm, 0.0)),
            Joint(f"{side}_shin", f"{side}_thigh", "X", (0.0, -42 * cm, 0.0)),
            Joint(f"{side}_foot", f"{side}_shin", "XZ", (0.0, -41 * cm, 0.0)),
            Joint(f"{side}_toe", f"{side}_foot", "", (0.0, -5 * cm, 14 * cm)),
        ]
    return Skeleton("biped-36", tuple(joints))
