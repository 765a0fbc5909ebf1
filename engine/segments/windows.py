"""Windows: overlapping stretches of a motion's keyframes, each with its own codebook.

A motion of keyframe times ``t_0 .. t_n`` is cut into windows ``[t_0 + j * hop_s, t_0 + j *
hop_s + window_s]`` for ``j = 0, 1, ...`` while the window fits inside the motion, plus one
last window that ends at ``t_n`` when the regular ones stop short of it (so the end of a take
is searchable too). A motion no longer than a window is one window, the whole motion. Each
window holds the keyframes whose times fall inside it and gets a codebook built from their
state vectors by the database's own quantizer, so a window is compared exactly as a whole
motion is (the state vectors are those of the whole motion, sliced: features that look at
neighbouring keyframes, such as velocities, see the same context).

Defaults (:class:`WindowSpec`): ``window_s = 2.0`` holds about two gait cycles of walking
(a stride takes 1.0-1.2 s), enough for a codebook to tell a walk from a run, a jump or a kick
while staying short beside a take of minutes; ``hop_s = 0.5`` puts a window start every half
second, so the best window starts at most a quarter second (half a hop) from any moment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from engine.codebook.quantize import QuantizerParams, quantize
from engine.errors import ConfigError, InvalidMotionError

DEFAULT_WINDOW_S = 2.0
"""About two gait cycles of walking (one stride: 1.0-1.2 s)."""
DEFAULT_HOP_S = 0.5
"""A window start every half second: the best window is at most 0.25 s from any moment."""
MAX_WINDOW_S = 3600.0
"""One hour: longer than any capture take."""
MIN_HOP_S = 1e-3
"""One millisecond: finer than any capture rate (a hop below it is a mistake, not a choice)."""
TIME_SLACK_S = 1e-9
"""Rounding allowance when comparing keyframe times with window bounds."""


@dataclass(frozen=True)
class WindowSpec:
    """How motions are cut into windows: ``window_s`` long, one every ``hop_s`` seconds."""

    window_s: float = DEFAULT_WINDOW_S
    hop_s: float = DEFAULT_HOP_S

    def __post_init__(self) -> None:
        for name, low in (("window_s", MIN_HOP_S), ("hop_s", MIN_HOP_S)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or not low <= value <= MAX_WINDOW_S:
                raise ConfigError(f"[segments] {name} must be a number of seconds between {low:g} and"
                                  f" {MAX_WINDOW_S:g}, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.hop_s > self.window_s:
            raise ConfigError(f"[segments] hop_s ({self.hop_s:g} s) must not exceed window_s ({self.window_s:g} s):"
                              " windows would leave gaps no segment search could find")

    def to_dict(self) -> dict:
        return {"window_s": self.window_s, "hop_s": self.hop_s}

    @classmethod
    def from_dict(cls, data: object) -> WindowSpec:
        if not isinstance(data, dict) or set(data) != {"window_s", "hop_s"}:
            raise ConfigError(f"a window spec needs window_s and hop_s, got {data!r}")
        return cls(data["window_s"], data["hop_s"])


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


SEGMENT_KEYS = ("windows", "window_s", "hop_s", "per_motion")
MAX_PER_MOTION = 10_000
"""More hits of one motion than any sheet or table shows."""


@dataclass(frozen=True)
class SegmentSettings:
    """``[segments]`` of a config (issue 16). ``windows``: true makes the database keep windows
    (the motions stored so far are windowed at the next add, or by ``biped windows``); false
    refuses a database that keeps them; None (not given) follows the database. Off unless
    asked for: windows multiply the index by about ``duration / hop_s`` and the ingest time by
    the number of windows, which a database of short clips searched whole does not need.
    ``per_motion``: how many non-overlapping hits one motion may give (1: the best one)."""

    windows: bool | None = None
    window_s: float = DEFAULT_WINDOW_S
    hop_s: float = DEFAULT_HOP_S
    per_motion: int = 1

    def __post_init__(self) -> None:
        if self.windows is not None and not isinstance(self.windows, bool):
            raise ConfigError(f"[segments] windows must be true or false, got {self.windows!r}")
        if isinstance(self.hop_s, (int, float)) and not isinstance(self.hop_s, bool) and self.hop_s == 0:
            raise ConfigError("[segments] hop_s must be more than 0 s: a hop of zero makes no second window")
        WindowSpec(self.window_s, self.hop_s)  # the range checks, with their messages
        object.__setattr__(self, "window_s", float(self.window_s))
        object.__setattr__(self, "hop_s", float(self.hop_s))
        value = self.per_motion
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_PER_MOTION:
            raise ConfigError(f"[segments] per_motion must be an integer between 1 and {MAX_PER_MOTION}, got {value!r}")

    @property
    def spec(self) -> WindowSpec:
        return WindowSpec(self.window_s, self.hop_s)

    @classmethod
    def from_mapping(cls, data) -> SegmentSettings:
        unknown = set(data) - set(SEGMENT_KEYS)
        if unknown:
            raise ConfigError(f"unknown key(s) {sorted(unknown)} in [segments]; valid: {', '.join(SEGMENT_KEYS)}")
        return cls(**dict(data))
