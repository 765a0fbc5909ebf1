"""``[cascade]``: the re-rank stage of a query (engine/database/cascade.py runs it)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from engine.errors import ConfigError

COMPONENTS = ("dtw", "mean_pose", "first", "emd")
ALIGNMENTS = ("dtw",)
STAGE_FIRST = "first"
STAGE_RERANK = "rerank"
MAX_CANDIDATES = 100_000
MAX_PAIRS = 1_000_000
CASCADE_KEYS = ("alignment", "candidates", "fusion", "pairs", "seed", "window_s")


@dataclass(frozen=True)
class CascadeSpec:
    """``[cascade]`` of a config: ``candidates`` K (0: off), ``alignment`` (dtw),
    ``window_s`` (DTW window in seconds, 0: none), ``fusion`` (components summed, each over
    its median), ``pairs`` (sample size for the medians and the calibrated radius), ``seed``."""

    candidates: int = 0
    alignment: str = "dtw"
    window_s: float = 0.0
    fusion: tuple[str, ...] = ("dtw", "mean_pose")
    pairs: int = 2000
    seed: int = 0

    def __post_init__(self) -> None:
        for name, high in (("candidates", MAX_CANDIDATES), ("pairs", MAX_PAIRS), ("seed", 2 ** 32)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= high:
                raise ConfigError(f"[cascade] {name} must be an integer between 0 and {high}, got {value!r}")
        if self.pairs < 1:
            raise ConfigError(f"[cascade] pairs must be at least 1, got {self.pairs}")
        if self.alignment not in ALIGNMENTS:
            raise ConfigError(f"[cascade] unknown alignment {self.alignment!r}; valid: {', '.join(ALIGNMENTS)}")
        w = self.window_s
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) or w < 0:
            raise ConfigError(f"[cascade] window_s must be a number >= 0, got {w!r}")
        fusion = tuple(self.fusion) if isinstance(self.fusion, (list, tuple)) else None
        if not fusion or any(c not in COMPONENTS for c in fusion) or len(set(fusion)) != len(fusion):
            raise ConfigError(f"[cascade] fusion must be a list of distinct components of {', '.join(COMPONENTS)},"
                              f" got {self.fusion!r}")
        object.__setattr__(self, "fusion", fusion)
        object.__setattr__(self, "window_s", float(w))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> CascadeSpec:
        unknown = set(data) - set(CASCADE_KEYS)
        if unknown:
            raise ConfigError(f"unknown key(s) {sorted(unknown)} in [cascade]; valid: {', '.join(CASCADE_KEYS)}")
        return cls(**{k: (tuple(v) if k == "fusion" and isinstance(v, list) else v) for k, v in data.items()})

    def to_dict(self) -> dict:
        return {"candidates": self.candidates, "alignment": self.alignment, "window_s": self.window_s,
                "fusion": list(self.fusion), "pairs": self.pairs, "seed": self.seed}
