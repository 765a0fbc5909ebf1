"""Ctrl-C (SIGINT) in the middle of a parallel ``biped add`` keeps what was committed,
says so in one line, leaves no worker running and no half-stored motion (``biped check``)."""

import os
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import closing
from pathlib import Path

import pytest
from support import BANDAI, ROOT

STARTED_S = 60.0  # time allowed for the first commits on a machine shared with other work


def biped(*argv, **options) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, "-m", "engine.cli", *map(str, argv)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **options)


def stored(path: Path) -> list[tuple[int, str]]:
    with closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5)) as db:
        return db.execute("SELECT number_animation, file_animation FROM animation ORDER BY 1").fetchall()


def children(pid: int) -> set[int]:
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                found.add(int(stat.parent.name))
        except (OSError, IndexError, ValueError):
            continue
    return found


@pytest.mark.skipif(not BANDAI.is_dir(), reason="needs ../shared/data/bandai-namco-1")
def test_sigint_keeps_the_committed_files_and_stops_the_workers(tmp_path):
    path = tmp_path / "m.db"
    assert biped("init", path).wait() == 0
    files = sorted(BANDAI.glob("*.bvh"))
    run = biped("add", path, *files, "--workers", "2")
    deadline = time.monotonic() + STARTED_S
    workers: set[int] = set()
    while time.monotonic() < deadline:
        workers |= children(run.pid)
        if len(workers) >= 2 and len(stored(path)) >= 3:
            break
        time.sleep(0.05)
    assert run.poll() is None, "the ingest ended before it could be interrupted"
    run.send_signal(signal.SIGINT)
    out, err = run.communicate(timeout=60)
    assert run.returncode == 130, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("biped: interrupted: kept the ") and "Traceback" not in err
    kept = stored(path)
    assert f"kept the {len(kept)} motion(s) added (ids 1..{len(kept)}); {len(files) - len(kept)} file(s) not added" \
        in lines[0]
    assert 3 <= len(kept) < len(files)
    assert kept == [(i, str(f)) for i, f in enumerate(files[:len(kept)], start=1)]  # the first files, in order
    time.sleep(0.2)
    assert not [pid for pid in workers if Path(f"/proc/{pid}").exists()], "a worker outlived the ingest"
    check = biped("check", path)
    report, problems = check.communicate(timeout=120)
    assert check.returncode == 0 and "healthy" in report, report + problems
