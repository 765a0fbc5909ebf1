"""Presets (paper, mocap), the calibrated radius, and a database that remembers its preset."""

import json
from pathlib import Path

import numpy as np
import pytest

from engine import synthetic
from engine.cli import main as biped
from engine.settings import FeatureSpec, Settings, load_settings, settings_from_mapping
from engine.database import MotionDatabase
from engine.errors import ConfigError, InvalidMotionError
from engine.settings.presets import PRESETS, layered


def test_the_paper_preset_is_the_paper_method_and_the_default():
    paper = settings_from_mapping({"preset": "paper"})
    assert paper == Settings() == load_settings(env={})
    assert paper.feature == FeatureSpec("angles")
    q = paper.quantizer
    assert (q.method, q.target_distortion, q.improvement_threshold, q.target_unit) == ("enhanced-lbg", 4.0, 0.2, "absolute")
    assert (paper.distance, paper.radius) == ("hausdorff", 15.0)


def test_the_mocap_preset_and_keys_that_override_it_one_by_one():
    mocap = load_settings(env={}, preset="mocap")
    assert mocap.preset == "mocap" and mocap.feature == FeatureSpec("positions", {"velocity_horizon_s": 0.5})
    assert (mocap.quantizer.method, mocap.quantizer.size, mocap.distance, mocap.radius) == ("lbg", 16, "modified_hausdorff", "auto")
    assert mocap.keyframes.step_s == pytest.approx(1 / 12) and Settings().keyframes.step_s == pytest.approx(1 / 6, abs=1e-4)
    # a file's key wins over the preset's, and the rest of the preset stays
    mine = settings_from_mapping({"preset": "mocap", "features": {"params": {"velocity_horizon_s": 0.25}},
                                  "search": {"distance": "hausdorff"}})
    assert mine.feature == FeatureSpec("positions", {"velocity_horizon_s": 0.25})
    assert mine.distance == "hausdorff" and mine.quantizer.size == 16
    # a flag wins over the file's preset; the environment's preset over the file's too
    assert load_settings(env={}, preset="paper", distance=None).preset == "paper"
    assert load_settings(env={"BIPED_PRESET": "mocap"}).preset == "mocap"


def test_layering_merges_nested_tables_key_by_key():
    merged = layered({"features": {"kind": "positions", "params": {"a": 1, "b": 2}}},
                     {"features": {"params": {"b": 3}}, "search": {"k": 4}})
    assert merged == {"features": {"kind": "positions", "params": {"a": 1, "b": 3}}, "search": {"k": 4}}


@pytest.mark.parametrize("document, message", [
    ({"preset": "fast"}, "unknown preset 'fast'; valid: paper, mocap, capture, mixed-rigs"),
    ({"preset": 3}, "unknown preset 3"),
    ({"search": {"radius": "sometimes"}}, "radius must be a number >= 0 or \"auto\""),
    ({"search": {"radius_quantile": 1.5}}, "radius_quantile must be a number between 0 and 1"),
    ({"quantizer": {"target_unit": "cm"}}, "unknown target_unit 'cm'"),
    ({"features": {"params": {"velocity_horizon_s": -1}}}, "velocity_horizon_s must be a number >= 0"),
])
def test_bad_preset_values_are_clear_errors(document, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        settings_from_mapping(document)
    assert set(PRESETS) == {"paper", "mocap", "capture", "mixed-rigs"}


def test_the_calibrated_radius_is_the_quantile_of_all_pair_distances():
    motions = synthetic.named_set("30motions")
    with MotionDatabase.open(":memory:", Settings(radius_quantile=0.1)) as db:
        ids = db.add_many(motions)
        pairs = [db.distance(db.index.codewords(a), db.index.codewords(b)) for i, a in enumerate(ids) for b in ids[i + 1:]]
        radius = db.calibrated_radius()
        assert radius == pytest.approx(np.quantile(pairs, 0.1, method="inverted_cdf"), rel=1e-12)
        assert np.mean(np.array(pairs) <= radius) >= 0.1 > np.mean(np.array(pairs) < radius)
        assert db.calibrated_radius(0.5) > radius
        # radius="auto" is that radius, and the result says which
        result = db.query_id(ids[0], radius="auto")
        assert result.radius == radius and all(h.distance <= radius for h in result.hits)
        assert result.to_dict()["radius"] == radius
        # a change of the database recalibrates
        db.remove(ids[-1])
        pairs = [p for (i, a) in enumerate(ids[:-1]) for p in
                 [db.distance(db.index.codewords(a), db.index.codewords(b)) for b in ids[i + 1:-1]]]
        assert db.calibrated_radius() == pytest.approx(np.quantile(pairs, 0.1, method="inverted_cdf"), rel=1e-12)
        with pytest.raises(InvalidMotionError, match="between 0 and 1"):
            db.calibrated_radius(0)
        with pytest.raises(InvalidMotionError, match="radius must be a number"):
            db.query_id(ids[0], radius=-1.0)


def test_a_calibrated_radius_needs_two_motions():
    with MotionDatabase.open(":memory:") as db:
        db.add(synthetic.generate("walk", 1))
        with pytest.raises(InvalidMotionError, match="at least 2 stored motions"):
            db.calibrated_radius()


def test_a_database_remembers_its_preset(tmp_path, capsys):
    path = str(tmp_path / "m.db")
    assert biped(["init", path, "--preset", "mocap"]) == 0
    assert biped(["add", path, "--synthetic", "walk", "--count", "3", "--quiet"]) == 0
    assert biped(["add", path, "--synthetic", "run", "--count", "3", "--quiet"]) == 0
    capsys.readouterr()
    # no flag, no config: the database's preset (positions with velocities, modified Hausdorff)
    assert biped(["info", path, "--json"]) == 0
    layout = json.loads(capsys.readouterr().out)["layout"]
    assert layout["feature"] == {"kind": "positions", "params": {"scale": 1.0, "velocity_horizon_s": 0.5, "column_weights": []}}
    assert biped(["query", path, "--id", "1", "--radius", "auto"]) == 0
    out = capsys.readouterr().out
    assert "(auto: the closest 5% of pairs)" in out and "modified_hausdorff" in out
    # the library opens it the same way when given no settings
    with MotionDatabase.open(path) as db:
        assert db.settings.preset == "mocap" and db.distance.name == "modified_hausdorff"
    # an explicit preset that asks for another codebook recipe is refused (one recipe a database)
    before = Path(path).read_bytes()
    assert biped(["query", path, "--id", "1", "-k", "2", "--preset", "paper"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds codebooks made with" in err and "method=lbg" in err
    assert Path(path).read_bytes() == before


def test_a_bad_radius_on_the_command_line_is_one_line(tmp_path, capsys):
    path = str(tmp_path / "m.db")
    biped(["init", path])
    with pytest.raises(SystemExit) as stop:
        biped(["query", path, "--id", "1", "--radius", "wide"])
    assert stop.value.code == 2
    assert "argument --radius: radius must be a number >= 0 or \"auto\"" in capsys.readouterr().err


@pytest.mark.parametrize("backend", ["fastscan", "kdtree", "rtree", "faiss", "sharded"])
def test_the_mocap_preset_searches_exactly_on_every_exact_backend(backend):
    from dataclasses import replace

    from indexes.search import brute_force

    motions = synthetic.generate_many(40, 77)
    settings = replace(load_settings(env={}, preset="mocap"), backend=backend)
    with MotionDatabase.open(":memory:", settings) as db:
        ids = db.add_many(motions)
        books = dict(db.store.codebooks())
        radius = db.calibrated_radius()
        for query in ids[::7]:
            want = brute_force(books, books[query], db.distance, frozenset({query}))
            got = db.query_id(query, k=len(ids) - 1).hits
            assert [h.id for h in got] == [m.motion_id for m in want]
            assert np.allclose([h.distance for h in got], [m.distance for m in want], rtol=1e-12)
            near = db.query_id(query, radius="auto").hits
            assert [h.id for h in near] == [m.motion_id for m in want if m.distance <= radius]


def test_the_recipe_check_remembers_only_what_it_checked(tmp_path):
    """check_recipe is checked once for the same settings and recorded recipe (a parallel
    ingest asks before every file), never past a recipe that changed meanwhile."""
    from engine.settings import recipe

    with MotionDatabase.open(tmp_path / "m.db", create=True) as db:
        db.add(synthetic.named_set("30motions")[0])
        db.check_recipe()
        db.check_recipe()  # the same settings and text: accepted again
        other = json.loads(db.store.meta(recipe.RECIPE_KEY))
        other["quantizer"]["method"] = "lbg"
        db.store.set_meta(recipe.RECIPE_KEY, json.dumps(other, sort_keys=True))  # as another writer would
        with pytest.raises(ConfigError, match="holds codebooks made with"):
            db.check_recipe()
