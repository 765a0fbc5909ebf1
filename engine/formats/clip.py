"""The data type every motion-file reader returns: what the file says, before any features.

A :class:`Clip` keeps a file's skeleton (joints in depth-first order, each joint's rotation
axes in the order the file lists its rotation channels), its frame time, one row of rotation
angles per frame in the skeleton's DOF column order, the root's translation, the position
channels of other joints (kept so a writer can reproduce the file; they are not degrees of
freedom), the channel layout of every joint and the End Sites. Nothing is wrapped, resampled
or converted: angles are in degrees exactly as read.

Translations, where a file gives them, are the joint's full translation from its parent (BVH
exporters write position channels that replace the OFFSET), so ``root_positions`` is where the
root is, not a displacement from its offset.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import InitVar, dataclass, field

import numpy as np

from engine.errors import InvalidMotionError
from engine.limits import FRAME_TIME_S, MAX_ABS_VALUE, MAX_JOINTS, bounded  # noqa: F401  (MAX_*: re-exported)
from engine.body.skeleton import Skeleton

#: Channel names in their canonical spelling; readers map any capitalisation onto these.
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
CHANNELS = POSITION_CHANNELS + ROTATION_CHANNELS

# The bounds on what a file holds live in engine/limits.py, with their reasons:
# MAX_ABS_VALUE (any number in a file), MAX_JOINTS (joints or bones), FRAME_TIME_S.


def default_channel_layout(skeleton: Skeleton, with_positions: set[str] | frozenset[str] = frozenset(),
                           root_positions: bool = True) -> tuple[tuple[str, ...], ...]:
    """Channel layout a writer uses when a clip does not carry one: position channels
    (X, Y, Z) for the root and for the joints in ``with_positions``, then each joint's
    rotation channels in its axes order."""
    layout = []
    for position, joint in enumerate(skeleton.joints):
        channels: list[str] = []
        if (position == 0 and root_positions) or (position > 0 and joint.name in with_positions):
            channels += POSITION_CHANNELS
        channels += [f"{axis}rotation" for axis in joint.axes]
        layout.append(tuple(channels))
    return tuple(layout)


def _frozen_array(values, shape: tuple[int, ...], what: str, adopt: bool = False) -> np.ndarray:
    """``values`` as a read-only float64 array of ``shape`` with finite values: a copy, or, with
    ``adopt``, ``values`` itself when it is already such an array that owns its memory."""
    keep = (adopt and isinstance(values, np.ndarray) and values.dtype == np.float64 and values.shape == shape
            and values.flags.owndata and values.flags.c_contiguous)
    array = values if keep else np.array(values, dtype=np.float64, copy=True)
    if array.shape != shape:
        raise InvalidMotionError(f"clip {what} has shape {array.shape}; expected {shape}")
    if not np.all(np.isfinite(array)):
        index = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise InvalidMotionError(f"clip {what} has a non-finite value at index {index}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Clip:
    """One motion file's content: skeleton, frame time, angles and translations per frame.

    Parameters
    ----------
    skeleton
        Joints in depth-first order; each joint's ``axes`` are its rotation channels in file
        order (``"ZXY"`` for ``Zrotation Xrotation Yrotation``); offsets as in the file.
    frame_time_s
        Seconds per frame.
    rotations_deg
        Shape (frames, skeleton.dof), degrees, in the skeleton's DOF column order.
    root_positions
        Shape (frames, 3), the root's X, Y, Z translation (zeros when the file has none).
    positions_channels
        Joint name -> shape (frames, 3) X, Y, Z translation, for non-root joints whose file
        entry has position channels (a component the file does not give is zero).
    channel_layout
        Per joint, the channel names in file order (``"Xposition"``, ..., ``"Zrotation"``).
        Empty means :func:`default_channel_layout`.
    end_sites
        Joint name -> offset of the joint's End Site (BVH leaves without channels).
    name, source
        A display name (the file stem) and the path read.
    adopt_arrays
        True when the caller hands its arrays over (a reader that made them): a float64 array
        of the right shape that owns its memory is made read-only and kept instead of copied,
        so a clip read from a big file is not held twice. Not stored.

    Equality is identity; use :meth:`allclose` to compare contents.
    """

    skeleton: Skeleton
    frame_time_s: float
    rotations_deg: np.ndarray
    root_positions: np.ndarray | None = None
    positions_channels: Mapping[str, np.ndarray] = field(default_factory=dict)
    channel_layout: tuple[tuple[str, ...], ...] = ()
    end_sites: Mapping[str, tuple[float, float, float]] = field(default_factory=dict)
    name: str = ""
    source: str = ""
    adopt_arrays: InitVar[bool] = False

    def __post_init__(self, adopt_arrays: bool = False) -> None:
        skeleton = self.skeleton
        if not isinstance(skeleton, Skeleton):
            raise InvalidMotionError(f"clip skeleton must be an engine.body.Skeleton, not {type(skeleton).__name__}")
        _check_depth_first(skeleton)
        object.__setattr__(self, "frame_time_s", bounded(
            "clip frame time", self.frame_time_s, low=FRAME_TIME_S[0], high=FRAME_TIME_S[1], unit="seconds",
            error=InvalidMotionError))

        rotations = np.asarray(self.rotations_deg, dtype=np.float64)
        if rotations.ndim != 2 or rotations.shape[0] == 0:
            raise InvalidMotionError(f"clip is empty: it needs at least one frame (rotations have shape {rotations.shape})")
        frames = rotations.shape[0]
        adopt = adopt_arrays or rotations is not self.rotations_deg  # handed over, or asarray's own copy
        object.__setattr__(self, "rotations_deg",
                           _frozen_array(rotations, (frames, skeleton.dof), "rotations_deg", adopt))
        root = np.zeros((frames, 3)) if self.root_positions is None else self.root_positions
        object.__setattr__(self, "root_positions",
                           _frozen_array(root, (frames, 3), "root_positions", adopt_arrays or self.root_positions is None))

        names = {j.name for j in skeleton.joints}
        root_name = skeleton.joints[0].name
        positions: dict[str, np.ndarray] = {}
        for joint_name, values in dict(self.positions_channels).items():
            if joint_name not in names:
                raise InvalidMotionError(f"clip positions_channels names joint {joint_name!r}, which is not in the skeleton")
            if joint_name == root_name:
                raise InvalidMotionError(f"clip positions_channels holds the root {joint_name!r}; use root_positions")
            positions[joint_name] = _frozen_array(values, (frames, 3), f"positions_channels[{joint_name!r}]", adopt_arrays)
        object.__setattr__(self, "positions_channels", positions)

        layout = self.channel_layout
        if not layout:
            layout = default_channel_layout(skeleton, frozenset(positions))
        layout = tuple(tuple(str(c) for c in channels) for channels in layout)
        if len(layout) != len(skeleton.joints):
            raise InvalidMotionError(f"clip channel_layout has {len(layout)} entries for {len(skeleton.joints)} joints")
        for position, (joint, channels) in enumerate(zip(skeleton.joints, layout)):
            unknown = [c for c in channels if c not in CHANNELS]
            if unknown:
                raise InvalidMotionError(f"joint {joint.name!r} has unknown channel {unknown[0]!r}; valid: {', '.join(CHANNELS)}")
            if len(set(channels)) != len(channels):
                raise InvalidMotionError(f"joint {joint.name!r} lists a channel twice: {' '.join(channels)}")
            axes = "".join(c[0] for c in channels if c in ROTATION_CHANNELS)
            if axes != joint.axes:
                raise InvalidMotionError(
                    f"joint {joint.name!r}: rotation channels {axes!r} do not match the skeleton's axes {joint.axes!r}")
            has_positions = any(c in POSITION_CHANNELS for c in channels)
            values = self.root_positions if position == 0 else positions.get(joint.name)
            for axis, channel in enumerate(POSITION_CHANNELS):
                if values is not None and channel not in channels and np.any(values[:, axis] != 0):
                    raise InvalidMotionError(
                        f"joint {joint.name!r} has non-zero {channel[0]} translations but its channel layout"
                        f" has no {channel}, so a file could not keep them")
            if position > 0 and has_positions != (joint.name in positions):
                raise InvalidMotionError(
                    f"joint {joint.name!r}: channel_layout {'has' if has_positions else 'has no'} position channels"
                    f" but positions_channels {'lacks' if has_positions else 'has'} it")
        object.__setattr__(self, "channel_layout", layout)

        ends: dict[str, tuple[float, float, float]] = {}
        for joint_name, offset in dict(self.end_sites).items():
            if joint_name not in names:
                raise InvalidMotionError(f"clip end_sites names joint {joint_name!r}, which is not in the skeleton")
            offset = tuple(float(v) for v in offset)
            if len(offset) != 3 or not all(math.isfinite(v) for v in offset):
                raise InvalidMotionError(f"End Site of joint {joint_name!r} needs a finite 3-vector offset")
            ends[joint_name] = offset
        object.__setattr__(self, "end_sites", ends)

    @property
    def n_frames(self) -> int:
        return int(self.rotations_deg.shape[0])

    @property
    def times_s(self) -> np.ndarray:
        """Time of every frame in seconds, the first at 0."""
        return np.arange(self.n_frames) * self.frame_time_s

    @property
    def duration_s(self) -> float:
        return (self.n_frames - 1) * self.frame_time_s

    def allclose(self, other: Clip, *, rtol: float = 1e-9, atol: float = 0.0) -> bool:
        """True when both clips hold the same content: joints (names, parents, axes, offsets
        exactly), channel layout, End Sites, frame time and every value within ``rtol`` and
        ``atol``. ``name``, ``source`` and the skeleton's name are not compared."""
        if (self.skeleton.joints != other.skeleton.joints or self.channel_layout != other.channel_layout
                or self.end_sites != other.end_sites or self.positions_channels.keys() != other.positions_channels.keys()
                or self.n_frames != other.n_frames or not math.isclose(self.frame_time_s, other.frame_time_s, rel_tol=rtol)):
            return False
        pairs = [(self.rotations_deg, other.rotations_deg), (self.root_positions, other.root_positions)]
        pairs += [(values, other.positions_channels[k]) for k, values in self.positions_channels.items()]
        return all(np.allclose(a, b, rtol=rtol, atol=atol) for a, b in pairs)

    def __repr__(self) -> str:
        return (f"Clip(name={self.name!r}, frames={self.n_frames}, frame_time_s={self.frame_time_s!r},"
                f" joints={len(self.skeleton.joints)}, dof={self.skeleton.dof}, source={self.source!r})")


def _check_depth_first(skeleton: Skeleton) -> None:
    """Reject joint orders that a BVH file cannot express (each joint must follow its
    parent's subtree in pre-order)."""
    parents = skeleton.parent_indices
    chain: list[int] = [0]
    for j in range(1, len(parents)):
        parent = int(parents[j])
        while chain and chain[-1] != parent:
            chain.pop()
        if not chain:
            joint = skeleton.joints[j]
            raise InvalidMotionError(
                f"skeleton {skeleton.name!r}: joint {joint.name!r} comes after joints outside its parent"
                f" {joint.parent!r}'s subtree; a clip needs joints in depth-first order"
                " (Skeleton.from_unordered builds one)")
        chain.append(j)


# -- writers' helper ------------------------------------------------------------------------

def format_exact(value: float) -> str:
    """Shortest text that reads back as exactly ``value`` (offsets, frame time)."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text
