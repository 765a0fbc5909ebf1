"""Windows in the store (SQLite schema 3): the migration of an older file, windows removed with their
motion, the window index file's lifecycle, and biped check's view of them."""

import logging
import sqlite3
from contextlib import closing

import pytest

from engine import MotionDatabase
from engine.settings import SegmentSettings, Settings
from engine.database import check_database
from engine.errors import ConfigError
from engine.synthetic import generate
from support import long_take, older_schema_file, snapshot

WINDOWS = Settings(segments=SegmentSettings(windows=True, window_s=1.5, hop_s=0.5))


@pytest.fixture
def windowed(tmp_path):
    path = tmp_path / "takes.db"
    with MotionDatabase.open(path, WINDOWS, create=True) as db:
        ids = db.add_many([long_take(["walk", "run", "jump"], seed=i) for i in range(4)])
    return path, ids


def _sql(path, statement, *params):
    with closing(sqlite3.connect(path)) as db:
        return db.execute(statement, params).fetchall()


def test_a_schema_2_database_is_upgraded_once_and_answers_as_before(tmp_path):
    motions = [generate("walk", s) for s in range(3)] + [generate("run", 0)]
    with MotionDatabase.open(tmp_path / "today.db", create=True) as db:  # the same motions, stored today
        before = db.query_id(db.add_many(motions)[0], k=3).hits
    path = tmp_path / "old.db"
    ids = older_schema_file(path, 2, motions)
    old = snapshot(path)
    with MotionDatabase.open(path) as db:
        assert db.query_id(ids[0], k=3).hits == before
        with pytest.raises(ConfigError, match="keeps no windows"):
            db.query_segments_id(ids[0], k=2)
    upgraded = snapshot(path)
    assert _sql(path, "PRAGMA user_version") == [(4,)]  # 3: windows; 4: kept files
    added = [line for line in upgraded if line not in old]
    assert added and all(any(part in line for part in ("motion_window", "window_digest", "source", "animation_by_hash"))
                         for line in added), added
    # nothing of the old state changed (but the content-hash index, unique since schema 4)
    assert all(line in upgraded for line in old if "animation_by_hash" not in line)
    with MotionDatabase.open(path):
        pass
    assert _sql(path, "PRAGMA user_version") == [(4,)]
    with MotionDatabase.open(path, WINDOWS) as db:  # turning windows on cuts the old motions' windows
        assert db.make_windows() == db.store.window_count() > 0
        assert db.query_segments_id(ids[0], k=2).hits


def test_removing_a_motion_removes_its_windows_in_the_same_transaction(windowed):
    path, ids = windowed
    with MotionDatabase.open(path) as db:
        before = db.store.window_count()
        mine = [w for w in db.store.window_rows() if w.motion_id == ids[1]]
        db.query_segments_id(ids[0], k=3)  # the window index is loaded
        db.remove(ids[1])
        assert db.store.window_count() == before - len(mine)
        assert all(w.id not in db.segments.cache.index for w in mine)
        assert all(h.id != ids[1] for h in db.query_segments_id(ids[0], k=5, per_motion=3).hits)
    with MotionDatabase.open(path) as db:  # the running window digest followed: the saved index is current
        db.query_segments_id(ids[0], k=1)
        assert db.segments.cache.status == "loaded"
    _sql(path, "PRAGMA foreign_keys = ON")
    with closing(sqlite3.connect(path)) as connection:  # SQL that deletes a motion takes its windows too
        connection.execute("PRAGMA foreign_keys = ON")
        connection.execute("DELETE FROM animation WHERE number_animation = ?", (ids[2],))
        connection.commit()
    assert _sql(path, "SELECT count(*) FROM motion_window WHERE number_animation = ?", ids[2]) == [(0,)]


def test_the_window_index_is_saved_loaded_and_rebuilt_when_damaged(windowed, caplog):
    path, ids = windowed
    file = path.parent / f"{path.name}.fastscan.window-index"
    assert file.exists()
    with MotionDatabase.open(path) as db:
        first = db.query_segments_id(ids[0], k=3).hits
        assert db.segments.cache.status == "loaded"
    file.write_bytes(file.read_bytes()[:-40] + bytes(40))
    with caplog.at_level(logging.WARNING), MotionDatabase.open(path) as db:
        assert db.query_segments_id(ids[0], k=3).hits == first
        assert db.segments.cache.status == "rebuilt"
    assert "rebuilding it from the database" in caplog.text
    with MotionDatabase.open(path, WINDOWS) as db:  # another write: the saved file follows it
        db.add(long_take(["kick", "walk"], seed=9))
    with MotionDatabase.open(path) as db:
        db.query_segments_id(ids[0], k=3)
        assert db.segments.cache.status == "loaded"


def test_check_reports_orphan_windows_and_repair_keeps_every_motion(windowed):
    path, ids = windowed
    with closing(sqlite3.connect(path)) as connection:
        connection.execute("INSERT INTO motion_window(number_animation, start_s, end_s, first_keyframe, n_keyframes,"
                           " codewords) SELECT 999, start_s, end_s, first_keyframe, n_keyframes, codewords"
                           " FROM motion_window LIMIT 2")
        connection.commit()
    report = check_database(path)
    assert any("2 window row(s) belong to motion 999" in f.message for f in report.problems)
    repaired = check_database(path, repair=True)
    assert repaired.healthy and repaired.motions == len(ids)
    assert _sql(path, "SELECT count(*) FROM motion_window WHERE number_animation = 999") == [(0,)]
    with MotionDatabase.open(path) as db:
        assert len(db) == len(ids) and db.query_segments_id(ids[0], k=2).hits


def test_check_flags_a_window_index_saved_for_other_windows(windowed):
    path, ids = windowed
    with closing(sqlite3.connect(path)) as connection:  # edited outside: same generation, other windows
        connection.execute("UPDATE meta SET value = ? WHERE key = 'window_digest'", ("0" * 64,))
        connection.commit()
    report = check_database(path)
    assert any("window-index looks current" in f.message for f in report.problems)
    assert check_database(path, repair=True).healthy
    assert not (path.parent / f"{path.name}.fastscan.window-index").exists()


def test_a_clean_windowed_database_checks_healthy_and_keeps_its_spec(windowed):
    path, ids = windowed
    report = check_database(path)
    assert report.healthy and not report.findings, [f.message for f in report.findings]
    for asked in (SegmentSettings(windows=False), SegmentSettings(window_s=3.0)):
        with MotionDatabase.open(path, Settings(segments=asked)) as db:
            before = snapshot(path)
            with pytest.raises(ConfigError, match="keeps windows"):
                db.add(generate("walk", 42))
            assert snapshot(path) == before
