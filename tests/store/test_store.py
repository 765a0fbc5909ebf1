"""The store contract (engine/store/protocol.py) on both stores: the same test, a SQLite file
and a PostgreSQL database (the ``location`` fixture of tests/conftest.py), the same answers;
the windows of segment search included."""

from __future__ import annotations

import os
import sqlite3
from contextlib import closing
from dataclasses import replace

import numpy as np
import pytest
from support import store_contents

from engine.settings import FeatureSpec, Settings
from engine.ingest import encoding
from engine.errors import DuplicateMotionError, SchemaVersionError, SkeletonMismatchError, UnknownMotionError
from engine.errors import DatabaseError
from engine.segments.windows import WindowRecord
from engine.store import (DIGEST_KEY, WINDOW_DIGEST_KEY, Layout, MotionStore, Snapshot, motion_digest, open_store,
                          pack_array)
from engine.store.digest import digest_text
from engine.synthetic import generate


def record(seed: int, kind: str = "walk", **changes):
    motion = generate(kind, seed, n_keyframes=6 + seed % 5)
    feature = FeatureSpec()
    found = encoding.record_of(motion, None, feature, Settings())
    return replace(found, **changes) if changes else found


def layout_of(seed: int = 0) -> Layout:
    return encoding.layout_of(generate("walk", seed), FeatureSpec())


@pytest.fixture
def store(location):
    with closing(open_store(location, create=True)) as opened:
        yield opened


def expected_digest(store: MotionStore) -> str:
    total = 0
    for motion_id, codewords in store.codebooks():
        total += motion_digest(motion_id, [pack_array(np.asarray(c, dtype=np.float32)) for c in codewords])
    return digest_text(total)


def test_a_store_implements_the_protocol_and_starts_empty(store):
    assert isinstance(store, MotionStore)
    assert store.count() == 0 and store.layout() is None and store.rows() == []
    assert store.state() == (0, digest_text(0)) and len(store.database_id) == 32 and not store.read_only
    assert store.meta(DIGEST_KEY) == digest_text(0)


def test_a_motion_round_trips_with_its_codebook(store):
    want = record(3, "kick", file="takes/kick-3.bvh", source_bytes=b"HIERARCHY\n...", rig={"rig": "biped-36"})
    motion_id = store.add(want, layout=layout_of())
    got = store.get(motion_id).record
    for name in ("name", "label", "file", "content_hash", "feature", "quantizer", "skeleton"):
        assert getattr(got, name) == getattr(want, name), name
    assert got.distortion == pytest.approx(want.distortion, rel=1e-15)
    for name in ("times_s", "state_vectors", "index_sequence"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    assert np.array_equal(got.codewords, np.asarray(want.codewords, dtype=np.float32))
    assert store.rig_of(motion_id) == {"rig": "biped-36"} and store.rigs() == {"biped-36": 1}
    source = store.source(motion_id)
    assert (source.file, source.data, source.content_hash) == ("takes/kick-3.bvh", b"HIERARCHY\n...", want.content_hash)
    assert store.find_by_hash(want.content_hash) == motion_id and store.find_by_hash("0" * 64) is None
    [row] = store.rows()
    assert (row.id, row.name, row.label, row.n_keyframes, row.n_codewords) == \
        (motion_id, want.name, want.label, len(want.times_s), len(want.codewords))
    assert store.layout() == layout_of()
    with pytest.raises(UnknownMotionError, match="no motion with id 999"):
        store.get(999)
    with pytest.raises(UnknownMotionError, match="no motion with id 999"):
        store.source(999)


def test_every_write_bumps_the_generation_once_and_keeps_the_digest_exact(store):
    ids = store.add_many([record(s) for s in range(4)], layout=layout_of())
    assert store.generation == 1 and store.written_generation == 1
    assert store.state() == (1, expected_digest(store)) == (1, store.written_digest)
    store.add(record(10))
    store.remove(ids[1])
    assert store.generation == 3 and store.state()[1] == expected_digest(store)
    store.set_meta("preset", "mocap")  # a setting of the store, no motion: the generation stays
    assert store.generation == 3 and store.meta("preset") == "mocap"
    assert [m for m, _ in store.codebooks()] == [ids[0], ids[2], ids[3], ids[3] + 1]
    assert [m for m, _, _ in store.sequences()] == [ids[0], ids[2], ids[3], ids[3] + 1]


def test_a_failure_halfway_through_a_batch_stores_nothing(store, monkeypatch):
    store.add(record(0), layout=layout_of())
    before = store_contents(store_location(store))
    cls, original, calls = type(store), type(store)._insert, []

    def failing(self, db, rec, layout):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("disk on fire")
        return original(self, db, rec, layout)

    monkeypatch.setattr(cls, "_insert", failing)
    with pytest.raises(RuntimeError, match="disk on fire"):
        store.add_many([record(s) for s in range(1, 6)])
    assert store_contents(store_location(store)) == before and store.count() == 1 and store.generation == 1


def test_a_stored_content_hash_is_refused_naming_the_stored_motion(store):
    first = store.add(record(5), layout=layout_of())
    before = store_contents(store_location(store))
    with pytest.raises(DuplicateMotionError, match=f"stored already \\(motion {first}") as caught:
        store.add_many([record(6), replace(record(7), content_hash=record(5).content_hash)])
    assert caught.value.motion_id == first
    assert store_contents(store_location(store)) == before


def test_a_layout_another_writer_recorded_first_is_enforced(store):
    store.add(record(0), layout=layout_of())
    other = replace(layout_of(), dimension=layout_of().dimension + 3)
    with pytest.raises(SkeletonMismatchError, match="another writer stored motions of another layout"):
        store.add(record(1), layout=other)
    assert store.count() == 1


def test_remove_takes_every_row_of_the_motion(store):
    ids = store.add_many([record(s, source_bytes=b"x" * s) for s in range(1, 4)], layout=layout_of())
    store.remove(ids[0])
    with pytest.raises(UnknownMotionError, match=f"no motion with id {ids[0]}"):
        store.remove(ids[0])
    with store.snapshot() as snapshot:
        assert isinstance(snapshot, Snapshot) and snapshot.integrity() == ["ok"]
        assert [m.id for m in snapshot.motions()] == ids[1:]
        assert snapshot.codeword_blobs(ids[0]) == [] and snapshot.codebook(ids[0]) is None
        assert (snapshot.orphan_codebooks(), snapshot.orphan_codewords(), snapshot.orphan_rigs(),
                snapshot.orphan_sources()) == ([], [], [], [])
        assert snapshot.meta()["generation"] == "2"


def test_the_repair_writes_commit_together_or_not_at_all(store):
    ids = store.add_many([record(s) for s in range(3)], layout=layout_of())
    before = store_contents(store_location(store))
    with pytest.raises(RuntimeError, match="crash"):
        with store.repair() as snapshot:
            assert len(snapshot.motions()) == 3
            store.repair_remove_motion(ids[0])
            store.repair_set_meta("note", "x")
            raise RuntimeError("crash")
    assert store_contents(store_location(store)) == before
    with store.repair():
        store.repair_remove_motion(ids[0])
        store.repair_bump_generation()
    assert store.count() == 2 and store.generation == 2 and store.state()[1] == expected_digest(store)


def test_names_and_paths_of_any_bytes_round_trip(store):
    path = os.fsdecode(b"takes/caf\xe9-walk.bvh")  # not UTF-8: held as a surrogate escape
    motion_id = store.add(record(2, file=path, name="walk\x00'; DROP TABLE animation; --", label='l"a'),
                          layout=layout_of())
    got = store.get(motion_id).record
    assert got.file == path and store.rows()[0].file == path and store.source(motion_id).file == path
    assert got.name.startswith("walk") and "DROP TABLE" in got.name and got.label == 'l"a'


def test_a_newer_schema_is_refused_and_left_as_it_is(location):
    open_store(location, create=True).close()
    set_schema_version(location, 99)
    before = store_contents(location)
    with pytest.raises(SchemaVersionError, match="schema version 99, newer than this program's 4"):
        open_store(location)
    assert store_contents(location) == before


# -- helpers that reach into one store's own representation -----------------------------------
def store_location(store: MotionStore) -> str:
    return getattr(store, "_url", store.path)


def set_schema_version(location: str, version: int) -> None:
    if location.startswith("postgresql://"):
        import psycopg

        with psycopg.connect(location) as db:
            db.execute("UPDATE biped_schema SET version = %s", (version,))
        return
    with closing(sqlite3.connect(location)) as db:
        db.execute(f"PRAGMA user_version = {int(version)}")


def windows_of(seed: int, count: int) -> tuple:
    """``count`` windows of 1 s every 0.5 s, each with a small codebook of its own."""
    rng = np.random.default_rng(seed)
    return tuple(WindowRecord(0.5 * n, 0.5 * n + 1.0, n, 3, rng.normal(0, 20, size=(2, 36)).astype(np.float32))
                 for n in range(count))


def expected_window_digest(store: MotionStore) -> str:
    return digest_text(sum(motion_digest(w, [pack_array(np.asarray(c, dtype=np.float32))])
                           for w, c in store.window_codebooks()))


SPEC = '{"hop_s": 0.5, "window_s": 1.0}'


def test_windows_are_stored_with_their_motion_and_go_with_it(store):
    assert store.window_spec() is None and store.window_count() == 0 and store.window_rows() == []
    ids = store.add_many([replace(record(s), windows=windows_of(s, 2 + s)) for s in range(3)], layout=layout_of(),
                         window_spec=SPEC)
    assert store.window_spec() == SPEC and store.window_count() == 2 + 3 + 4
    rows = store.window_rows()
    assert [w.motion_id for w in rows] == [ids[0]] * 2 + [ids[1]] * 3 + [ids[2]] * 4
    assert [w.id for w in rows] == sorted(w.id for w in rows) and (rows[1].start_s, rows[1].end_s) == (0.5, 1.5)
    assert (rows[1].first_keyframe, rows[1].n_keyframes) == (1, 3)
    mine = store.windows_of([ids[1]])
    assert [w for w, _ in mine] == [w.id for w in rows if w.motion_id == ids[1]]
    np.testing.assert_array_equal(mine[0][1], windows_of(1, 3)[0].codewords)
    assert store.window_state() == (1, expected_window_digest(store)) == (1, store.written_window_digest)
    assert store.meta(WINDOW_DIGEST_KEY) == store.written_window_digest
    store.remove(ids[1])  # its windows go by cascade, in the same transaction; the digest follows
    assert store.window_count() == 6 and {w.motion_id for w in store.window_rows()} == {ids[0], ids[2]}
    assert store.window_state() == (2, expected_window_digest(store))
    with store.snapshot() as snapshot:
        assert snapshot.orphan_windows() == []


def test_windows_for_stored_motions_come_in_one_transaction_and_one_spec(store):
    ids = store.add_many([record(s) for s in range(2)], layout=layout_of())
    assert store.motions_without_windows() == ids and store.window_spec() is None
    before = store_contents(store_location(store))
    with pytest.raises(UnknownMotionError, match="no motion with id 999"):
        store.add_windows({ids[0]: windows_of(0, 2), 999: windows_of(1, 2)}, SPEC)
    assert store_contents(store_location(store)) == before
    store.add_windows({ids[0]: windows_of(0, 2), ids[1]: windows_of(1, 1)}, SPEC)
    assert store.motions_without_windows() == [] and store.window_count() == 3 and store.generation == 2
    assert store.window_state() == (2, expected_window_digest(store))
    store.add(replace(record(5), windows=windows_of(5, 1)))  # cut by the recorded spec
    assert store.window_count() == 4
    before = store_contents(store_location(store))
    with pytest.raises(DatabaseError, match="keeps windows cut by"):
        store.add_many([replace(record(6), windows=windows_of(6, 1))], window_spec='{"hop_s": 1, "window_s": 2}')
    assert store_contents(store_location(store)) == before


def test_a_repair_removes_windows_and_recomputes_their_digest(store):
    ids = store.add_many([replace(record(s), windows=windows_of(s, 2)) for s in range(3)], layout=layout_of(),
                         window_spec=SPEC)
    with store.repair():
        store.repair_remove_motion(ids[0])
        store.repair_bump_generation()
    assert store.window_count() == 4 and store.window_state() == (2, expected_window_digest(store))
    assert store.window_state()[1] == store.meta(WINDOW_DIGEST_KEY)
