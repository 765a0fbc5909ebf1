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
POSTGRES_USER = "biped"
POSTGRES_PASSWORD = "s3cret-for-tests"  # a throwaway cluster's, on loopback only


def postgres_binaries() -> Path | None:
    """The folder holding ``initdb`` and ``pg_ctl``: on PATH, else the newest
    ``/usr/lib/postgresql/*/bin``; None when neither has them."""
    import shutil

    found = shutil.which("initdb")
    if found and shutil.which("pg_ctl"):
        return Path(found).parent
    candidates = sorted(Path("/usr/lib/postgresql").glob("*/bin"),
                        key=lambda p: int(p.parent.name) if p.parent.name.isdigit() else 0)
    for folder in reversed(candidates):
        if (folder / "initdb").exists() and (folder / "pg_ctl").exists():
            return folder
    return None


def free_loopback_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class PostgresCluster:
    """A cluster made with ``initdb`` in a temporary folder and run with ``pg_ctl`` on a free
    loopback port (its unix socket in the folder too), password login on TCP. As root (initdb
    refuses root) the cluster belongs to an unprivileged user (``postgres``, else ``nobody``)
    and its commands run through ``runuser``."""

    def __init__(self, binaries: Path) -> None:
        import os
        import pwd
        import tempfile

        self.binaries = binaries
        self.root = Path(tempfile.mkdtemp(prefix="biped-pg-"))
        self.owner = None
        if os.geteuid() == 0:
            for name in ("postgres", "nobody"):
                try:
                    entry = pwd.getpwnam(name)
                except KeyError:
                    continue
                self.owner = name
                os.chown(self.root, entry.pw_uid, entry.pw_gid)
                break
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        self.port = free_loopback_port()

    def _run(self, *argv: str) -> None:
        import subprocess

        command = [str(self.binaries / argv[0]), *argv[1:]]
        if self.owner is not None:
            command = ["runuser", "-u", self.owner, "--", *command]
        done = subprocess.run(command, capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            log = self.log.read_text(errors="replace")[-2000:] if self.log.exists() else ""
            raise RuntimeError(f"{' '.join(argv[:1])} failed ({done.returncode}): {done.stderr.strip()} {log}")

    def start(self) -> None:
        import os
        import pwd

        secret = self.root / "password"
        secret.write_text(POSTGRES_PASSWORD + "\n")
        if self.owner is not None:
            entry = pwd.getpwnam(self.owner)
            os.chown(secret, entry.pw_uid, entry.pw_gid)
        self._run("initdb", "-D", str(self.data), "-U", POSTGRES_USER, f"--pwfile={secret}", "--auth-local=trust",
                  "--auth-host=scram-sha-256", "-E", "UTF8", "--no-sync", "--locale=C")
        # fsync off: a throwaway cluster (a crash loses nothing a test keeps)
        options = f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.root} -c fsync=off -c max_connections=60"
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-w", "-t", "60", "-o", options, "start")

    def stop(self) -> None:
        import shutil

        try:
            if (self.data / "postmaster.pid").exists():
                self._run("pg_ctl", "-D", str(self.data), "-m", "fast", "-w", "stop")
        finally:
            shutil.rmtree(self.root, ignore_errors=True)

    def url(self, database: str = "postgres", *, password: str | None = POSTGRES_PASSWORD,
            user: str = POSTGRES_USER) -> str:
        secret = f":{password}" if password else ""
        return f"postgresql://{user}{secret}@127.0.0.1:{self.port}/{database}"

    def create_database(self) -> str:
        """A new empty database; its URL."""
        import uuid

        import psycopg

        name = f"t_{uuid.uuid4().hex[:16]}"
        with psycopg.connect(self.url(), autocommit=True) as admin:
            admin.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def drop_database(self, url: str) -> None:
        import psycopg

        name = url.rsplit("/", 1)[1]
        with psycopg.connect(self.url(), autocommit=True) as admin:
            admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def store_contents(location) -> list:
    """Everything a store holds, table by table in key order (the SQL dump of a SQLite file;
    every row of every table of a PostgreSQL database): equal before and after means unchanged."""
    if not str(location).startswith("postgresql://"):
        return snapshot(Path(location))
    import psycopg

    tables = ("biped_schema", "skeleton", "animation", "codebook", "representation", "meta", "rig", "source")
    with psycopg.connect(str(location)) as db:
        return [(table, db.execute(f"SELECT * FROM {table} ORDER BY 1, 2").fetchall()) for table in tables]
