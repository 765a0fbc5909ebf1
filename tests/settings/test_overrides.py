"""``Settings.with_overrides``: a feature kind by name, other types refused."""

import pytest

from engine import MotionDatabase, Settings, synthetic
from engine.errors import ConfigError


def test_with_overrides_takes_a_kind_name_and_refuses_other_types(tmp_path):
    settings = Settings().with_overrides(feature="positions")
    assert settings.feature.kind == "positions"
    with MotionDatabase.open(":memory:", settings) as db:
        db.add_many(synthetic.generate_many(2, 0))
        assert db.layout.feature["kind"] == "positions"
    for bad in ({"feature": 3}, {"keyframes": "fixed"}, {"quantizer": "lbg"}, {"target_distortion": "big"}):
        with pytest.raises(ConfigError):
            Settings().with_overrides(**bad)
