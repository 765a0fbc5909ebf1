"""Biped motion retrieval: keyframe state vectors, enhanced-LBG codebooks, exact search.

The public API is small::

    from engine import MotionDatabase, Settings, synthetic
    db = MotionDatabase.open("motions.db", create=True)
    db.add_many(synthetic.named_set("30motions"))
    result = db.query(synthetic.generate("walk", seed=7), k=5)

See docs/api.md. Names are imported on first use, so ``import engine.errors`` (which the
``indexes`` package does) stays light and free of import cycles.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Settings": "engine.config", "load_settings": "engine.config",
    "Hit": "engine.database", "MotionDatabase": "engine.database", "QueryResult": "engine.database",
    "MotionError": "engine.errors",
    "Motion": "engine.motion",
    "Codebook": "engine.quantize", "QuantizerParams": "engine.quantize", "enhanced_lbg": "engine.quantize",
    "lbg": "engine.quantize", "lbg_split": "engine.quantize", "quantize": "engine.quantize",
    "Joint": "engine.skeleton", "Skeleton": "engine.skeleton", "default_biped": "engine.skeleton",
}
_SUBMODULES = {"synthetic", "formats"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    if name in _SUBMODULES:
        return importlib.import_module(f"engine.{name}")
    raise AttributeError(f"module 'engine' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS) | _SUBMODULES)
