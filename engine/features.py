"""State vectors: the numbers per keyframe that codebooks are made of.

A feature kind turns a motion into one state vector per keyframe. Three kinds exist, and in
every one the character's global translation and heading (yaw about the vertical Y axis)
are removed, so the same clip walked in any direction from any place gives the same vectors:

``angles`` (the paper's)
    One number per rotational degree of freedom, in degrees, joint by joint in skeleton
    order. Values are wrapped to [-180, 180), then unwrapped along time (a channel that
    jumps by about 360 degrees between keyframes is made continuous) and each channel is
    shifted by a whole number of turns so that its mean lies in [-180, 180]: the result does
    not depend on which of the equivalent values a file happened to write.
``expmap``
    Per joint the rotation vector (axis times angle, the logarithm of its local rotation),
    three numbers per joint with at least one DOF, in degrees (so a one-axis joint's numbers
    are its angle, as in ``angles``). Along time every vector takes the representative
    nearest the previous keyframe's (angle + 360 k along the same axis), so a rotation
    passing through 180 degrees does not flip; the first keyframe takes the principal one.
    Parameter ``reference``: ``"identity"`` (default: the log of the local rotation itself),
    or ``"first-motion"``: rotations are measured from a reference pose, the mean pose of
    the first motion stored in the database, which is fitted then (:func:`resolve_feature`)
    and recorded in the database's layout as a table joint -> rotation vector. Use it for
    skeletons whose rest pose is far from their poses (Bandai Namco's thighs sit near 180
    degrees, right on the log map's cut: see docs/real-files.md).
``positions``
    Every joint below the pelvis, positioned by forward kinematics from the skeleton's
    offsets, relative to the pelvis, in a heading-aligned frame, in the file's units times
    ``scale`` (parameter, default 1). Joints with no DOF (toe tips) are included.

**Dynamics.** Every kind takes ``velocity_horizon_s`` (default 0, off): when positive, each
state vector gets its coordinates' rates of change times that many seconds appended (how far
each coordinate moves in that time, in the pose's units), which doubles its length. A set of
poses forgets their order; velocities keep the direction of travel.

**Per-column scaling.** ``column_weights`` (default empty, off): one multiplier per state
vector column (velocities included), e.g. the inverse of each column's spread in a
collection (``bench accuracy --scaling standardize``) or weights that favour some joints.

**Pelvis and heading.** The *pelvis* is the first joint, going down from the root, that has
two or more children (the root itself when the tree never branches). Real files often put a
static joint above it (Bandai Namco's ``joint_Root``); the joints from the root down to the
pelvis are one rigid chain, and their combined rotation W is the pelvis' world orientation.
When that chain has a rotation about the vertical axis (Y), the heading is removed:
the pelvis' *forward* axis F is read off the skeleton (the cross product of the line between
the pelvis' two mirror-image children, the hips, and the direction to its other children,
the spine), the heading is psi = atan2(Fx, Fz) of the world forward vector W F, and the
heading-free orientation is Ry(-psi) W. A yaw applied to the whole clip changes psi by the
same angle and nothing else, so every kind is invariant to it (up to rounding). A skeleton
whose root chain has no Y axis (the default biped: hips X and Z only) has no heading in its
pose by construction, and nothing is removed.

Per kind, the pelvis carries the heading-free orientation: ``angles`` writes it as Euler
angles in the pelvis' own channel order (for a three-axis pelvis all three numbers remain:
they describe the pelvis' tilt relative to its own heading frame); ``expmap`` its rotation
vector; ``positions`` uses it as the frame of the whole body. Joints above the pelvis are left
out of every kind (their rotation is in W and they carry the translation).

The kind and its parameters are stored with every motion and with the database's layout;
only motions of the same kind, parameters and skeleton layout are ever compared.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from engine.errors import ConfigError, InvalidMotionError
from engine.limits import MAX_HORIZON_S, MAX_PAIRED_CHILDREN, MAX_SCALE, bounded
from engine.motion import Motion
from engine.skeleton import Skeleton, axis_rotation

FEATURE_KINDS = ("angles", "expmap", "positions")

#: Parameters of each kind with their defaults; a spec always holds all of them.
_COMMON_PARAMS = {"velocity_horizon_s": 0.0, "column_weights": []}
FEATURE_PARAMS: dict[str, dict] = {"angles": dict(_COMMON_PARAMS),
                                   "expmap": {"reference": "identity", **_COMMON_PARAMS},
                                   "positions": {"scale": 1.0, **_COMMON_PARAMS}}

#: Values of the expmap ``reference`` parameter besides a fitted one (a mapping).
EXPMAP_REFERENCES = ("identity", "first-motion")

UP_AXIS = "Y"


@dataclass(frozen=True)
class FeatureSpec:
    """A feature kind and its parameters.

    Parameters are completed with their defaults on construction, so
    ``FeatureSpec("positions")`` and ``FeatureSpec("positions", {"scale": 1.0})`` are equal
    (and are stored alike). Unknown parameters are errors that list the valid ones.

    Examples
    --------
    >>> FeatureSpec("positions").to_dict()
    {'kind': 'positions', 'params': {'scale': 1.0, 'velocity_horizon_s': 0.0, 'column_weights': []}}
    """

    kind: str = "angles"
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in FEATURE_KINDS:
            raise ConfigError(f"unknown feature kind {self.kind!r}; valid: {', '.join(FEATURE_KINDS)}")
        defaults = FEATURE_PARAMS[self.kind]
        given = dict(self.params or {})
        unknown = sorted(set(given) - set(defaults))
        if unknown:
            valid = ", ".join(sorted(defaults)) or "none"
            raise ConfigError(f"unknown parameter(s) {unknown} for feature kind {self.kind!r}; valid: {valid}")
        params = {**defaults, **given}
        if self.kind == "expmap":
            params["reference"] = _check_reference(params["reference"])
        if self.kind == "positions":
            params["scale"] = bounded("feature parameter scale", params["scale"], low=0, low_open=True,
                                      high=MAX_SCALE)
        params["velocity_horizon_s"] = bounded("feature parameter velocity_horizon_s", params["velocity_horizon_s"],
                                               low=0, high=MAX_HORIZON_S)
        weights = params["column_weights"]
        if not isinstance(weights, (list, tuple)) or not all(
                isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w) and 0 <= w <= MAX_SCALE
                for w in weights):
            raise ConfigError(f"feature parameter column_weights must be a list of numbers >= 0 (at most"
                              f" {MAX_SCALE:g}), got {weights!r}")
        params["column_weights"] = [float(w) for w in weights]
        object.__setattr__(self, "params", params)

    def to_dict(self) -> dict:
        params = {k: (dict(v) if isinstance(v, dict) else list(v) if isinstance(v, list) else v)
                  for k, v in self.params.items()}
        return {"kind": self.kind, "params": params}

    @property
    def resolved(self) -> bool:
        """False for an ``expmap`` whose reference is still to be fitted (``"first-motion"``)."""
        return not (self.kind == "expmap" and self.params["reference"] == "first-motion")

    def accepts(self, stored: dict) -> bool:
        """Whether motions stored with feature ``stored`` (a :meth:`to_dict`) can be compared
        with this spec: equal, or this spec asks for a reference to be fitted and ``stored``
        has one."""
        try:
            stored = FeatureSpec.from_dict(stored).to_dict()  # completed with today's defaults
        except ConfigError:
            return False
        if stored == self.to_dict():
            return True
        if self.resolved or stored.get("kind") != self.kind:
            return False
        return isinstance((stored.get("params") or {}).get("reference"), dict)

    @classmethod
    def from_dict(cls, data: dict) -> FeatureSpec:
        return cls(str(data.get("kind", "angles")), dict(data.get("params", {})))

    def dimension(self, skeleton: Skeleton | int) -> int:
        """Length of a state vector for ``skeleton`` (an int DOF count is accepted for the
        ``angles`` kind of a skeleton whose root is its pelvis)."""
        if isinstance(skeleton, (int, np.integer)):
            if self.kind != "angles":
                raise ConfigError(f"the dimension of feature kind {self.kind!r} depends on the skeleton, not only its DOF")
            return int(skeleton)
        body = body_of(skeleton)
        if self.kind == "angles":
            pose = int(len(body.angle_columns))
        elif self.kind == "expmap":
            pose = 3 * len(body.rotating)
        else:
            pose = 3 * len(body.below)
        return 2 * pose if self.params["velocity_horizon_s"] else pose

    def column_names(self, skeleton: Skeleton) -> list[str]:
        """What each state-vector column means, e.g. ``"Hips.Z"``, ``"Hips.rx"``, ``"Head.y"``."""
        body = body_of(skeleton)
        joints = skeleton.joints
        if self.kind == "angles":
            names = [skeleton.dof_names[c] for c in body.angle_columns]
        elif self.kind == "expmap":
            names = [f"{joints[j].name}.r{a}" for j in body.rotating for a in "xyz"]
        else:
            names = [f"{joints[j].name}.{a}" for j in body.below for a in "xyz"]
        if self.params["velocity_horizon_s"]:
            names += [f"{name}'" for name in names]
        return names


def _check_reference(reference):
    if isinstance(reference, str):
        if reference not in EXPMAP_REFERENCES:
            raise ConfigError(f"unknown expmap reference {reference!r}; valid: {', '.join(EXPMAP_REFERENCES)},"
                              " or a table of joint name -> rotation vector (degrees)")
        return reference
    if not isinstance(reference, dict):
        raise ConfigError(f"expmap reference must be a name or a table of joint rotation vectors, got {reference!r}")
    checked = {}
    for joint, vector in reference.items():
        values = list(vector) if isinstance(vector, (list, tuple)) else None
        if values is None or len(values) != 3 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
            raise ConfigError(f"expmap reference of joint {joint!r} must be 3 finite numbers, got {vector!r}")
        checked[str(joint)] = [float(v) for v in values]
    return checked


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
    local = _local_rotations(motion)[:, list(body.rotating)]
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


def _reference_rotations(motion: Motion, reference) -> np.ndarray | None:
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


# -- skeleton structure ---------------------------------------------------------------------------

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


def _children(skeleton: Skeleton) -> list[list[int]]:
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
    children = _children(skeleton)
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


# -- rotations ------------------------------------------------------------------------------------

def joint_rotations(axes: str, angles_deg: np.ndarray) -> np.ndarray:
    """R = R_axes[0](a0) @ R_axes[1](a1) @ ... for each row of ``angles_deg``, shape (n, 3, 3)."""
    angles = np.asarray(angles_deg, dtype=np.float64)
    rotations = np.broadcast_to(np.eye(3), (angles.shape[0], 3, 3)).copy()
    for k, axis in enumerate(axes):
        rotations = rotations @ axis_rotation(axis, angles[:, k])
    return rotations


def euler_deg(matrices: np.ndarray, axes: str) -> np.ndarray:
    """Euler angles (degrees) of rotation matrices in the order ``axes`` (1 to 3 letters):
    the inverse of :func:`joint_rotations` for rotations that the axes can express. Axes
    missing from a shorter order are appended and their angles dropped."""
    from engine.formats.milkshape import matrices_to_euler_deg

    full = axes + "".join(a for a in "XYZ" if a not in axes)
    return matrices_to_euler_deg(matrices, full)[..., :len(axes)]


def rotation_log(matrices: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis times angle in radians, angle in [0, pi]) of rotation
    matrices (..., 3, 3), through the unit quaternion (numerically safe near 0 and pi)."""
    r = np.asarray(matrices, dtype=np.float64)
    trace = r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2]
    # Shepperd: build the quaternion from its largest component
    candidates = np.stack([trace, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], axis=-1)
    pick = np.argmax(candidates, axis=-1)
    q = np.empty(r.shape[:-2] + (4,))
    for case in range(4):
        mask = pick == case
        if not np.any(mask):
            continue
        m = r[mask]
        if case == 0:
            s = np.sqrt(1.0 + m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]) * 2
            q[mask] = np.stack([s / 4, (m[:, 2, 1] - m[:, 1, 2]) / s, (m[:, 0, 2] - m[:, 2, 0]) / s,
                                (m[:, 1, 0] - m[:, 0, 1]) / s], axis=-1)
        else:
            i = case - 1
            j, k = (i + 1) % 3, (i + 2) % 3
            s = np.sqrt(1.0 + m[:, i, i] - m[:, j, j] - m[:, k, k]) * 2
            part = np.empty((len(m), 4))
            part[:, 0] = (m[:, k, j] - m[:, j, k]) / s
            part[:, 1 + i] = s / 4
            part[:, 1 + j] = (m[:, j, i] + m[:, i, j]) / s
            part[:, 1 + k] = (m[:, k, i] + m[:, i, k]) / s
            q[mask] = part
    q = np.where(q[..., :1] < 0, -q, q)
    vector_norm = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2 * np.arctan2(vector_norm, q[..., 0])
    # angle / sin(angle / 2) -> 2 as the angle -> 0
    factor = np.where(vector_norm > 1e-12, angle / np.where(vector_norm > 1e-12, vector_norm, 1.0), 2.0)
    return q[..., 1:] * factor[..., None]


def rotation_exp(vectors_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices of rotation vectors (..., 3) in radians (Rodrigues)."""
    v = np.asarray(vectors_rad, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1)
    safe = np.where(angle > 1e-12, angle, 1.0)
    axis = v / safe[..., None]
    x, y, z = np.moveaxis(axis, -1, 0)
    zero = np.zeros_like(x)
    k = np.moveaxis(np.array([[zero, -z, y], [z, zero, -x], [-y, x, zero]]), (0, 1), (-2, -1))
    sin, cos = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + sin * k + (1 - cos) * (k @ k)


def continuous_rotation_vectors(vectors_rad: np.ndarray) -> np.ndarray:
    """Make a time series of rotation vectors (time, ..., 3) continuous: each vector takes
    the equivalent representative (angle + 2 pi k along its axis) nearest the previous one."""
    out = np.array(vectors_rad, dtype=np.float64, copy=True)
    if out.shape[0] < 2:
        return out
    angles = np.linalg.norm(out, axis=-1)
    units = np.where(angles[..., None] > 1e-12, out / np.where(angles > 1e-12, angles, 1.0)[..., None], 0.0)
    turns = np.array([-2, -1, 0, 1, 2], dtype=np.float64) * 2 * np.pi
    for t in range(1, out.shape[0]):
        if not np.any(angles[t] > 1e-12):
            continue
        options = (angles[t][..., None] + turns)[..., None] * units[t][..., None, :]  # (..., 5, 3)
        gaps = np.linalg.norm(options - out[t - 1][..., None, :], axis=-1)
        best = np.argmin(gaps, axis=-1)
        out[t] = np.take_along_axis(options, best[..., None, None], axis=-2)[..., 0, :]
    return out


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


def heading_free_pelvis(motion: Motion) -> np.ndarray:
    """The pelvis' world orientation with the heading removed, shape (keyframes, 3, 3)."""
    skeleton = motion.skeleton
    body = body_of(skeleton)
    local = _chain_rotations(motion)
    world = local[0]
    for rotation in local[1:]:
        world = world @ rotation
    if not body.remove_heading:
        return world
    forward = world @ body.forward
    heading = np.arctan2(forward[:, 0], forward[:, 2])
    return axis_rotation("Y", -np.degrees(heading)) @ world


def _chain_rotations(motion: Motion) -> list[np.ndarray]:
    skeleton = motion.skeleton
    starts = np.cumsum([0] + [j.dof for j in skeleton.joints])
    return [joint_rotations(skeleton.joints[j].axes, motion.angles_deg[:, starts[j]:starts[j + 1]])
            for j in body_of(skeleton).chain]


# -- the kinds ------------------------------------------------------------------------------------

def state_vectors(motion: Motion, spec: FeatureSpec | None = None) -> np.ndarray:
    """One state vector per keyframe, shape (keyframes, ``spec.dimension(skeleton)``), float64.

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
    else:
        vectors = _positions(motion, spec.params["scale"])
    if spec.params["velocity_horizon_s"]:
        vectors = with_velocities(vectors, motion.times_s, spec.params["velocity_horizon_s"])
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
            angles[:, columns] = euler_deg(heading_free_pelvis(motion), pelvis.axes)
    angles = angles[:, body.angle_columns]
    return unwrap_degrees(angles)


def _local_rotations(motion: Motion) -> np.ndarray:
    """Local rotations of every joint (keyframes, joints, 3, 3), the pelvis heading-free."""
    body = body_of(motion.skeleton)
    local = motion.skeleton.local_rotations(motion.angles_deg)
    local[:, body.pelvis] = heading_free_pelvis(motion)
    return local


def _expmap(motion: Motion, reference) -> np.ndarray:
    body = body_of(motion.skeleton)
    inverse = _reference_rotations(motion, reference)
    local = _local_rotations(motion)[:, list(body.rotating)]
    if inverse is not None:
        local = inverse[None] @ local
    vectors = continuous_rotation_vectors(rotation_log(local))
    return np.degrees(vectors).reshape(motion.n_keyframes, -1)


def _positions(motion: Motion, scale: float) -> np.ndarray:
    skeleton = motion.skeleton
    body = body_of(skeleton)
    local = _local_rotations(motion)
    frames = motion.n_keyframes
    world = {body.pelvis: local[:, body.pelvis]}
    position = {body.pelvis: np.zeros((frames, 3))}
    parents = skeleton.parent_indices
    for j in body.below:  # in skeleton order, so parents come first
        parent = int(parents[j])
        offset = np.array(skeleton.joints[j].offset, dtype=np.float64)
        position[j] = position[parent] + world[parent] @ offset
        world[j] = world[parent] @ local[:, j]
    if not body.below:
        return np.zeros((frames, 0))
    return np.concatenate([position[j] for j in body.below], axis=1) * scale
