"""Settings: which back-end, which quantizer, which distance; from TOML, environment and flags.

Precedence is flag > environment > config file > preset > defaults. A config file looks like::

    preset = "mocap"            # paper (the defaults) or mocap: engine/presets.py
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

    [segments]                  # issue 16: windows for segment search (docs/segments.md)
    windows = true              # keep windows (default: what the database does; off for a new one)
    window_s = 2.0              # window length, about two gait cycles
    hop_s = 0.5                 # a window start every half second
    per_motion = 1              # hits one motion may give

Environment: ``BIPED_CONFIG`` (a config file path), ``BIPED_PRESET`` and ``BIPED_BACKEND``. Unknown sections,
keys and values are errors that list the valid ones (docs/configuration.md has them all).
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from engine.codebook.distances import DISTANCES
from engine.codebook.transport import TRANSPORT_DISTANCES
from engine.errors import ConfigError
from engine.features import FeatureSpec
from engine.features.keyframes import KeyframeSpec
from engine.limits import MAX_CONFIG_DEPTH, MAX_K, MAX_RADIUS, bounded, nesting_depth
from engine.presets import PRESETS, layered, preset_document
from engine.codebook.quantize import QuantizerParams
from engine.segments.windows import SEGMENT_KEYS, SegmentSettings  # issue 16

# -- issue 13: [cascade], the re-rank stage (engine/database/cascade.py) -------------------------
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


AUTO = "auto"
"""The radius that is calibrated to the database (:meth:`MotionDatabase.calibrated_radius`)."""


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
    cascade: CascadeSpec = field(default_factory=CascadeSpec)  # issue 13: the re-rank stage
    threshold: bool = False
    """Issue 15: a query given neither k nor a radius is a threshold query by ``radius`` (a
    config file's ``search.radius``, or ``with_overrides(radius=...)``), not a top-k one."""
    keep_files: bool = False
    """Issue 17 (``[store] keep_files``): keep the bytes of every file added in the database, so
    a server on another machine can hand the file out (:meth:`MotionDatabase.source_file`)."""
    segments: SegmentSettings = field(default_factory=SegmentSettings)  # issue 16: windows

    def __post_init__(self) -> None:
        if self.distance not in DISTANCES and self.distance not in TRANSPORT_DISTANCES:  # issue 13: emd
            raise ConfigError(f"unknown distance {self.distance!r}; valid:"
                              f" {', '.join(sorted(DISTANCES) + list(TRANSPORT_DISTANCES))}")
        bounded("k", self.k, low=1, high=MAX_K, integer=True)
        if self.radius != AUTO and (not isinstance(self.radius, (int, float)) or isinstance(self.radius, bool)
                                    or not 0 <= self.radius <= MAX_RADIUS):
            raise ConfigError(f"radius must be a number >= 0 or \"auto\" (at most {MAX_RADIUS:g}), got {self.radius!r}")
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
        # issue 15: every part of its own type, so a wrong one is named here and not deep inside a query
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
        if "radius" in top and "threshold" not in top:  # a radius asked for is the default query (issue 15)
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
    "cascade": set(CASCADE_KEYS),  # issue 13
    "store": {"keep_files"},  # issue 17
    "segments": set(SEGMENT_KEYS),  # issue 16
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
        raise ConfigError(f"{source}: unknown section(s) {sorted(unknown)}; valid: {', '.join(sorted(_SECTIONS))}")
    for section, keys in _SECTIONS.items():
        values = data.get(section, {})
        if not isinstance(values, Mapping):
            raise ConfigError(f"{source}: [{section}] must be a table")
        bad = set(values) - keys
        if bad:
            raise ConfigError(f"{source}: unknown key(s) {sorted(bad)} in [{section}]; valid: {', '.join(sorted(keys))}")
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
            cascade=CascadeSpec.from_mapping(dict(data.get("cascade", {}))),  # issue 13
            threshold="radius" in user_search,  # issue 15: the file's radius makes threshold queries
            keep_files=data.get("store", {}).get("keep_files", False),  # issue 17
            segments=SegmentSettings.from_mapping(dict(data.get("segments", {}))),  # issue 16
        )
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    except TypeError as exc:
        raise ConfigError(f"{source}: {exc}") from None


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


def parse_toml(text: str, source: str) -> dict:
    """A TOML document whose arrays and tables nest at most :data:`~engine.limits.MAX_CONFIG_DEPTH`
    deep; ConfigError otherwise. The TOML reader recurses once a level, so a document nested
    thousands deep is refused by its bracket depth before it is parsed (or, should the
    count miss a form, when the reader runs out of stack), never with a RecursionError."""
    too_deep = ConfigError(f"config file {source}: arrays and tables nest too deep; at most {MAX_CONFIG_DEPTH}"
                           f" levels are read")
    if _bracket_depth(text) > 4 * MAX_CONFIG_DEPTH:  # a quick bound: brackets in strings count too
        raise too_deep
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {source} is not valid TOML: {exc}") from None
    except RecursionError:
        raise too_deep from None
    if nesting_depth(document) > MAX_CONFIG_DEPTH:
        raise too_deep
    return document


def _bracket_depth(text: str) -> int:
    """The deepest nesting of ``[`` and ``{`` in ``text``, quotes ignored (an upper bound of the
    document's nesting, up to brackets inside strings), without a Python loop over the text."""
    codes = np.frombuffer(text.encode("utf-8", "replace"), dtype=np.uint8)
    steps = (np.isin(codes, (ord("["), ord("{"))).astype(np.int64)
             - np.isin(codes, (ord("]"), ord("}"))).astype(np.int64))
    return int(np.cumsum(steps).max(initial=0))


def load_settings(path: str | Path | None = None, *, env: Mapping[str, str] | None = None,
                  fallback_preset: str | None = None, **overrides: Any) -> Settings:
    """Defaults, then the preset, then the config file (``path`` or ``$BIPED_CONFIG``), then
    the environment, then ``overrides`` (flags; None means "not given"). The preset is the
    ``preset`` flag, else ``$BIPED_PRESET``, else the file's, else ``fallback_preset`` (the
    one a database was created with), else ``paper``."""
    env = os.environ if env is None else env
    path = path or env.get("BIPED_CONFIG") or None
    preset = overrides.pop("preset", None) or env.get("BIPED_PRESET") or None
    document: dict = {}
    if path:
        file = Path(path)
        try:
            text = file.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ConfigError(f"config file {file} does not exist") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"config file {file} cannot be read: {exc}") from None
        document = parse_toml(text, str(file))
    if preset is not None:
        document["preset"] = preset
    elif fallback_preset is not None:
        document.setdefault("preset", fallback_preset)
    settings = settings_from_mapping(document, source=str(path) if path else "settings")
    if env.get("BIPED_BACKEND"):
        settings = settings.with_overrides(backend=env["BIPED_BACKEND"])
    return settings.with_overrides(**overrides)
