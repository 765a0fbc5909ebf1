"""The server's database session (engine/serve/session.py) in process: an upload-add is
encoded outside the write lock, so a query is answered while it encodes; an add encoded for
a layout that changed meanwhile is encoded again, never stored under the old one; the same
bytes stored by another process after the look-up are answered as found, not as an error;
with ``store.keep_files`` an upload's bytes are kept and handed out."""

from __future__ import annotations

import asyncio
import threading

import httpx

from support import bvh_library

from engine.settings import Settings
from engine.database import MotionDatabase
from engine.ingest import encoding
from engine.serve.app import create_app
from engine.serve.context import ServerConfig
from engine.serve.security import Access
from engine.serve.session import SharedDatabase

TOKEN = "session-token-0123456789abcdef"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
#: Seconds the encoding waits for the query; a query that waits on the add's lock never comes,
#: so the wait ends here and the test fails instead of hanging.
QUERY_WAIT_S = 30.0


def served(db: MotionDatabase) -> httpx.AsyncClient:
    app = create_app(SharedDatabase(db), ServerConfig(Access(TOKEN, False)))
    return httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://127.0.0.1", timeout=60)


def test_a_query_is_answered_while_an_upload_is_encoded(tmp_path, monkeypatch):
    from bench.accuracy import render_synthetic

    path, _ = bvh_library(tmp_path, 6)
    (new,) = render_synthetic(tmp_path / "new", 1, seed=606)
    encoding_started, query_answered = threading.Event(), threading.Event()
    events: list[str] = []
    real_encode = encoding.encode

    def slow_encode(*args, **kwargs):
        events.append("encoding")
        encoding_started.set()
        events.append("query answered during encoding" if query_answered.wait(QUERY_WAIT_S) else "no query answer")
        return real_encode(*args, **kwargs)

    monkeypatch.setattr(encoding, "encode", slow_encode)

    async def run():
        async with served(db) as http:
            async def add():
                return await http.post("/api/motions", params={"name": new.name}, content=new.read_bytes(),
                                       headers=AUTH)

            async def query():
                await asyncio.to_thread(encoding_started.wait, QUERY_WAIT_S)
                response = await http.get("/api/query", params={"id": 1, "k": 3})
                events.append("query")
                query_answered.set()
                return response

            added, queried = await asyncio.gather(add(), query())
            events.append("added")
            after = await http.post("/api/query", params={"k": 1}, content=new.read_bytes())
            return added, queried, after

    with MotionDatabase.open(path) as db:
        added, queried, after = asyncio.run(run())
        assert len(db) == 7
    assert events == ["encoding", "query", "query answered during encoding", "added"]
    assert queried.status_code == 200 and len(queried.json()["hits"]) == 3
    assert added.status_code == 201, added.text
    assert after.json()["hits"][0]["id"] == added.json()["id"]


def test_an_add_encoded_while_the_database_was_refilled_is_stored_once_it_fits(tmp_path, monkeypatch):
    """The database is emptied and refilled while the upload encodes: the upload, encoded for
    the empty database, is stored under the layout the refill fixed because it is the layout
    the upload made (a layout that really differs is encoded again, see
    tests/robustness/test_processes.py)."""
    from bench.accuracy import render_synthetic

    first, new = render_synthetic(tmp_path, 2, seed=77)
    real_encode = encoding.encode
    layouts = []

    async def run(db):
        def refilling_encode(motions, hashes, settings, layout, preset=None, progress=None):
            layouts.append(layout)
            if len(layouts) == 1:  # another writer empties and refills the database meanwhile
                shared.write_now(lambda d: [d.remove(r.id) for r in d.list()])
                shared.write_now(lambda d: d.add_file(first))
            return real_encode(motions, hashes, settings, layout, preset, progress)

        monkeypatch.setattr(encoding, "encode", refilling_encode)
        app = create_app(shared, ServerConfig(Access(TOKEN, False)))
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://127.0.0.1") as http:
            return await http.post("/api/motions", params={"name": new.name}, content=new.read_bytes(), headers=AUTH)

    with MotionDatabase.open(tmp_path / "db.db", create=True) as db:
        shared = SharedDatabase(db)
        added = asyncio.run(run(db))
        assert added.status_code == 201, added.text
        # the upload encoded for the empty database, then the other writer's add; no second encoding
        assert layouts == [None, None]
        assert sorted(r.name for r in db.list()) == sorted([first.stem, new.stem])
        assert db.query_file(new, k=1).hits[0].id == added.json()["id"]


def upload(db: MotionDatabase, body: bytes, name: str, *requests) -> list[httpx.Response]:
    """Send ``requests`` (method, path) in order to a server of ``db`` in this process; a POST
    carries ``body`` as the upload named ``name``."""
    async def run():
        app = create_app(SharedDatabase(db), ServerConfig(Access(TOKEN, False)))
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://127.0.0.1") as http:
            return [await http.post(path, params={"name": name}, content=body, headers=AUTH) if method == "POST"
                    else await http.request(method, path) for method, path in requests]

    return asyncio.run(run())


def test_the_same_bytes_stored_by_another_process_after_the_look_up_answer_as_found(tmp_path, monkeypatch):
    from bench.accuracy import render_synthetic

    (new,) = render_synthetic(tmp_path, 1, seed=31)
    with MotionDatabase.open(tmp_path / "db.db", create=True) as db:
        monkeypatch.setattr(db, "find", lambda motion=None, content_hash=None: None)  # every look-up misses
        first, again = upload(db, new.read_bytes(), new.name, ("POST", "/api/motions"), ("POST", "/api/motions"))
        assert first.status_code == 201, first.text
        stored = first.json()["id"]
        # the store refused the repeat inside its transaction (DuplicateMotionError): nothing else changed
        assert again.status_code == 200 and again.json() == {"id": stored, "added": False, "duplicate_of": stored}
        assert len(db) == 1


def test_with_keep_files_an_upload_is_downloadable_from_the_database(tmp_path):
    from bench.accuracy import render_synthetic

    (new,) = render_synthetic(tmp_path, 1, seed=32)
    body = new.read_bytes()
    for keep in (False, True):
        with MotionDatabase.open(tmp_path / f"keep-{keep}.db", Settings(keep_files=keep), create=True) as db:
            added, listed, one, download = upload(db, body, new.name, ("POST", "/api/motions"), ("GET", "/api/motions"),
                                                  ("GET", "/api/motions/1?poses=0"), ("GET", "/api/motions/1/file"))
            assert added.status_code == 201 and added.json()["id"] == 1, added.text
            assert listed.json()["motions"][0]["downloadable"] is keep and one.json()["downloadable"] is keep
            if keep:
                assert download.status_code == 200 and download.content == body
                assert new.name in download.headers["content-disposition"]
            else:
                assert download.status_code == 404 and "uploaded to the server" in download.json()["error"]["message"]


def test_a_source_file_changed_since_it_was_stored_is_410_and_a_missing_one_404(tmp_path):
    from bench.accuracy import render_synthetic

    (clip,) = render_synthetic(tmp_path, 1, seed=33)
    with MotionDatabase.open(tmp_path / "db.db", create=True) as db:
        motion_id = db.add_file(clip)
        path = f"/api/motions/{motion_id}/file"
        (served,) = upload(db, b"", "", ("GET", path))
        assert served.status_code == 200 and served.content == clip.read_bytes()
        clip.write_bytes(clip.read_bytes() + b"\n")
        (changed,) = upload(db, b"", "", ("GET", path))
        assert changed.status_code == 410 and "holds other bytes" in changed.json()["error"]["message"]
        clip.unlink()
        (missing,) = upload(db, b"", "", ("GET", path))
        assert missing.status_code == 404 and "cannot be read" in missing.json()["error"]["message"]
