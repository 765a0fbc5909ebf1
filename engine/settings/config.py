"""Settings: which back-end, which quantizer, which distance; from TOML, environment and flags.

Precedence is flag > environment > config file > preset > defaults. A config file looks like::

    preset = "mocap"            # paper (the defaults), mocap, capture, mixed-rigs: engine/settings/presets.py
    [index]
    backend = "fastscan"        # fastscan, kdtree, rtree, faiss, ...
    [index.options]             # passed to the back-end's constructor
    probes = 4

    [quantizer]
    method = "enhanced-lbg"     # enhanced-lbg, lbg, lbg-split
    target_distortion = 4.0     # S
    improvement_threshold = 0.2 # T
    insertion = "random"        # random, farthest, split-worst
    distortion = "mean"         # mean, mse
    size = 16                   # for lbg and lbg-split
    seed = 0
    target_unit = "absolute"    # S in the features' units, or "spread": a share of the motion's spread

    [search]
    distance = "hausdorff"      # hausdorff, modified_hausdorff
    k = 10
    radius = 15.0               # or "auto": calibrated to the database
    radius_quantile = 0.05      # "auto" = the distance under which this share of pairs falls

    [features]
    kind = "angles"             # angles, expmap, positions
    [features.params]           # velocity_horizon_s (all kinds), scale (positions), reference (expmap)
    [features.keyframes]        # how dense clips (files) are cut into keyframes
    rule = "fixed"              # fixed, adaptive
    step_s = 0.1667             # seconds between keyframes (fixed; the budget of adaptive)
    max_keyframes = 1000

    [store]
    keep_files = false          # keep each added file's bytes in the database (docs/server-store.md)

    [segments]                  # windows for segment search (docs/segments.md)
    windows = true              # keep windows (default: what the database does; off for a new one)
    window_s = 2.0              # window length, about two gait cycles
    hop_s = 0.5                 # a window start every half second
    per_motion = 1              # hits one motion may give

Environment: ``BIPED_CONFIG`` (a config file path), ``BIPED_PRESET`` and ``BIPED_BACKEND``. Unknown sections,
keys and values are errors that list the valid ones (docs/configuration.md has them all).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping

from engine.errors import ConfigError
from engine.settings.cascade import CASCADE_KEYS, CascadeSpec
from engine.settings.distances import SET_DISTANCES, TRANSPORT_DISTANCES
from engine.settings.feature import FeatureSpec
from engine.settings.keyframes import KeyframeSpec
from engine.settings.presets import PRESETS, layered, preset_document
from engine.settings.query import checked_k, checked_radius
from engine.settings.quantizer import QuantizerParams
from engine.settings.segments import SEGMENT_KEYS, SegmentSettings




# The bounds on every number here (k, radius, max_iterations, nesting depth, ...) and their
# reasons live in engine/limits.py.


@dataclass(frozen=True)
class Settings:
    """Everything a database session needs to know besides its file."""

    backend: str = "fastscan"
    backend_options: dict = field(default_factory=dict)
    quantizer: QuantizerParams = field(default_factory=QuantizerParams)
    distance: str = "hausdorff"
    k: int = 10
    radius: float | str = 15.0
    radius_quantile: float = 0.05
    feature: FeatureSpec = field(default_factory=FeatureSpec)
    keyframes: KeyframeSpec = field(default_factory=KeyframeSpec)
    preset: str = "paper"
    joint_map: str | None = None
    """A TOML file mapping body points to joints, for rigs the names and topology miss (docs/rigs.md)."""
    cascade: CascadeSpec = field(default_factory=CascadeSpec)
    """The re-rank stage of a query (``[cascade]``)."""
    threshold: bool = False
    """A query given neither k nor a radius is a threshold query by ``radius`` (a
    config file's ``search.radius``, or ``with_overrides(radius=...)``), not a top-k one."""
    keep_files: bool = False
    """``[store] keep_files``: keep the bytes of every file added in the database, so
    a server on another machine can hand the file out (:meth:`MotionDatabase.source_file`)."""
    segments: SegmentSettings = field(default_factory=SegmentSettings)
    """Windows for segment search (``[segments]``)."""

    def __post_init__(self) -> None:
        if self.distance not in SET_DISTANCES and self.distance not in TRANSPORT_DISTANCES:
            raise ConfigError(f"unknown distance {self.distance!r}; valid:"
                              f" {', '.join(sorted(SET_DISTANCES) + list(TRANSPORT_DISTANCES))}")
        checked_k(self.k, error=ConfigError)  # a config's defaults obey the rules of a query's options
        checked_radius(self.radius, error=ConfigError)
        quantile = self.radius_quantile
        if isinstance(quantile, bool) or not isinstance(quantile, (int, float)) or not 0 < quantile < 1:
            raise ConfigError(f"radius_quantile must be a number between 0 and 1 (exclusive), got {quantile!r}")
        if not isinstance(self.threshold, bool):
            raise ConfigError(f"setting threshold must be true or false, got {self.threshold!r}")
        if not isinstance(self.keep_files, bool):
            raise ConfigError(f"[store] keep_files must be true or false, got {self.keep_files!r}")
        if self.preset not in PRESETS:
            raise ConfigError(f"unknown preset {self.preset!r}; valid: {', '.join(PRESETS)}")
        if not isinstance(self.backend, str) or not self.backend:
            raise ConfigError(f"backend must be a back-end name, got {self.backend!r}")
        # every part of its own type, so a wrong one is named here and not deep inside a query
        for name, kind in (("feature", FeatureSpec), ("keyframes", KeyframeSpec), ("quantizer", QuantizerParams),
                           ("cascade", CascadeSpec), ("backend_options", dict), ("segments", SegmentSettings)):
            if not isinstance(getattr(self, name), kind):
                raise ConfigError(f"setting {name} must be a {kind.__name__}, got {getattr(self, name)!r}")
        if self.joint_map is not None and not isinstance(self.joint_map, (str, os.PathLike)):
            raise ConfigError(f"setting joint_map must be a file path, got {self.joint_map!r}")

    def with_preset(self) -> Settings:
        """The settings of preset ``self.preset`` alone (no file, no flags)."""
        return settings_from_mapping({"preset": self.preset}, source=f"preset {self.preset}")

    def with_overrides(self, **overrides: Any) -> Settings:
        """A copy with the non-None ``overrides`` applied (quantizer keys go to the quantizer)."""
        quantizer_keys = {f.name for f in fields(QuantizerParams)}
        top = {k: v for k, v in overrides.items() if v is not None and k not in quantizer_keys}
        quantizer = {k: v for k, v in overrides.items() if v is not None and k in quantizer_keys}
        unknown = set(top) - {f.name for f in fields(Settings)}
        if unknown:
            raise ConfigError(f"unknown settings {sorted(unknown)}")
        if "radius" in top and "threshold" not in top:  # a radius asked for is the default query
            top["threshold"] = True
        if isinstance(top.get("feature"), str):  # a kind name is that kind with its default parameters
            top["feature"] = FeatureSpec(top["feature"])
        if isinstance(top.get("keyframes"), Mapping):
            top["keyframes"] = KeyframeSpec.from_mapping(dict(top["keyframes"]))
        for key, value in quantizer.items():
            _check_type("settings", f"quantizer {key}", value, type(getattr(QuantizerParams, key)))
        settings = replace(self, **top)
        if quantizer:
            settings = replace(settings, quantizer=replace(settings.quantizer, **quantizer))
        return settings


_SECTIONS = {
    "index": {"backend", "options"},
    "quantizer": {f.name for f in fields(QuantizerParams)},
    "search": {"distance", "k", "radius", "radius_quantile"},
    "features": {"kind", "params", "keyframes", "joint_map"},
    "cascade": set(CASCADE_KEYS),
    "store": {"keep_files"},
    "segments": set(SEGMENT_KEYS),
}


def settings_from_mapping(data: Mapping[str, Any], source: str = "config") -> Settings:
    """Settings from a parsed TOML document laid over its preset (key ``preset``, default
    ``paper``); unknown sections or keys are errors."""
    preset = data.get("preset", "paper")
    if not isinstance(preset, str) or preset not in PRESETS:
        raise ConfigError(f"{source}: unknown preset {preset!r}; valid: {', '.join(PRESETS)}")
    data = {k: v for k, v in data.items() if k != "preset"}
    unknown = set(data) - set(_SECTIONS)
    if unknown:
        raise ConfigError(f"{source}: unknown section(s) {_listed(unknown)}; valid: {', '.join(sorted(_SECTIONS))}")
    for section, keys in _SECTIONS.items():
        values = data.get(section, {})
        if not isinstance(values, Mapping):
            raise ConfigError(f"{source}: [{section}] must be a table")
        bad = set(values) - keys
        if bad:
            raise ConfigError(f"{source}: unknown key(s) {_listed(bad)} in [{section}]; valid: {', '.join(sorted(keys))}")
    user_search = dict(data.get("search", {}))
    data = layered(preset_document(preset), data)
    index = data.get("index", {})
    search = data.get("search", {})
    features = data.get("features", {})
    options = index.get("options", {})
    if not isinstance(options, Mapping):
        raise ConfigError(f"{source}: [index.options] must be a table")
    for key in ("params", "keyframes"):
        if not isinstance(features.get(key, {}), Mapping):
            raise ConfigError(f"{source}: [features.{key}] must be a table")
    for key, value in data.get("quantizer", {}).items():
        _check_type(source, f"[quantizer] {key}", value, type(getattr(QuantizerParams, key)))
    try:
        return Settings(
            backend=index.get("backend", Settings.backend),
            backend_options=dict(options),
            quantizer=QuantizerParams(**data.get("quantizer", {})),
            distance=search.get("distance", Settings.distance),
            k=search.get("k", Settings.k),
            radius=search.get("radius", Settings.radius),
            radius_quantile=search.get("radius_quantile", Settings.radius_quantile),
            preset=preset,
            feature=FeatureSpec(features.get("kind", "angles"), dict(features.get("params", {}))),
            keyframes=KeyframeSpec.from_mapping(dict(features.get("keyframes", {}))),
            joint_map=_joint_map_path(features.get("joint_map")),
            cascade=CascadeSpec.from_mapping(dict(data.get("cascade", {}))),
            threshold="radius" in user_search,  # the file's radius makes threshold queries
            keep_files=data.get("store", {}).get("keep_files", False),
            segments=SegmentSettings.from_mapping(dict(data.get("segments", {}))),
        )
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    except TypeError as exc:
        raise ConfigError(f"{source}: {exc}") from None


#: Unknown names an error shows, and the characters of each: enough to spot a typo, and a file
#: of thousands of wrong keys still gives one readable line.
_SHOWN_NAMES = 5
_SHOWN_NAME_CHARS = 40


def _listed(names: set[str]) -> str:
    """``['a', 'b']``, or the first few names (each cut short) and how many there are in all."""
    ordered = sorted(names)
    shown = [repr(n) if len(n) <= _SHOWN_NAME_CHARS else repr(n[:_SHOWN_NAME_CHARS]) + "..."
             for n in ordered[:_SHOWN_NAMES]]
    more = f" and {len(ordered) - _SHOWN_NAMES} more ({len(ordered)} in all)" if len(ordered) > _SHOWN_NAMES else ""
    return f"[{', '.join(shown)}]{more}"


def _joint_map_path(value: Any) -> str | None:
    """``[features] joint_map``: the path of a joint map (docs/rigs.md), or None."""
    if value is None or value == "":
        return None
    if not isinstance(value, str):
        raise ConfigError(f"[features] joint_map must be a file path (a string), got {value!r}")
    return value


def _check_type(source: str, what: str, value: Any, expected: type) -> None:
    """A value of the type its default has (an int is a fine float, a bool is no number), so
    that a wrong type is named here instead of failing somewhere inside a constructor."""
    if isinstance(value, bool) and expected is not bool:
        ok = False
    elif expected is float:
        ok = isinstance(value, (int, float))
    else:
        ok = isinstance(value, expected)
    if not ok:
        kind = {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(expected, expected.__name__)
        raise ConfigError(f"{source}: {what} must be {kind}, got {value!r}")
