"""A database's one codebook recipe: feature, keyframe rule, quantizer and distance.

The recipe is recorded (``meta`` key :data:`RECIPE_KEY`, JSON) when the first motion goes into
an empty database, and holds while the database holds motions. Opening a database adopts it
for every part the settings leave at the database preset's values (:func:`adopt`, through
:func:`engine.settings.load_settings`); a part the settings change to something else is refused, before anything is written or searched, with a
:class:`~engine.errors.ConfigError` that says what the database holds (:func:`check`).
"""

from __future__ import annotations

import json
from dataclasses import replace

from engine.errors import ConfigError
from engine.settings.config import Settings
from engine.settings.feature import FeatureSpec
from engine.settings.keyframes import KeyframeSpec
from engine.settings.quantizer import QuantizerParams

RECIPE_KEY = "recipe"
"""The ``meta`` key of the recorded recipe (a JSON object of :data:`PARTS`)."""
PARTS = ("feature", "keyframes", "quantizer", "distance")


def recipe_of(settings: Settings, feature: FeatureSpec | None = None) -> dict:
    """The recipe ``settings`` make codebooks with (``feature``: the resolved one, if any)."""
    return {"feature": (feature or settings.feature).to_dict(), "keyframes": settings.keyframes.to_dict(),
            "quantizer": settings.quantizer.to_dict(), "distance": settings.distance}


def parse(text: str | None) -> dict | None:
    """A recorded recipe, or None (none recorded, or unreadable: ``biped check`` says so)."""
    if not text:
        return None
    try:
        found = json.loads(text)
    except ValueError:
        return None
    return found if isinstance(found, dict) and all(part in found for part in PARTS) else None


def _part(settings: Settings, part: str):
    return {"feature": settings.feature.to_dict(), "keyframes": settings.keyframes.to_dict(),
            "quantizer": settings.quantizer.to_dict(), "distance": settings.distance}[part]


def _same(part: str, asked, recorded) -> bool:
    if part == "feature":
        return FeatureSpec.from_dict(asked).accepts(recorded)
    if part == "keyframes":
        return KeyframeSpec(**{**KeyframeSpec().to_dict(), **asked}).to_dict() == \
            KeyframeSpec(**{**KeyframeSpec().to_dict(), **recorded}).to_dict()
    if part == "quantizer":
        return QuantizerParams.from_dict(asked).to_dict() == QuantizerParams.from_dict(recorded).to_dict()
    return asked == recorded


def adopt(settings: Settings, recorded: dict | None, baseline: Settings | None) -> Settings:
    """``settings`` with every part of the recipe that they leave at ``baseline``'s value (the
    database preset's settings; None: every part) replaced by the recorded one. ``recorded``
    may hold some parts only (a database without a recipe records its feature in its layout)."""
    if recorded is None:
        return settings
    changes = {}
    for part in PARTS:
        if part not in recorded:
            continue
        if baseline is not None and not _same(part, _part(settings, part), _part(baseline, part)):
            continue  # asked for: check() decides
        value = recorded[part]
        if part == "feature":
            changes["feature"] = FeatureSpec.from_dict(value)
        elif part == "keyframes":
            changes["keyframes"] = KeyframeSpec.from_mapping(dict(value))
        elif part == "quantizer":
            changes["quantizer"] = QuantizerParams.from_dict(dict(value))
        else:
            changes["distance"] = value
    return replace(settings, **changes) if changes else settings


def describe(part: str, value, other=None) -> str:
    if part == "feature":
        params = {k: v for k, v in (value.get("params") or {}).items()
                  if v not in (0, 0.0, [], None) and not isinstance(v, dict)}
        return f"feature {value.get('kind')!r}" + (f" {json.dumps(params, sort_keys=True)}" if params else "")
    if part == "keyframes":
        return f"keyframes {value.get('rule')} every {value.get('step_s'):.4g} s"
    if part == "quantizer":
        keys = [k for k in value if other is None or value.get(k) != other.get(k)]
        shown = {k: value.get(k) for k in (["method"] if "method" not in keys else []) + keys}
        return "quantizer " + ", ".join(f"{k}={v}" for k, v in shown.items())
    return f"distance {value}"


def check(settings: Settings, recorded: dict | None, where: str, *, parts: tuple[str, ...] = PARTS) -> None:
    """Refuse settings whose recipe differs from the recorded one, naming both."""
    if recorded is None:
        return
    differ = [part for part in parts if not _same(part, _part(settings, part), recorded[part])]
    if not differ:
        return
    holds = "; ".join(describe(part, recorded[part], _part(settings, part)) for part in differ)
    asked = "; ".join(describe(part, _part(settings, part), recorded[part]) for part in differ)
    raise ConfigError(f"{where} holds codebooks made with {holds}, but these settings ask for {asked}: a database"
                      f" has one codebook recipe (drop the flag, preset or config key that changes it, or use"
                      f" another database)")
