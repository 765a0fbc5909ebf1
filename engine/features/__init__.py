"""State vectors: the numbers per keyframe that codebooks are made of.

A feature kind turns a motion into one state vector per keyframe. Four kinds exist, and in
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
``canonical`` (rig-free)
    The 18 points of the canonical body other than the pelvis (spine, chest, neck, head and,
    per side, shoulder, elbow, wrist, hip, knee, ankle, toe), found in any humanoid rig by
    name, by topology or by a user's joint map (:mod:`engine.body.canonical`), relative to
    the pelvis, the heading removed, divided by the body size (leg length) times ``scale``
    (default 100: percent of leg length). The same for every skeleton, so one database may
    hold clips of several rigs (docs/rigs.md).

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

The spec of a kind and its parameters (:class:`~engine.settings.feature.FeatureSpec`) and
the keyframe rule (:class:`~engine.settings.keyframes.KeyframeSpec`) are settings, in
:mod:`engine.settings`. Modules here: :mod:`engine.features.spec` (a spec's state-vector length
and column names on a skeleton, the fitted expmap reference), :mod:`engine.features.kinds`
(:func:`state_vectors`), :mod:`engine.features.positions` (joint positions relative to the
pelvis), :mod:`engine.features.trajectory` (the pelvis' travel), :mod:`engine.features.keyframes`
(which frames of a dense clip become keyframes). The body they work on (pelvis, heading,
rotations, forward kinematics) is :mod:`engine.body`.
"""

from engine.features.keyframes import select_keyframes, simplify, stride_frames
from engine.features.kinds import state_vectors, unwrap_degrees, with_velocities
from engine.features.spec import reference_rotations, resolve_feature, state_column_names, state_dimension

__all__ = [
    "reference_rotations", "resolve_feature", "select_keyframes", "simplify", "state_column_names", "state_dimension",
    "state_vectors", "stride_frames", "unwrap_degrees", "with_velocities",
]
