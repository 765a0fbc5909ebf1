"""Stick-figure poses as JSON, for the web page's canvas playback.

The page draws what ``biped render`` draws (:class:`engine.render.StickMotion`: forward
kinematics of the stored state vectors, side view, on the ground, facing +Z), so here each
keyframe's joint positions go out as numbers: the side view's two coordinates per joint
(forward Z and up Y, in figure heights, so every figure has one scale on the page), with the
bones, each joint's side (left, right, centre) and the head. Joints above the pelvis (a
static root chain) are not part of any pose and are ``null``.
"""

from __future__ import annotations

import numpy as np

#: Decimals of a coordinate in figure heights: 1e-4 of a 1.8 m body is 0.2 mm, far below a pixel.
DECIMALS = 4


def poses_of(stick) -> dict:
    """The JSON document of one :class:`~engine.render.StickMotion`."""
    grounded = stick.grounded()
    height = stick.height
    side_view = np.round(grounded[..., [2, 1]] / height, DECIMALS)
    frames = [[None if np.isnan(z) or np.isnan(y) else [float(z), float(y)] for z, y in pose] for pose in side_view]
    return {"times_s": [float(t) for t in stick.times_s], "bones": [[int(p), int(c)] for p, c in stick.bones],
            "sides": list(stick.sides), "head": list(stick.head) if stick.head else None,
            "height": float(height), "positions": frames}


def stored_poses(stored) -> dict:
    """The poses of a stored motion (:meth:`MotionDatabase.get`)."""
    from engine.render import StickMotion

    return poses_of(StickMotion.from_stored(stored))


def motion_poses(motion, db) -> dict:
    """The poses of a query motion, drawn as its hits are (the canonical body for a rig-free
    database, else its ``angles``), as ``biped query --show`` draws it."""
    from engine.render import StickMotion

    spec = db.feature() if db.feature().kind == "canonical" else None
    return poses_of(StickMotion.from_motion(motion, spec))
