"""The server's database session (engine/serve/session.py) in process: an upload-add is
encoded outside the write lock, so a query is answered while it encodes; an add encoded for
a layout that changed meanwhile is encoded again, never stored under the old one."""

from __future__ import annotations

import asyncio
import threading

import httpx

from support import bvh_library

from engine.database import MotionDatabase, encoding
from engine.serve.app import ServerConfig, create_app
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


def test_an_add_encoded_for_a_layout_that_changed_is_encoded_again(tmp_path, monkeypatch):
    """The database is emptied and refilled while the upload encodes: the add encodes again
    for the layout now stored (what add_encoded would refuse is never stored)."""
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
        # the upload encoded for the empty database, the other writer's add, the upload again for its layout
        assert layouts == [None, None, db.layout]
        assert sorted(r.name for r in db.list()) == sorted([first.stem, new.stem])
        assert db.query_file(new, k=1).hits[0].id == added.json()["id"]
