"""What many test files share: where things are, a database's contents as SQL, and a memory
cap for tests that feed hostile inputs."""

from __future__ import annotations

import resource
import sqlite3
from contextlib import closing
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED_DATA = ROOT.parent / "shared" / "data"
BANDAI = SHARED_DATA / "bandai-namco-1" / "data"

MEMORY_HEADROOM = 2 << 30  # bytes of address space a test may add to what the process holds


def snapshot(path: Path) -> list[str]:
    """Everything the database holds, as SQL (independent of page layout)."""
    with closing(sqlite3.connect(path)) as db:
        return list(db.iterdump())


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


# -- a throwaway PostgreSQL cluster (issue 17) --------------------------------------------------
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

    tables = ("biped_schema", "skeleton", "animation", "codebook", "representation", "meta", "rig", "source")
    with psycopg.connect(str(location)) as db:
        return [(table, db.execute(f"SELECT * FROM {table} ORDER BY 1, 2").fetchall()) for table in tables]
