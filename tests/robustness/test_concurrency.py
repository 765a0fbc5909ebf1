"""Concurrent use of one database file: readers querying while a writer ingests and removes
(WAL), two writers at once, and a writer that finds the database locked.

The processes are forked from a ``multiprocessing`` fork server with the engine imported
(see tests/robustness/test_crash.py). What is shown:

* every answer a reader gets is the exact answer on *one* committed state of the database
  (its set of motions is one of the states the writer's operations went through, and each
  distance is the brute-force distance to that motion), and no reader ever errs;
* two writers serialize (``BEGIN IMMEDIATE`` waits for the lock) and nothing is lost;
* a writer that cannot get the lock within the busy timeout fails with a one-line
  "database ... is busy" error after a bounded wait, and the database is exactly as before.

The counts are printed (``pytest -rP tests/robustness/test_concurrency.py``) and recorded in
docs/robustness.md.
"""

from __future__ import annotations

import json
import sqlite3
import sys
import threading
import time
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest
from support import fork_context, snapshot

import engine.store.sqlite
from engine import MotionDatabase
from engine.database.check import check_database
from engine.cli import main
from engine.codebook.distances import hausdorff
from engine.errors import DatabaseBusyError
from engine.synthetic import KINDS, generate
from indexes.search import as_stored

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="uses a fork server")

READERS = 3
INITIAL = 10
WRITER_OPS = 48


def planned_motion(op: int):
    return generate(KINDS[op % 4], 500 + op, n_keyframes=8 + op % 7)


WRITER_SCRIPT = '''
import json, os, time
from engine import MotionDatabase
from engine.synthetic import KINDS, generate

out = open(OUT, "w")
db = MotionDatabase.open(DB)
READY.set()
GO.wait()
for op, (kind, target) in enumerate(PLAN):
    try:
        if kind == "add":
            motion = generate(KINDS[target % 4], 500 + target, n_keyframes=8 + target % 7)
            out.write(json.dumps(["add", op, db.add(motion)]) + "\\n")
        else:
            db.remove(target)
            out.write(json.dumps(["remove", op, target]) + "\\n")
    except Exception as exc:
        out.write(json.dumps(["error", op, f"{type(exc).__name__}: {exc}"]) + "\\n")
    out.flush()
    time.sleep(0.04)
db.close()
out.close()
'''

READER_SCRIPT = '''
import json, traceback
from engine import MotionDatabase
from engine.synthetic import generate

query = generate("walk", QUERY_SEED)
out = open(OUT, "w")
db = MotionDatabase.open(DB)
READY.set()
GO.wait()
after = 0
while after < 5:  # a few more once the writer is done: the last state is answered too
    after += DONE.is_set()
    try:
        everything = db.query(query, radius=1e9).hits
        top = db.query(query, k=3).hits
        out.write(json.dumps([[h.id for h in everything], [h.distance for h in everything],
                              [h.id for h in top], [h.distance for h in top]]) + "\\n")
    except Exception:
        out.write(json.dumps(["error", traceback.format_exc()]) + "\\n")
db.close()
out.close()
'''

TWO_WRITERS_SCRIPT = '''
import json
from engine import MotionDatabase
from engine.synthetic import generate

db = MotionDatabase.open(DB)
READY.set()
GO.wait()
ids = [db.add(generate(KIND, seed, n_keyframes=10)) for seed in range(FIRST, FIRST + COUNT)]
BOTH_DONE.wait(60)
seen = [h.id for h in db.query(generate(KIND, 0), radius=1e9).hits]
db.close()
with open(OUT, "w") as out:
    json.dump({"ids": ids, "seen": seen}, out)
'''


def start(context, script: str, **params):
    ready = context.Event()
    process = context.Process(target=exec, args=(script, {"__name__": "__worker__", "READY": ready, **params}),
                              daemon=True)
    process.start()
    return process, ready


def test_readers_always_answer_from_one_committed_state_while_a_writer_works(tmp_path):
    context = fork_context()
    path = tmp_path / "shared.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add_many([generate(KINDS[i % 4], 900 + i, n_keyframes=12) for i in range(INITIAL)])
        codebooks = {m: db.get(m).record.codewords for m in range(1, INITIAL + 1)}
        query = as_stored(db.codebook(generate("walk", 77)).codewords)
    # the writer's plan and the states it goes through (ids are assigned in order: one writer)
    plan, states, alive, next_id = [], [frozenset(codebooks)], set(codebooks), INITIAL + 1
    with MotionDatabase.open(":memory:") as scratch:
        for op in range(WRITER_OPS):
            if op % 4 == 3:  # every fourth change removes a motion, old or new
                target = sorted(alive)[(7 * op) % len(alive)]
                plan.append(("remove", target))
                alive.discard(target)
            else:
                plan.append(("add", op))
                codebooks[next_id] = scratch.codebook(planned_motion(op)).codewords
                alive.add(next_id)
                next_id += 1
            states.append(frozenset(alive))
    expected = {m: hausdorff(query, as_stored(c)) for m, c in codebooks.items()}
    state_index = {state: i for i, state in enumerate(states)}

    go, done = context.Event(), context.Event()
    readers = [start(context, READER_SCRIPT, DB=str(path), OUT=str(tmp_path / f"reader{r}.jsonl"), QUERY_SEED=77,
                     GO=go, DONE=done) for r in range(READERS)]
    writer = start(context, WRITER_SCRIPT, DB=str(path), OUT=str(tmp_path / "writer.jsonl"), PLAN=plan, GO=go)
    for _, ready in readers + [writer]:
        assert ready.wait(60)
    go.set()
    writer[0].join(120)
    done.set()
    for process, _ in readers:
        process.join(120)
    assert writer[0].exitcode == 0 and all(p.exitcode == 0 for p, _ in readers)

    log = [json.loads(line) for line in (tmp_path / "writer.jsonl").read_text().splitlines()]
    assert [entry[0] for entry in log] == [kind for kind, _ in plan], [e for e in log if e[0] == "error"]
    answered, states_seen = 0, set()
    for r in range(READERS):
        for line in (tmp_path / f"reader{r}.jsonl").read_text().splitlines():
            entry = json.loads(line)
            assert entry[0] != "error", entry[1]
            ids, distances, top_ids, top_distances = entry
            state = frozenset(ids)
            assert state in state_index, f"an answer mixes states: {sorted(ids)}"
            states_seen.add(state_index[state])
            assert np.allclose(distances, [expected[m] for m in ids], rtol=1e-9, atol=1e-9)
            assert distances == sorted(distances)
            # the top 3 is the exact top 3 of some committed state (maybe a later one)
            assert any(top_ids == sorted(s, key=lambda m: (expected[m], m))[:3] for s in states), top_ids
            assert np.allclose(top_distances, [expected[m] for m in top_ids], rtol=1e-9, atol=1e-9)
            answered += 2
    with MotionDatabase.open(path) as db:
        assert {row.id for row in db.list()} == states[-1]  # nothing lost, nothing extra
    assert check_database(path).healthy
    assert len(states_seen) >= 3  # the readers did run while the writer worked
    print(f"concurrency: {READERS} readers answered {answered} queries while a writer made {WRITER_OPS} changes;"
          f" {len(states_seen)} of {len(states)} committed states were observed, no answer mixed two, no reader erred")


def test_two_writers_serialize_and_nothing_is_lost(tmp_path):
    context = fork_context()
    path = tmp_path / "two.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add(generate("walk", 1))
    go, both_done = context.Event(), context.Barrier(2)
    writers = [start(context, TWO_WRITERS_SCRIPT, DB=str(path), OUT=str(tmp_path / f"w{w}.json"), GO=go,
                     BOTH_DONE=both_done,
                     KIND=kind, FIRST=100 * (w + 1), COUNT=15) for w, kind in enumerate(("run", "kick"))]
    for _, ready in writers:
        assert ready.wait(60)
    go.set()
    for process, _ in writers:
        process.join(120)
        assert process.exitcode == 0
    results = [json.loads((tmp_path / f"w{w}.json").read_text()) for w in range(2)]
    every_id = sorted(results[0]["ids"] + results[1]["ids"])
    assert len(set(every_id)) == 30
    for result in results:  # each writer's own index caught up with the other's writes
        assert sorted(result["seen"]) == sorted([1] + every_id)
    with MotionDatabase.open(path) as db:
        assert sorted(row.id for row in db.list()) == [1] + every_id
    assert check_database(path).healthy
    print("concurrency: 2 writers added 15 motions each at once; all 30 stored, each writer saw all 31")




def test_a_writer_that_finds_the_database_locked_fails_clearly_after_a_bounded_wait(tmp_path, monkeypatch,
                                                                                    capsys):
    path = tmp_path / "locked.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add(generate("walk", 1))
    before = snapshot(path)
    monkeypatch.setattr(engine.store.sqlite, "BUSY_TIMEOUT_MS", 300)
    holder = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    holder.execute("BEGIN IMMEDIATE")  # another process in the middle of a write
    try:
        with MotionDatabase.open(path) as db:  # reading still works while the lock is held (WAL)
            assert len(db.query_id(1, k=1, include_self=True).hits) == 1
            started = time.perf_counter()
            with pytest.raises(DatabaseBusyError, match=r"is busy \(another process is writing\); tried for 300 ms"):
                db.add(generate("run", 2))
            waited = time.perf_counter() - started
            assert 0.25 <= waited < 5.0
        code = main(["add", str(path), "--synthetic", "kick", "--quiet"])
        err = capsys.readouterr().err
        assert code == 1 and err.startswith("biped: error: database ") and "is busy" in err
        assert err.count("\n") == 1 and "Traceback" not in err
        assert snapshot(path) == before  # nothing half-written

        # a lock held for less than the timeout is waited for: the writes serialize
        monkeypatch.setattr(engine.store.sqlite, "BUSY_TIMEOUT_MS", 5000)
        release = threading.Timer(0.3, lambda: holder.execute("ROLLBACK"))
        release.start()
        with MotionDatabase.open(path) as db:
            started = time.perf_counter()
            new_id = db.add(generate("run", 2))
            assert time.perf_counter() - started >= 0.2
            assert len(db) == 2 and db.get(new_id).record.name == "run-0002"
        release.join()
    finally:
        holder.close()
