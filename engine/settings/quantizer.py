"""``[quantizer]``: the parameters that determine a codebook (engine/codebook/quantize.py uses them)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

from engine.errors import ConfigError
from engine.limits import MAX_CODEBOOK_SIZE, MAX_DISTORTION, MAX_ITERATIONS, bounded

Insertion = Literal["random", "farthest", "split-worst"]
Distortion = Literal["mean", "mse"]

METHODS = ("enhanced-lbg", "lbg", "lbg-split")
INSERTIONS = ("random", "farthest", "split-worst")
DISTORTIONS = ("mean", "mse")
TARGET_UNITS = ("absolute", "spread")


@dataclass(frozen=True)
class QuantizerParams:
    """Everything that determines a codebook, besides the input vectors.

    ``target_distortion`` (S) and ``improvement_threshold`` (T) are the paper's; ``size`` is
    used by the fixed-size methods; ``max_iterations`` caps one LBG run (the relative
    improvement rule ends it long before on real data). ``target_unit`` says what S is
    measured in: ``"absolute"`` (the paper's: the state vectors' own units, e.g. degrees) or
    ``"spread"`` (a fraction of the motion's own spread, the distortion of the one-codeword
    codebook at the mean of its vectors), which means the same on any feature and skeleton.
    """

    method: str = "enhanced-lbg"
    target_distortion: float = 4.0
    improvement_threshold: float = 0.2
    insertion: str = "random"
    distortion: str = "mean"
    size: int = 16
    max_iterations: int = 100
    seed: int = 0
    target_unit: str = "absolute"

    def __post_init__(self) -> None:
        _choice("method", self.method, METHODS)
        _choice("target_unit", self.target_unit, TARGET_UNITS)
        _choice("insertion", self.insertion, INSERTIONS)
        _choice("distortion", self.distortion, DISTORTIONS)
        # every number checked before any work (engine/limits.py has each bound's reason)
        bounded("target_distortion", self.target_distortion, low=0, high=MAX_DISTORTION)
        bounded("improvement_threshold", self.improvement_threshold, low=0, high=MAX_DISTORTION)
        bounded("size", self.size, low=1, high=MAX_CODEBOOK_SIZE, integer=True)
        bounded("max_iterations", self.max_iterations, low=1, high=MAX_ITERATIONS, integer=True)
        bounded("seed", self.seed, low=0, integer=True)  # numpy takes any integer >= 0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> QuantizerParams:
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"unknown quantizer keys {sorted(unknown)}; valid: {sorted(cls.__dataclass_fields__)}")
        return cls(**data)


def _choice(name: str, value: str, valid: tuple[str, ...]) -> None:
    if value not in valid:
        raise ConfigError(f"unknown {name} {value!r}; valid: {', '.join(valid)}")
