"""The motion database: schema, round trips, transactions, and every kind of bad input. The
tests that hold for any store run on both (``location``: a SQLite file, a PostgreSQL database)."""

import sqlite3

import numpy as np
import pytest
from support import snapshot, store_contents

from engine import MotionDatabase, Settings
from engine.errors import (DatabaseNotFoundError, InvalidMotionError, NotADatabaseError, SchemaVersionError,
                           SkeletonMismatchError, UnknownBackendError, UnknownMotionError)
from engine.motion import Motion
from engine.body.skeleton import Joint, Skeleton, default_biped
from engine.store import pack_array, unpack_array
from engine.store.sql import SQLStore
from engine.synthetic import generate
from indexes.search import brute_force




@pytest.fixture
def filled(db_path, thirty):
    with MotionDatabase.open(db_path, create=True) as db:
        db.add_many(thirty[:10])
    return db_path


@pytest.fixture
def filled_anywhere(location, thirty):
    """Ten motions on each store (tests/conftest.py: ``location``)."""
    with MotionDatabase.open(location, create=True) as db:
        db.add_many(thirty[:10])
    return location


def test_schema_follows_the_papers_entities(filled):
    with sqlite3.connect(filled) as db:
        columns = {t: [r[1] for r in db.execute(f"PRAGMA table_info({t})")]
                   for t in ("animation", "representation", "codebook", "skeleton", "meta")}
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert db.execute("PRAGMA user_version").fetchone()[0] == 4  # 2: rigs (docs/rigs.md); 3: windows; 4: kept source files
    assert columns["animation"][:3] == ["number_animation", "file_animation", "name"]
    assert {"label", "skeleton_id", "n_keyframes", "state_vectors", "keyframe_times"} <= set(columns["animation"])
    assert columns["representation"] == ["number_animation", "number_representation", "codeword"]
    assert {"quantizer", "index_sequence", "distortion", "n_codewords"} <= set(columns["codebook"])


def test_motion_round_trips_with_its_codebook(location):
    motion = generate("kick", 4)
    settings = Settings().with_overrides(seed=9)
    with MotionDatabase.open(location, settings, create=True) as db:
        motion_id = db.add(motion)
    with MotionDatabase.open(location, settings) as db:
        stored = db.get(motion_id).record
        book = db.codebook(motion)
        assert stored.name == motion.name and stored.label == "kick" and stored.file == motion.source
        assert np.array_equal(stored.state_vectors, motion.angles_deg)
        assert np.array_equal(stored.times_s, motion.times_s)
        assert np.array_equal(stored.codewords, book.codewords) and stored.codewords.dtype == np.float32
        assert np.array_equal(stored.index_sequence, book.assignment)
        assert len(stored.index_sequence) == motion.n_keyframes
        assert stored.quantizer["seed"] == 9 and stored.quantizer["target_distortion"] == 4.0
        assert stored.skeleton == motion.skeleton
        assert db.find(motion) == motion_id


def test_arrays_are_blobs_with_dtype_and_shape_and_malformed_blobs_are_refused():
    for array in (np.arange(12, dtype=np.float32).reshape(3, 4), np.array([1, 2], dtype=np.int32), np.zeros((0, 5))):
        back = unpack_array(pack_array(array))
        assert back.dtype == array.dtype and back.shape == array.shape and np.array_equal(back, array)
    blob = pack_array(np.ones((2, 2)))
    with pytest.raises(NotADatabaseError, match="malformed array"):
        unpack_array(blob[:-3])
    with pytest.raises(NotADatabaseError, match="malformed array"):
        unpack_array(b"pickle-me")


def test_a_failure_halfway_through_a_batch_leaves_the_database_as_it_was(filled_anywhere, thirty, monkeypatch):
    filled = filled_anywhere
    before = store_contents(filled)
    calls = {"n": 0}
    original = SQLStore._insert

    def failing(self, db, record, layout):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("disk on fire")
        return original(self, db, record, layout)

    monkeypatch.setattr(SQLStore, "_insert", failing)
    with MotionDatabase.open(filled) as db:
        with pytest.raises(RuntimeError, match="disk on fire"):
            db.add_many(thirty[10:15])
        assert len(db) == 10 and db.index.n_motions == 10
    assert store_contents(filled) == before


def test_remove_deletes_codewords_and_keeps_the_index_consistent(filled, thirty):
    with MotionDatabase.open(filled) as db:
        db.remove(3)
        db.add_many(thirty[10:14])
        db.remove(12)
        with sqlite3.connect(filled) as raw:
            assert raw.execute("SELECT count(*) FROM representation WHERE number_animation IN (3, 12)").fetchone()[0] == 0
            assert raw.execute("SELECT count(*) FROM codebook WHERE number_animation = 3").fetchone()[0] == 0
        stored = dict(db.store.codebooks())
        assert sorted(stored) == sorted(db.index.motion_ids())
        for motion_id in stored:
            want = brute_force(stored, stored[motion_id], db.distance, frozenset({motion_id}))[:4]
            got = db.query_id(motion_id, k=4).hits
            assert [h.id for h in got] == [m.motion_id for m in want]
            np.testing.assert_allclose([h.distance for h in got], [m.distance for m in want], rtol=1e-12)


def test_reopen_rebuilds_the_index_from_the_database(filled_anywhere):
    filled = filled_anywhere
    with MotionDatabase.open(filled) as db:
        first = db.query_id(1, k=5).hits
    with MotionDatabase.open(filled) as db:
        assert db.query_id(1, k=5).hits == first
        assert db.index.n_motions == 10


def test_in_memory_database(thirty):
    with MotionDatabase.open(":memory:") as db:
        ids = db.add_many(thirty)
        result = db.query(thirty[0], k=3)
        assert result.hits[0].id == ids[0] and result.hits[0].distance == 0.0
        assert db.query_id(ids[0], radius=1e9).hits[-1].distance >= result.hits[-1].distance


# -- bad input: a clear error of our own type, and nothing changed ------------------------------
def test_empty_and_non_finite_motions_are_refused():
    skeleton = default_biped()
    with pytest.raises(InvalidMotionError, match="is empty"):
        Motion(skeleton, np.empty(0), np.empty((0, skeleton.dof)), name="blank")
    angles = np.zeros((5, skeleton.dof))
    angles[2, 7] = np.nan
    with pytest.raises(InvalidMotionError, match="non-finite value .* at keyframe 2"):
        Motion(skeleton, np.arange(5.0), angles, name="nan")
    angles[2, 7] = np.inf
    with pytest.raises(InvalidMotionError, match="non-finite"):
        Motion(skeleton, np.arange(5.0), angles)
    with pytest.raises(InvalidMotionError, match="strictly increasing"):
        Motion(skeleton, np.zeros(5), np.zeros((5, skeleton.dof)))


def test_a_skeleton_that_does_not_match_is_refused_and_nothing_changes(filled):
    arm = Skeleton("arm", (Joint("shoulder", None, "XZ"), Joint("elbow", "shoulder", "X"), Joint("wrist", "elbow", "X")))
    alien = Motion(arm, np.arange(3.0), np.zeros((3, 4)), name="arm-wave")
    before = snapshot(filled)
    with MotionDatabase.open(filled) as db:
        with pytest.raises(SkeletonMismatchError, match="motion 'arm-wave' has 4 DOF but the database skeleton 'biped-36' has 36"):
            db.add(alien)
        with pytest.raises(SkeletonMismatchError, match="query has 4 DOF"):
            db.query(alien, k=3)
        renamed = Skeleton("biped-36", tuple(j if j.name != "head" else Joint("skull", j.parent, j.axes, j.offset)
                                             for j in default_biped().joints))
        other = Motion(renamed, np.arange(2.0), np.zeros((2, 36)), name="odd")
        with pytest.raises(SkeletonMismatchError, match="joints or axes differ"):
            db.add(other)
    assert snapshot(filled) == before


def test_unknown_motion_ids(filled_anywhere):
    filled = filled_anywhere
    with MotionDatabase.open(filled):
        pass  # the index is saved: what follows must change nothing
    before = store_contents(filled)
    with MotionDatabase.open(filled) as db:
        for call in (lambda: db.query_id(999), lambda: db.remove(999), lambda: db.get(999)):
            with pytest.raises(UnknownMotionError, match="no motion with id 999"):
                call()
    assert store_contents(filled) == before


def test_missing_database_is_not_created(tmp_path):
    path = tmp_path / "nope.db"
    with pytest.raises(DatabaseNotFoundError, match="does not exist"):
        MotionDatabase.open(path)
    assert not path.exists()


def test_a_text_file_is_not_a_database_and_stays_untouched(tmp_path):
    path = tmp_path / "notes.db"
    path.write_text("walk, run, jump\n" * 100)
    before = path.read_bytes()
    with pytest.raises(NotADatabaseError, match="is not a motion database"):
        MotionDatabase.open(path)
    assert path.read_bytes() == before


def test_another_applications_sqlite_file_is_refused(tmp_path):
    path = tmp_path / "other.db"
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE customers (id INTEGER)")
    with pytest.raises(NotADatabaseError, match="SQLite file but not a motion database"):
        MotionDatabase.open(path)


def test_a_newer_schema_is_refused(filled):
    with sqlite3.connect(filled) as db:
        db.execute("PRAGMA user_version = 99")
    before = snapshot(filled)
    with pytest.raises(SchemaVersionError, match="schema version 99, newer than this program's 4"):
        MotionDatabase.open(filled)
    assert snapshot(filled) == before


def test_a_corrupt_codeword_blob_is_reported(filled):
    with sqlite3.connect(filled) as db:
        db.execute("UPDATE representation SET codeword = X'00' WHERE number_animation = 2")
    with MotionDatabase.open(filled) as db:  # the saved index is current: opening works
        with pytest.raises(NotADatabaseError, match="malformed array"):
            db.get(2)
        db.index_path.unlink()
    with pytest.raises(NotADatabaseError, match="malformed array"):
        MotionDatabase.open(filled)  # rebuilding the index reads every codeword


def test_unknown_backend_lists_the_valid_ones(filled):
    with pytest.raises(UnknownBackendError, match=r"unknown back-end 'kd'; available: .*fastscan"):
        MotionDatabase.open(filled, Settings(backend="kd"))
    with pytest.raises(UnknownBackendError):
        MotionDatabase.open(":memory:", Settings(backend="kd"))


# -- the index file beside the database -------------------------------------------------------
def test_index_is_saved_beside_the_database_and_loaded_when_current(filled):
    with MotionDatabase.open(filled) as db:
        assert db.index_status in ("built", "loaded")
        path = db.index_path
    assert path.exists() and path.name == "motions.db.fastscan.index"
    with MotionDatabase.open(filled) as db:
        assert db.index_status == "loaded" and db.index.n_motions == 10


def test_stale_or_corrupt_index_is_rebuilt_with_a_message(filled, thirty, caplog):
    with MotionDatabase.open(filled) as db:
        path = db.index_path
        saved = path.read_bytes()
        db.add(thirty[20])
    path.write_bytes(saved)  # the index of an older generation
    with MotionDatabase.open(filled) as db:
        assert db.index_status == "rebuilt" and db.index.n_motions == 11
    assert "stale or from another database; rebuilding it from the database" in caplog.text
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    caplog.clear()
    with MotionDatabase.open(filled) as db:
        assert db.index_status == "rebuilt" and db.index.n_motions == 11
    assert "checksum mismatch" in caplog.text


def test_a_second_connection_sees_writes_of_the_first(filled_anywhere, thirty):
    filled = filled_anywhere
    with MotionDatabase.open(filled) as reader, MotionDatabase.open(filled) as writer:
        new_id = writer.add(thirty[25])
        assert reader.query_id(new_id, k=1).hits  # the reader re-syncs on the changed generation
        writer.remove(new_id)
        with pytest.raises(UnknownMotionError):
            reader.query_id(new_id)
        assert reader.index.n_motions == 10
