"""A database keeps one codebook recipe: the library opens with the recorded one, refuses
another, reads files with it, and ``check`` finds a codebook made by another."""

import json

import pytest

from engine import MotionDatabase, Settings, synthetic
from engine.errors import ConfigError
from support import run_cli as run, write_bvh_files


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
