"""The trajectory block: how the pelvis travels, in its own heading frame, unit-free.

Every feature kind removes the clip's global position and heading from the pose, and with
them the one thing that tells a walk from a walk backwards or sideways, a turn to the left
from one to the right, a jump from a crouch: how the body travels. The trajectory block puts
that back in a form that is still invariant to where the clip happens and which way it faces.
Per keyframe, five numbers:

========  ======================================================================  ==========
column    quantity                                                                 unit-free by
========  ======================================================================  ==========
forward   pelvis velocity along the heading, times the horizon, over body size     size, time
lateral   pelvis velocity to the character's left, times the horizon, over size    size, time
vertical  pelvis vertical velocity, times the horizon, over body size              size, time
turning   heading rate (rad/s) times the horizon (radians turned in that time)     time
height    pelvis height above the clip's lowest foot position, over body size      size
========  ======================================================================  ==========

Constants and their reasons:

* ``trajectory_horizon_s`` (default 1 s): a velocity times a time is a distance, "where the
  pelvis will be". One second is about one human gait cycle (two steps); a prototype measured
  the gain growing with the horizon up to 1.6 s on two data sets, so the choice is the
  physical scale of the motions, not a fitted value.
* **Body size** (:func:`body_size`): the canonical mapping's leg length (hip-knee plus
  knee-ankle, :mod:`engine.body.canonical`); it makes speeds of a child's rig and a giant's
  comparable.
* The block is unit-free; to sit beside the pose block it is multiplied by ``weight`` times
  one *pose unit per body size*: for ``positions``, the body size itself in the file's units
  (times the feature's ``scale``), so a column reads "distance travelled in the horizon"; for
  the angle kinds (degrees), 180/pi degrees: a displacement of one body size is the arc a limb
  of that length sweeps through one radian.
* ``trajectory_turn_weight`` and ``trajectory_height_weight`` (default 1) scale the turning
  and height columns; a zero keeps the column (the dimension stays 5) at zero.

Heading: from the pose when the skeleton's root chain rotates about the vertical axis (as in
BVH files), else from the motion's ``heading_deg`` (the synthetic biped has no yaw DOF), else
constant. Translation: the motion's ``pelvis_positions`` (world pelvis position per keyframe,
filled by the file readers and the synthetic generator); a motion without it is taken as
standing in place (velocity and turning zero, height at rest).
"""

from __future__ import annotations

import math
import numpy as np

from engine.body.canonical import map_rig
from engine.body.rig import body_of, pelvis_heading
from engine.body.rotations import joint_rotations
from engine.errors import SkeletonMismatchError
from engine.features.positions import pelvis_relative_positions

TRAJECTORY_COLUMNS = ("forward", "lateral", "vertical", "turning", "height")


def enabled(params: dict) -> bool:
    return bool(params.get("trajectory_weight", 0.0))


def column_names() -> list[str]:
    return [f"pelvis.{name}" for name in TRAJECTORY_COLUMNS]


# -- skeleton ------------------------------------------------------------------------------------

def body_size(skeleton) -> float:
    """The body size of the canonical mapping (:class:`engine.body.canonical.Rig`: the mean
    over both legs of hip-knee plus knee-ankle in the rest pose), the one body size of the
    project. A skeleton the mapping cannot place (no hip, knee, ankle) keeps the file's units
    (size 1)."""
    try:
        return map_rig(skeleton).body_size
    except SkeletonMismatchError:
        return 1.0


def pelvis_world_positions(clip) -> np.ndarray:
    """World position of the pelvis in every frame of a clip (frames, 3): the root's
    translation (its position channels, else its offset), then down the root chain each joint's
    translation (its position channels, else its offset) turned by the world rotation above it.
    Bandai Namco files keep a static ``joint_Root`` and move ``Hips`` by its position channels;
    this finds the translation wherever the chain carries it."""
    skeleton = clip.skeleton
    body = body_of(skeleton)
    frames = clip.rotations_deg.shape[0]
    starts = np.cumsum([0] + [j.dof for j in skeleton.joints])
    root = skeleton.joints[0]
    translation = clip.root_positions if clip.root_positions is not None else None
    if translation is None or not np.any(translation):
        translation = np.broadcast_to(np.asarray(root.offset, dtype=np.float64), (frames, 3))
    position = np.array(translation, dtype=np.float64)
    world = np.broadcast_to(np.eye(3), (frames, 3, 3))
    for previous, j in zip(body.chain[:-1], body.chain[1:]):
        joint_prev = skeleton.joints[previous]
        world = world @ joint_rotations(joint_prev.axes, clip.rotations_deg[:, starts[previous]:starts[previous + 1]])
        joint = skeleton.joints[j]
        local = clip.positions_channels.get(joint.name) if clip.positions_channels else None
        if local is None:
            local = np.broadcast_to(np.asarray(joint.offset, dtype=np.float64), (frames, 3))
        position = position + np.einsum("fij,fj->fi", world, np.asarray(local, dtype=np.float64))
    return position


def sample_positions(positions: np.ndarray, times_s: np.ndarray, at_s: np.ndarray) -> np.ndarray:
    """Dense positions (frames, 3) at ``times_s`` sampled linearly at ``at_s``."""
    return np.stack([np.interp(at_s, times_s, positions[:, c]) for c in range(3)], axis=1)


# -- the block -------------------------------------------------------------------------------------

def heading_rad(motion) -> np.ndarray:
    """The pelvis heading per keyframe (radians, unwrapped along time): from the pose when the
    root chain has a vertical-axis rotation, else the motion's ``heading_deg``, else zero."""
    if body_of(motion.skeleton).remove_heading:
        return np.unwrap(pelvis_heading(motion.skeleton, motion.angles_deg))
    given = getattr(motion, "heading_deg", None)
    if given is not None:
        return np.unwrap(np.radians(np.asarray(given, dtype=np.float64)))
    # the skeleton's own facing: the pelvis' forward axis turned by the (yaw-free) chain
    return np.zeros(motion.n_keyframes)


def _rates(values: np.ndarray, times: np.ndarray) -> np.ndarray:
    if len(times) < 2:
        return np.zeros_like(values)
    return np.gradient(values, times, axis=0)


def unit_free_block(motion, relative_lowest_y: np.ndarray | None = None, horizon_s: float = 1.0) -> np.ndarray:
    """The five unit-free columns (keyframes, 5) before any weight.

    ``relative_lowest_y``: per keyframe the height of the lowest joint relative to the pelvis
    (from the positions of the pose; computed here when not given)."""
    times = np.asarray(motion.times_s, dtype=np.float64)
    size = body_size(motion.skeleton)
    heading = heading_rad(motion)
    frames = motion.n_keyframes
    pelvis = getattr(motion, "pelvis_positions", None)
    out = np.zeros((frames, 5))
    out[:, 3] = horizon_s * _rates(heading, times)
    if pelvis is None:
        out[:, 4] = 1.0
        return out
    pelvis = np.asarray(pelvis, dtype=np.float64)
    velocity = _rates(pelvis, times)
    sin, cos = np.sin(heading), np.cos(heading)
    out[:, 0] = horizon_s * (sin * velocity[:, 0] + cos * velocity[:, 2]) / size
    out[:, 1] = horizon_s * (cos * velocity[:, 0] - sin * velocity[:, 2]) / size
    out[:, 2] = horizon_s * velocity[:, 1] / size
    if relative_lowest_y is None:
        relative_lowest_y = _lowest_relative_y(motion)
    ground = float(np.min(pelvis[:, 1] + relative_lowest_y))
    out[:, 4] = (pelvis[:, 1] - ground) / size
    return out


def _lowest_relative_y(motion) -> np.ndarray:
    relative = pelvis_relative_positions(motion, 1.0)
    if relative.shape[1] == 0:
        return np.zeros(motion.n_keyframes)
    return relative[:, 1::3].min(axis=1)


def pose_unit(kind: str, skeleton, params: dict) -> float:
    """One body size in the pose block's units (see the module docstring)."""
    if kind == "positions":
        return body_size(skeleton) * float(params.get("scale", 1.0))
    return 180.0 / math.pi


def trajectory_block(motion, kind: str, params: dict) -> np.ndarray:
    """The weighted block (keyframes, 5) appended to the state vectors of feature ``kind``."""
    block = unit_free_block(motion, None, params["trajectory_horizon_s"])
    weights = np.array([1.0, 1.0, 1.0, params["trajectory_turn_weight"], params["trajectory_height_weight"]])
    return block * weights * params["trajectory_weight"] * pose_unit(kind, motion.skeleton, params)
