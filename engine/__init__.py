"""Biped motion retrieval: keyframe state vectors, enhanced-LBG codebooks, exact search.

The public API is small::

    from engine import MotionDatabase, Settings, synthetic
    db = MotionDatabase.open("motions.db", create=True)
    db.add_many(synthetic.named_set("30motions"))
    result = db.query(synthetic.generate("walk", seed=7), k=5)

See docs/api.md.
"""

from engine.config import Settings, load_settings
from engine.database import Hit, MotionDatabase, QueryResult
from engine.errors import MotionError
from engine.motion import Motion
from engine.quantize import Codebook, QuantizerParams, enhanced_lbg, lbg, lbg_split, quantize
from engine.skeleton import Joint, Skeleton, default_biped

__all__ = ["Codebook", "Hit", "Joint", "Motion", "MotionDatabase", "MotionError", "QuantizerParams",
           "QueryResult", "Settings", "Skeleton", "default_biped", "enhanced_lbg", "lbg", "lbg_split",
           "load_settings", "quantize"]
