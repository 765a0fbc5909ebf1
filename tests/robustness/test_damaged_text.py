"""A damaged database is read, told and mended without loss where it can be.

One stored text value that is not UTF-8 never makes a read fail (it is shown escaped), ``check``
names the motion and column and ``--repair`` mends that one row; a killed repair leaves no
backup that looks complete; a motion whose state vectors are damaged is rebuilt from its source
file when that still hashes the same; a damaged index b-tree is rebuilt (REINDEX); a damaged
file is not answered with "see what is damaged with: biped check"; a missing write-ahead log
beside its shared-memory file is named as such; a PostgreSQL writer reconnects after a restart.
"""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
from contextlib import closing
from pathlib import Path

import pytest

from engine import MotionDatabase
from engine.database.check import check_database
from engine.errors import CorruptDatabaseError
from engine.synthetic import generate, generate_many
from support import cli_run, one_line_error

N = 6


@pytest.fixture
def library(tmp_path) -> Path:
    """A new database of a few generated motions."""
    path = tmp_path / "library.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add_many(generate_many(N, seed=1))
    return path


def sql(path: Path, statement: str, params: tuple = ()) -> list[tuple]:
    with closing(sqlite3.connect(path)) as db, db:
        return db.execute(statement, params).fetchall()


def rows_of(path: Path, but: int) -> list[tuple]:
    """Every ``animation`` row (as bytes) of the motions other than ``but``."""
    return sql(path, "SELECT number_animation, CAST(name AS BLOB), CAST(label AS BLOB), file_animation, added_at,"
                     " state_vectors FROM animation WHERE number_animation != ? ORDER BY 1", (but,))


# -- text that is not UTF-8 ------------------------------------------------------------------------
@pytest.mark.parametrize("column", ["label", "name", "added_at", "file_animation"])
def test_one_byte_that_is_not_utf8_is_read_shown_found_and_mended(library, column):
    sql(library, f"UPDATE animation SET {column} = CAST(x'41c3' AS TEXT) WHERE number_animation = 5")
    with MotionDatabase.open(library) as db:  # every read works, the damaged value shown escaped
        shown = {row.id: row for row in db.list()}
        assert len(shown) == N
        assert "A\\xc3" in (shown[5].name, shown[5].label, shown[5].file, shown[5].added_at)
        assert db.query(generate("walk", seed=7), k=3).hits
        db.info()
    others = rows_of(library, 5)
    report = check_database(library)
    assert not report.healthy
    (finding,) = report.problems
    assert finding.motion_id == 5 and column in finding.message and "UTF-8" in finding.message
    repaired = check_database(library, repair=True)
    assert repaired.healthy and repaired.backup is None
    assert rows_of(library, 5) == others  # no other motion touched
    (value,) = sql(library, f"SELECT {column} FROM animation WHERE number_animation = 5")[0]
    assert value == (b"A\xc3" if column == "file_animation" else "A\\xc3")  # a path keeps its bytes
    assert check_database(library).healthy


def test_text_that_is_not_utf8_in_the_cli(library):
    sql(library, "UPDATE animation SET label = CAST(x'c3' AS TEXT) WHERE number_animation = 5")
    code, out, err = cli_run("list", library)
    assert code == 0 and "\\xc3" in out, err
    code, out, err = cli_run("check", library)
    assert code != 0 and "motion 5: its label is not valid UTF-8" in out + err
    code, out, err = cli_run("check", library, "--repair")
    assert code == 0, out + err


# -- a killed repair -------------------------------------------------------------------------------
_KILLED_IN_BACKUP = """
import os, signal, sys
from engine.store import sqlite
from engine.database.check import check_database

def killed(self, target):
    with open(target, "wb") as half:
        half.write(b"SQLite format 3\\0")  # the first bytes of the copy, then the kill
    open(str(target) + "-journal", "wb").close()
    os.kill(os.getpid(), signal.SIGKILL)

sqlite.SQLiteStore.repair_backup = killed
check_database(sys.argv[1], repair=True)
"""


def break_one_motion(path: Path, motion_id: int = 3) -> None:
    """Damage a motion's state vectors (one wrong dtype byte): it cannot be made whole from the database."""
    (blob,) = sql(path, "SELECT state_vectors FROM animation WHERE number_animation = ?", (motion_id,))[0]
    sql(path, "UPDATE animation SET state_vectors = ? WHERE number_animation = ?", (blob[:-3], motion_id))


def test_a_repair_killed_while_writing_its_backup_leaves_no_backup_and_the_next_run_removes_the_torn_one(library):
    break_one_motion(library)
    before = sql(library, "SELECT number_animation FROM animation ORDER BY 1")
    run = subprocess.run([sys.executable, "-c", _KILLED_IN_BACKUP, str(library)], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert run.returncode == -9, run.stderr
    beside = sorted(f.name for f in library.parent.iterdir() if ".backup-" in f.name)
    assert beside and all(".partial" in name for name in beside)  # nothing that looks like a complete backup
    assert sql(library, "SELECT number_animation FROM animation ORDER BY 1") == before
    report = check_database(library)
    assert any(f.kind == "leftover" and "half-written" in f.message for f in report.findings)
    repaired = check_database(library, repair=True)
    assert any("half-written" in action for action in repaired.actions)
    left = sorted(f.name for f in library.parent.iterdir() if ".backup-" in f.name)
    assert left == [Path(repaired.backup).name]
    with closing(sqlite3.connect(repaired.backup)) as copy:  # the backup is whole
        assert copy.execute("SELECT count(*) FROM animation").fetchone()[0] == N


# -- dead ends in recovery -------------------------------------------------------------------------
def damage_index(path: Path, motion_id: int = 5) -> None:
    """Change a motion's content hash while SQLite cannot see the hash index: the table is
    sound, its index misses the row."""
    with closing(sqlite3.connect(path, isolation_level=None)) as db:
        db.execute("PRAGMA writable_schema = ON")
        index = db.execute("SELECT type, name, tbl_name, rootpage, sql FROM sqlite_master"
                           " WHERE name = 'animation_by_hash'").fetchone()
        db.execute("DELETE FROM sqlite_master WHERE name = 'animation_by_hash'")
    with closing(sqlite3.connect(path, isolation_level=None)) as db:
        db.execute("UPDATE animation SET content_hash = 'f' || substr(content_hash, 2) WHERE number_animation = ?",
                   (motion_id,))
    with closing(sqlite3.connect(path, isolation_level=None)) as db:
        db.execute("PRAGMA writable_schema = ON")
        db.execute("INSERT INTO sqlite_master VALUES (?, ?, ?, ?, ?)", index)


def test_a_damaged_index_btree_is_rebuilt_without_loss(library):
    damage_index(library)
    assert sql(library, "PRAGMA integrity_check") == [("row 5 missing from index animation_by_hash",)]
    rows = sql(library, "SELECT * FROM animation ORDER BY 1")
    report = check_database(library)
    assert not report.healthy and "animation_by_hash" in report.problems[0].message
    dry = check_database(library, repair=True, dry_run=True)
    assert any("REINDEX" in action for action in dry.actions) and not dry.healthy
    repaired = check_database(library, repair=True)
    assert repaired.healthy and any("REINDEX" in action for action in repaired.actions), repaired.actions
    assert repaired.backup is None
    assert sql(library, "PRAGMA integrity_check") == [("ok",)]
    assert sql(library, "SELECT * FROM animation ORDER BY 1") == rows


def test_check_of_a_truncated_file_does_not_send_you_to_check(library):
    library.write_bytes(library.read_bytes()[:20000])
    with pytest.raises(CorruptDatabaseError) as caught:
        check_database(library)
    message = str(caught.value)
    assert "biped check" not in message and "nothing was changed" in message and ".recover" in message
    code, out, err = cli_run("check", library)
    assert code != 0 and one_line_error(err) and "biped check" not in err, err


def test_a_missing_write_ahead_log_beside_its_shared_memory_file_is_named(library):
    with MotionDatabase.open(library):
        pass  # the library's files are in WAL mode
    holder = sqlite3.connect(library, isolation_level=None)  # another process holding the database open
    try:
        holder.execute("PRAGMA wal_autocheckpoint = 0")
        holder.execute("UPDATE animation SET label = 'changed'")
        Path(f"{library}-wal").unlink()
        with pytest.raises(CorruptDatabaseError) as caught:
            MotionDatabase.open(library)
        message = str(caught.value)
        assert "write-ahead log" in message and "-shm" in message and "remove" in message, message
        assert "not a motion database" not in message
    finally:
        holder.close()


# -- a motion rebuilt from its source file ---------------------------------------------------------
@pytest.fixture(scope="module")
def bvh_files(tmp_path_factory) -> list[Path]:
    from support import write_bvh_files

    return write_bvh_files(tmp_path_factory.mktemp("bvh"), 3)


def library_of_files(folder: Path, bvh_files: list[Path]) -> tuple[Path, list[Path]]:
    """A new database in ``folder`` and copies of the BVH files there (to add, change or delete)."""
    files = []
    for file in bvh_files:
        files.append(folder / file.name)
        files[-1].write_bytes(file.read_bytes())
    path = folder / "files.db"
    assert cli_run("init", path)[0] == 0
    return path, files


@pytest.mark.parametrize("kept", [False, True], ids=["file-on-disk", "bytes-kept"])
def test_a_motion_with_damaged_state_vectors_is_rebuilt_from_its_source_file(tmp_path, bvh_files, kept):
    path, files = library_of_files(tmp_path, bvh_files)
    code, out, err = cli_run("add", path, *files, *(["--keep-files"] if kept else []))
    assert code == 0, err
    pristine = sql(path, "SELECT * FROM animation ORDER BY 1")
    codebooks = sql(path, "SELECT * FROM representation ORDER BY 1, 2")
    break_one_motion(path, 2)
    if kept:
        files[1].unlink()  # only the kept bytes are left
    report = check_database(path)
    (finding,) = report.problems
    assert finding.motion_id == 2 and "rebuilds it" in finding.message
    repaired = check_database(path, repair=True)
    assert repaired.healthy, repaired.remaining
    assert any("rebuilt the keyframes and state vectors" in a for a in repaired.actions)
    assert sql(path, "SELECT * FROM animation ORDER BY 1") == pristine  # the motion as it was added
    assert sql(path, "SELECT * FROM representation ORDER BY 1, 2") == codebooks


def test_a_motion_whose_source_file_changed_is_still_removed(tmp_path, bvh_files):
    path, files = library_of_files(tmp_path, bvh_files)
    assert cli_run("add", path, *files)[0] == 0
    break_one_motion(path, 2)
    (source,) = sql(path, "SELECT file_animation FROM animation WHERE number_animation = 2")[0]
    Path(source).write_bytes(Path(source).read_bytes().replace(b"\n", b" \n", 1))
    report = check_database(path)
    assert "has changed since it was added" in report.problems[0].message
    repaired = check_database(path, repair=True)
    assert repaired.healthy and [row[0] for row in sql(path, "SELECT number_animation FROM animation ORDER BY 1")] == [1, 3]


# -- a PostgreSQL server restarted under a writer --------------------------------------------------
def test_a_writer_reconnects_after_the_postgresql_server_restarts(postgres_cluster, postgres_url):
    motions = generate_many(4, seed=3)
    with MotionDatabase.open(postgres_url, create=True) as db:
        db.add_many(motions[:2])
        postgres_cluster._run("pg_ctl", "-D", str(postgres_cluster.data), "-l", str(postgres_cluster.log),
                              "-m", "fast", "-w", "restart")  # every connection is dropped
        assert db.add(motions[2]) and db.add(motions[3])  # connected again, nothing lost
        assert len(db.list()) == 4
        assert db.query(generate("walk", seed=7), k=2).hits


def test_a_server_that_stays_away_is_told_in_one_line(postgres_cluster, postgres_url, monkeypatch):
    import psycopg

    from engine.errors import DatabaseUnreachableError
    from engine.store import postgres

    with MotionDatabase.open(postgres_url, create=True) as db:
        db.add(generate("walk", seed=1))
        with closing(psycopg.connect(postgres_cluster.url(), autocommit=True)) as admin:
            admin.execute("SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = %s",
                          (postgres_url.rsplit("/", 1)[1],))

        def refused(url):
            raise DatabaseUnreachableError("cannot reach the PostgreSQL server: Connection refused")

        tries = []
        monkeypatch.setattr(postgres, "connect", lambda url: tries.append(url) or refused(url))
        monkeypatch.setattr(postgres, "RECONNECT_FIRST_WAIT_S", 0.01)
        with pytest.raises(DatabaseUnreachableError) as caught:
            db.add(generate("run", seed=2))
        assert len(tries) == postgres.RECONNECT_ATTEMPTS
        assert "could not connect again" in str(caught.value) and "\n" not in str(caught.value)
        monkeypatch.undo()  # the server is back
        assert len(db.list()) == 1


def test_writes_into_a_database_check_found_integrity_errors_in_are_refused_until_it_is_repaired(library):
    damage_index(library)
    before = sql(library, "SELECT * FROM animation ORDER BY 1")
    assert not check_database(library).healthy
    with MotionDatabase.open(library) as db:  # reads still work
        assert len(db.list()) == N
        with pytest.raises(CorruptDatabaseError, match="integrity errors.*--repair"):
            db.add(generate("walk", seed=99))
        with pytest.raises(CorruptDatabaseError):
            db.remove(1)
    code, out, err = cli_run("add", library, "--synthetic", "walk")
    assert code != 0 and one_line_error(err) and "--repair" in err, err
    assert sql(library, "SELECT * FROM animation ORDER BY 1") == before
    assert check_database(library, repair=True).healthy
    with MotionDatabase.open(library) as db:
        db.add(generate("walk", seed=99))
        assert len(db.list()) == N + 1


def test_a_postgresql_database_that_checks_no_encoding_is_read_found_and_mended(postgres_cluster, monkeypatch,
                                                                                  tmp_path):
    """A UTF8 database refuses such text on write; a ``SQL_ASCII`` one takes any bytes."""
    import psycopg

    monkeypatch.setenv("BIPED_CACHE_DIR", str(tmp_path / "cache"))
    name = "ascii_" + os.urandom(6).hex()
    with closing(psycopg.connect(postgres_cluster.url(), autocommit=True)) as admin:
        admin.execute(f"CREATE DATABASE {name} ENCODING 'SQL_ASCII' TEMPLATE template0 LC_COLLATE 'C' LC_CTYPE 'C'")
    url = postgres_cluster.url(name)
    try:
        with MotionDatabase.open(url, create=True) as db:
            db.add_many(generate_many(3, seed=1))
        with closing(psycopg.connect(url, autocommit=True)) as raw:
            raw.execute("UPDATE animation SET label = E'A\\303' WHERE number_animation = 2")
        with MotionDatabase.open(url) as db:
            assert [row.label for row in db.list()][1] == "A\\xc3"
        (finding,) = check_database(url).problems
        assert finding.motion_id == 2 and "label" in finding.message
        assert check_database(url, repair=True).healthy
    finally:
        postgres_cluster.drop_database(url)
