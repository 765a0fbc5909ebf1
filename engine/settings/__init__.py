"""Settings: where options become values.

A session's :class:`Settings` come from one function, :func:`load_settings`, which lays the
preset, the config file, the environment, the database's recorded recipe and the flags in
one order (:mod:`engine.settings.sources`). The sections each validate themselves:
``[features]`` (:mod:`.feature`), ``[features.keyframes]`` (:mod:`.keyframes`),
``[quantizer]`` (:mod:`.quantizer`), the distance names (:mod:`.distances`), ``[cascade]``
(:mod:`.cascade`), ``[segments]`` (:mod:`.segments`); the presets are :mod:`.presets`, the
recorded recipe :mod:`.recipe`, and TOML reading :mod:`.toml`.

Everything imports this package and it imports none of them: only :mod:`engine.errors` and
:mod:`engine.limits`. A list of valid names a higher module also keeps (distances, feature
kinds) lives here, and the higher module takes it from here.
"""

from engine.settings.cascade import CascadeSpec
from engine.settings.config import Settings, settings_from_mapping
from engine.settings.query import AUTO
from engine.settings.feature import FeatureSpec
from engine.settings.keyframes import KeyframeSpec
from engine.settings.quantizer import QuantizerParams
from engine.settings.segments import SegmentSettings, WindowSpec
from engine.settings.sources import load_settings

__all__ = ["AUTO", "CascadeSpec", "FeatureSpec", "KeyframeSpec", "QuantizerParams", "SegmentSettings", "Settings",
           "WindowSpec", "load_settings", "settings_from_mapping"]
