"""Segment queries over HTTP (``biped serve``): a real server on a database (a
SQLite file, a PostgreSQL database) cut into windows, its answers compared with the library's
on the same database; a database without
windows and every misuse of the segment parameters answered 400."""

from __future__ import annotations

import httpx
import numpy as np
import pytest

from support import bvh_library

from engine.cli import main
from engine.database import MotionDatabase
from engine.serve.process import ServerProcess

TOKEN = "segment-token-0123456789abcdef"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
#: Windows shorter than the synthetic clips (1 to 3 s), so each clip has several to search inside.
WINDOW = ["--window", "1.0", "--hop", "0.5"]


@pytest.fixture(scope="module")
def windowed(tmp_path_factory, module_location):
    """A windowed library, on each store (segment search over HTTP on SQLite and PostgreSQL)."""
    folder = tmp_path_factory.mktemp("windowed")
    db, files = bvh_library(folder, 8, seed=777, location=module_location)
    assert main(["windows", str(db), *WINDOW, "--quiet"]) == 0
    return db, files


@pytest.fixture(scope="module")
def server(windowed):
    with ServerProcess(windowed[0], env={"BIPED_TOKEN": TOKEN}) as running:
        yield running


@pytest.fixture
def client(server):
    with httpx.Client(base_url=server.url, timeout=60) as http:
        yield http


def same_segments(served: dict, library: dict) -> None:
    assert served["segments"] is True and served["hits"], served
    assert [(h["id"], h["window_id"]) for h in served["hits"]] == [(h["id"], h["window_id"]) for h in library["hits"]]
    for key in ("start_s", "end_s", "distance"):
        assert np.allclose([h[key] for h in served["hits"]], [h[key] for h in library["hits"]])
    assert served["query_start_s"] == pytest.approx(library["query_start_s"])
    assert served["query_end_s"] == pytest.approx(library["query_end_s"])


@pytest.mark.parametrize("asked", [{"k": 6}, {"k": 6, "from": 0.3, "to": 1.2, "per_motion": 2},
                                   {"k": 6, "include_self": True, "per_motion": 3}, {"radius": "third hit"}])
def test_a_segment_query_by_id_equals_the_library(client, windowed, asked):
    if asked.get("radius") == "third hit":  # a radius that holds a few windows of this database
        third = client.get("/api/query", params={"id": 7, "k": 3, "segments": 1}).json()["hits"][2]["distance"]
        asked = {"radius": third * (1 + 1e-9)}
    served = client.get("/api/query", params={"id": 7, "segments": "true", **asked}).json()
    names = {"from": "start_s", "to": "end_s"}
    with MotionDatabase.open(windowed[0]) as db:
        expected = db.query_segments_id(7, **{names.get(key, key): value for key, value in asked.items()}).to_dict()
    same_segments(served, expected)
    assert all(h["end_s"] > h["start_s"] for h in served["hits"])


def test_a_segment_query_by_upload_equals_the_library_and_keeps_its_stretch(client, windowed):
    db, files = windowed
    served = client.post("/api/query", params={"k": 5, "segments": 1, "from": 0.5, "to": 1.5, "poses": 1},
                         files={"file": (files[6].name, files[6].read_bytes())}).json()
    with MotionDatabase.open(db) as opened:
        expected = opened.query_segments_file(files[6], k=5, start_s=0.5, end_s=1.5).to_dict()
    same_segments(served, expected)
    assert 0.5 <= served["query_start_s"] < served["query_end_s"] <= 1.5
    assert served["query"]["poses"]["positions"]  # the page draws the query's stretch from these


def test_added_motions_are_windowed_and_found_inside(client, windowed, tmp_path):
    """An upload-add and an add by another process both reach the window index the server
    searches (the second is read again under the write lock)."""
    from bench.accuracy import render_synthetic

    served_new, other_new = render_synthetic(tmp_path, 2, seed=4711)
    added = client.post("/api/motions", params={"name": served_new.name}, content=served_new.read_bytes(),
                        headers=AUTH)
    assert added.status_code == 201, added.text
    with MotionDatabase.open(windowed[0]) as other_process:
        other_id = other_process.add_file(other_new)
    try:
        for file, wanted in ((served_new, added.json()["id"]), (other_new, other_id)):
            hits = client.post("/api/query", params={"k": 1, "segments": 1, "from": 0, "to": 1.0},
                               content=file.read_bytes()).json()["hits"]  # the stretch of its first window
            assert hits[0]["id"] == wanted and hits[0]["start_s"] == pytest.approx(0.0)
            assert hits[0]["distance"] == pytest.approx(0.0, abs=1e-9)
    finally:
        for motion_id in (added.json()["id"], other_id):
            assert client.delete(f"/api/motions/{motion_id}", headers=AUTH).status_code == 200
    assert client.get("/api/info").json()["segments"]["windows"] == 27


@pytest.mark.parametrize("params, words", [
    ({"from": 0.5}, "from goes with segments"),
    ({"per_motion": 2, "to": 1}, "to, per_motion go with segments"),
    ({"segments": "maybe"}, "segments must be true or false"),
    ({"segments": 1, "from": 1.0, "to": 0.5}, "must come before to"),
    ({"segments": 1, "from": "nan"}, "from must be a number of seconds >= 0"),
    ({"segments": 1, "per_motion": 0}, "per_motion must be"),
    ({"segments": 1, "from": 50, "to": 60}, "lies outside the motion"),
    ({"segments": 1, "radius": "auto"}, "calibrated on whole motions"),
])
def test_misused_segment_parameters_are_400(client, params, words):
    response = client.get("/api/query", params={"id": 2, **params})
    assert response.status_code == 400, response.text
    assert words in response.json()["error"]["message"]


def test_a_database_without_windows_answers_400_saying_how_to_cut_them(tmp_path):
    db, files = bvh_library(tmp_path, 3)
    with ServerProcess(db, env={"BIPED_TOKEN": None}) as plain:
        by_id = httpx.get(f"{plain.url}/api/query", params={"id": 1, "segments": 1})
        by_file = httpx.post(f"{plain.url}/api/query", params={"segments": 1}, content=files[0].read_bytes())
        whole = httpx.get(f"{plain.url}/api/query", params={"id": 1, "k": 2})
    for response in (by_id, by_file):
        assert response.status_code == 400 and "keeps no windows" in response.json()["error"]["message"]
        assert "biped windows" in response.json()["error"]["message"]
    assert whole.status_code == 200 and len(whole.json()["hits"]) == 2
