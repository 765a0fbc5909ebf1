"""Biped motion retrieval: keyframe state vectors, enhanced-LBG codebooks, exact search.

The public API is small::

    from engine import MotionDatabase, Settings, synthetic
    db = MotionDatabase.open("motions.db", create=True)
    db.add_many(synthetic.named_set("30motions"))
    result = db.query(synthetic.generate("walk", seed=7), k=5)

See docs/api.md. The data path runs through the subpackages in order: ``formats`` (files to
clips), ``body`` (skeletons, rotations, kinematics, the rig), ``features`` (keyframes and state
vectors), ``codebook`` (quantizers and set distances), ``store`` (the motion store),
``database`` (the library API over store and index); the codeword search back-ends are the
separate ``indexes`` package, which imports nothing from here.
"""

from __future__ import annotations

from engine import formats, synthetic
from engine.body import Joint, Skeleton, default_biped
from engine.codebook import Codebook, enhanced_lbg, lbg, lbg_split, quantize
from engine.settings import QuantizerParams, Settings, load_settings
from engine.database import Hit, MotionDatabase, QueryResult
from engine.errors import MotionError
from engine.motion import Motion

__all__ = ["Codebook", "Hit", "Joint", "Motion", "MotionDatabase", "MotionError", "QuantizerParams", "QueryResult",
           "Settings", "Skeleton", "default_biped", "enhanced_lbg", "formats", "lbg", "lbg_split", "load_settings",
           "quantize", "synthetic"]
