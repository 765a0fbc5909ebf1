"""The cascade (engine/database/cascade.py): config, the re-rank stage, the fused final distance with
its medians and calibrated radius, and the stage shown by the library and `biped query`."""

import json
from dataclasses import replace

import numpy as np
import pytest

from engine import MotionDatabase, synthetic
from engine.settings import CascadeSpec, load_settings, settings_from_mapping
from engine.cli import main as biped
from engine.errors import ConfigError


def test_the_cascade_section_and_its_errors():
    settings = settings_from_mapping({"preset": "capture", "cascade": {"candidates": 5, "window_s": 0.5}})
    assert settings.cascade.candidates == 5 and settings.cascade.fusion == ("dtw", "mean_pose")
    assert load_settings(env={}).cascade == CascadeSpec()  # the paper preset: no cascade
    for bad in ({"candidates": -1}, {"fusion": ["dtw", "nope"]}, {"alignment": "lcss"}, {"extra": 1}):
        with pytest.raises(ConfigError):
            settings_from_mapping({"cascade": bad})


@pytest.fixture(scope="module")
def database():
    settings = load_settings(env={}, preset="capture")
    db = MotionDatabase.open(":memory:", replace(settings, cascade=replace(settings.cascade, candidates=6)))
    ids = db.add_many(synthetic.generate_many(40, 8, kinds=synthetic.TRAVEL_SET_KINDS))
    yield db, ids
    db.close()


def test_top_k_reranks_the_first_candidates(database):
    db, ids = database
    hits = db.query_id(ids[0], k=10).hits
    assert [h.stage for h in hits] == ["rerank"] * 6 + ["first"] * 4
    reranked = [h.distance for h in hits[:6]]
    assert reranked == sorted(reranked)
    assert ids[0] not in [h.id for h in hits]
    assert db.query(synthetic.generate_many(40, 8, kinds=synthetic.TRAVEL_SET_KINDS)[0], k=3).hits[0].id == ids[0]


def test_the_radius_query_is_exact_for_the_final_distance(database):
    db, ids = database
    radius = db.calibrated_radius()
    medians = db.cascade.medians()
    assert set(medians) == {"dtw", "mean_pose"} and all(v > 0 for v in medians.values())
    state = db.cascade.state()
    for query in ids[::9]:
        codewords = np.array(db.index.codewords(query))
        want = db.cascade.brute_force(state.vectors[query], codewords, state.weights[query], frozenset({query}))
        got = db.query_id(query, radius="auto").hits
        assert [h.id for h in got] == [m.motion_id for m in want if m.distance <= radius]
        assert all(h.stage == "rerank" for h in got)


def test_biped_query_shows_the_stage(tmp_path, capsys):
    path = str(tmp_path / "c.db")
    assert biped(["init", path, "--preset", "capture"]) == 0
    with MotionDatabase.open(path) as db:
        db.add_many(synthetic.generate_many(24, 2, kinds=synthetic.TRAVEL_SET_KINDS))
    capsys.readouterr()
    assert biped(["query", path, "--id", "1", "-k", "3", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert [h["stage"] for h in document["hits"]] == ["rerank"] * 3
    assert biped(["query", path, "--id", "1", "-k", "3"]) == 0
    assert "stage" in capsys.readouterr().out
