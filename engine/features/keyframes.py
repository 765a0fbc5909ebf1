"""Keyframe selection: which frames of a dense clip become the motion's keyframes.

Motion capture is dense (30 to 120 frames a second); the method works on keyframes. Two rules:

``fixed`` (the default)
    One frame every ``step_s`` seconds, starting at the first frame: frame indices
    0, n, 2n, ... with n = round(step_s / frame_time), at least 1. The default step,
    :data:`DEFAULT_STEP_S`, was chosen by measurement (docs/real-files.md).
``adaptive``
    Keep the frames where the pose changes most: the same number of keyframes as the fixed
    rule would give, chosen by curve simplification of the pose trajectory. Start with the
    first and the last frame; repeatedly add the frame that is farthest from the straight
    line (linear interpolation in time) between its two neighbouring keyframes, until the
    budget is used. Fast movements get more keyframes, holds fewer.

Both rules cap the count at ``max_keyframes`` (a longer clip gets a longer step). Sparse
clips, whose file gives keys (Milkshape with keys at some frames only, synthetic motions),
keep their keys: selection is only for dense input.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from engine.errors import ConfigError
from engine.settings.keyframes import KeyframeSpec


def stride_frames(n_frames: int, frame_time_s: float, spec: KeyframeSpec) -> int:
    """Frames between keyframes of the fixed rule (after the ``max_keyframes`` cap). A frame
    time below the readers' bound (:data:`~engine.limits.FRAME_TIME_S`) still gives a finite
    stride: at most ``n_frames``."""
    ratio = spec.step_s / frame_time_s if frame_time_s > 0 else 1.0
    stride = max(1, int(round(min(ratio, float(max(n_frames, 1))))))
    if math.ceil(n_frames / stride) > spec.max_keyframes:
        stride = math.ceil(n_frames / spec.max_keyframes)
    return stride


def select_keyframes(n_frames: int, frame_time_s: float, spec: KeyframeSpec | None = None,
                     poses: np.ndarray | None = None) -> np.ndarray:
    """Indices (increasing) of the frames to keep out of ``n_frames``.

    Parameters
    ----------
    n_frames, frame_time_s
        The dense clip's frame count and frame time.
    spec
        The rule; default :class:`KeyframeSpec` (fixed step).
    poses
        Shape (n_frames, D): the pose of every frame in the space the change is measured in
        (the state vectors of the database's feature kind). Needed by ``adaptive`` only.

    Examples
    --------
    >>> select_keyframes(31, 1 / 30, KeyframeSpec(step_s=0.1)).tolist()
    [0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30]
    """
    spec = spec or KeyframeSpec()
    if n_frames < 1:
        raise ConfigError("a clip needs at least one frame to select keyframes from")
    stride = stride_frames(n_frames, frame_time_s, spec)
    fixed = np.arange(0, n_frames, stride, dtype=np.int64)
    if spec.rule == "fixed" or n_frames <= 2 or len(fixed) >= n_frames:
        return fixed
    if poses is None:
        raise ConfigError("the adaptive keyframe rule needs the pose of every frame")
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape[0] != n_frames:
        raise ConfigError(f"adaptive keyframes: {poses.shape[0]} poses for {n_frames} frames")
    return simplify(poses, max(len(fixed), 2))


def simplify(poses: np.ndarray, count: int) -> np.ndarray:
    """``count`` frame indices, first and last included, chosen greedily: each new one is
    the frame farthest (Euclidean) from the linear interpolation between its neighbours."""
    n = len(poses)
    count = min(count, n)
    if count >= n:
        return np.arange(n, dtype=np.int64)
    if count == 1:
        return np.zeros(1, dtype=np.int64)
    keys = {0, n - 1}
    heap: list[tuple[float, int, int, int]] = []

    def push(start: int, end: int) -> None:
        if end - start < 2:
            return
        inner = np.arange(start + 1, end)
        u = ((inner - start) / (end - start))[:, None]
        line = (1 - u) * poses[start] + u * poses[end]
        error = np.linalg.norm(poses[start + 1:end] - line, axis=1)
        best = int(np.argmax(error))
        # ties: the larger error first, then the earlier frame
        heapq.heappush(heap, (-float(error[best]), int(inner[best]), start, end))

    push(0, n - 1)
    while len(keys) < count and heap:
        _, frame, start, end = heapq.heappop(heap)
        keys.add(frame)
        push(start, frame)
        push(frame, end)
    return np.array(sorted(keys), dtype=np.int64)
