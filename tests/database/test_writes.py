"""The one write path (engine/database/writes.py): every way in stores the same records, a
batch encoded for another state of the database is refused, and the add of one file's bytes
answers a duplicate as found, keeps the bytes when asked, and gives up on a database in churn."""

from __future__ import annotations

from dataclasses import replace

import pytest

from engine import MotionDatabase, Settings
from engine.database import writes
from engine.errors import DatabaseBusyError, InvalidMotionError
from engine.synthetic import generate


@pytest.fixture
def files(tmp_path):
    from bench.accuracy import render_synthetic

    return render_synthetic(tmp_path / "clips", 3, seed=41)


def direct(db):
    return lambda action: action(db)


def stored_records(db: MotionDatabase) -> list[tuple]:
    return [(s.record.name, s.record.content_hash, s.record.codewords.tobytes(), s.record.state_vectors.tobytes())
            for s in (db.get(row.id) for row in db.list())]


def test_every_way_in_stores_the_same_records(tmp_path, files):
    with MotionDatabase.open(tmp_path / "files.db", create=True) as db:
        for file in files:
            db.add_file(file)
        one_by_one = stored_records(db)
    with MotionDatabase.open(tmp_path / "ingest.db", create=True) as db:
        report = writes.ingest_files(db, files)
        assert report.ids == [1, 2, 3]
        ingested = stored_records(db)
    with MotionDatabase.open(tmp_path / "bytes.db", create=True) as db:
        for file in files:
            motion_id, added = writes.add_file_bytes(direct(db), direct(db), lambda d, f=file: d.load_file(f)[0],
                                                     file.read_bytes(), file.name)
            assert added
        from_bytes = stored_records(db)
    assert one_by_one == ingested == from_bytes


def test_a_batch_encoded_for_another_state_is_refused(tmp_path, files):
    with MotionDatabase.open(tmp_path / "m.db", create=True) as db:
        state = writes.target(db)
        batch = state.encode([generate("walk", 1)], [None])
        db.add_file(files[0])  # another skeleton fixed the layout meanwhile: the batch was made for an empty database
        with pytest.raises(writes.EncodedForAnotherState, match="layout changed while the motion was encoded"):
            writes.add_encoded(db, batch)
        assert issubclass(writes.EncodedForAnotherState, InvalidMotionError) and len(db) == 1


def test_a_batch_encoded_for_the_empty_database_is_stored_under_the_layout_it_made(tmp_path):
    with MotionDatabase.open(tmp_path / "m.db", create=True) as db:
        batch = writes.target(db).encode([generate("walk", 1)], [None])
        db.add(generate("run", 2))  # another writer's first motion fixed the very layout the batch made
        assert writes.add_encoded(db, batch) == [2]
        again = writes.target(db).encode([generate("walk", 3)], [None])
        assert writes.add_encoded(db, again) == [3]


def test_the_bytes_of_a_stored_file_answer_as_found_and_are_kept_when_asked(tmp_path, files):
    settings = replace(Settings(), keep_files=True)
    with MotionDatabase.open(tmp_path / "m.db", settings, create=True) as db:
        data = files[0].read_bytes()
        first = writes.add_file_bytes(direct(db), direct(db), lambda d: d.load_file(files[0])[0], data, "a.bvh")
        again = writes.add_file_bytes(direct(db), direct(db), lambda d: d.load_file(files[0])[0], data, "a.bvh")
        assert first == (1, True) and again == (1, False)
        assert db.source_file(1).data == data and db.source_file(1).origin == "database"


def test_a_database_whose_settings_change_at_every_encoding_gives_up(tmp_path, files):
    with MotionDatabase.open(tmp_path / "m.db", create=True) as db:
        def churning(action):  # another writer gives the database new settings before each commit
            db.settings = replace(db.settings)
            return action(db)

        with pytest.raises(DatabaseBusyError, match=f"each of {writes.ADD_ATTEMPTS} encodings of 'a.bvh'"):
            writes.add_file_bytes(direct(db), churning, lambda d: d.load_file(files[0])[0],
                                  files[0].read_bytes(), "a.bvh")
        assert len(db) == 0
        assert writes.add_file(db, files[0]) == 1  # a database at rest takes it
