"""The library and the command line on a PostgreSQL URL as on a file: add, query, remove, check
and repair, segment search, the same answers as the SQLite store's and as brute
force; a motion's source file handed back on both stores."""

from __future__ import annotations

import hashlib
import json
import os

import numpy as np
import psycopg
import pytest
from support import POSTGRES_PASSWORD

from engine import MotionDatabase, Settings
from engine.cli import main
from engine.database import check_database
from engine.errors import SourceUnavailableError, UnknownMotionError
from engine.formats import Clip, write_bvh
from indexes.search import brute_force


def write_takes(folder, motions) -> list:
    folder.mkdir(exist_ok=True)
    paths = []
    for motion in motions:
        path = folder / f"{motion.name}.bvh"
        write_bvh(Clip(skeleton=motion.skeleton, frame_time_s=1 / 30, rotations_deg=motion.angles_deg), path)
        paths.append(path)
    return paths


@pytest.mark.parametrize("backend", ["fastscan", "kdtree", "faiss"])
def test_queries_on_postgresql_equal_sqlites_and_brute_force(postgres_url, tmp_path, thirty, backend):
    settings = Settings(backend=backend)
    answers = {}
    for name, location in (("sqlite", tmp_path / "motions.db"), ("postgres", postgres_url)):
        with MotionDatabase.open(location, settings, create=True) as db:
            ids = db.add_many(thirty[:20])
            db.remove(ids[4])
            db.add_many(thirty[20:])
            stored = dict(db.store.codebooks())
            found = []
            for motion_id in stored:
                top = db.query_id(motion_id, k=5).hits
                near = db.query_id(motion_id, radius=60.0).hits
                want = brute_force(stored, stored[motion_id], db.distance, frozenset({motion_id}))
                assert [h.id for h in top] == [m.motion_id for m in want[:5]]
                np.testing.assert_allclose([h.distance for h in top], [m.distance for m in want[:5]], rtol=1e-12)
                assert [h.id for h in near] == [m.motion_id for m in want if m.distance <= 60.0]
                found.append([(h.id, h.name, h.label, h.distance) for h in top + near])
            found.append([(h.id, h.distance) for h in db.query(thirty[3], k=8).hits])
            answers[name] = (ids, found, [(r.id, r.name, r.label, r.n_codewords) for r in db.list()])
    assert answers["sqlite"][0] == answers["postgres"][0]
    assert answers["sqlite"][2] == answers["postgres"][2]
    for mine, theirs in zip(answers["sqlite"][1], answers["postgres"][1]):
        assert [row[:-1] for row in mine] == [row[:-1] for row in theirs]
        np.testing.assert_allclose([row[-1] for row in mine], [row[-1] for row in theirs], rtol=1e-12)


def test_every_command_takes_the_url(postgres_url, tmp_path, thirty, capsys):
    takes = write_takes(tmp_path / "takes", thirty[:6])
    assert main(["init", postgres_url, "--quiet"]) == 0
    assert main(["add", postgres_url, str(tmp_path / "takes"), "--label", "take", "--quiet", "--json"]) == 0
    out = capsys.readouterr().out.splitlines()[-1]
    assert json.loads(out)["added"] == 6
    assert main(["add", postgres_url, str(takes[0]), "--quiet"]) == 0  # the same bytes: a duplicate
    assert "skipped 1 duplicates" in capsys.readouterr().out
    assert main(["list", postgres_url, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["file"] for r in rows] == [str(p) for p in takes]
    assert main(["query", postgres_url, str(takes[2]), "-k", "3", "--json"]) == 0
    hits = json.loads(capsys.readouterr().out)["hits"]
    assert hits[0]["id"] == rows[2]["id"] and hits[0]["distance"] == 0.0
    assert main(["query", postgres_url, "--id", "1", "--radius", "auto", "--quiet"]) == 0
    assert "within" in capsys.readouterr().out
    assert main(["info", postgres_url, "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["motions"] == 6 and info["path"].startswith("postgresql://biped@") and POSTGRES_PASSWORD not in info["path"]
    assert main(["remove", postgres_url, "2"]) == 0
    assert main(["check", postgres_url]) == 0
    out = capsys.readouterr().out
    assert "5 motion(s)" in out and "PostgreSQL integrity check ok" in out and POSTGRES_PASSWORD not in out
    pytest.importorskip("matplotlib")
    assert main(["render", postgres_url, "3", "--out", str(tmp_path / "three.png")]) == 0
    assert (tmp_path / "three.png").stat().st_size > 0


def test_check_repairs_a_codebook_damaged_by_outside_sql(postgres_url, thirty):
    with MotionDatabase.open(postgres_url, create=True) as db:
        db.add_many(thirty[:8])
        before = db.query_id(3, k=4).hits
    with psycopg.connect(postgres_url) as raw:
        raw.execute("DELETE FROM representation WHERE number_animation = 3 AND number_representation = 0")
    report = check_database(postgres_url)
    assert not report.healthy and any(f.motion_id == 3 for f in report.problems)
    repaired = check_database(postgres_url, repair=True)
    assert repaired.healthy and any("quantized" in a for a in repaired.actions), repaired.actions
    with MotionDatabase.open(postgres_url) as db:
        assert db.query_id(3, k=4).hits == before  # quantizing is deterministic: the codebook came back


def test_a_source_file_comes_back_from_the_database_or_its_path(location, tmp_path, thirty):
    takes = write_takes(tmp_path / "takes", thirty[:3])
    with MotionDatabase.open(location, create=True) as db:
        db.settings = Settings(keep_files=True)
        kept = db.add_file(takes[0])
        db.settings = Settings()
        by_path = db.add_file(takes[1])
        generated = db.add(thirty[10])
        moved = db.add_file(takes[2])
    os.rename(takes[2], tmp_path / "elsewhere.bvh")
    takes[1].write_bytes(takes[1].read_bytes())  # unchanged bytes: still the file
    original = takes[0].read_bytes()
    takes[0].unlink()  # its bytes were kept: the database hands them out
    with MotionDatabase.open(location) as db:
        first = db.source_file(kept)
        assert (first.data, first.origin, first.name) == (original, "database", takes[0].name)
        second = db.source_file(by_path)
        assert second.origin == "path" and second.data == takes[1].read_bytes()
        with pytest.raises(SourceUnavailableError, match="its bytes were not kept and its recorded path"):
            db.source_file(moved)
        with pytest.raises(SourceUnavailableError, match="has no source file"):
            db.source_file(generated)
        with pytest.raises(UnknownMotionError, match="no motion with id 99"):
            db.source_file(99)
    takes[1].write_text("HIERARCHY\nchanged\n")
    with MotionDatabase.open(location) as db:
        with pytest.raises(SourceUnavailableError, match="holds other bytes than when it was stored"):
            db.source_file(by_path)


def test_keep_files_from_the_config_and_the_flag(location, tmp_path, thirty, capsys):
    takes = write_takes(tmp_path / "takes", thirty[:2])
    config = tmp_path / "biped.toml"
    config.write_text("[store]\nkeep_files = true\n")
    assert main(["init", location, "--quiet"]) == 0
    assert main(["add", location, str(takes[0]), "--config", str(config), "--quiet"]) == 0
    assert main(["add", location, str(takes[1]), "--keep-files", "--quiet"]) == 0
    assert main(["add", location, "--synthetic", "walk", "--keep-files"]) == 2
    assert "--keep-files is for motion files" in capsys.readouterr().err
    config.write_text("[store]\nkeep_files = 1\n")
    assert main(["add", location, str(takes[0]), "--config", str(config)]) == 2
    assert "keep_files must be true or false" in capsys.readouterr().err
    for take in takes:
        expected = take.read_bytes()
        take.unlink()
        with MotionDatabase.open(location) as db:
            found = db.find(content_hash=hashlib.sha256(expected).hexdigest())
            assert db.source_file(found).data == expected


def test_segment_search_on_postgresql_equals_sqlites_and_brute_force(postgres_url, tmp_path, capsys):
    """Issue 16 on both stores: windows cut after the fact (``biped windows URL``) and with each
    later add, then ``biped query URL --segments``: the same windows and hits on both stores,
    and the hits those of a brute force over every stored window codebook."""
    from engine.codebook.quantize import quantize
    from indexes.search import Match
    from oracles import assert_same, ranked, suppressed
    from support import long_take

    takes = [long_take(["walk", "run", "jump", "kick"][i % 4:] + ["walk"], seed=i) for i in range(5)]
    answers = {}
    for name, location in (("sqlite", str(tmp_path / "takes.db")), ("postgres", postgres_url)):
        with MotionDatabase.open(location, create=True) as db:  # no windows yet
            ids = db.add_many(takes[:3])
            db.remove(ids[1])
        assert main(["windows", location, "--window", "1.5", "--hop", "0.5", "--quiet"]) == 0  # cut after the fact
        with MotionDatabase.open(location) as db:  # cut with each add, by the recorded spec
            db.add_many(takes[3:])
        capsys.readouterr()
        with MotionDatabase.open(location) as db:
            books = dict(db.store.window_codebooks())
            rows = {w.id: (w.motion_id, w.start_s, w.end_s) for w in db.store.window_rows()}
            assert db.store.motions_without_windows() == [] and len(books) == db.store.window_count() > 20
            assert check_database(location).healthy
            found = []
            for motion_id in [r.id for r in db.list()]:
                record = db.get(motion_id).record
                part = (record.times_s >= 1.0 - 1e-9) & (record.times_s <= 2.5 + 1e-9)
                query = quantize(record.state_vectors[part], db.settings.quantizer).codewords.astype(np.float32)
                own = {w for w, (m, _, _) in rows.items() if m == motion_id}
                want = suppressed(ranked(books, query, exclude=own), rows, 1)[:4]
                assert main(["query", location, "--id", str(motion_id), "--segments", "--from", "1.0", "--to", "2.5",
                             "-k", "4", "--json"]) == 0
                hits = json.loads(capsys.readouterr().out)["hits"]
                assert_same([Match(h["window_id"], h["distance"]) for h in hits], want)
                assert all((h["id"], h["start_s"], h["end_s"]) == rows[h["window_id"]] for h in hits)
                found.append(hits)
        answers[name] = (sorted(rows.items()), found)
    assert answers["sqlite"][0] == answers["postgres"][0]
    for mine, theirs in zip(answers["sqlite"][1], answers["postgres"][1]):
        assert [{k: v for k, v in h.items() if k != "distance"} for h in mine] == \
            [{k: v for k, v in h.items() if k != "distance"} for h in theirs]
        np.testing.assert_allclose([h["distance"] for h in mine], [h["distance"] for h in theirs], rtol=1e-12)
