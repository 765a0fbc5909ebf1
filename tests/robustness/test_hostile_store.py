"""The database file under hostile conditions: an empty database on every back-end,
a file name that is not UTF-8, damaged SQLite pages, read-only files and folders, a copied
database beside another copy's index, and failures that must cost no other file."""

from __future__ import annotations

import io
import json
import os
import select
import shutil
import sqlite3
import sys
import tempfile
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest

from engine import MotionDatabase
from engine.cli import main
from engine.errors import CorruptDatabaseError, DatabaseError, DatabaseReadOnlyError
from engine.formats import Clip, write_bvh
from engine.store import DIGEST_KEY, SQLiteStore
from engine.store.digest import digest_text
from engine.synthetic import generate, generate_many
from indexes.registry import available_backends, backend_class
from support import files_beside, snapshot

BACKENDS = available_backends()


def run(capsys, *argv) -> tuple[int, str, str]:
    import logging

    for name in ("engine", "indexes", "bench"):  # notes go to this test's stderr, not an old one's
        logging.getLogger(name).handlers.clear()
    code = main([a if isinstance(a, str) else os.fsdecode(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> None:
    assert "Traceback" not in err and err.count("\n") == 1 and err.endswith("\n"), err


def bvh_file(path: Path | bytes, seed: int = 4) -> None:
    motion = generate("walk", seed, n_keyframes=10)
    path = os.fsdecode(path) if isinstance(path, bytes) else path
    write_bvh(Clip(skeleton=motion.skeleton, frame_time_s=1 / 30, rotations_deg=motion.angles_deg), path)


# -- 2: an empty database is a valid database -------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_an_empty_database_works_on_every_command(tmp_path, capsys, backend):
    path = tmp_path / "empty.db"
    b = ["--backend", backend, "--quiet"]
    assert run(capsys, "init", path, *b)[0] == 0
    for argv in (["list"], ["info"], ["check"], ["query", "--synthetic", "walk"], ["query", "--synthetic", "walk",
                                                                                      "--radius", "50"]):
        code, out, err = run(capsys, argv[0], path, *argv[1:], *b)
        assert code == 0 and not err, (argv, err)
        if argv[0] == "query":
            assert out.splitlines()[-1].startswith("0 hit(s)")
    for argv in (["query", "--id", "1"], ["remove", "1"]):
        code, _, err = run(capsys, argv[0], path, *argv[1:], *b)
        assert code == 2 and "no motion with id 1" in err
        one_line(err)
    code, _, err = run(capsys, "render", path, "1", "--out", tmp_path / "x.png")
    assert code == 2 and "no motion with id 1" in err
    one_line(err)

    # remove the last motion: the database stays valid, and takes new motions
    assert run(capsys, "add", path, "--synthetic", "walk", "--seed", "1", *b)[0] == 0
    code, out, err = run(capsys, "remove", path, "1", *b)
    assert (code, out, err) == (0, "removed motion 1\n", "")
    for argv in (["list"], ["info"], ["check"], ["query", "--synthetic", "walk"], ["list", "--json"]):
        code, out, err = run(capsys, argv[0], path, *argv[1:], *b)
        assert code == 0 and not err, (argv, err)
    assert json.loads(out) == []
    with MotionDatabase.open(path) as db:
        assert len(db) == 0 and db.query(generate("walk", 3), k=3).hits == []
    assert run(capsys, "add", path, "--synthetic", "run", "--seed", "2", *b)[0] == 0
    code, out, err = run(capsys, "query", path, "--id", "2", "--include-self", "-k", "3", "--json", *b)
    assert code == 0 and not err
    assert [(h["id"], h["distance"]) for h in json.loads(out)["hits"]] == [(2, 0.0)]


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_empty_index_saves_and_loads(tmp_path, backend):
    cls = backend_class(backend)
    index = cls(5)
    index.add(3, np.ones((2, 5)))
    index.remove(3)
    index.save(tmp_path / "x.index", token="t")
    loaded = cls.load(tmp_path / "x.index", token="t")
    assert loaded.n_motions == 0 and len(loaded) == 0
    assert loaded.candidates(np.zeros((1, 5)), 1.0)[0].size == 0
    loaded.add(4, np.zeros((1, 5)))
    assert loaded.n_motions == 1


# -- 5: a file name that is not valid UTF-8 ----------------------------------------------------------
@pytest.mark.skipif(sys.platform == "darwin", reason="macOS file systems refuse names that are not UTF-8")
def test_a_file_name_that_is_not_utf8_is_stored_losslessly_and_shown_escaped(tmp_path, capsys):
    path = tmp_path / "names.db"
    raw = os.fsencode(tmp_path) + b"/caf\xe9.bvh"
    bvh_file(raw)
    name = os.fsdecode(raw)  # what os.listdir, argv and Path give: 'caf\udce9.bvh'
    assert run(capsys, "init", path)[0] == 0
    code, out, err = run(capsys, "add", path, raw, "--quiet")
    assert code == 0 and not err, err
    with MotionDatabase.open(path) as db:
        stored = db.get(1).record
        assert stored.file == name and os.fsencode(stored.file) == raw  # the same path, byte for byte
        assert stored.name == "caf\\xe9"
    code, out, err = run(capsys, "list", path)
    assert code == 0 and "caf\\xe9.bvh" in out and not err
    code, out, _ = run(capsys, "list", path, "--json")
    assert json.loads(out)[0]["file"].endswith("caf\\xe9.bvh")
    code, out, _ = run(capsys, "query", path, raw, "-k", "1", "--json")
    assert code == 0 and json.loads(out)["hits"][0]["name"] == "caf\\xe9"
    code, out, err = run(capsys, "render", raw, "--out", tmp_path / "strip.png")
    assert code == 0 and "caf\\xe9" in out and not err, err
    code, out, err = run(capsys, "add", path, raw, "--quiet")  # a duplicate, found by its bytes
    assert code == 0 and "skipped 1" in out


# -- 6: damaged SQLite pages ---------------------------------------------------------------------------
def damaged_copies(tmp_path: Path) -> list[Path]:
    """Copies of a database with the header of one page overwritten each (those that SQLite
    notices when listing)."""
    base = tmp_path / "base.db"
    with MotionDatabase.open(base, create=True) as db:
        db.add_many(generate_many(12, seed=3))
    Path(f"{base}.fastscan.index").unlink()
    with closing(sqlite3.connect(base)) as db:
        db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        page_size = db.execute("PRAGMA page_size").fetchone()[0]
    data = base.read_bytes()
    found = []
    for page in range(1, len(data) // page_size):
        damaged = bytearray(data)
        damaged[page * page_size: page * page_size + 8] = b"\xff" * 8
        path = tmp_path / f"damaged-{page}.db"
        path.write_bytes(bytes(damaged))
        try:
            with closing(sqlite3.connect(path)) as db:
                db.execute("SELECT a.number_animation, a.name, c.n_codewords FROM animation a"
                           " JOIN codebook c USING (number_animation)").fetchall()
                db.execute("SELECT codeword FROM representation").fetchall()
        except sqlite3.DatabaseError:
            found.append(path)
        else:
            path.unlink()
    return found


def test_damaged_pages_give_one_line_and_change_nothing(tmp_path, capsys):
    damaged = damaged_copies(tmp_path)
    refused = {}
    for path in damaged:
        for argv in (["list"], ["info"], ["query", "--id", "1"], ["query", "--synthetic", "walk"],
                     ["add", "--synthetic", "kick", "--seed", "77"], ["remove", "2"]):
            before = files_beside(path)
            code, out, err = run(capsys, argv[0], path, *argv[1:], "--quiet")
            if code == 0:  # SQLite met no damaged page on this command's way
                assert "Traceback" not in err
                continue
            assert code == 2, (path.name, argv, err)
            one_line(err)
            assert "is damaged" in err and f"biped check {path}" in err, err
            assert files_beside(path) == before
            refused.setdefault(path, []).append(argv[0])
    assert sum(len(commands) == 6 for commands in refused.values()) >= 3, refused
    with pytest.raises(CorruptDatabaseError) as caught:
        with MotionDatabase.open(damaged[0]) as db:
            db.list()
            db.remove(1)
    assert isinstance(caught.value, DatabaseError)


# -- 7: read-only files and folders --------------------------------------------------------------------
def _restricted_uid() -> int | None:
    """The user to run as so that file permissions apply (root ignores them): nobody."""
    if os.geteuid() != 0:
        return None
    import pwd

    return pwd.getpwnam("nobody").pw_uid


def run_restricted(*argv) -> tuple[int, str, str]:
    """``biped ARGV`` in a forked child that file permissions bind (as nobody when we are
    root): a child cannot exec the venv's interpreter as nobody, so it runs main() itself."""
    uid = _restricted_uid()
    out_r, out_w = os.pipe()
    err_r, err_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        code = 99
        try:
            os.dup2(out_w, 1)
            os.dup2(err_w, 2)
            if uid is not None:
                os.setgroups([])
                os.setgid(uid)
                os.setuid(uid)
            sys.stdout = io.TextIOWrapper(os.fdopen(1, "wb", closefd=False), write_through=True)
            sys.stderr = io.TextIOWrapper(os.fdopen(2, "wb", closefd=False), write_through=True,
                                          errors="backslashreplace")
            import logging

            for name in ("engine", "indexes", "bench"):  # handlers bound to pytest's streams
                logging.getLogger(name).handlers.clear()
            code = main([str(a) for a in argv])
        except BaseException:  # noqa: BLE001 - report anything, as a traceback
            import traceback

            traceback.print_exc()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    os.close(out_w)
    os.close(err_w)
    chunks = {out_r: [], err_r: []}
    open_fds = [out_r, err_r]
    while open_fds:
        ready, _, _ = select.select(open_fds, [], [], 60)
        assert ready, "the child hangs"
        for fd in ready:
            data = os.read(fd, 65536)
            if data:
                chunks[fd].append(data)
            else:
                open_fds.remove(fd)
                os.close(fd)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status), b"".join(chunks[out_r]).decode(), b"".join(chunks[err_r]).decode()


@pytest.fixture
def shared_dir():
    """A folder the restricted user owns (pytest's tmp_path is private to root)."""
    folder = Path(tempfile.mkdtemp(prefix="biped-ro-"))
    os.chmod(folder, 0o755)
    yield folder
    os.chmod(folder, 0o755)
    shutil.rmtree(folder)


def _give_away(folder: Path) -> None:
    uid = _restricted_uid()
    if uid is not None:
        for item in [folder, *folder.iterdir()]:
            os.chown(item, uid, uid)


@pytest.mark.parametrize("file_mode, folder_mode", [(0o444, 0o777), (0o644, 0o555), (0o444, 0o555)],
                         ids=["read-only file", "read-only folder", "both"])
def test_a_read_only_database_can_be_read_and_refuses_writes_clearly(shared_dir, file_mode, folder_mode):
    path = shared_dir / "lib.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add_many(generate_many(5, seed=6))
    _give_away(shared_dir)
    probe = shared_dir / "probe"
    os.chmod(path, file_mode)
    os.chmod(shared_dir, folder_mode)
    try:
        if folder_mode == 0o555:  # the restriction must really bind the child
            code, _, _ = run_restricted("init", probe)
            assert code != 0 and not probe.exists()
        before = path.read_bytes()
        before_index = Path(f"{path}.fastscan.index").read_bytes()
        for argv in (["list"], ["info"], ["check"], ["query", "--id", "1", "-k", "2"], ["list", "--json"]):
            code, out, err = run_restricted(argv[0], path, *argv[1:], "--quiet")
            assert code == 0 and "Traceback" not in err, (argv, err)
            assert len(err.splitlines()) <= 1, err  # at most one note
        assert [row["id"] for row in json.loads(out)] == [1, 2, 3, 4, 5]
        code, out, _ = run_restricted("query", path, "--id", "1", "-k", "5", "--include-self", "--json")
        assert json.loads(out)["hits"][0] == {"id": 1, "name": "walk-0006", "label": "walk", "distance": 0.0} \
            or json.loads(out)["hits"][0]["distance"] == 0.0
        bvh = Path(tempfile.mkdtemp()) / "one.bvh"
        bvh_file(bvh)
        os.chmod(bvh.parent, 0o755)
        for argv in (["add", "--synthetic", "kick", "--seed", "9"], ["remove", "1"], ["add", bvh]):
            code, out, err = run_restricted(argv[0], path, *argv[1:], "--quiet")
            assert code == 1, (argv, out, err)
            one_line(err)
            assert f"database {path} is read-only" in err, err
        shutil.rmtree(bvh.parent)
        assert path.read_bytes() == before and Path(f"{path}.fastscan.index").read_bytes() == before_index
    finally:
        os.chmod(shared_dir, 0o755)
        os.chmod(path, 0o644)
    assert snapshot(path) and SQLiteStore.open(path).count() == 5


def test_a_read_only_store_refuses_writes_in_the_library(tmp_path):
    path = tmp_path / "lib.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add(generate("walk", 1))
    store = SQLiteStore.open(path)
    store.read_only = True
    with pytest.raises(DatabaseReadOnlyError, match="is read-only"):
        store.remove(1)
    store.close()


# -- 8: a copied database does not trust the other copy's index ----------------------------------------
def test_a_copied_database_does_not_trust_the_other_copys_index(tmp_path, capsys, caplog):
    first = tmp_path / "first.db"
    with MotionDatabase.open(first, create=True) as db:
        db.add_many(generate_many(6, seed=2))
    second = tmp_path / "second.db"
    third = tmp_path / "third.db"
    shutil.copy(first, second)
    shutil.copy(first, third)
    with MotionDatabase.open(second) as db:
        db.add(generate("run", 40))
    with MotionDatabase.open(third) as db:
        db.add(generate("kick", 41))
    shutil.copy(f"{second}.fastscan.index", f"{third}.fastscan.index")
    code, out, err = run(capsys, "query", third, "--id", "7", "-k", "1", "--include-self", "--json")
    assert code == 0 and json.loads(out)["hits"][0]["distance"] == 0.0
    assert "stale or from another database" in err and err.count("\n") == 1
    with MotionDatabase.open(third) as db:
        assert db.index_status == "loaded"  # rebuilt and saved for this copy's content


def test_the_codebook_digest_follows_every_write_and_is_made_for_old_databases(tmp_path):
    path = tmp_path / "lib.db"
    with MotionDatabase.open(path, create=True) as db:
        ids = db.add_many(generate_many(4, seed=5))
        db.remove(ids[1])
        db.add(generate("jump", 50))
    store = SQLiteStore.open(path)
    try:
        assert store.meta(DIGEST_KEY) == digest_text(store._computed_digest(store._db))
    finally:
        store.close()
    with closing(sqlite3.connect(path)) as db, db:  # a database made before the digest existed
        db.execute("DELETE FROM meta WHERE key = ?", (DIGEST_KEY,))
    with MotionDatabase.open(path) as db:
        assert db.store.meta(DIGEST_KEY) == digest_text(db.store._computed_digest(db.store._db))
        assert db.index_status == "loaded"  # the same codebooks give the same digest


# -- 1 (part) and 4 (part): a failure costs no other file --------------------------------------------------
def test_a_failure_after_the_commit_does_not_fail_the_file(tmp_path, capsys, monkeypatch):
    path = tmp_path / "lib.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add_many(generate_many(3, seed=1))
    bvh = tmp_path / "one.bvh"
    bvh_file(bvh)
    cls = backend_class("fastscan")

    def broken(self, motion_id, codewords):
        raise RuntimeError("index exploded")

    monkeypatch.setattr(cls, "add", broken)
    code, out, err = run(capsys, "add", path, bvh, "--quiet")
    assert code == 0 and out.startswith("added 1,") and "Traceback" not in err
    assert err.count("\n") == 1 and "motion(s) 4 stored" in err and "RuntimeError" in err
    monkeypatch.undo()
    with MotionDatabase.open(path) as db:
        assert sorted(int(i) for i in db.index.motion_ids()) == [1, 2, 3, 4]
        assert db.query_id(4, k=1, include_self=True).hits[0].distance == 0.0


def test_an_internal_error_in_one_file_costs_no_other_file(tmp_path, capsys, monkeypatch):
    import engine.ingest as ingest

    path = tmp_path / "lib.db"
    assert run(capsys, "init", path)[0] == 0
    hostile, fine = tmp_path / "hostile.bvh", tmp_path / "fine.bvh"
    bvh_file(hostile, seed=1)
    bvh_file(fine, seed=2)
    real = ingest.read_motion_file

    def reading(file, **kwargs):
        if Path(file).name == "hostile.bvh":
            raise OverflowError("cannot convert float infinity to integer")
        return real(file, **kwargs)

    monkeypatch.setattr(ingest, "read_motion_file", reading)
    code, out, err = run(capsys, "add", path, hostile, fine, "--quiet")
    assert code == 1 and "added 1," in out and "failed 1" in out
    one_line(err)
    assert err.startswith(f"{hostile}: internal error (OverflowError: cannot convert float infinity")
