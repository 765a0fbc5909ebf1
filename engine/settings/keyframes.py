"""``[features.keyframes]``: how dense clips are cut into keyframes (the rules are
engine/features/keyframes.py's)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from engine.errors import ConfigError
from engine.limits import KEYFRAME_STEP_S, MAX_KEYFRAMES, bounded

KEYFRAME_RULES = ("fixed", "adaptive")

#: Default spacing of keyframes, seconds (every 5th frame at 30 fps); see docs/real-files.md.
DEFAULT_STEP_S = 1.0 / 6.0


@dataclass(frozen=True)
class KeyframeSpec:
    """How keyframes are picked from a dense clip (:func:`engine.features.keyframes.select_keyframes`)."""

    rule: str = "fixed"
    step_s: float = DEFAULT_STEP_S
    max_keyframes: int = 1000

    def __post_init__(self) -> None:
        if self.rule not in KEYFRAME_RULES:
            raise ConfigError(f"unknown keyframe rule {self.rule!r}; valid: {', '.join(KEYFRAME_RULES)}")
        object.__setattr__(self, "step_s", bounded("keyframe step_s", self.step_s, low=KEYFRAME_STEP_S[0],
                                                   high=KEYFRAME_STEP_S[1], unit="seconds"))
        object.__setattr__(self, "max_keyframes", bounded("max_keyframes", self.max_keyframes, low=1,
                                                          high=MAX_KEYFRAMES, integer=True))

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_mapping(cls, data: dict) -> KeyframeSpec:
        """From a ``[features.keyframes]`` table; unknown keys are errors."""
        valid = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - valid)
        if unknown:
            raise ConfigError(f"unknown key(s) {unknown} in [features.keyframes]; valid: {', '.join(sorted(valid))}")
        return cls(**data)
