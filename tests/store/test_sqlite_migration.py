"""SQLite schema 2 -> 3 (issue 17): the ``source`` table and a unique content hash, added on
open in one transaction; a file with a repeated hash keeps its plain index (new repeats are
still refused); a file that cannot be written is read at version 2 as it is."""

from __future__ import annotations

import os
import sqlite3
import stat
from contextlib import closing

import pytest

from engine import MotionDatabase
from engine.errors import DuplicateMotionError
from engine.store import open_store
from engine.synthetic import generate


def version_2_file(path, motions) -> list[int]:
    """A database as schema 2 left it: no ``source`` table, a plain content-hash index."""
    with MotionDatabase.open(path, create=True) as db:
        ids = db.add_many(motions)
    with closing(sqlite3.connect(path)) as raw:
        raw.executescript("DROP TABLE source; DROP INDEX animation_by_hash;"
                          " CREATE INDEX animation_by_hash ON animation(content_hash); PRAGMA user_version = 2;")
    return ids


def index_is_unique(path) -> bool:
    with closing(sqlite3.connect(path)) as raw:
        return bool(raw.execute("SELECT \"unique\" FROM pragma_index_list('animation')"
                                " WHERE name = 'animation_by_hash'").fetchone()[0])


def test_a_version_2_file_is_migrated_on_open_and_answers_the_same(tmp_path):
    path = tmp_path / "v2.db"
    ids = version_2_file(path, [generate("walk", s) for s in range(4)])
    with closing(sqlite3.connect(path)) as raw:
        before = raw.execute("SELECT number_animation, name, content_hash FROM animation ORDER BY 1").fetchall()
    with MotionDatabase.open(path) as db:
        assert db.store.source(ids[0]).data is None and len(db) == 4
        hits = db.query_id(ids[0], k=2).hits
    with closing(sqlite3.connect(path)) as raw:
        assert raw.execute("PRAGMA user_version").fetchone()[0] == 3
        assert raw.execute("SELECT count(*) FROM sqlite_master WHERE name = 'source'").fetchone()[0] == 1
        assert raw.execute("SELECT number_animation, name, content_hash FROM animation ORDER BY 1").fetchall() == before
    assert index_is_unique(path)
    with MotionDatabase.open(path) as db:
        assert db.query_id(ids[0], k=2).hits == hits


def test_a_repeated_hash_keeps_the_plain_index_and_new_repeats_are_refused(tmp_path):
    path = tmp_path / "v2.db"
    ids = version_2_file(path, [generate("walk", s) for s in range(3)])
    with closing(sqlite3.connect(path)) as raw:  # what schema 2 let the library store
        (content_hash,) = raw.execute("SELECT content_hash FROM animation WHERE number_animation = ?",
                                      (ids[0],)).fetchone()
        raw.execute("UPDATE animation SET content_hash = ? WHERE number_animation = ?", (content_hash, ids[1]))
        raw.commit()
    store = open_store(path)
    assert not index_is_unique(path)
    with closing(sqlite3.connect(path)) as raw:
        assert raw.execute("PRAGMA user_version").fetchone()[0] == 3
    with pytest.raises(DuplicateMotionError):
        store.add(store.get(ids[0]).record)
    assert store.count() == 3
    store.close()


def test_a_version_2_file_that_cannot_be_written_is_read_as_it_is(tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root writes any file: nothing is read-only")
    path = tmp_path / "v2.db"
    ids = version_2_file(path, [generate("walk", s) for s in range(2)])
    path.chmod(stat.S_IRUSR)
    try:
        with MotionDatabase.open(path) as db:
            assert db.store.read_only and db.store.source(ids[0]).data is None and db.query_id(ids[0], k=1).hits
        with closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as raw:
            assert raw.execute("PRAGMA user_version").fetchone()[0] == 2
    finally:
        path.chmod(stat.S_IRUSR | stat.S_IWUSR)
