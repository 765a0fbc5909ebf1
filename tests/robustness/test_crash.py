"""Crash safety, by fault injection: ingests and index saves killed with SIGKILL at random
moments, then the database and its index files are inspected.

Each run is a fresh process (forked from a ``multiprocessing`` fork server that has the
engine imported, so a run costs milliseconds, not an interpreter start) executing a small
ingest or save script, killed after a random delay. A database is reused across runs (15
kills in a row), so every run starts from the state the previous kill left. After each kill:

* ``PRAGMA integrity_check`` is ``ok`` and the foreign keys hold;
* the database holds only whole motions (state vectors, codebook row, codewords numbered
  0..n-1, index sequence of the right length and range), no orphan rows, and
  :func:`engine.database.check.check_database` finds no problem (in the save test, every fourth kill);
* nothing committed is lost: every batch the script logged as committed is stored, and the
  batch the kill interrupted is stored entirely or not at all;
* the index each back-end opens with is exactly the database's codebooks, whether it was
  loaded from its file (current) or detected as stale and rebuilt; an index file is never
  torn (a kill during a save leaves the old file or the new one, both whole).

The counts are printed (``pytest -rP tests/robustness/test_crash.py``) and recorded in docs/robustness.md.
"""

from __future__ import annotations

import os
import random
import signal
import sqlite3
import sys
import time
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest

import engine.database.check.index_files
from engine import MotionDatabase, Settings
from engine.database.check import check_database
from engine.database.index_cache import index_files, leftover_files
from engine.store import SQLiteStore, pack_array, unpack_array
from support import fork_context
from indexes.persist import read_index_file
from indexes.registry import backend_class

pytestmark = pytest.mark.skipif(sys.platform == "win32" or not hasattr(signal, "SIGKILL"),
                                reason="needs POSIX processes and SIGKILL")

INGEST_KILLS = 60
KILLS_PER_DATABASE = 15  # one database takes this many kills in a row (then a fresh one: keeps rebuilds cheap)
RUNS_PER_BACKEND = 5     # consecutive runs share a back-end, so its index file is often current
SAVE_KILLS = 50  # kills that land inside an index save
DIM = 36         # the synthetic biped's angles

def usable_backends() -> list[str]:
    names = []
    for name in ("fastscan", "kdtree", "rtree", "faiss"):
        try:
            backend_class(name)
            names.append(name)
        except Exception:  # a back-end whose library is missing is skipped, not tested
            pass
    return names


# The scripts the killed processes run (exec'd with DB, LOG, READY and their parameters).
INGEST_SCRIPT = '''
import os
from engine import MotionDatabase, Settings
from engine.synthetic import KINDS, generate

log = os.open(LOG, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
def note(text):
    os.write(log, (text + "\\n").encode())

db = MotionDatabase.open(DB, Settings(backend=BACKEND))
note("ready")
READY.set()
seed, round_ = START, 0
while True:
    round_ += 1
    size = 3 if round_ % 4 == 0 else 1          # now and then a batch: all or none
    batch = [generate(KINDS[s % 4], s, n_keyframes=8 + s % 9) for s in range(seed, seed + size)]
    seed += size
    note("begin " + " ".join(m.name for m in batch))
    ids = db.add_many(batch)
    note("commit " + " ".join(f"{i}={m.name}" for i, m in zip(ids, batch)))
    if round_ % 5 == 0:
        note("save")
        db.save_index()
        note("saved")
'''

SAVE_SCRIPT = '''
import os
from engine import MotionDatabase, Settings
from engine.synthetic import generate

log = os.open(LOG, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
def note(text):
    os.write(log, (text + "\\n").encode())

db = MotionDatabase.open(DB, Settings(backend=BACKEND))
extra = generate("jump", SEED, n_keyframes=8)
note("ready")
READY.set()
round_ = 0
while True:
    round_ += 1
    if round_ % 8 == 2:  # now and then a write, so files of older generations are saved too
        found = db.find(extra)
        db.add(extra) if found is None else db.remove(found)
    db.index_cache.dirty = True  # save again although nothing changed: the save is what is killed
    note("save")
    db.save_index()
    note("saved")
'''


def run_and_kill(context, script: str, delay_s: float, *, wait_ready: bool, after_line: str | None = None,
                 **params) -> list[str]:
    """Start ``script`` in a new process, SIGKILL it ``delay_s`` after it is ready (or after
    it started; with ``after_line``, after it next logged that line), wait for it to be gone,
    and return the lines it logged."""
    log = Path(params["LOG"])
    log.unlink(missing_ok=True)
    ready = context.Event()
    process = context.Process(target=exec, args=(script, {"__name__": "__killed__", "READY": ready, **params}),
                              daemon=True)
    process.start()
    if wait_ready and not ready.wait(timeout=60):
        process.kill()
        pytest.fail(f"the script did not get ready: {log.read_text() if log.exists() else 'no log'}")
    if after_line is not None:  # aim at a stretch of the script rather than at a moment after it started
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not log.read_text().endswith(after_line + "\n"):
            time.sleep(0.0002)
    time.sleep(delay_s)
    os.kill(process.pid, signal.SIGKILL)
    process.join(timeout=60)
    assert process.exitcode == -signal.SIGKILL, f"the script ended by itself ({process.exitcode}): {log.read_text()}"
    return log.read_text().splitlines() if log.exists() else []


def blob_size(dtype: str, shape: tuple[int, ...]) -> int:
    return len(pack_array(np.zeros(shape, dtype=dtype)))


def stored_motions(path: Path, seen: set[int] | None = None) -> tuple[dict[str, int], dict[int, np.ndarray]]:
    """Independent of engine.database.check: assert SQLite integrity and that every stored motion is
    whole (row counts, codeword numbering and array sizes for all; dtypes, shapes and index
    ranges decoded for the motions not in ``seen``), with no orphan rows. Returns name -> id
    and id -> codewords."""
    seen = set() if seen is None else seen
    with closing(sqlite3.connect(path)) as db:
        assert db.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        assert db.execute("PRAGMA foreign_key_check").fetchall() == []
        for table in ("codebook", "representation"):
            orphans = db.execute(f"SELECT count(*) FROM {table} WHERE number_animation NOT IN"
                                 " (SELECT number_animation FROM animation)").fetchone()[0]
            assert orphans == 0, f"{orphans} orphan {table} rows"
        rows = db.execute(
            "SELECT a.number_animation, a.name, a.n_keyframes, length(a.keyframe_times), length(a.state_vectors),"
            " c.n_codewords, length(c.index_sequence), count(r.number_representation), min(r.number_representation),"
            " max(r.number_representation), sum(length(r.codeword)) FROM animation a"
            " LEFT JOIN codebook c USING (number_animation) LEFT JOIN representation r USING (number_animation)"
            " GROUP BY a.number_animation").fetchall()
        names = {}
        for motion_id, name, n_keyframes, times, vectors, n_codewords, sequence, count, first, last, words in rows:
            assert n_codewords is not None, f"motion {motion_id} has no codebook"
            assert (count, first, last) == (n_codewords, 0, n_codewords - 1), f"motion {motion_id} lacks codewords"
            assert times == blob_size("<f8", (n_keyframes,)) and vectors == blob_size("<f8", (n_keyframes, DIM))
            assert sequence == blob_size("<i4", (n_keyframes,))
            assert words == n_codewords * blob_size("<f4", (DIM,))
            names[name] = motion_id
        codebooks: dict[int, list] = {}
        for motion_id, blob in db.execute("SELECT number_animation, codeword FROM representation"
                                          " ORDER BY number_animation, number_representation"):
            codebooks.setdefault(motion_id, []).append(unpack_array(blob))
        for motion_id in set(codebooks) - seen:
            vectors, sequence = db.execute(
                "SELECT a.state_vectors, c.index_sequence FROM animation a JOIN codebook c USING (number_animation)"
                " WHERE number_animation = ?", (motion_id,)).fetchone()
            state, assignment = unpack_array(vectors), unpack_array(sequence)
            assert state.dtype == np.float64 and np.all(np.isfinite(state))
            assert assignment.dtype == np.int32 and assignment.shape == state.shape[:1]
            assert 0 <= assignment.min() and assignment.max() < len(codebooks[motion_id])
            assert all(c.dtype == np.float32 and c.shape == (DIM,) for c in codebooks[motion_id])
    return names, {m: np.stack(c) for m, c in codebooks.items()}


def assert_index_matches(path: Path, backend: str, codebooks: dict[int, np.ndarray]) -> str:
    """Open with ``backend``: its index must hold exactly the database's codebooks."""
    with MotionDatabase.open(path, Settings(backend=backend)) as db:
        status = db.index_status
        held = {int(i): db.index.codewords(int(i)) for i in db.index.motion_ids()} if db.index else {}
    assert status in ("loaded", "built", "rebuilt", "empty")
    assert held.keys() == codebooks.keys()
    assert all(np.array_equal(held[i], codebooks[i]) for i in held)
    return status


def assert_check_finds_no_problem(path: Path) -> list[str]:
    report = check_database(path)
    assert report.healthy, [f.message for f in report.problems]
    assert all(f.kind in ("index", "leftover") for f in report.findings), report.findings
    return [f.message for f in report.findings]


def committed_names(lines: list[str]) -> tuple[list[str], list[str]]:
    """(names logged as committed, names of the batch the kill interrupted)."""
    committed, pending = [], []
    for line in lines:
        kind, _, rest = line.partition(" ")
        if kind == "begin":
            pending = rest.split()
        elif kind == "commit":
            committed += [item.split("=", 1)[1] for item in rest.split()]
            pending = []
    return committed, pending


def test_killed_ingests_leave_only_whole_motions_and_lose_nothing(tmp_path):
    context = fork_context()
    backends = usable_backends()
    rng = random.Random(20240507)
    counts = {"kills": 0, "during open": 0, "inside a write": 0, "inside an index save": 0,
              "batches interrupted and absent": 0, "batches interrupted but committed": 0,
              "index loaded": 0, "index rebuilt": 0}
    committed_in_all = 0
    pace = 1.0  # the scale of the delays after ready
    for run in range(INGEST_KILLS):
        if run % KILLS_PER_DATABASE == 0:
            committed_in_all += len(every_commit) if run else 0
            path = tmp_path / f"killed-{run // KILLS_PER_DATABASE}.db"
            MotionDatabase.open(path, create=True).close()
            every_commit: dict[str, int] = {}
            seen: set[int] = set()
        backend = backends[run // RUNS_PER_BACKEND % len(backends)]
        early = rng.random() < 0.15  # some kills land while the process opens the database
        lines = run_and_kill(context, INGEST_SCRIPT, rng.uniform(0, 0.06) if early else rng.uniform(0, 0.15) * pace,
                             wait_ready=not early, DB=str(path), LOG=str(tmp_path / "run.log"),
                             BACKEND=backend, START=1000 * (run + 1))
        if not early:  # follow the machine's speed: a loaded one needs longer delays to reach its writes
            commits = sum(line.startswith("commit") for line in lines)
            pace = min(16.0, pace * 2) if commits == 0 else max(1.0, pace / 2) if commits >= 3 else pace
        counts["kills"] += 1
        if "ready" not in lines:
            counts["during open"] += 1
        elif lines[-1].startswith("begin"):
            counts["inside a write"] += 1
        elif lines[-1] == "save":
            counts["inside an index save"] += 1

        names, codebooks = stored_motions(path, seen)
        seen = set(codebooks)
        committed, pending = committed_names(lines)
        for name in committed:
            every_commit[name] = run
        lost = [name for name in every_commit if name not in names]
        assert not lost, f"run {run}: committed motions lost: {lost}"
        stored_pending = [name for name in pending if name in names]
        assert stored_pending in ([], pending), f"run {run}: batch {pending} half stored: {stored_pending}"
        if pending:
            counts["batches interrupted but committed" if stored_pending else "batches interrupted and absent"] += 1
            for name in stored_pending:
                every_commit[name] = run
        assert set(names) == set(every_commit), "a motion no script committed is stored"

        assert_check_finds_no_problem(path)
        status = assert_index_matches(path, backend, codebooks)
        counts["index loaded" if status == "loaded" else "index rebuilt"] += status in ("loaded", "rebuilt")
        if run % KILLS_PER_DATABASE == KILLS_PER_DATABASE - 1:  # every back-end, each from its own (maybe stale) file
            for other in backends:
                assert_index_matches(path, other, codebooks)
    committed_in_all += len(every_commit)
    assert committed_in_all > INGEST_KILLS  # the kills did not all land before the first write
    assert counts["inside a write"] >= INGEST_KILLS // 4
    print(f"crash safety: {counts['kills']} SIGKILLs survived during ingest ({committed_in_all} motions committed"
          f" in all); {counts}; back-ends {backends}")


def test_killed_index_saves_never_leave_a_torn_file(tmp_path, monkeypatch):
    from engine.synthetic import generate_many

    context = fork_context()
    backends = usable_backends()
    path = tmp_path / "saves.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add_many(generate_many(24, seed=5))
    rng = random.Random(7)
    counts = {"kills": 0, "inside an index save": 0, "file loaded": 0, "file stale, rebuilt": 0, "no file yet, built": 0}
    attempts = 0
    while counts["inside an index save"] < SAVE_KILLS:
        attempts += 1
        # a bound on tries, not on luck: half the kills are aimed at a save (a random moment of
        # the few milliseconds after the script logged "save"), the rest land anywhere after ready
        # (inside the writes too, which leave saved files stale)
        assert attempts <= 6 * SAVE_KILLS, f"too few kills landed inside a save: {counts}"
        backend = backends[attempts % len(backends)]
        aimed = rng.random() < 0.5
        lines = run_and_kill(context, SAVE_SCRIPT, rng.uniform(0.0, 0.004) if aimed else rng.uniform(0.002, 0.06),
                             wait_ready=True, after_line="save" if aimed else None,
                             DB=str(path), LOG=str(tmp_path / "save.log"), BACKEND=backend, SEED=attempts % 3)
        counts["kills"] += 1
        counts["inside an index save"] += lines[-1] == "save"

        with closing(SQLiteStore.open(path)) as store:  # the database itself is the ingest test's subject
            codebooks, current = dict(store.codebooks()), [store.database_id, str(store.generation)]
        file = index_files(path).get(backend)
        stale = False
        if file is not None:  # checksum and structure: never torn, whatever the kill hit
            backend_class(backend).load(file)
            stale = read_index_file(file)[0]["token"].split(":")[:2] != current
        if attempts % 4 == 0:
            notes = assert_check_finds_no_problem(path)
            assert not any("corrupt" in note for note in notes), notes
            assert stale == any("stale" in note and f".{backend}.index" in note for note in notes)
        status = assert_index_matches(path, backend, codebooks)
        expected = "built" if file is None else "rebuilt" if stale else "loaded"
        assert status == expected, (status, expected)
        counts[{"built": "no file yet, built", "rebuilt": "file stale, rebuilt", "loaded": "file loaded"}[status]] += 1

    leftovers = leftover_files(path)
    monkeypatch.setattr(engine.database.check.index_files, "LEFTOVER_AGE_S", 0.0)
    report = check_database(path, repair=True)
    assert report.healthy and not leftover_files(path)
    assert sum("interrupted index save" in action for action in report.actions) == len(leftovers)
    print(f"crash safety: {counts['kills']} SIGKILLs during index saves, {counts['inside an index save']} inside"
          f" the save call; {counts}; {len(leftovers)} temporary files left, removed by check --repair;"
          f" back-ends {backends}")
