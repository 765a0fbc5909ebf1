"""``[features]``: a feature kind and its parameters, checked and completed with their defaults.

What each kind computes is :mod:`engine.features`; the trajectory block the parameters
``trajectory_*`` switch on is :mod:`engine.features.trajectory`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from engine.errors import ConfigError
from engine.limits import MAX_HORIZON_S, MAX_SCALE, bounded

FEATURE_KINDS = ("angles", "expmap", "positions", "canonical")  # canonical: rig-free (engine/body/canonical.py)

#: Parameters of each kind with their defaults; a spec always holds all of them.
_COMMON_PARAMS = {"velocity_horizon_s": 0.0, "column_weights": []}
FEATURE_PARAMS: dict[str, dict] = {"angles": dict(_COMMON_PARAMS),
                                   "expmap": {"reference": "identity", **_COMMON_PARAMS},
                                   "positions": {"scale": 1.0, **_COMMON_PARAMS},
                                   "canonical": {"scale": 100.0, **_COMMON_PARAMS}}  # percent of leg length

#: Values of the expmap ``reference`` parameter besides a fitted one (a mapping).
EXPMAP_REFERENCES = ("identity", "first-motion")


@dataclass(frozen=True)
class FeatureSpec:
    """A feature kind and its parameters.

    Parameters are completed with their defaults on construction, so
    ``FeatureSpec("positions")`` and ``FeatureSpec("positions", {"scale": 1.0})`` are equal
    (and are stored alike). Unknown parameters are errors that list the valid ones.

    Examples
    --------
    >>> FeatureSpec("positions").to_dict()
    {'kind': 'positions', 'params': {'scale': 1.0, 'velocity_horizon_s': 0.0, 'column_weights': []}}
    """

    kind: str = "angles"
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in FEATURE_KINDS:
            raise ConfigError(f"unknown feature kind {self.kind!r}; valid: {', '.join(FEATURE_KINDS)}")
        defaults = FEATURE_PARAMS[self.kind]
        given = dict(self.params or {})
        unknown = sorted(set(given) - set(defaults) - set(TRAJECTORY_PARAMS))
        if unknown:
            valid = ", ".join(sorted(defaults)) or "none"
            raise ConfigError(f"unknown parameter(s) {unknown} for feature kind {self.kind!r}; valid: {valid}")
        params = {**defaults, **given}
        if self.kind == "expmap":
            params["reference"] = _check_reference(params["reference"])
        if self.kind in ("positions", "canonical"):
            params["scale"] = bounded("feature parameter scale", params["scale"], low=0, low_open=True,
                                      high=MAX_SCALE)
        params["velocity_horizon_s"] = bounded("feature parameter velocity_horizon_s", params["velocity_horizon_s"],
                                               low=0, high=MAX_HORIZON_S)
        weights = params["column_weights"]
        if not isinstance(weights, (list, tuple)) or not all(
                isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w) and 0 <= w <= MAX_SCALE
                for w in weights):
            raise ConfigError(f"feature parameter column_weights must be a list of numbers >= 0 (at most"
                              f" {MAX_SCALE:g}), got {weights!r}")
        params["column_weights"] = [float(w) for w in weights]
        params = complete_params(params)  # the trajectory block's keys, only when it is on
        object.__setattr__(self, "params", params)

    def to_dict(self) -> dict:
        params = {k: (dict(v) if isinstance(v, dict) else list(v) if isinstance(v, list) else v)
                  for k, v in self.params.items()}
        return {"kind": self.kind, "params": params}

    @property
    def resolved(self) -> bool:
        """False for an ``expmap`` whose reference is still to be fitted (``"first-motion"``)."""
        return not (self.kind == "expmap" and self.params["reference"] == "first-motion")

    def accepts(self, stored: dict) -> bool:
        """Whether motions stored with feature ``stored`` (a :meth:`to_dict`) can be compared
        with this spec: equal, or this spec asks for a reference to be fitted and ``stored``
        has one."""
        try:
            stored = FeatureSpec.from_dict(stored).to_dict()  # completed with today's defaults
        except ConfigError:
            return False
        if stored == self.to_dict():
            return True
        if self.resolved or stored.get("kind") != self.kind:
            return False
        return isinstance((stored.get("params") or {}).get("reference"), dict)

    @classmethod
    def from_dict(cls, data: dict) -> FeatureSpec:
        return cls(str(data.get("kind", "angles")), dict(data.get("params", {})))


def _check_reference(reference):
    if isinstance(reference, str):
        if reference not in EXPMAP_REFERENCES:
            raise ConfigError(f"unknown expmap reference {reference!r}; valid: {', '.join(EXPMAP_REFERENCES)},"
                              " or a table of joint name -> rotation vector (degrees)")
        return reference
    if not isinstance(reference, dict):
        raise ConfigError(f"expmap reference must be a name or a table of joint rotation vectors, got {reference!r}")
    checked = {}
    for joint, vector in reference.items():
        values = list(vector) if isinstance(vector, (list, tuple)) else None
        if values is None or len(values) != 3 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
            raise ConfigError(f"expmap reference of joint {joint!r} must be 3 finite numbers, got {vector!r}")
        checked[str(joint)] = [float(v) for v in values]
    return checked


#: The trajectory parameters of every feature kind, with their defaults (present in a
#: feature spec only when the block is on: ``trajectory_weight`` > 0).
TRAJECTORY_PARAMS = {"trajectory_weight": 0.0, "trajectory_horizon_s": 1.0,
                     "trajectory_turn_weight": 1.0, "trajectory_height_weight": 1.0}
MAX_TRAJECTORY_VALUE = 1e6


def complete_params(params: dict) -> dict:
    """``params`` with the trajectory keys completed when ``trajectory_weight`` > 0, and
    removed (all of them) when it is 0 or absent, so specs without the block stay as they
    were stored before it existed."""
    given = {k: params[k] for k in TRAJECTORY_PARAMS if k in params}
    out = {k: v for k, v in params.items() if k not in TRAJECTORY_PARAMS}
    weight = given.get("trajectory_weight", 0.0)
    for key, value in given.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or not 0 <= value <= MAX_TRAJECTORY_VALUE:
            raise ConfigError(f"feature parameter {key} must be a number >= 0 (at most {MAX_TRAJECTORY_VALUE:g}),"
                              f" got {value!r}")
    if not weight:
        return out
    return {**out, **{k: float(given.get(k, v)) for k, v in TRAJECTORY_PARAMS.items()}}
