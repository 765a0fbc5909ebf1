"""Feature specs: a feature kind and its parameters, and the fitted expmap reference.

See :mod:`engine.features` for what each kind computes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from engine.body.canonical import FEATURE_POINTS
from engine.body.canonical import column_names as canonical_column_names
from engine.body.rig import body_of, pose_rotations
from engine.body.rotations import rotation_exp, rotation_log
from engine.body.skeleton import Skeleton
from engine.errors import ConfigError
from engine.features import trajectory
from engine.limits import MAX_HORIZON_S, MAX_SCALE, bounded
from engine.motion import Motion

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
        unknown = sorted(set(given) - set(defaults) - set(trajectory.TRAJECTORY_PARAMS))  # issue 13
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
        params = trajectory.complete_params(params)  # issue 13: the trajectory block's keys, only when on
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

    def dimension(self, skeleton: Skeleton | int) -> int:
        """Length of a state vector for ``skeleton`` (an int DOF count is accepted for the
        ``angles`` kind of a skeleton whose root is its pelvis)."""
        if isinstance(skeleton, (int, np.integer)):
            if self.kind != "angles":
                raise ConfigError(f"the dimension of feature kind {self.kind!r} depends on the skeleton, not only its DOF")
            return int(skeleton)
        if self.kind == "canonical":  # rig-free: the same for every skeleton
            pose = 3 * len(FEATURE_POINTS)
        elif self.kind == "angles":
            pose = int(len(body_of(skeleton).angle_columns))
        elif self.kind == "expmap":
            pose = 3 * len(body_of(skeleton).rotating)
        else:
            pose = 3 * len(body_of(skeleton).below)
        pose = 2 * pose if self.params["velocity_horizon_s"] else pose
        return pose + (len(trajectory.TRAJECTORY_COLUMNS) if trajectory.enabled(self.params) else 0)

    def column_names(self, skeleton: Skeleton) -> list[str]:
        """What each state-vector column means, e.g. ``"Hips.Z"``, ``"Hips.rx"``, ``"Head.y"``."""
        body = body_of(skeleton)
        joints = skeleton.joints
        if self.kind == "canonical":
            names = canonical_column_names()
        elif self.kind == "angles":
            names = [skeleton.dof_names[c] for c in body.angle_columns]
        elif self.kind == "expmap":
            names = [f"{joints[j].name}.r{a}" for j in body.rotating for a in "xyz"]
        else:
            names = [f"{joints[j].name}.{a}" for j in body.below for a in "xyz"]
        if self.params["velocity_horizon_s"]:
            names += [f"{name}'" for name in names]
        if trajectory.enabled(self.params):
            names += trajectory.column_names()
        return names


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


def resolve_feature(spec: FeatureSpec, motion: Motion) -> FeatureSpec:
    """A spec whose expmap reference ``"first-motion"`` is replaced by the fitted one: per
    joint, the mean (chordal L2 mean) of ``motion``'s local rotations, as rotation vectors in
    degrees. Other specs come back unchanged.

    Why: a joint whose rotation lives near 180 degrees (Bandai Namco's thighs, about 170)
    sits on the log map's cut, where equal poses can get rotation vectors 360 degrees apart.
    Measured from a typical pose of the same skeleton, rotations stay far from the cut.
    """
    if spec.resolved:
        return spec
    body = body_of(motion.skeleton)
    local = pose_rotations(motion.skeleton, motion.angles_deg)[:, list(body.rotating)]
    u, _, vt = np.linalg.svd(local.mean(axis=0))
    mean = u @ vt
    flip = np.linalg.det(mean) < 0
    if np.any(flip):
        u[flip, :, -1] *= -1
        mean = u @ vt
    vectors = np.degrees(rotation_log(mean))
    names = [motion.skeleton.joints[j].name for j in body.rotating]
    reference = {name: [round(float(v), 9) for v in vector] for name, vector in zip(names, vectors)}
    return FeatureSpec("expmap", {**spec.params, "reference": reference})


def reference_rotations(motion: Motion, reference) -> np.ndarray | None:
    """Transposed reference rotation of every rotating joint (joints, 3, 3), or None."""
    if reference == "identity":
        return None
    if reference == "first-motion":
        raise ConfigError("expmap reference 'first-motion' is fitted when the first motion is stored;"
                          " compute state vectors through the database or resolve_feature() first")
    body = body_of(motion.skeleton)
    vectors = np.zeros((len(body.rotating), 3))
    for k, j in enumerate(body.rotating):
        name = motion.skeleton.joints[j].name
        if name not in reference:
            raise ConfigError(f"the expmap reference has no joint {name!r}; it was fitted on another skeleton")
        vectors[k] = reference[name]
    return np.swapaxes(rotation_exp(np.radians(vectors)), -1, -2)
