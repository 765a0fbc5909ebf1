"""Windows: overlapping stretches of a motion's keyframes, each with its own codebook.

A motion of keyframe times ``t_0 .. t_n`` is cut into windows ``[t_0 + j * hop_s, t_0 + j *
hop_s + window_s]`` for ``j = 0, 1, ...`` while the window fits inside the motion, plus one
last window that ends at ``t_n`` when the regular ones stop short of it (so the end of a take
is searchable too). A motion no longer than a window is one window, the whole motion. Each
window holds the keyframes whose times fall inside it and gets a codebook built from their
state vectors by the database's own quantizer, so a window is compared exactly as a whole
motion is (the state vectors are those of the whole motion, sliced: features that look at
neighbouring keyframes, such as velocities, see the same context).

Defaults (:class:`~engine.settings.segments.WindowSpec`): ``window_s = 2.0`` holds about two gait cycles of walking
(a stride takes 1.0-1.2 s), enough for a codebook to tell a walk from a run, a jump or a kick
while staying short beside a take of minutes; ``hop_s = 0.5`` puts a window start every half
second, so the best window starts at most a quarter second (half a hop) from any moment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from engine.codebook.quantize import quantize
from engine.errors import InvalidMotionError
from engine.settings.quantizer import QuantizerParams
from engine.settings.segments import WindowSpec

TIME_SLACK_S = 1e-9
"""Rounding allowance when comparing keyframe times with window bounds."""


@dataclass(frozen=True)
class Window:
    """One window of a motion: its time range and the keyframes ``first .. first + count - 1``."""

    start_s: float
    end_s: float
    first: int
    count: int


@dataclass(frozen=True)
class WindowRecord:
    """A window with its codebook (what the store keeps per window)."""

    start_s: float
    end_s: float
    first: int
    count: int
    codewords: np.ndarray


def spans(times_s: np.ndarray, spec: WindowSpec) -> list[Window]:
    """The windows of a motion with keyframe times ``times_s`` (see the module docstring)."""
    times = np.asarray(times_s, dtype=np.float64)
    if times.ndim != 1 or len(times) == 0:
        raise InvalidMotionError("a motion needs at least one keyframe to be cut into windows")
    first, last = float(times[0]), float(times[-1])
    if last - first <= spec.window_s + TIME_SLACK_S:
        return [Window(first, last, 0, len(times))]
    count = int(math.floor((last - first - spec.window_s) / spec.hop_s + TIME_SLACK_S)) + 1
    starts = first + spec.hop_s * np.arange(count)
    bounds = [(float(s), float(s) + spec.window_s) for s in starts]
    if bounds[-1][1] < last - TIME_SLACK_S:
        bounds.append((last - spec.window_s, last))
    found = []
    for start, end in bounds:
        low = int(np.searchsorted(times, start - TIME_SLACK_S, side="left"))
        high = int(np.searchsorted(times, end + TIME_SLACK_S, side="right"))
        if high > low:  # sparse keyframes may leave a window empty: it has nothing to compare
            found.append(Window(start, end, low, high - low))
    return found


def window_records(times_s: np.ndarray, vectors: np.ndarray, spec: WindowSpec,
                   quantizer: QuantizerParams) -> list[WindowRecord]:
    """Every window of one motion with its codebook, from the motion's state vectors."""
    records = []
    for window in spans(times_s, spec):
        book = quantize(vectors[window.first: window.first + window.count], quantizer)
        records.append(WindowRecord(window.start_s, window.end_s, window.first, window.count,
                                    np.asarray(book.codewords, dtype=np.float32)))
    return records


def keyframe_range(times_s: np.ndarray, start_s: float | None, end_s: float | None, what: str) -> slice:
    """The keyframes of ``times_s`` inside ``[start_s, end_s]`` (None: the motion's own end),
    or InvalidMotionError for a range that is reversed, outside the motion or holds none."""
    times = np.asarray(times_s, dtype=np.float64)
    first, last = float(times[0]), float(times[-1])
    for name, value in (("--from", start_s), ("--to", end_s)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float, np.floating))
                                  or not math.isfinite(value)):
            raise InvalidMotionError(f"{name} must be a number of seconds, got {value!r}")
    low = first if start_s is None else float(start_s)
    high = last if end_s is None else float(end_s)
    if low >= high and not (start_s is None and end_s is None):
        raise InvalidMotionError(f"{what}: --from {low:g} s must come before --to {high:g} s")
    if low < first - TIME_SLACK_S or high > last + TIME_SLACK_S:
        raise InvalidMotionError(f"{what}: the range {low:g}..{high:g} s lies outside the motion, whose keyframes"
                                 f" span {first:g}..{last:g} s")
    a = int(np.searchsorted(times, low - TIME_SLACK_S, side="left"))
    b = int(np.searchsorted(times, high + TIME_SLACK_S, side="right"))
    if b <= a:
        raise InvalidMotionError(f"{what}: the range {low:g}..{high:g} s holds no keyframe")
    return slice(a, b)
