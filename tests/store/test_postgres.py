"""What only the PostgreSQL store has: opening by URL and its one-line errors (no password
shown), the tables of another application, the schema migration runner, a login that may only
read, the per-machine folder of index files, and the SQLite backup a repair writes."""

from __future__ import annotations

import sqlite3
from contextlib import closing

import psycopg
import pytest
from support import POSTGRES_PASSWORD, free_loopback_port, store_contents

from engine.cli import main
from engine.errors import (BadLocationError, DatabaseAuthError, DatabaseNotFoundError, DatabaseReadOnlyError,
                           DatabaseUnreachableError, NotADatabaseError, SchemaVersionError)
from engine.store import SQLiteStore, open_store, shown_location
from engine.store import postgres
from engine.synthetic import generate
from engine import MotionDatabase


def test_the_shown_location_never_holds_the_password():
    assert shown_location("postgresql://ann:pw@db.example:5432/lib") == "postgresql://ann@db.example:5432/lib"
    assert shown_location("postgres://ann:p%40w@h/lib?sslmode=require&password=pw") == \
        "postgres://ann@h/lib?sslmode=require"
    assert shown_location("/tmp/x.db") == "/tmp/x.db"


def test_unreachable_server_bad_url_bad_login_and_missing_database_are_one_line_each(postgres_cluster, capsys):
    closed = free_loopback_port()
    cases = [
        (f"postgresql://biped:{POSTGRES_PASSWORD}@127.0.0.1:{closed}/lib", DatabaseUnreachableError,
         "cannot reach the PostgreSQL server"),
        ("postgresql://biped@127.0.0.1:notaport/lib", BadLocationError, "not a number"),
        (f"postgresql://biped:{POSTGRES_PASSWORD}@127.0.0.1:{postgres_cluster.port}", BadLocationError,
         "names no database"),
        (postgres_cluster.url("postgres", password="wrong-password"), DatabaseAuthError, "refused the login"),
        (postgres_cluster.url("postgres", user="nobody_here"), DatabaseAuthError, "refused the login"),
        (postgres_cluster.url("no_such_db"), DatabaseNotFoundError, "does not exist on the server"),
    ]
    for url, error, words in cases:
        with pytest.raises(error, match=words) as caught:
            open_store(url)
        assert POSTGRES_PASSWORD not in str(caught.value) and "wrong-password" not in str(caught.value)
        code = main(["list", url])
        err = capsys.readouterr().err
        assert code == error.exit_code and err.count("\n") == 1 and "Traceback" not in err, err
        assert err.startswith("biped: error: ") and words in err
        assert POSTGRES_PASSWORD not in err and "wrong-password" not in err


def test_a_database_without_our_tables_is_not_created_unless_asked(postgres_url, capsys):
    with pytest.raises(DatabaseNotFoundError, match="holds no motion database .create it with: biped init"):
        open_store(postgres_url)
    with psycopg.connect(postgres_url) as db:
        assert db.execute("SELECT count(*) FROM pg_tables WHERE schemaname = 'public'").fetchone()[0] == 0
    assert main(["init", postgres_url]) == 0
    out = capsys.readouterr().out
    assert out.startswith("created postgresql://biped@127.0.0.1") and POSTGRES_PASSWORD not in out
    assert main(["init", postgres_url]) == 0  # again: the tables are there, nothing changes
    assert open_store(postgres_url).count() == 0


def test_another_applications_tables_are_refused_and_left_alone(postgres_url):
    with psycopg.connect(postgres_url) as db:
        db.execute("CREATE TABLE meta (k text)")
    before = store_contents_public(postgres_url)
    with pytest.raises(NotADatabaseError, match=r"tables named like a motion database's \(meta\)"):
        open_store(postgres_url, create=True)
    assert store_contents_public(postgres_url) == before


def test_a_schema_3_database_gains_the_windows_once_on_open(postgres_url):
    """PostgreSQL schema 3 (the first one: today's tables without ``motion_window``) is brought
    to 4 on open, in one transaction, and answers as before; a version no step leads from is
    refused, unchanged."""
    with MotionDatabase.open(postgres_url, create=True) as db:
        ids = db.add_many([generate("walk", s) for s in range(3)])
        before = db.query_id(ids[0], k=2).hits
    with psycopg.connect(postgres_url) as db:  # what schema 3 held
        db.execute("DROP TABLE motion_window")
        db.execute("UPDATE biped_schema SET version = 3")
    old = store_contents(postgres_url)
    with MotionDatabase.open(postgres_url) as db:
        assert db.query_id(ids[0], k=2).hits == before and db.store.window_count() == 0
    with psycopg.connect(postgres_url) as db:
        assert db.execute("SELECT version FROM biped_schema").fetchone()[0] == postgres.SCHEMA_VERSION == 4
        assert db.execute("SELECT to_regclass('motion_window') IS NOT NULL").fetchone()[0]
    assert [t for t in store_contents(postgres_url) if t[0] not in ("biped_schema", "motion_window")] == \
        [t for t in old if t[0] not in ("biped_schema", "motion_window")]
    with psycopg.connect(postgres_url) as db:
        db.execute("UPDATE biped_schema SET version = 1")
    unchanged = store_contents(postgres_url)
    with pytest.raises(SchemaVersionError, match="schema version 1, which this program cannot migrate"):
        open_store(postgres_url)
    assert store_contents(postgres_url) == unchanged


def test_a_login_that_may_only_read_reads_and_refuses_writes_clearly(postgres_cluster, postgres_url):
    with MotionDatabase.open(postgres_url, create=True) as db:
        db.add_many([generate("walk", s) for s in range(3)])
    name = postgres_url.rsplit("/", 1)[1]
    with psycopg.connect(postgres_cluster.url(name), autocommit=True) as admin:
        admin.execute("DROP ROLE IF EXISTS viewer")
        admin.execute("CREATE ROLE viewer LOGIN PASSWORD 'viewpw'")
        admin.execute("GRANT SELECT ON ALL TABLES IN SCHEMA public TO viewer")
    viewer = f"postgresql://viewer:viewpw@127.0.0.1:{postgres_cluster.port}/{name}"
    before = store_contents(postgres_url)
    try:
        with MotionDatabase.open(viewer) as db:
            assert db.store.read_only and len(db) == 3 and db.query_id(1, k=2).hits
            with pytest.raises(DatabaseReadOnlyError, match="read-only for this login"):
                db.add(generate("run", 9))
        assert store_contents(postgres_url) == before
    finally:
        with psycopg.connect(postgres_cluster.url(name), autocommit=True) as admin:
            admin.execute("DROP OWNED BY viewer")
            admin.execute("DROP ROLE viewer")


def test_index_files_live_in_the_cache_folder_named_by_the_database_id(postgres_url, tmp_path):
    with MotionDatabase.open(postgres_url, create=True) as db:
        db.add_many([generate("walk", s) for s in range(4)])
        database_id = db.store.database_id
    file = tmp_path / "cache" / "postgres" / database_id / "fastscan.index"
    assert file.is_file()
    with MotionDatabase.open(postgres_url) as db:
        assert db.index_status == "loaded" and db.index_path == file
        db.add(generate("run", 5))
    saved = file.read_bytes()
    with MotionDatabase.open(postgres_url) as db:
        db.remove(5)
    file.write_bytes(saved)  # an index of an older generation
    with MotionDatabase.open(postgres_url) as db:
        assert db.index_status == "rebuilt" and db.index.n_motions == 4


def test_a_repairs_backup_is_a_sqlite_motion_database_with_the_same_rows(postgres_url, tmp_path):
    with MotionDatabase.open(postgres_url, create=True) as db:
        db.add_many([generate("walk", s) for s in range(3)])
        want = [(r.id, r.name, r.file, r.n_codewords) for r in db.list()]
    store = open_store(postgres_url)
    target = tmp_path / "backup.db"
    target.touch()
    with store.repair():
        store.repair_backup(target)
    store.close()
    with closing(SQLiteStore.open(target)) as copy:
        assert [(r.id, r.name, r.file, r.n_codewords) for r in copy.rows()] == want
    with MotionDatabase.open(target) as copy, MotionDatabase.open(postgres_url) as db:
        assert copy.query_id(1, k=2).hits == db.query_id(1, k=2).hits
    with closing(sqlite3.connect(target)) as raw:
        assert raw.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def store_contents_public(url: str) -> list:
    with psycopg.connect(url) as db:
        return db.execute("SELECT tablename FROM pg_tables WHERE schemaname = 'public' ORDER BY 1").fetchall()
