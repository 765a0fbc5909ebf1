"""``[segments]``: whether a database keeps windows, and how motions are cut into them
(engine/segments/windows.py cuts them)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from engine.errors import ConfigError

DEFAULT_WINDOW_S = 2.0
"""About two gait cycles of walking (one stride: 1.0-1.2 s)."""
DEFAULT_HOP_S = 0.5
"""A window start every half second: the best window is at most 0.25 s from any moment."""
MAX_WINDOW_S = 3600.0
"""One hour: longer than any capture take."""
MIN_HOP_S = 1e-3
"""One millisecond: finer than any capture rate (a hop below it is a mistake, not a choice)."""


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


SEGMENT_KEYS = ("windows", "window_s", "hop_s", "per_motion")
MAX_PER_MOTION = 10_000
"""More hits of one motion than any sheet or table shows."""


@dataclass(frozen=True)
class SegmentSettings:
    """``[segments]`` of a config. ``windows``: true makes the database keep windows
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
