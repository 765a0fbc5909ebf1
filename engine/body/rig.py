"""What the features need to know about a body: its pelvis, root chain and forward axis, and
its pelvis' orientation with the heading removed.

The *pelvis* is the first joint, going down from the root, that has two or more children
(the root itself when the tree never branches). The joints from the root down to the pelvis
are one rigid chain whose combined rotation W is the pelvis' world orientation. When that
chain has a rotation about the vertical axis (Y), the heading is removed: the pelvis'
*forward* axis F is read off the skeleton (:func:`_forward_axis`), the heading is
psi = atan2(Fx, Fz) of the world forward vector W F, and the heading-free orientation is
Ry(-psi) W (see :mod:`engine.features`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from engine.body.kinematics import forward_kinematics, local_rotations
from engine.body.rotations import axis_rotation
from engine.body.skeleton import Skeleton
from engine.limits import MAX_PAIRED_CHILDREN

UP_AXIS = "Y"


@dataclass(frozen=True)
class Body:
    """What the features need to know about a skeleton, computed once per skeleton."""

    pelvis: int
    chain: tuple[int, ...]          # root .. pelvis
    remove_heading: bool
    forward: np.ndarray             # the pelvis' forward axis in its own frame (unit)
    angle_columns: np.ndarray       # DOF columns kept by ``angles``
    rotating: tuple[int, ...]       # joints with a rotation: pelvis and its descendants with DOF
    below: tuple[int, ...]          # descendants of the pelvis (``positions``)


def children_of(skeleton: Skeleton) -> list[list[int]]:
    """The children of every joint (indices, in file order)."""
    children: list[list[int]] = [[] for _ in skeleton.joints]
    for j, parent in enumerate(skeleton.parent_indices):
        if parent >= 0:
            children[int(parent)].append(j)
    return children


def _effective_vector(skeleton: Skeleton, children: list[list[int]], j: int) -> np.ndarray:
    """Offset of joint ``j`` from its parent; a zero offset (a helper joint) is extended by
    its first child's, and so on, until the vector has a length."""
    vector = np.array(skeleton.joints[j].offset, dtype=np.float64)
    while np.linalg.norm(vector) < 1e-9 and children[j]:
        j = children[j][0]
        vector = vector + np.array(skeleton.joints[j].offset, dtype=np.float64)
    return vector


def _forward_axis(skeleton: Skeleton, children: list[list[int]], pelvis: int) -> np.ndarray:
    """The pelvis' forward axis from its children: the mirror-image pair (the hips) gives the
    lateral axis L, the rest (the spine) the up axis U; forward = L x U. Falls back to +Z.

    The pair is sought among the first :data:`~engine.limits.MAX_PAIRED_CHILDREN` children
    (a biped's pelvis has two to five), so the cost is linear in the number of children."""
    kids = children[pelvis]
    vectors = {k: _effective_vector(skeleton, children, k) for k in kids}
    paired = kids[:MAX_PAIRED_CHILDREN]
    points = np.array([vectors[k] for k in paired], dtype=np.float64)
    norms = np.linalg.norm(points, axis=1)
    first, second = np.triu_indices(len(paired), k=1)  # pairs in the order of the old double loop
    gaps = np.linalg.norm(points[first] - points[second], axis=1)
    usable = gaps >= 1e-9
    best = None
    if usable.any():
        first, second, gaps = first[usable], second[usable], gaps[usable]
        scores = np.abs(norms[first] - norms[second]) / gaps
        # lowest score, then the widest gap, then the first pair in file order
        pick = int(np.lexsort((np.arange(len(scores)), -gaps, scores))[0])
        best = (float(scores[pick]), float(gaps[pick]), paired[first[pick]], paired[second[pick]])
    fallback = np.array([0.0, 0.0, 1.0])
    if best is None or best[0] > 0.25:
        return fallback
    _, _, a, b = best
    lateral = vectors[a] - vectors[b]
    middle = (vectors[a] + vectors[b]) / 2
    others = [vectors[k] for k in kids if k != a and k != b]
    up = (np.mean(others, axis=0) - middle) if others else -middle
    forward = np.cross(lateral, up)
    norm = float(np.linalg.norm(forward))
    if norm < 1e-9 * max(float(np.linalg.norm(lateral)) * float(np.linalg.norm(up)), 1e-300):
        return fallback
    return forward / norm


@lru_cache(maxsize=256)
def body_of(skeleton: Skeleton) -> Body:
    """Pelvis, root chain, forward axis and the columns every kind keeps (cached)."""
    children = children_of(skeleton)
    chain = [0]
    while len(children[chain[-1]]) == 1:
        chain.append(children[chain[-1]][0])
    if len(children[chain[-1]]) == 0:  # the tree never branches: the root is the pelvis
        chain = [0]
    pelvis = chain[-1]
    remove_heading = any(UP_AXIS in skeleton.joints[j].axes for j in chain)
    forward = _forward_axis(skeleton, children, pelvis) if len(children[pelvis]) >= 2 else np.array([0.0, 0.0, 1.0])
    below: list[int] = []
    stack = list(reversed(children[pelvis]))
    while stack:
        j = stack.pop()
        below.append(j)
        stack.extend(reversed(children[j]))
    below.sort()
    above = set(chain[:-1])
    columns = []
    start = 0
    for j, joint in enumerate(skeleton.joints):
        if j not in above:
            columns.extend(range(start, start + joint.dof))
        start += joint.dof
    rotating = tuple(j for j in [pelvis] + below if skeleton.joints[j].dof > 0)
    forward.setflags(write=False)
    angle_columns = np.array(columns, dtype=np.int64)
    angle_columns.setflags(write=False)
    return Body(pelvis, tuple(chain), remove_heading, forward, angle_columns, rotating, tuple(below))


def _pelvis_world(skeleton: Skeleton, angles_deg: np.ndarray) -> np.ndarray:
    """The pelvis' world orientation (frames, 3, 3): the rotations of the root chain composed."""
    chain = list(body_of(skeleton).chain)
    starts = np.cumsum([0] + [j.dof for j in skeleton.joints])
    columns = np.concatenate([np.arange(starts[j], starts[j + 1]) for j in chain]).astype(np.int64)
    local = local_rotations([skeleton.joints[j].axes for j in chain], np.asarray(angles_deg)[:, columns])
    world, _ = forward_kinematics(local, [-1] + list(range(len(chain) - 1)), np.zeros((len(chain), 3)))
    return world[:, -1]


def _heading(body: Body, world: np.ndarray) -> np.ndarray:
    forward = world @ body.forward
    return np.arctan2(forward[:, 0], forward[:, 2])


def pelvis_heading(skeleton: Skeleton, angles_deg: np.ndarray) -> np.ndarray:
    """The heading psi (radians, in (-pi, pi]) of the pelvis' forward axis per frame: zero
    for every frame when the root chain has no rotation about Y (the trajectory
    block turns the pelvis velocity into this frame)."""
    body = body_of(skeleton)
    if not body.remove_heading:
        return np.zeros(np.asarray(angles_deg).shape[0])
    return _heading(body, _pelvis_world(skeleton, angles_deg))


def heading_free_pelvis(skeleton: Skeleton, angles_deg: np.ndarray) -> np.ndarray:
    """The pelvis' world orientation with the heading removed, shape (frames, 3, 3), from
    angles (frames, DOF): the rotations of the root chain composed, then turned about Y so
    that the pelvis' forward axis points along +Z in the horizontal plane."""
    body = body_of(skeleton)
    world = _pelvis_world(skeleton, angles_deg)
    if not body.remove_heading:
        return world
    return axis_rotation("Y", -np.degrees(_heading(body, world))) @ world


def pose_rotations(skeleton: Skeleton, angles_deg: np.ndarray) -> np.ndarray:
    """Local rotations of every joint (frames, joints, 3, 3), the pelvis' replaced by its
    heading-free world orientation (what every feature kind starts from)."""
    local = skeleton.local_rotations(angles_deg)
    local[:, body_of(skeleton).pelvis] = heading_free_pelvis(skeleton, angles_deg)
    return local
