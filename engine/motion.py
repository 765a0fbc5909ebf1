"""Motions: a skeleton, keyframe times, and one pose (state vector) per keyframe.

A pose is a row of joint angles in degrees, one per degree of freedom of the skeleton, in the
skeleton's column order. Angles are kept wrapped to [-180, 180) so that a value and the same
value plus 360 compare equal. Construction validates everything once: an empty clip, a wrong
column count, NaN or infinite values, or keyframe times that do not increase raise
:class:`~engine.errors.InvalidMotionError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from engine.errors import InvalidMotionError
from engine.limits import MAX_ABS_VALUE
from engine.body.skeleton import Skeleton


MAX_ABS_ANGLE = MAX_ABS_VALUE
"""Largest angle magnitude a motion accepts, in degrees: the file readers' number limit
(:data:`engine.limits.MAX_ABS_VALUE`)."""


def wrap_degrees(angles_deg: np.ndarray) -> np.ndarray:
    """Map angles to [-180, 180)."""
    return (np.asarray(angles_deg, dtype=np.float64) + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class Motion:
    """One clip. ``angles_deg`` has shape (keyframes, skeleton.dof)."""

    skeleton: Skeleton
    times_s: np.ndarray
    angles_deg: np.ndarray
    name: str = ""
    label: str = ""
    source: str = ""
    meta: dict = field(default_factory=dict, compare=False)
    # -- the pelvis trajectory (engine/features/trajectory.py) ------------------------
    pelvis_positions: np.ndarray | None = field(default=None, compare=False)
    """World position of the pelvis per keyframe (keyframes, 3), in the skeleton's units; None
    when the source gives no translation (the trajectory block then takes it as standing)."""
    heading_deg: np.ndarray | None = field(default=None, compare=False)
    """Heading (yaw about Y, degrees) per keyframe for skeletons whose DOF carry none (the
    synthetic biped); ignored when the root chain rotates about Y (the pose has the heading)."""

    def __post_init__(self) -> None:
        what = f"motion {self.name!r}" if self.name else "motion"
        angles = np.asarray(self.angles_deg, dtype=np.float64)
        times = np.asarray(self.times_s, dtype=np.float64)
        if angles.ndim != 2 or angles.shape[0] == 0:
            raise InvalidMotionError(f"{what} is empty: it needs at least one keyframe (got shape {angles.shape})")
        if angles.shape[1] != self.skeleton.dof:
            raise InvalidMotionError(
                f"{what} has {angles.shape[1]} values per keyframe but skeleton"
                f" {self.skeleton.name!r} has {self.skeleton.dof} DOF")
        bad = ~np.isfinite(angles)
        if bad.any():
            row, col = map(int, np.argwhere(bad)[0])
            raise InvalidMotionError(
                f"{what} has a non-finite value ({angles[row, col]}) at keyframe {row},"
                f" {self.skeleton.dof_names[col]}; {int(bad.sum())} such values in all")
        huge = np.abs(angles) > MAX_ABS_ANGLE
        if huge.any():
            row, col = map(int, np.argwhere(huge)[0])
            raise InvalidMotionError(
                f"{what} has an angle of {angles[row, col]:g} degrees at keyframe {row}, {self.skeleton.dof_names[col]}:"
                f" beyond ±{MAX_ABS_ANGLE:g} no angle means anything (wrapping it would hide a broken file)")
        if times.shape != (angles.shape[0],):
            raise InvalidMotionError(f"{what} has {times.size} keyframe times for {angles.shape[0]} keyframes")
        if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
            raise InvalidMotionError(f"{what}: keyframe times must be finite and strictly increasing")
        wrapped = wrap_degrees(angles)
        wrapped.setflags(write=False)
        times = times.copy()
        times.setflags(write=False)
        object.__setattr__(self, "angles_deg", wrapped)
        object.__setattr__(self, "times_s", times)
        for name, width in (("pelvis_positions", 3), ("heading_deg", None)):  # the trajectory's inputs
            value = getattr(self, name)
            if value is None:
                continue
            array = np.array(value, dtype=np.float64)
            shape = (angles.shape[0], width) if width else (angles.shape[0],)
            if array.shape != shape:
                raise InvalidMotionError(f"{what}: {name} has shape {array.shape}, expected {shape}")
            if not np.all(np.isfinite(array)) or np.any(np.abs(array) > MAX_ABS_VALUE):
                raise InvalidMotionError(f"{what}: {name} holds non-finite or huge values")
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def n_keyframes(self) -> int:
        return int(self.angles_deg.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1] - self.times_s[0])
