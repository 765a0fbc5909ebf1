"""The sharded back-end under a database: saved and loaded beside it through the
index cache, rebuilt when stale or corrupt, a dead shard rebuilt from the database, and
``biped check`` reading its parts."""

import re

import numpy as np
import pytest
from support import kill_shard

from engine import MotionDatabase, Settings
from engine.database.check import check_database
from indexes.search import brute_force
from indexes.sharded.driver import part_path

ray = pytest.importorskip("ray")
SHARDED = Settings(backend="sharded")


@pytest.fixture
def sharded_db(db_path, thirty):
    with MotionDatabase.open(db_path, SHARDED, create=True) as db:
        db.add_many(thirty[:12])
    return db_path


def test_the_index_is_saved_as_parts_and_loaded_when_current(sharded_db):
    with MotionDatabase.open(sharded_db, SHARDED) as db:
        assert db.index_status == "loaded" and db.index.n_motions == 12
        path = db.index_path
    assert path.name == "motions.db.sharded.index"
    assert [part_path(path, s, 2).exists() for s in range(2)] == [True, True]
    report = check_database(sharded_db)
    assert report.healthy, report.findings


def test_stale_or_corrupt_parts_are_rebuilt_with_a_message(sharded_db, thirty, caplog):
    with MotionDatabase.open(sharded_db, SHARDED) as db:
        part = part_path(db.index_path, 0, 2)
        saved = part.read_bytes()
        db.add(thirty[20])
    part.write_bytes(saved)  # a part of an older generation beside a current manifest
    with MotionDatabase.open(sharded_db, SHARDED) as db:
        assert db.index_status == "rebuilt" and db.index.n_motions == 13
    assert "stale or from another database; rebuilding it from the database" in caplog.text
    data = bytearray(part.read_bytes())
    data[len(data) // 2] ^= 0xFF
    part.write_bytes(bytes(data))
    report = check_database(sharded_db)
    assert any("checksum mismatch" in f.message for f in report.findings)
    caplog.clear()
    with MotionDatabase.open(sharded_db, SHARDED) as db:
        assert db.index_status == "rebuilt" and db.index.n_motions == 13
    assert "checksum mismatch" in caplog.text


def test_a_dead_shard_is_rebuilt_from_the_database_and_the_query_retried(sharded_db, caplog):
    with MotionDatabase.open(sharded_db, SHARDED) as db:
        books = dict(db.store.codebooks())
        want = brute_force(books, books[4], db.distance, frozenset({4}))
        kill_shard(db.index.actors[0])
        hits = db.query_id(4, k=5).hits
        assert [h.id for h in hits] == [m.motion_id for m in want[:5]]
        assert np.allclose([h.distance for h in hits], [m.distance for m in want[:5]], rtol=1e-12)
    assert "shard 0 of 2 of the sharded index died; rebuilding its 6 motions from the database" in caplog.text


def test_bad_sharded_options_are_config_errors_and_change_nothing(sharded_db):
    from support import snapshot

    from engine.errors import ConfigError

    before = snapshot(sharded_db)
    for options, message in (({"shards": 0}, "sharded option shards must be a positive integer"),
                             ({"shard": 2}, "back-end 'sharded' has no option(s) ['shard'] in [index.options];"
                                            " valid: address, inner, inner_options, shard_cpus, shards"),
                             ({"inner": "faiss-hnsw"}, "sharded option inner must be an exact back-end")):
        with pytest.raises(ConfigError, match=re.escape(message)):
            MotionDatabase.open(sharded_db, Settings(backend="sharded", backend_options=options))
    assert snapshot(sharded_db) == before
