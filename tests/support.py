"""What many test files share: where things are, a database's contents as SQL, and a memory
cap for tests that feed hostile inputs."""

from __future__ import annotations

import resource
import sqlite3
from contextlib import closing
from pathlib import Path

import pytest

from bench.ingest import stored_content  # noqa: F401 - what two ingests must agree on

ROOT = Path(__file__).resolve().parent.parent
SHARED_DATA = ROOT.parent / "shared" / "data"
BANDAI = SHARED_DATA / "bandai-namco-1" / "data"

MEMORY_HEADROOM = 2 << 30  # bytes of address space a test may add to what the process holds


def snapshot(path: Path) -> list[str]:
    """Everything the database holds, as SQL (independent of page layout)."""
    with closing(sqlite3.connect(path)) as db:
        return list(db.iterdump())


#: What each older SQLite schema lacks of today's (engine/store/sqlite.py counts the versions):
#: the statements that take it out of a file of the next version.
_OLDER_SCHEMA = {
    3: ["DROP TABLE source", "DROP INDEX animation_by_hash",  # schema 4: kept files, unique hash
        "CREATE INDEX animation_by_hash ON animation(content_hash)"],
    2: ["DROP TABLE motion_window", "DELETE FROM meta WHERE key = 'window_digest'"],  # schema 3: windows
    1: ["DROP TABLE rig"],  # schema 2: rigs
}


def older_schema_file(path: Path, version: int, motions) -> list[int]:
    """A SQLite motion database holding ``motions`` as schema ``version`` (1, 2 or 3) left it:
    made today, then with every later schema's additions taken out, newest first, and marked
    with that version (what the older code wrote; migrations are tested from it). Returns the ids."""
    from engine import MotionDatabase

    with MotionDatabase.open(path, create=True) as db:
        ids = db.add_many(motions)
    with closing(sqlite3.connect(path)) as raw:
        for step in sorted(_OLDER_SCHEMA, reverse=True):
            if step >= version:
                for statement in _OLDER_SCHEMA[step]:
                    raw.execute(statement)
        raw.execute(f"PRAGMA user_version = {int(version)}")
        raw.commit()
    return ids



# -- a fork server with the engine imported (tests/robustness: crash and concurrency) ----------
FORK_PRELOAD = ["engine.database", "engine.synthetic", "engine.database.check", "indexes.backends.fastscan",
                "indexes.backends.kdtree", "indexes.backends.rtree_index", "indexes.backends.faiss_index"]
"""What the fork server imports once, so a forked run costs milliseconds, not an interpreter start."""


def fork_context():
    """A fork-server context whose server has the engine imported (one thread per BLAS)."""
    import multiprocessing
    import os

    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(FORK_PRELOAD)
    saved = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    os.environ.update({k: "1" for k in saved})
    try:
        from multiprocessing import forkserver
        forkserver.ensure_running()
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    return context


# -- docs/cli.md against the parsers (tests/test_docs.py, tests/cli/test_documented_flags.py) ---
def cli_subcommands():
    """(program, command, its option strings) for every sub-command of ``biped`` and ``bench``."""
    import argparse

    from bench.cli import build_parser as bench_parser
    from engine.cli import build_parser as biped_parser

    found = []
    for prog, parser in (("biped", biped_parser()), ("bench", bench_parser())):
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        for name, sub in action.choices.items():
            flags = {o for a in sub._actions for o in a.option_strings if o not in ("-h", "--help")}
            found.append((prog, name, flags))
    return found


def cli_sections() -> dict[str, str]:
    """Text of each ``## `prog command` `` section of docs/cli.md, by heading."""
    import re

    text = (ROOT / "docs" / "cli.md").read_text()
    parts = re.split(r"^## ", text, flags=re.M)
    return {part.split("\n", 1)[0].strip(): part for part in parts[1:]}


def table_flags(section: str) -> set[str]:
    """Flags named in the first cell of the section's table rows: | `--flag ARG` | ..."""
    import re

    flags = set()
    for cell in re.findall(r"^\|\s*([^|]*)\|", section, flags=re.M):
        flags.update(re.findall(r"`(-{1,2}[a-zA-Z][\w-]*)", cell))
    return flags


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    """``biped ARGV`` in this process: exit code, stdout, stderr."""
    from engine.cli import main

    try:
        code = main([str(a) for a in argv])
    except SystemExit as stop:
        code = stop.code
    out, err = capsys.readouterr()
    return code, out, err


TINY_ASF = b""":version 1.10
:name tiny
:units
  mass 1.0
  length 0.5
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name upper
     direction 0 1 0
     length 2
     axis 0 0 0 XYZ
     dof rx rz
     limits (-90 90)
            (-45 45)
  end
  begin
     name lower
     direction 0 1 0
     length 1
     axis 0 0 90 XYZ
     dof rx
  end
:hierarchy
  begin
    root upper
    upper lower
  end
"""
"""A two-bone ASF skeleton (units, a root, dof, limits, a hierarchy) for AMC tests; its
line numbers are quoted by the reader tests' expected errors."""


MILKSHAPE_MATERIAL = """Materials: 1
"skin"
0.2 0.2 0.2 1.0
0.8 0.8 0.8 1.0
0 0 0 1
0 0 0 1
0.0
1.0
""
""
"""
"""A Milkshape materials section (ambient, diffuse, specular, emissive, shininess,
transparency, two texture names) for readers to read past."""


def assert_every_prefix_reads_or_is_refused(read, data: bytes) -> None:
    """Every truncation of ``data`` either parses or raises the reader's FormatError: a cut
    file never escapes as another exception."""
    from engine.errors import FormatError

    for end in range(len(data)):
        try:
            read(data[:end])
        except FormatError:
            pass


def files_beside(path: Path) -> dict[str, bytes]:
    """The bytes of the database file and of every file named after it (index files, logs)."""
    return {f.name: f.read_bytes() for f in sorted(path.parent.iterdir()) if f.name.startswith(path.name)}


def address_space_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    raise OSError("no VmSize in /proc/self/status")


@pytest.fixture(autouse=True)
def memory_cap():
    """Cap this process's address space for the test (Linux; elsewhere no cap). Autouse in
    every module that imports it."""
    try:
        limit = address_space_bytes() + MEMORY_HEADROOM
    except OSError:
        yield
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (limit if hard == resource.RLIM_INFINITY else min(limit, hard), hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


# -- a throwaway PostgreSQL cluster --------------------------------------------------------
REQUIRE_POSTGRES = "BIPED_REQUIRE_POSTGRES"
"""Set to 1 (CI does) and missing PostgreSQL binaries fail the tests that need them instead of
skipping them."""
from bench.postgres_cluster import (POSTGRES_PASSWORD, POSTGRES_USER, PostgresCluster,  # noqa: E402,F401
                                    free_loopback_port, postgres_binaries)


def store_contents(location) -> list:
    """Everything a store holds, table by table in key order (the SQL dump of a SQLite file;
    every row of every table of a PostgreSQL database): equal before and after means unchanged."""
    if not str(location).startswith("postgresql://"):
        return snapshot(Path(location))
    import psycopg

    tables = ("biped_schema", "skeleton", "animation", "codebook", "representation", "meta", "rig", "motion_window",
              "source")
    with psycopg.connect(str(location)) as db:
        return [(table, db.execute(f"SELECT * FROM {table} ORDER BY 1, 2").fetchall()) for table in tables
                if db.execute("SELECT to_regclass(%s) IS NOT NULL", (table,)).fetchone()[0]]
def long_take(kinds: list[str], seed: int, name: str = ""):
    """Issue 16: one long motion made of generated clips of ``kinds`` played one after another
    (each clip's keyframes shifted to follow the previous one by its mean keyframe gap)."""
    import numpy as np

    from engine.motion import Motion
    from engine.synthetic import generate

    clips = [generate(kind, seed * 100 + number) for number, kind in enumerate(kinds)]
    times, angles, start = [], [], 0.0
    for clip in clips:
        local = clip.times_s - clip.times_s[0]
        times.append(start + local)
        angles.append(clip.angles_deg)
        start += float(local[-1]) + float(np.mean(np.diff(local)))
    return Motion(skeleton=clips[0].skeleton, times_s=np.concatenate(times), angles_deg=np.vstack(angles),
                  name=name or f"take-{seed}", label="+".join(kinds))


def bvh_library(folder: Path, count: int, seed: int = 12345, location: str | None = None) -> tuple[str | Path, list[Path]]:
    """A database of ``count`` synthetic clips written as BVH files (``bench.accuracy.render_synthetic``;
    labelled by kind), and the files: what a server test serves, with real source files to
    download. The database is ``folder/library.db``, or the empty one at ``location`` (a
    PostgreSQL URL)."""
    from bench.accuracy import render_synthetic
    from engine.cli import main

    files = render_synthetic(folder / "clips", count, seed=seed)
    db = location or folder / "library.db"
    assert main(["init", str(db), "--quiet"]) == 0
    assert main(["add", str(db), *map(str, files), "--label-pattern", r"synthetic_([a-z_]+?)_", "--quiet"]) == 0
    return db, files


def kill_shard(actor) -> None:
    """Stop a shard's Ray actor and wait until its process is gone: ``ray.kill`` returns before
    it is, and Ray reports the actor dead while its process may still answer on its line."""
    import os
    import time

    import ray

    pid = ray.get(actor.pid.remote())
    ray.kill(actor)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as stat:
                if stat.read().rpartition(")")[2].split()[0] == "Z":  # exited, not yet reaped
                    return
        except FileNotFoundError:
            return
        time.sleep(0.05)
    raise AssertionError("the shard did not die")


def cli_run(*argv) -> tuple[int, str, str]:
    """``biped ARGV`` in this process: (exit code, stdout, stderr)."""
    import contextlib
    import io

    from engine.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as stop:
            code = stop.code
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module", name="clips")
def dense_clips(tmp_path_factory) -> list[Path]:
    """Five dense BVH files of generated clips (a fixture named ``clips``)."""
    from bench.accuracy import render_synthetic

    return render_synthetic(tmp_path_factory.mktemp("clips"), 5, seed=11)


def one_line_error(err: str) -> bool:
    """Whether ``err`` is the CLI's one-line error and nothing else."""
    return err.count("\n") == 1 and err.startswith("biped: error: ")


def write_bvh_files(folder: Path, count: int = 3, seed: int = 7) -> list[Path]:
    """``count`` synthetic clips rendered as BVH files into ``folder``."""
    from bench.accuracy import render_synthetic

    return render_synthetic(folder, count, seed=seed)
