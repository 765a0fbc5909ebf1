"""Settings: which back-end, which quantizer, which distance; from TOML, environment and flags.

Precedence is flag > environment > config file > defaults. A config file looks like::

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

    [search]
    distance = "hausdorff"      # hausdorff, modified_hausdorff
    k = 10
    radius = 15.0

    [features]
    kind = "angles"             # angles, expmap, positions
    [features.params]           # per kind: positions takes scale (default 1.0)
    [features.keyframes]        # how dense clips (files) are cut into keyframes
    rule = "fixed"              # fixed, adaptive
    step_s = 0.1667             # seconds between keyframes (fixed; the budget of adaptive)
    max_keyframes = 1000

Environment: ``BIPED_CONFIG`` (a config file path) and ``BIPED_BACKEND``. Unknown sections,
keys and values are errors that list the valid ones (docs/configuration.md has them all).
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

from engine.distances import DISTANCES
from engine.errors import ConfigError
from engine.features import FeatureSpec
from engine.keyframes import KeyframeSpec
from engine.quantize import QuantizerParams


@dataclass(frozen=True)
class Settings:
    """Everything a database session needs to know besides its file."""

    backend: str = "fastscan"
    backend_options: dict = field(default_factory=dict)
    quantizer: QuantizerParams = field(default_factory=QuantizerParams)
    distance: str = "hausdorff"
    k: int = 10
    radius: float = 15.0
    feature: FeatureSpec = field(default_factory=FeatureSpec)
    keyframes: KeyframeSpec = field(default_factory=KeyframeSpec)

    def __post_init__(self) -> None:
        if self.distance not in DISTANCES:
            raise ConfigError(f"unknown distance {self.distance!r}; valid: {', '.join(sorted(DISTANCES))}")
        if not isinstance(self.k, int) or isinstance(self.k, bool) or self.k < 1:
            raise ConfigError(f"k must be a positive integer, got {self.k!r}")
        if not isinstance(self.radius, (int, float)) or isinstance(self.radius, bool) or not self.radius >= 0:
            raise ConfigError(f"radius must be a number >= 0, got {self.radius!r}")
        if not isinstance(self.backend, str) or not self.backend:
            raise ConfigError(f"backend must be a back-end name, got {self.backend!r}")

    def with_overrides(self, **overrides: Any) -> Settings:
        """A copy with the non-None ``overrides`` applied (quantizer keys go to the quantizer)."""
        quantizer_keys = {f.name for f in fields(QuantizerParams)}
        top = {k: v for k, v in overrides.items() if v is not None and k not in quantizer_keys}
        quantizer = {k: v for k, v in overrides.items() if v is not None and k in quantizer_keys}
        unknown = set(top) - {f.name for f in fields(Settings)}
        if unknown:
            raise ConfigError(f"unknown settings {sorted(unknown)}")
        settings = replace(self, **top)
        if quantizer:
            settings = replace(settings, quantizer=replace(settings.quantizer, **quantizer))
        return settings


_SECTIONS = {
    "index": {"backend", "options"},
    "quantizer": {f.name for f in fields(QuantizerParams)},
    "search": {"distance", "k", "radius"},
    "features": {"kind", "params", "keyframes"},
}


def settings_from_mapping(data: Mapping[str, Any], source: str = "config") -> Settings:
    """Settings from a parsed TOML document; unknown sections or keys are errors."""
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
    index = data.get("index", {})
    search = data.get("search", {})
    features = data.get("features", {})
    options = index.get("options", {})
    if not isinstance(options, Mapping):
        raise ConfigError(f"{source}: [index.options] must be a table")
    for key in ("params", "keyframes"):
        if not isinstance(features.get(key, {}), Mapping):
            raise ConfigError(f"{source}: [features.{key}] must be a table")
    try:
        return Settings(
            backend=index.get("backend", Settings.backend),
            backend_options=dict(options),
            quantizer=QuantizerParams(**data.get("quantizer", {})),
            distance=search.get("distance", Settings.distance),
            k=search.get("k", Settings.k),
            radius=search.get("radius", Settings.radius),
            feature=FeatureSpec(features.get("kind", "angles"), dict(features.get("params", {}))),
            keyframes=KeyframeSpec.from_mapping(dict(features.get("keyframes", {}))),
        )
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    except TypeError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_settings(path: str | Path | None = None, *, env: Mapping[str, str] | None = None,
                  **overrides: Any) -> Settings:
    """Defaults, then the config file (``path`` or ``$BIPED_CONFIG``), then the environment,
    then ``overrides`` (flags; None means "not given")."""
    env = os.environ if env is None else env
    path = path or env.get("BIPED_CONFIG") or None
    settings = Settings()
    if path:
        file = Path(path)
        try:
            text = file.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ConfigError(f"config file {file} does not exist") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"config file {file} cannot be read: {exc}") from None
        try:
            document = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {file} is not valid TOML: {exc}") from None
        settings = settings_from_mapping(document, source=str(file))
    if env.get("BIPED_BACKEND"):
        settings = settings.with_overrides(backend=env["BIPED_BACKEND"])
    return settings.with_overrides(**overrides)
