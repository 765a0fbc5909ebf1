"""State vectors: the numbers per keyframe that codebooks are made of.

A feature kind turns a motion into one state vector per keyframe. ``angles`` is the paper's:
the joint angles in degrees, one per degree of freedom, wrapped to [-180, 180). The kind and
its parameters are stored with every motion, and only motions of the same kind and skeleton
layout are ever compared.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from engine.errors import ConfigError
from engine.motion import Motion

FEATURE_KINDS = ("angles",)


@dataclass(frozen=True)
class FeatureSpec:
    """A feature kind and its parameters (none yet for ``angles``)."""

    kind: str = "angles"
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in FEATURE_KINDS:
            raise ConfigError(f"unknown feature kind {self.kind!r}; valid: {', '.join(FEATURE_KINDS)}")

    def to_dict(self) -> dict:
        return {"kind": self.kind, "params": dict(self.params)}

    def dimension(self, motion_dof: int) -> int:
        return motion_dof


def state_vectors(motion: Motion, spec: FeatureSpec | None = None) -> np.ndarray:
    """One state vector per keyframe, shape (keyframes, dimension), float64."""
    spec = spec or FeatureSpec()
    return np.array(motion.angles_deg, dtype=np.float64)
