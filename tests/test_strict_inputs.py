"""Issue 15: every setting means what it says (one codebook recipe a database, strict flags,
the library's file API, the stored calibrated radius, ingest notes, batch query and CSV)."""

import csv
import io
import json
from pathlib import Path

import pytest

from engine import MotionDatabase, Settings, synthetic
from engine.errors import ConfigError
from support import run_cli as run


def one_line_error(err: str) -> bool:
    return err.count("\n") == 1 and err.startswith("biped: error: ")


def write_bvh_files(folder: Path, count: int = 3, seed: int = 7) -> list[Path]:
    from bench.accuracy import render_synthetic

    return render_synthetic(folder, count, seed=seed)


@pytest.fixture
def paper_db(tmp_path, capsys):
    path = tmp_path / "p.db"
    assert run(capsys, "init", path)[0] == 0
    assert run(capsys, "add", path, "--synthetic", "walk", "--count", "3", "--quiet")[0] == 0
    assert run(capsys, "add", path, "--synthetic", "run", "--count", "2", "--quiet")[0] == 0
    return path


# -- item 1: one codebook recipe a database ------------------------------------------------------

def test_an_add_with_another_preset_is_refused_and_changes_nothing(paper_db, capsys):
    before = paper_db.read_bytes()
    code, _, err = run(capsys, "add", paper_db, "--synthetic", "kick", "--preset", "mocap", "--quiet")
    assert code == 2 and one_line_error(err)
    assert "holds codebooks made with" in err and "enhanced-lbg" in err and "lbg" in err
    assert paper_db.read_bytes() == before


@pytest.mark.parametrize("flags", [["--keyframes", "adaptive"], ["--step", "0.05"]])
def test_a_file_add_with_another_keyframe_rule_is_refused(paper_db, tmp_path, capsys, flags):
    files = write_bvh_files(tmp_path / "clips", 1)
    code, _, err = run(capsys, "add", paper_db, files[0], *flags, "--quiet")
    assert code == 2 and one_line_error(err) and "keyframes fixed every 0.1667 s" in err


def test_a_config_with_another_quantizer_is_refused(paper_db, tmp_path, capsys):
    config = tmp_path / "q.toml"
    config.write_text("[quantizer]\ntarget_distortion = 2.0\n")
    code, _, err = run(capsys, "add", paper_db, "--synthetic", "kick", "--config", config, "--quiet")
    assert code == 2 and one_line_error(err) and "target_distortion=4.0" in err


def test_the_library_refuses_another_recipe_and_adopts_the_recorded_one(tmp_path):
    path = tmp_path / "lib.db"
    custom = Settings().with_overrides(target_distortion=2.5)
    with MotionDatabase.open(path, custom, create=True) as db:
        db.add_many(synthetic.generate_many(3, 0))
    with MotionDatabase.open(path) as db:  # no settings: the recorded recipe
        assert db.settings.quantizer.target_distortion == 2.5
        db.add(synthetic.generate("run", 1))
    with MotionDatabase.open(path, Settings().with_overrides(target_distortion=3.0)) as db:
        with pytest.raises(ConfigError, match="target_distortion=2.5"):
            db.add(synthetic.generate("run", 2))
        with pytest.raises(ConfigError, match="one codebook recipe"):
            db.query_id(1, k=1)


def test_check_finds_a_codebook_made_by_another_recipe(paper_db, capsys):
    import sqlite3

    from engine.database import check_database

    assert check_database(paper_db).healthy
    con = sqlite3.connect(paper_db)
    [(text,)] = con.execute("SELECT quantizer FROM codebook WHERE number_animation = 2").fetchall()
    params = json.loads(text)
    params["seed"] = 7
    con.execute("UPDATE codebook SET quantizer = ? WHERE number_animation = 2", (json.dumps(params),))
    con.commit()
    con.close()
    report = check_database(paper_db)
    assert not report.healthy
    assert any("recipe" in f.message and f.motion_id == 2 for f in report.problems)
    repaired = check_database(paper_db, repair=True)
    assert repaired.healthy


# -- item 2: --feature must match ------------------------------------------------------------------

def test_query_with_another_feature_is_refused(tmp_path, capsys):
    path = tmp_path / "pos.db"
    assert run(capsys, "add", path, "--synthetic", "walk", "--count", "3", "--feature", "positions")[0] == 2  # no db
    run(capsys, "init", path)
    assert run(capsys, "add", path, "--synthetic", "walk", "--count", "3", "--feature", "positions", "--quiet")[0] == 0
    code, _, err = run(capsys, "query", path, "--id", "1", "--feature", "angles")
    assert code == 2 and one_line_error(err) and "feature 'positions'" in err
    assert run(capsys, "query", path, "--id", "1", "--feature", "positions", "-k", "1")[0] == 0


# -- item 3: -k 0 ------------------------------------------------------------------------------------

@pytest.mark.parametrize("k", ["0", "-1", "two"])
def test_k_below_one_is_an_error(paper_db, capsys, k):
    code, out, err = run(capsys, "query", paper_db, "--id", "1", "-k", k)
    assert code == 2 and out == "" and one_line_error(err) and "-k" in err


def test_the_library_refuses_k_zero(paper_db):
    from engine.errors import MotionError

    with MotionDatabase.open(paper_db) as db:
        with pytest.raises(MotionError, match="k must be"):
            db.query_id(1, k=0)


# -- item 4: search.radius in a config file -----------------------------------------------------

@pytest.mark.parametrize("radius", ["35.0", '"auto"'])
def test_a_config_radius_makes_a_threshold_query(paper_db, tmp_path, capsys, radius):
    config = tmp_path / "r.toml"
    config.write_text(f"[search]\nradius = {radius}\n")
    code, out, _ = run(capsys, "query", paper_db, "--id", "1", "--config", config, "--json")
    assert code == 0 and "radius" in json.loads(out)
    code, out, _ = run(capsys, "query", paper_db, "--id", "1", "--config", config, "-k", "2", "--json")
    result = json.loads(out)
    assert "radius" not in result and len(result["hits"]) == 2


# -- item 5: unknown back-end options ---------------------------------------------------------

def test_an_unknown_backend_option_is_refused_up_front(paper_db, tmp_path, capsys):
    for backend in ("fastscan", "kdtree"):
        config = tmp_path / f"{backend}.toml"
        config.write_text(f'[index]\nbackend = "{backend}"\n[index.options]\nfoo = 1\n')
        code, _, err = run(capsys, "query", paper_db, "--id", "1", "--config", config)
        assert code == 2 and one_line_error(err), err
        assert "foo" in err and "probes" in err and "stale" not in err and "__init__" not in err


# -- item 6: one-line argparse errors -----------------------------------------------------------

@pytest.mark.parametrize("argv", [["query", "X", "--id", "1", "--radius", "-5"],
                                  ["query", "X", "--id", "1", "--radius", "banana"],
                                  ["query", "X", "--bogus"], ["frobnicate"], []])
def test_usage_errors_are_one_line(capsys, argv):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == "" and one_line_error(err), err


def test_bench_usage_errors_are_one_line(capsys):
    from bench.cli import main as bench

    with pytest.raises(SystemExit) as stop:
        bench(["compare", "--bogus"])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and err.startswith("bench: error: ")


# -- item 7: with_overrides types ---------------------------------------------------------------

def test_with_overrides_takes_a_kind_name_and_refuses_other_types(tmp_path):
    settings = Settings().with_overrides(feature="positions")
    assert settings.feature.kind == "positions"
    with MotionDatabase.open(":memory:", settings) as db:
        db.add_many(synthetic.generate_many(2, 0))
        assert db.layout.feature["kind"] == "positions"
    for bad in ({"feature": 3}, {"keyframes": "fixed"}, {"quantizer": "lbg"}, {"target_distortion": "big"}):
        with pytest.raises(ConfigError):
            Settings().with_overrides(**bad)


# -- item 8: the library opens with the recorded recipe, and reads files ------------------------

def test_the_library_opens_a_cli_database_with_its_recipe_and_reads_files(tmp_path, capsys):
    clips = write_bvh_files(tmp_path / "clips", 4)
    path = tmp_path / "m.db"
    run(capsys, "init", path, "--preset", "mocap")
    assert run(capsys, "add", path, clips[0], clips[1], "--feature", "positions", "--quiet")[0] == 0
    with MotionDatabase.open(path) as db:
        assert db.settings.feature.kind == "positions" and db.settings.keyframes.step_s == pytest.approx(1 / 12)
        assert db.distance.name == "modified_hausdorff"
        new = db.add_file(clips[2], label="x")
        assert db.add_file(clips[2]) == new  # the same bytes: the stored id
        report = db.add_files([clips[3]])
        assert len(report.added) == 1
        hits = db.query_file(clips[0], k=2).hits
        assert hits[0].distance == pytest.approx(0.0, abs=1e-9) and hits[0].id == 1
    _, out, _ = run(capsys, "query", path, clips[0], "-k", "2", "--json")
    assert [h["id"] for h in json.loads(out)["hits"]] == [h.id for h in hits]


# -- item 10: the calibrated radius is stored ------------------------------------------------------

def test_the_calibrated_radius_is_stored_until_the_database_changes(paper_db, monkeypatch):
    from engine.database import calibration

    with MotionDatabase.open(paper_db) as db:
        first = db.query_id(1, radius="auto").radius
    calls = []
    real = calibration.pair_distances
    monkeypatch.setattr(calibration, "pair_distances", lambda *a, **k: calls.append(1) or real(*a, **k))
    with MotionDatabase.open(paper_db) as db:
        assert db.query_id(1, radius="auto").radius == first
        assert calls == []  # read from the file, not measured again
        db.add(synthetic.generate("kick", 5))
        db.query_id(1, radius="auto")
        assert calls == [1]  # the database changed: measured again
        db.query_id(1, radius="auto")
        assert calls == [1]


# -- item 12: duplicates named, non-motion files of a folder skipped ----------------------------

def test_duplicates_are_named_and_a_readme_in_a_folder_is_skipped(tmp_path, capsys):
    clips = write_bvh_files(tmp_path / "clips", 2)
    (tmp_path / "clips" / "README.txt").write_text("these are my clips\n")
    path = tmp_path / "d.db"
    run(capsys, "init", path)
    code, out, err = run(capsys, "add", path, tmp_path / "clips", "--json")
    result = json.loads(out)
    assert code == 0 and result["added"] == 2 and result["failed"] == []
    assert result["skipped_not_motion"] == [str(tmp_path / "clips" / "README.txt")]
    assert "skipped 1 file(s) that are not motion files" in err
    code, out, err = run(capsys, "add", path, clips[0])
    assert code == 0 and f"{clips[0]}: same bytes as stored motion " in err
    code, out, _ = run(capsys, "add", path, clips[1], "--json")
    [duplicate] = json.loads(out)["duplicates"]
    assert duplicate["file"] == str(clips[1]) and duplicate["id"] in (1, 2)
    code, _, err = run(capsys, "add", path, tmp_path / "clips" / "README.txt")  # named: it fails
    assert code == 1 and "not a motion file" in err


# -- item 15: --version, list --label, batch query, CSV ---------------------------------------------

def test_version_list_label_batch_query_and_csv(paper_db, tmp_path, capsys):
    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.startswith("biped ")
    code, out, _ = run(capsys, "list", paper_db, "--label", "run", "--json")
    assert [r["label"] for r in json.loads(out)] == ["run", "run"]
    code, out, _ = run(capsys, "list", paper_db, "--label", "walk", "--csv")
    table = list(csv.DictReader(io.StringIO(out)))
    assert code == 0 and len(table) == 3 and table[0]["label"] == "walk" and table[0]["id"] == "1"
    code, out, _ = run(capsys, "query", paper_db, "--id", "1", "-k", "2", "--csv")
    table = list(csv.DictReader(io.StringIO(out)))
    assert [r["rank"] for r in table] == ["1", "2"] and set(table[0]) == {"rank", "id", "name", "label", "distance"}
    queries = write_bvh_files(tmp_path / "queries", 2, seed=3)
    code, out, _ = run(capsys, "query", paper_db, tmp_path / "queries", "-k", "2", "--feature", "angles", "--csv")
    assert code == 2  # a file with another skeleton than the database's: one error
    folder = tmp_path / "db2"
    path = folder / "f.db"
    folder.mkdir()
    run(capsys, "init", path)
    run(capsys, "add", path, *write_bvh_files(tmp_path / "stored", 3), "--quiet")
    code, out, _ = run(capsys, "query", path, tmp_path / "queries", "-k", "2", "--csv")
    table = list(csv.DictReader(io.StringIO(out)))
    assert code == 0 and len(table) == 4 and {r["query"] for r in table} == {str(q) for q in queries}
    code, out, _ = run(capsys, "query", path, str(tmp_path / "queries" / "*.bvh"), "-k", "1")
    assert code == 0 and out.splitlines()[0].split()[:2] == ["query", "rank"] and "2 query file(s)" in out
    code, out, _ = run(capsys, "query", path, *queries, "-k", "1", "--json")
    assert [q["file"] for q in json.loads(out)["queries"]] == [str(q) for q in queries]
