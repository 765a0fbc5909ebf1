"""Processes that must not outlive their parent, and writers that must not race on a new database.

* The worker processes of ``biped add --workers N`` end when ``biped`` is killed (SIGKILL: no
  handler runs), instead of staying behind, reparented, blocked reading their queue.
* A local Ray started by a process goes with it: no process of its session survives a SIGKILL.
* An address where no Ray listens is one line of error, without Ray's own log.
* Two writers into one new database: the first motion another writer commits while a file is
  encoded for the empty database is no "layout changed" failure when its layout is the file's
  own; a layout that really differs is the file's skeleton error.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import ROOT, one_line_error, write_bvh_files

from engine import MotionDatabase
from engine.ingest import encoding
from engine.synthetic import generate

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

GONE_WITHIN_S = 30.0
"""How long the processes of a killed parent may take to go: far beyond a signal's delivery,
and beyond Ray's own checks of its parent (every 0.4 s, five times)."""

BIPED = [sys.executable, "-c", "import sys; from engine.cli import main; sys.exit(main(sys.argv[1:]))"]
"""``biped`` of this tree, run as its own process."""


def _children(pid: int) -> set[int]:
    """The processes whose parent is ``pid`` (from /proc: psutil may not be installed)."""
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                status = (entry / "status").read_text()
            except OSError:
                continue
            ppid = next((line.split()[1] for line in status.splitlines() if line.startswith("PPid:")), None)
            if ppid == str(pid):
                found.add(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, exited and not yet reaped, does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rpartition(")")[2].split()[0] != "Z"


def _wait_until(condition, seconds: float, step: float = 0.05) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(step)
    return condition()


def _reap(pids) -> list[int]:
    """Kill the processes of ``pids`` still running (what a failed test leaves behind); returns them."""
    survivors = sorted(pid for pid in pids if _alive(pid))
    for pid in survivors:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return survivors


def _environment() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}


# -- the workers of a killed `biped add --workers 2` ------------------------------------------

def _variants(folder: Path, count: int) -> list[Path]:
    """``count`` BVH files of one skeleton with distinct bytes (each its own motion, not a
    duplicate): one rendered clip with its first value of motion changed."""
    source = write_bvh_files(folder / "source", 1, seed=5)[0].read_text().splitlines(keepends=True)
    motion = next(i for i, line in enumerate(source) if line.startswith("Frame Time")) + 1
    first, _, rest = source[motion].partition(" ")
    paths = []
    for number in range(count):
        lines = list(source)
        lines[motion] = f"{float(first) + number * 1e-3:.6f} {rest}"
        path = folder / f"clip{number:03d}.bvh"
        path.write_text("".join(lines))
        paths.append(path)
    return paths


def test_the_workers_of_a_killed_parallel_add_end_with_it(tmp_path):
    files = _variants(tmp_path / "clips", 150)
    db = tmp_path / "m.db"
    subprocess.run([*BIPED, "init", str(db), "--quiet"], check=True, env=_environment())
    parent = subprocess.Popen([*BIPED, "add", str(db), *map(str, files), "--workers", "2", "--quiet"],
                              env=_environment(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert _wait_until(lambda: len(_children(parent.pid)) >= 2, 120), "the ingest never started its workers"
        workers = _children(parent.pid)
    finally:
        parent.kill()
        parent.wait()
    gone = _wait_until(lambda: not any(map(_alive, workers)), GONE_WITHIN_S)
    survivors = _reap(workers)
    assert gone, f"workers {survivors} outlived their killed parent"


# -- a second writer of a new database ---------------------------------------------------------

@pytest.fixture
def writers(location):
    """Two databases opened on one new database (a SQLite file or a PostgreSQL database): two
    writers, one process."""
    first = MotionDatabase.open(location, create=True)
    second = MotionDatabase.open(location)
    yield first, second
    second.close()
    first.close()


def _other_writer_commits_first(monkeypatch, store) -> list:
    """While a motion is encoded for the empty database, ``store()`` (the other writer) commits
    its first motion; returns the ids it stored."""
    original = encoding.EncodingTarget.encode
    stored: list = []

    def encode(self, motions, content_hashes, progress=None):
        batch = original(self, motions, content_hashes, progress)
        if self.layout is None and not stored:
            stored.append(None)  # armed once: the other writer's own encoding passes through
            stored[0] = store()
        return batch

    monkeypatch.setattr(encoding.EncodingTarget, "encode", encode)
    return stored


def test_a_file_encoded_for_the_empty_database_is_stored_under_the_layout_another_writer_fixed(
        writers, tmp_path, monkeypatch):
    first, second = writers
    files = write_bvh_files(tmp_path / "clips", 3, seed=9)
    other = _other_writer_commits_first(monkeypatch, lambda: first.add_file(files[0]))
    report = second.add_files(files[1:])
    assert other == [1]
    assert not report.failed, report.failed
    assert report.ids == [2, 3]
    assert len(second) == 3


def test_a_motion_added_for_the_empty_database_is_stored_under_the_layout_another_writer_fixed(
        writers, monkeypatch):
    first, second = writers
    other = _other_writer_commits_first(monkeypatch, lambda: first.add(generate("walk", 1, n_keyframes=8)))
    assert second.add(generate("run", 2, n_keyframes=8)) == 2
    assert other == [1] and len(second) == 2


def test_a_layout_that_really_differs_fails_the_file_with_its_skeleton_error(writers, tmp_path, monkeypatch):
    first, second = writers
    files = write_bvh_files(tmp_path / "clips", 2, seed=9)
    other = _other_writer_commits_first(monkeypatch, lambda: first.add(generate("walk", 1, n_keyframes=8)))
    report = second.add_files(files)
    assert other == [1]
    assert [file for file, _ in report.failed] == [str(f) for f in files]
    assert all("layout changed" not in line and "skeleton" in line for _, line in report.failed), report.failed
    assert len(second) == 1


# -- a local Ray goes with the process that started it -------------------------------------------

def _descendants(pid: int) -> set[int]:
    found, todo = set(), [pid]
    while todo:
        children = _children(todo.pop()) - found
        found |= children
        todo.extend(children)
    return found


STARTS_RAY = """
import sys
from indexes.sharded.cluster import connect
connect()  # what `biped query --backend sharded` does: a local Ray on this machine's CPUs
print("ready", flush=True)
sys.stdin.read()
"""


def test_no_process_of_a_local_ray_outlives_the_killed_process_that_started_it():
    pytest.importorskip("ray")
    environment = {key: value for key, value in _environment().items() if key != "RAY_ADDRESS"}
    parent = subprocess.Popen([sys.executable, "-c", STARTS_RAY], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, env=environment, text=True)
    try:
        assert parent.stdout.readline() == "ready\n", "the local Ray did not start"
        ray = _descendants(parent.pid)
    finally:
        parent.kill()
        parent.wait()
    assert len(ray) >= 2  # at least the GCS and the raylet
    gone = _wait_until(lambda: not any(map(_alive, ray)), GONE_WITHIN_S)
    survivors = _reap(ray)
    assert gone, f"Ray processes {survivors} outlived the killed process that started them"


# -- an address where no Ray listens ------------------------------------------------------------

def _free_port() -> int:
    """A loopback port that nothing listens on (bound, then let go)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_an_address_where_no_ray_listens_is_one_line_of_error(tmp_path):
    pytest.importorskip("ray")
    db = tmp_path / "m.db"
    files = write_bvh_files(tmp_path / "clips", 2)
    address = f"127.0.0.1:{_free_port()}"
    subprocess.run([*BIPED, "init", str(db), "--quiet"], check=True, env=_environment(), capture_output=True)
    run = subprocess.run([*BIPED, "add", str(db), *map(str, files), "--ray", address], capture_output=True,
                         text=True, env=_environment(), timeout=120)
    assert run.returncode != 0
    assert one_line_error(run.stderr), run.stderr
    assert f"cannot reach the Ray cluster at {address}" in run.stderr
    with MotionDatabase.open(db) as stored:
        assert len(stored) == 0
