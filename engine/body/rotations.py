"""Rotation math, all of it through :mod:`scipy.spatial.transform`.

Conventions (those of the whole engine):

* Matrices act on column vectors; a joint with axes ``"ZXY"`` and angles (a, b, c) has the
  rotation R = Rz(a) @ Rx(b) @ Ry(c): *intrinsic* rotations in channel order, which scipy
  spells with capital letters (``Rotation.from_euler("ZXY", ...)``).
* Angles of joints are in degrees; rotation vectors (axis times angle, the log map) in radians.
* Euler angles read back from matrices (:func:`matrices_to_euler_deg`) have the middle angle in
  [-90, 90] and the others in (-180, 180]; at gimbal lock (middle angle at ±90, within scipy's
  tolerance of 1e-7 radians) the last angle is 0 and the first carries the rest.

Only :func:`continuous_rotation_vectors` is written here by hand: it picks, along time, the
representative of each rotation vector nearest the previous one, which scipy does not do.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from engine.errors import SkeletonError

AXES = "XYZ"


def _check_axes(axes: str) -> None:
    bad = set(axes) - set(AXES)
    if bad:
        raise SkeletonError(f"unknown rotation axis {sorted(bad)[0]!r}; expected X, Y or Z")


def _matrices(rotation: Rotation, shape: tuple[int, ...]) -> np.ndarray:
    return rotation.as_matrix().reshape(shape + (3, 3))


def axis_rotation(axis: str, angles_deg) -> np.ndarray:
    """Rotation matrices about one principal axis (``"X"``, ``"Y"`` or ``"Z"``), shape
    ``angles_deg.shape + (3, 3)``."""
    if axis not in ("X", "Y", "Z"):
        raise SkeletonError(f"unknown rotation axis {axis!r}; expected X, Y or Z")
    return _about_axis(AXES.index(axis), np.radians(np.asarray(angles_deg, dtype=np.float64)))


def _about_axis(axis: int, angles_rad: np.ndarray) -> np.ndarray:
    """Rotations by ``angles_rad`` about principal axis number ``axis``, from scipy's rotation
    vectors: ``Rotation.from_euler`` costs about 4 microseconds a rotation in scipy 1.17,
    ``from_rotvec`` a thirtieth of that, and the product of the axis rotations is one numpy
    matmul."""
    if angles_rad.size == 0:
        return np.zeros(angles_rad.shape + (3, 3))
    vectors = np.zeros((angles_rad.size, 3))
    vectors[:, axis] = angles_rad.ravel()
    return _matrices(Rotation.from_rotvec(vectors), angles_rad.shape)


def joint_rotations(axes: str, angles, *, degrees: bool = True) -> np.ndarray:
    """R = R_axes[0](a0) @ R_axes[1](a1) @ ... (intrinsic, channel order) for angles of shape
    (..., len(axes)); shape (..., 3, 3). No axes give identities."""
    _check_axes(axes)
    angles = np.asarray(angles, dtype=np.float64)
    if angles.shape[-1:] != (len(axes),):
        raise SkeletonError(f"{len(axes)} rotation axes {axes!r} need angles of shape (..., {len(axes)}),"
                            f" got {angles.shape}")
    shape = angles.shape[:-1]
    if not axes or angles.size == 0:
        return np.broadcast_to(np.eye(3), shape + (3, 3)).copy()
    radians = np.radians(angles) if degrees else angles
    rotation = _about_axis(AXES.index(axes[0]), radians[..., 0])
    for position in range(1, len(axes)):  # intrinsic: each later axis turns in the rotated frame
        rotation = rotation @ _about_axis(AXES.index(axes[position]), radians[..., position])
    return rotation


def matrices_to_euler_deg(matrices: np.ndarray, axes: str) -> np.ndarray:
    """Euler angles in degrees, shape (..., 3), of rotation matrices (..., 3, 3), the inverse
    of :func:`joint_rotations`: for ``axes="ZXY"``, R = Rz(a0) @ Rx(a1) @ Ry(a2).

    The middle angle is in [-90, 90], the others in (-180, 180]. At gimbal lock (middle angle
    ±90) the last angle is set to 0.
    """
    if len(axes) != 3 or set(axes) != set(AXES):
        raise SkeletonError(f"Euler axes {axes!r}: expected a permutation of 'XYZ' such as 'ZYX'")
    r = np.asarray(matrices, dtype=np.float64)
    shape = r.shape[:-2]
    if r.size == 0:
        return np.zeros(shape + (3,))
    angles = Rotation.from_matrix(r.reshape(-1, 3, 3)).as_euler(axes, degrees=True, suppress_warnings=True)
    angles = np.where(angles == -180.0, 180.0, angles)  # scipy's range is [-180, 180)
    return angles.reshape(shape + (3,))


def euler_deg(matrices: np.ndarray, axes: str) -> np.ndarray:
    """Euler angles (degrees) of rotation matrices in the order ``axes`` (1 to 3 letters):
    the inverse of :func:`joint_rotations` for rotations that the axes can express. Axes
    missing from a shorter order are appended and their angles dropped."""
    full = axes + "".join(a for a in AXES if a not in axes)
    return matrices_to_euler_deg(matrices, full)[..., :len(axes)]


def rotation_log(matrices: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis times angle in radians, angle in [0, pi]) of rotation matrices
    (..., 3, 3)."""
    r = np.asarray(matrices, dtype=np.float64)
    shape = r.shape[:-2]
    if r.size == 0:
        return np.zeros(shape + (3,))
    return Rotation.from_matrix(r.reshape(-1, 3, 3)).as_rotvec().reshape(shape + (3,))


def rotation_exp(vectors_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices of rotation vectors (..., 3) in radians."""
    v = np.asarray(vectors_rad, dtype=np.float64)
    shape = v.shape[:-1]
    if v.size == 0:
        return np.zeros(shape + (3, 3))
    return _matrices(Rotation.from_rotvec(v.reshape(-1, 3)), shape)


def interpolate_rotations(key_times: np.ndarray, key_rotations: np.ndarray | Rotation,
                          times: np.ndarray) -> np.ndarray:
    """Rotations at ``times`` from keys: spherical linear interpolation (slerp, the shortest
    arc at constant speed) between the two keys around each time; before the first key or
    after the last one that key holds. Key times must not decrease; at a time given twice the
    later key holds (the rotation jumps there). Shape (len(times), 3, 3)."""
    key_times = np.asarray(key_times, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    keys = key_rotations if isinstance(key_rotations, Rotation) else Rotation.from_matrix(key_rotations)
    n = len(key_times)
    if n == 1:
        return np.broadcast_to(keys[0].as_matrix(), (len(times), 3, 3)).copy()
    # which pair of keys and how far between them: a fractional key number for scipy's Slerp
    index = np.clip(np.searchsorted(key_times, times, side="right") - 1, 0, n - 2)
    t0, t1 = key_times[index], key_times[index + 1]
    span = t1 - t0
    u = np.clip(np.where(span > 0, (times - t0) / np.where(span > 0, span, 1.0), 1.0), 0.0, 1.0)
    return Slerp(np.arange(n, dtype=np.float64), keys)(index + u).as_matrix()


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
