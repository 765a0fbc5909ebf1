"""Several writer processes and a reader at once, on both stores: no acknowledged motion lost,
none half-stored, a file raced by every writer stored once, the generation one step per write,
the digest exact, and every answer the reader got the exact answer on one committed state."""

from __future__ import annotations

import json
import multiprocessing
import sys
from pathlib import Path

import numpy as np
import pytest

from engine import MotionDatabase
from engine.codebook.distances import hausdorff
from engine.database import check_database
from engine.formats import Clip, write_bvh
from engine.synthetic import KINDS, generate

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="forks writer processes")

WRITERS = 3
ADDS = 6  # motions of its own each writer adds, one transaction each
SHARED_FILE_ROUNDS = 2  # times every writer tries to add the one file all of them share


def own_motion(writer: int, n: int):
    return generate(KINDS[(writer + n) % 4], 1000 * (writer + 1) + n, n_keyframes=6 + n % 4)


def writer(location: str, number: int, shared: str, out: str, go) -> None:
    """Add this writer's motions and try the shared file, writing what was acknowledged."""
    lines = []
    go.wait()
    with MotionDatabase.open(location) as db:
        for n in range(ADDS):
            lines.append(["add", db.add(own_motion(number, n))])
            if n % (ADDS // SHARED_FILE_ROUNDS) == 0:
                lines.append(["file", db.add_file(shared)])
    Path(out).write_text(json.dumps(lines))


def reader(location: str, out: str, go, stop) -> None:
    """Query by a fixed motion until told to stop; record each answer with its state."""
    answers = []
    probe = generate("walk", 7, n_keyframes=8)
    go.wait()
    with MotionDatabase.open(location) as db:
        while not stop.is_set() or not answers:
            try:
                hits = db.query(probe, radius=1e9).hits
                answers.append({"ids": [h.id for h in hits], "distances": [h.distance for h in hits]})
            except Exception as exc:  # noqa: BLE001 - any error is the finding
                answers.append({"error": f"{type(exc).__name__}: {exc}"})
    Path(out).write_text(json.dumps(answers))


def test_writers_and_a_reader_at_once_lose_nothing(location, tmp_path):
    shared = tmp_path / "shared-take.bvh"
    motion = generate("jump", 77, n_keyframes=10)
    write_bvh(Clip(skeleton=motion.skeleton, frame_time_s=1 / 30, rotations_deg=motion.angles_deg), shared)
    with MotionDatabase.open(location, create=True) as db:
        db.add(generate("walk", 1))  # the layout is fixed before the race
    context = multiprocessing.get_context("fork")
    go, stop = context.Event(), context.Event()
    outs = [tmp_path / f"writer-{i}.json" for i in range(WRITERS)]
    writers = [context.Process(target=writer, args=(location, i, str(shared), str(outs[i]), go)) for i in range(WRITERS)]
    watcher = context.Process(target=reader, args=(location, str(tmp_path / "reader.json"), go, stop))
    for process in writers + [watcher]:
        process.start()
    go.set()
    for process in writers:
        process.join(180)
    stop.set()
    watcher.join(60)
    assert all(p.exitcode == 0 for p in writers + [watcher]), [p.exitcode for p in writers + [watcher]]

    acknowledged = [json.loads(out.read_text()) for out in outs]
    added = [motion_id for lines in acknowledged for kind, motion_id in lines if kind == "add"]
    shared_ids = {motion_id for lines in acknowledged for kind, motion_id in lines if kind == "file"}
    assert len(added) == len(set(added)) == WRITERS * ADDS
    assert len(shared_ids) == 1  # raced by every writer, stored once, every writer told its id
    with MotionDatabase.open(location) as db:
        stored = {row.id for row in db.list()}
        assert stored == {1, *added, *shared_ids}
        # one generation step per stored motion (each add was its own transaction)
        assert db.store.generation == 1 + WRITERS * ADDS + 1
        for motion_id in added:
            record = db.get(motion_id).record
            assert len(record.codewords) > 0 and len(record.index_sequence) == len(record.times_s)
        codebooks = dict(db.store.codebooks())
    assert check_database(location).healthy

    # every answer is exact on one committed state: the distances to the motions it names
    probe = generate("walk", 7, n_keyframes=8)
    with MotionDatabase.open(location) as db:
        query = db.codebook(probe).codewords
    answers = json.loads((tmp_path / "reader.json").read_text())
    assert answers and not [a for a in answers if "error" in a]
    for answer in answers:
        assert 1 in answer["ids"] and set(answer["ids"]) <= set(codebooks)
        want = [hausdorff(query, codebooks[i]) for i in answer["ids"]]
        np.testing.assert_allclose(answer["distances"], want, rtol=1e-12)
        assert answer["distances"] == sorted(answer["distances"])


def steady_writer(location: str, out: str) -> None:
    """Add motions one transaction each until killed, acknowledging each id once committed."""
    with MotionDatabase.open(location) as db, open(out, "a") as acks:
        for n in range(10_000):
            motion_id = db.add(own_motion(9, n))
            acks.write(f"{motion_id}\n")
            acks.flush()


def test_a_writer_killed_mid_write_leaves_every_acknowledged_motion_whole(location, tmp_path):
    import os
    import signal
    import time

    with MotionDatabase.open(location, create=True) as db:
        db.add(generate("walk", 1))
    acks = tmp_path / "acks.txt"
    acks.touch()
    process = multiprocessing.get_context("fork").Process(target=steady_writer, args=(location, str(acks)))
    process.start()
    deadline = time.monotonic() + 60
    while len(acks.read_text().split()) < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
    os.kill(process.pid, signal.SIGKILL)  # most likely inside a transaction: writes never pause
    process.join(30)
    acknowledged = [int(line) for line in acks.read_text().split()]
    assert len(acknowledged) >= 5
    report = check_database(location)
    assert report.healthy, [f.message for f in report.problems]
    with MotionDatabase.open(location) as db:
        stored = {row.id for row in db.list()}
        assert set(acknowledged) <= stored and stored - set(acknowledged) - {1} <= {max(stored)}
        assert db.store.generation == len(stored)  # one step per committed add, none for the killed one
        for motion_id in stored:
            assert len(db.get(motion_id).record.codewords) > 0
        db.add(generate("run", 3))  # the killed writer's lock is gone
