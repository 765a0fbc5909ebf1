"""What many test files share: where things are, a database's contents as SQL, and a memory
cap for tests that feed hostile inputs."""

from __future__ import annotations

import resource
import sqlite3
from contextlib import closing
from pathlib import Path

import pytest

from bench.ingest import stored_content  # noqa: F401 - issue 18: what two ingests must agree on

ROOT = Path(__file__).resolve().parent.parent
SHARED_DATA = ROOT.parent / "shared" / "data"
BANDAI = SHARED_DATA / "bandai-namco-1" / "data"

MEMORY_HEADROOM = 2 << 30  # bytes of address space a test may add to what the process holds


def snapshot(path: Path) -> list[str]:
    """Everything the database holds, as SQL (independent of page layout)."""
    with closing(sqlite3.connect(path)) as db:
        return list(db.iterdump())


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


def bvh_library(folder: Path, count: int, seed: int = 12345) -> tuple[Path, list[Path]]:
    """A database ``folder/library.db`` of ``count`` synthetic clips written as BVH files
    (``bench.accuracy.render_synthetic``; labelled by kind), and the files: what a server test
    serves, with real source files to download."""
    from bench.accuracy import render_synthetic
    from engine.cli import main

    files = render_synthetic(folder / "clips", count, seed=seed)
    db = folder / "library.db"
    assert main(["init", str(db), "--quiet"]) == 0
    assert main(["add", str(db), *map(str, files), "--label-pattern", r"synthetic_([a-z_]+?)_", "--quiet"]) == 0
    return db, files


def kill_shard(actor) -> None:
    """Stop a shard's Ray actor and wait until it is dead (``ray.kill`` returns before it is)."""
    import time

    import ray

    ray.kill(actor)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            ray.get(actor.held_counts.remote(), timeout=5)
        except (ray.exceptions.RayActorError, ray.exceptions.GetTimeoutError):
            return
        except ray.exceptions.RayTaskError:  # alive, without an index: not dead yet
            pass
        time.sleep(0.05)
    raise AssertionError("the shard did not die")
