"""The one path from a session's sources to its settings: preset, config file, environment,
the database's recorded recipe and the flags, laid in one order (:func:`load_settings`)."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping

from engine.errors import ConfigError
from engine.settings.recipe import adopt
from engine.settings.config import Settings, settings_from_mapping
from engine.settings.feature import FeatureSpec
from engine.settings.toml import read_toml_file

_KEYFRAME_FLAGS = {"keyframe_rule": "rule", "keyframe_step_s": "step_s"}


def load_settings(path: str | Path | None = None, *, env: Mapping[str, str] | None = None,
                  settings: Settings | None = None, database_preset: str | None = None,
                  recorded: dict | None = None, **flags: Any) -> Settings:
    """The settings of a session, from its sources laid in this order:

    1. the preset: the ``preset`` flag, else ``$BIPED_PRESET``, else the config file's, else
       ``database_preset`` (the one a database was created with), else ``paper``;
    2. the config file (``path``, else ``$BIPED_CONFIG``), key by key over the preset;
    3. the environment: ``$BIPED_BACKEND``;
    4. the database's recorded recipe ``recorded`` (:mod:`engine.settings.recipe`), for every
       part that 1-3 leave at the values of the database's preset; a part they change stays,
       for :func:`engine.settings.recipe.check` to refuse;
    5. the flags (None: not given), over the recipe, so a flag that asks for another recipe
       is refused like a config key.

    ``settings``: the caller's own settings, in place of 1-3 (``env`` and ``path`` are then
    not read). The flags are any :class:`Settings` field or quantizer key
    (:meth:`Settings.with_overrides`), and ``feature`` (a kind: its default spec, unless the
    settings are of that kind already), ``velocity_horizon_s``, ``expmap_reference`` (for the
    ``expmap`` kind), ``keyframe_rule`` and ``keyframe_step_s``.
    """
    flags = {k: v for k, v in flags.items() if v is not None}
    preset = flags.pop("preset", None)
    if settings is None:
        settings = _from_sources(path, os.environ if env is None else env, preset, database_preset)
    elif preset is not None and preset != settings.preset:
        raise ConfigError(f"a preset ({preset!r}) and settings were both given; the settings hold preset"
                          f" {settings.preset!r}")
    if recorded is not None:
        baseline = Settings(preset=database_preset or "paper").with_preset()
        settings = adopt(settings, recorded, baseline)
    return _with_flags(settings, flags)


def _from_sources(path: str | Path | None, env: Mapping[str, str], preset: str | None,
                  database_preset: str | None) -> Settings:
    """Steps 1-3 of :func:`load_settings`: the preset, the config file, the environment."""
    path = path or env.get("BIPED_CONFIG") or None
    preset = preset or env.get("BIPED_PRESET") or None
    document: dict = {}
    if path:
        document = read_toml_file(Path(path), "config file")
    if preset is not None:
        document["preset"] = preset
    elif database_preset is not None:
        document.setdefault("preset", database_preset)
    settings = settings_from_mapping(document, source=str(path) if path else "settings")
    if env.get("BIPED_BACKEND"):
        settings = settings.with_overrides(backend=env["BIPED_BACKEND"])
    return settings


def _with_flags(settings: Settings, flags: dict[str, Any]) -> Settings:
    """Step 5 of :func:`load_settings`: the flags given (None already dropped)."""
    kind = flags.pop("feature", None)
    if kind is not None and kind != settings.feature.kind:
        settings = replace(settings, feature=FeatureSpec(kind))
    params = {}
    if "velocity_horizon_s" in flags:
        params["velocity_horizon_s"] = flags.pop("velocity_horizon_s")
    reference = flags.pop("expmap_reference", None)
    if reference is not None and settings.feature.kind == "expmap":
        params["reference"] = reference
    if params:
        settings = replace(settings, feature=FeatureSpec(settings.feature.kind, {**settings.feature.params, **params}))
    keyframes = {field: flags.pop(flag) for flag, field in _KEYFRAME_FLAGS.items() if flag in flags}
    if keyframes:
        settings = replace(settings, keyframes=replace(settings.keyframes, **keyframes))
    return settings.with_overrides(**flags)
