"""``biped serve`` from outside: a real uvicorn process on a free loopback port, asked over
HTTP (httpx), its answers compared with the library's on the same database, a SQLite file
and a PostgreSQL database (``biped serve postgresql://...``)."""

from __future__ import annotations

import threading

import httpx
import numpy as np
import pytest

from support import bvh_library

from engine.database import MotionDatabase
from engine.serve.process import ServerProcess

TOKEN = "test-token-0123456789abcdef"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def library(tmp_path_factory, module_location):
    """The served database, on each store: the same answers on SQLite and PostgreSQL."""
    folder = tmp_path_factory.mktemp("served")
    db, files = bvh_library(folder, 10, location=module_location)
    return folder, db, files


@pytest.fixture(scope="module")
def server(library):
    _, db, _ = library
    with ServerProcess(db, env={"BIPED_TOKEN": TOKEN}) as running:
        yield running


@pytest.fixture
def client(server):
    with httpx.Client(base_url=server.url, timeout=60) as http:
        yield http


def library_answer(db, **query):
    with MotionDatabase.open(db) as opened:
        if "file" in query:
            return opened.query_file(query.pop("file"), **query).to_dict()
        return opened.query_id(query.pop("id"), **query).to_dict()


def same_hits(served: dict, library: dict) -> None:
    assert [h["id"] for h in served["hits"]] == [h["id"] for h in library["hits"]]
    assert np.allclose([h["distance"] for h in served["hits"]], [h["distance"] for h in library["hits"]])


# -- reads ---------------------------------------------------------------------------------------

def test_health_info_and_listing_with_label_and_paging(client):
    assert client.get("/api/health").json() == {"status": "ok"}
    info = client.get("/api/info").json()
    assert info["motions"] == 10 and info["server"]["writes"] is True and info["server"]["read_token"] is False
    walks = client.get("/api/motions", params={"label": "walk"}).json()
    assert walks["total"] == info["labels"]["walk"] and {m["label"] for m in walks["motions"]} == {"walk"}
    first, second = (client.get("/api/motions", params={"offset": o, "limit": 4}).json() for o in (0, 4))
    assert [m["id"] for m in first["motions"]] == [1, 2, 3, 4] and [m["id"] for m in second["motions"]] == [5, 6, 7, 8]
    assert first["total"] == 10


def test_one_motion_carries_its_keyframe_poses(client):
    motion = client.get("/api/motions/3").json()
    poses = motion["poses"]
    assert len(poses["positions"]) == motion["keyframes"] == len(poses["times_s"])
    joints = len(poses["positions"][0])
    assert all(0 <= p < joints and 0 <= c < joints for p, c in poses["bones"])
    drawn = np.array([pose[c] for pose in poses["positions"] for _, c in poses["bones"]])
    assert np.isfinite(drawn).all() and drawn[:, 1].min() == pytest.approx(0.0, abs=1e-3)  # on the ground
    assert "poses" not in client.get("/api/motions/3", params={"poses": 0}).json()


@pytest.mark.parametrize("query", [{"k": 4}, {"radius": "auto"}, {"radius": 30.0}, {"k": 3, "include_self": True}])
def test_query_by_id_equals_the_library(client, library, query):
    served = client.get("/api/query", params={"id": 2, **query}).json()
    same_hits(served, library_answer(library[1], id=2, **query))


def test_query_by_uploaded_file_raw_or_form_equals_the_library(client, library):
    _, db, files = library
    expected = library_answer(db, file=files[4], k=5)
    raw = client.post("/api/query", params={"k": 5, "name": files[4].name}, content=files[4].read_bytes()).json()
    form = client.post("/api/query", params={"k": 5, "poses": 1},
                       files={"file": (files[4].name, files[4].read_bytes())}).json()
    same_hits(raw, expected)
    same_hits(form, expected)
    assert form["query"]["name"] == files[4].stem and len(form["query"]["poses"]["positions"]) > 1


def test_download_hands_out_the_stored_bytes_only(client, library):
    _, _, files = library
    response = client.get("/api/motions/1/file")
    assert response.status_code == 200 and response.content == files[0].read_bytes()
    assert files[0].name in response.headers["content-disposition"]


# -- writes ----------------------------------------------------------------------------------------

def test_add_query_remove_round_trip_keeps_the_index_fresh(client, library, tmp_path):
    from bench.accuracy import render_synthetic

    (new,) = render_synthetic(tmp_path, 1, seed=999)
    body = new.read_bytes()
    added = client.post("/api/motions", params={"label": "fresh", "name": "../../" + new.name}, content=body,
                        headers=AUTH)
    assert added.status_code == 201, added.text
    new_id = added.json()["id"]
    again = client.post("/api/motions", params={"name": new.name}, content=body, headers=AUTH)
    assert again.status_code == 200 and again.json() == {"id": new_id, "added": False, "duplicate_of": new_id}
    hits = client.post("/api/query", params={"k": 1}, content=body).json()["hits"]
    assert hits[0]["id"] == new_id and hits[0]["distance"] == pytest.approx(0.0, abs=1e-9)
    stored = client.get(f"/api/motions/{new_id}", params={"poses": 0}).json()
    assert stored["file"] == "upload:" + new.name and stored["label"] == "fresh" and not stored["downloadable"]
    assert client.get(f"/api/motions/{new_id}/file").status_code == 404  # an upload's bytes are not kept
    assert client.delete(f"/api/motions/{new_id}", headers=AUTH).json() == {"removed": new_id}
    assert client.get(f"/api/motions/{new_id}").status_code == 404
    assert new_id not in [h["id"] for h in client.post("/api/query", params={"k": 20}, content=body).json()["hits"]]
    assert client.delete(f"/api/motions/{new_id}", headers=AUTH).status_code == 404


def test_reads_during_writes_see_no_error_and_every_write_lands(client, server, library, tmp_path):
    from bench.accuracy import render_synthetic

    files = render_synthetic(tmp_path, 4, seed=4242)
    errors: list[str] = []
    stop = threading.Event()

    def reader() -> None:
        with httpx.Client(base_url=server.url, timeout=60) as http:
            while not stop.is_set():
                response = http.get("/api/query", params={"id": 1, "k": 5})
                if response.status_code != 200 or len(response.json()["hits"]) != 5:
                    errors.append(response.text)

    readers = [threading.Thread(target=reader) for _ in range(4)]
    for thread in readers:
        thread.start()
    try:
        ids = [client.post("/api/motions", params={"name": f.name}, content=f.read_bytes(), headers=AUTH).json()["id"]
               for f in files]
    finally:
        stop.set()
        for thread in readers:
            thread.join()
    assert not errors
    listed = {m["id"] for m in client.get("/api/motions", params={"limit": 1000}).json()["motions"]}
    assert set(ids) <= listed
    for motion_id in ids:
        assert client.delete(f"/api/motions/{motion_id}", headers=AUTH).status_code == 200


# -- errors as JSON with their status ---------------------------------------------------------------

@pytest.mark.parametrize("path, params, status, words", [
    ("/api/query", {"id": 1, "k": "nan"}, 400, "k must be a positive integer"),
    ("/api/query", {"id": 1, "radius": "nan"}, 400, "radius must be a number >= 0"),
    ("/api/query", {"id": 1, "radius": "inf"}, 400, "radius must be a number >= 0"),
    ("/api/query", {"id": 1, "radius": -1}, 400, "radius must be"),
    ("/api/query", {"id": 1, "k": 0}, 400, "k must be"),
    ("/api/query", {"id": 1, "k": 3, "radius": 2}, 400, "not both"),
    ("/api/query", {"id": 1, "kk": 3}, 400, "unknown parameter(s) kk"),
    ("/api/query", {}, 400, "needs id=N"),
    ("/api/query", {"id": 999}, 404, "no motion with id 999"),
    ("/api/motions", {"limit": 0}, 400, "limit must be"),
    ("/api/motions/abc", {}, 404, "ids are positive integers"),
    ("/api/motions/999", {}, 404, "no motion with id 999"),
    ("/api/nothing", {}, 404, "no route"),
])
def test_bad_reads_are_json_errors(client, path, params, status, words):
    response = client.get(path, params=params)
    assert response.status_code == status and response.headers["content-type"] == "application/json"
    assert response.json()["error"]["status"] == status and words in response.json()["error"]["message"]


@pytest.mark.parametrize("body, words", [
    (b"", "no body"),
    (b"\x00\x01binary", "not a motion file"),
    (b"HIERARCHY\nROOT Hips\n{\n", "m.bvh line"),
])
def test_malformed_uploads_are_400_naming_the_file(client, body, words):
    response = client.post("/api/query", params={"name": "m.bvh"}, content=body)
    assert response.status_code == 400 and words in response.json()["error"]["message"]


def test_a_nan_in_an_uploaded_file_is_400(client, library):
    text = library[2][0].read_text().splitlines()
    frames = text.index(next(line for line in text if line.startswith("Frame Time"))) + 1
    values = text[frames].split()
    values[4] = "nan"
    text[frames] = " ".join(values)
    response = client.post("/api/query", params={"name": "nan.bvh"}, content="\n".join(text).encode())
    assert response.status_code == 400 and "nan.bvh" in response.json()["error"]["message"]


def test_an_unknown_method_is_405_with_allow(client):
    response = client.put("/api/motions/1")
    assert response.status_code == 405 and response.json()["error"]["status"] == 405
    assert set(response.headers["allow"].split(", ")) == {"GET", "HEAD", "DELETE"}


def test_an_amc_without_its_asf_part_is_not_looked_for_on_disk(client, library):
    folder = library[0]
    (folder / "02.asf").write_text(":version 1.10\n")  # a file the server must never look for
    response = client.post("/api/query", params={"name": str(folder / "02_01.amc")},
                           content=b":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\n")
    assert response.status_code == 400
    assert "send it as the form part 'asf'" in response.json()["error"]["message"]


def test_a_milkshape_upload_is_read_and_a_rig_that_does_not_fit_is_400(client, tmp_path):
    from engine.formats import Clip, write_milkshape
    from engine.synthetic import generate

    motion = generate("walk", 3)
    write_milkshape(Clip(motion.skeleton, 1 / 30, motion.angles_deg, name="walk3"), tmp_path / "w.txt")
    response = client.post("/api/query", params={"name": "w.txt"}, content=(tmp_path / "w.txt").read_bytes())
    assert response.status_code == 400, response.text
    assert "query has 63 DOF but the database skeleton" in response.json()["error"]["message"]  # read, then compared


def test_the_openapi_document_describes_every_parameter_each_route_takes(client):
    """Each route names the parameters it takes when refusing an unknown one: they are the
    query parameters the OpenAPI document gives it (the path's own id aside)."""
    document = client.get("/api/openapi.json").json()
    for path, item in document["paths"].items():
        for method, operation in item.items():
            described = sorted(p["name"] for p in operation.get("parameters", []) if p["in"] == "query")
            response = client.request(method.upper(), path.replace("{motion_id}", "1"),
                                      params={"zz_unknown": 1}, headers=AUTH)
            assert response.status_code == 400, (method, path, response.text)
            valid = response.json()["error"]["message"].split("valid here: ")[1]
            assert sorted([] if valid == "none" else valid.split(", ")) == described, (method, path)
