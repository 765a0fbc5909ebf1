"""SQLite schema 2 -> 3 -> 4 and 3 -> 4 (windows, then kept files): on open, each step in one
transaction, a file gains the window table (3) and then the ``source`` table and a unique
content hash (4); a file with a repeated hash keeps its plain index (new repeats are still
refused); a file that cannot be written is read at its version as it is."""

from __future__ import annotations

import os
import sqlite3
import stat
from contextlib import closing

import pytest

from engine import MotionDatabase
from engine.errors import DuplicateMotionError
from engine.store import open_store
from engine.store.sqlite import SCHEMA_VERSION
from engine.synthetic import generate
from support import older_schema_file


def index_is_unique(path) -> bool:
    with closing(sqlite3.connect(path)) as raw:
        return bool(raw.execute("SELECT \"unique\" FROM pragma_index_list('animation')"
                                " WHERE name = 'animation_by_hash'").fetchone()[0])


def tables(path) -> set[str]:
    with closing(sqlite3.connect(path)) as raw:
        return {name for (name,) in raw.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}


def user_version(path) -> int:
    with closing(sqlite3.connect(path)) as raw:
        return raw.execute("PRAGMA user_version").fetchone()[0]


def test_today_is_schema_4():
    assert SCHEMA_VERSION == 4


@pytest.mark.parametrize("version", [2, 3])
def test_an_older_file_is_migrated_on_open_and_answers_the_same(tmp_path, version):
    path = tmp_path / f"v{version}.db"
    ids = older_schema_file(path, version, [generate("walk", s) for s in range(4)])
    assert ("motion_window" in tables(path)) == (version == 3) and "source" not in tables(path)
    with closing(sqlite3.connect(path)) as raw:
        before = raw.execute("SELECT number_animation, name, content_hash FROM animation ORDER BY 1").fetchall()
    with MotionDatabase.open(path) as db:
        assert db.store.source(ids[0]).data is None and len(db) == 4
        assert db.store.window_count() == 0 and db.store.motions_without_windows() == ids
        hits = db.query_id(ids[0], k=2).hits
    assert user_version(path) == 4
    assert {"motion_window", "source", "rig"} <= tables(path)
    with closing(sqlite3.connect(path)) as raw:
        assert raw.execute("SELECT number_animation, name, content_hash FROM animation ORDER BY 1").fetchall() == before
    assert index_is_unique(path)
    with MotionDatabase.open(path) as db:
        assert db.query_id(ids[0], k=2).hits == hits


def test_each_step_is_its_own_transaction(tmp_path, monkeypatch):
    """A step that fails leaves the file at the version of the step before: 2 -> 3 is kept
    when 3 -> 4 cannot run, and the next open finishes it."""
    from engine.store import sqlite as lite

    path = tmp_path / "v2.db"
    ids = older_schema_file(path, 2, [generate("walk", s) for s in range(2)])
    broken = dict(lite._MIGRATIONS)
    broken[3] = [*broken[3][:-1], "CREATE TABLE no_such_step (x REFERENCES)("]  # a syntax error
    monkeypatch.setattr(lite, "_MIGRATIONS", broken)
    with pytest.raises(Exception):
        open_store(path).close()
    assert user_version(path) == 3 and "motion_window" in tables(path) and "source" not in tables(path)
    monkeypatch.undo()
    with MotionDatabase.open(path) as db:
        assert db.query_id(ids[0], k=1).hits
    assert user_version(path) == 4 and "source" in tables(path)


@pytest.mark.parametrize("version", [2, 3])
def test_a_repeated_hash_keeps_the_plain_index_and_new_repeats_are_refused(tmp_path, version):
    path = tmp_path / f"v{version}.db"
    ids = older_schema_file(path, version, [generate("walk", s) for s in range(3)])
    with closing(sqlite3.connect(path)) as raw:  # what the older schemas let the library store
        (content_hash,) = raw.execute("SELECT content_hash FROM animation WHERE number_animation = ?",
                                      (ids[0],)).fetchone()
        raw.execute("UPDATE animation SET content_hash = ? WHERE number_animation = ?", (content_hash, ids[1]))
        raw.commit()
    store = open_store(path)
    assert not index_is_unique(path)
    assert user_version(path) == 4
    with pytest.raises(DuplicateMotionError):
        store.add(store.get(ids[0]).record)
    assert store.count() == 3
    store.close()


@pytest.mark.parametrize("version", [2, 3])
def test_an_older_file_that_cannot_be_written_is_read_as_it_is(tmp_path, version):
    if os.geteuid() == 0:
        pytest.skip("root writes any file: nothing is read-only")
    path = tmp_path / f"v{version}.db"
    ids = older_schema_file(path, version, [generate("walk", s) for s in range(2)])
    path.chmod(stat.S_IRUSR)
    try:
        with MotionDatabase.open(path) as db:
            assert db.store.read_only and db.store.source(ids[0]).data is None and db.query_id(ids[0], k=1).hits
            assert db.store.window_count() == 0
        with closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as raw:
            assert raw.execute("PRAGMA user_version").fetchone()[0] == version
    finally:
        path.chmod(stat.S_IRUSR | stat.S_IWUSR)
