"""The security rules of ``biped serve``, each tried from outside a real server: tokens for
writes (and for reads when asked), loopback binding, upload limits (declared and streamed),
no CORS, the Host check; and the OpenAPI document against the routes."""

from __future__ import annotations

import httpx
import pytest
from support import TINY_ASF

from engine.serve.process import ServerProcess

TOKEN = "security-token-0123456789"
SMALL_LIMIT_MB = 0.01  # 10,485 bytes: a test body of 20 kB is above it


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    from engine.cli import main

    path = tmp_path_factory.mktemp("security") / "s.db"
    assert main(["init", str(path), "--quiet"]) == 0
    assert main(["add", str(path), "--synthetic", "walk", "--count", "3", "--quiet"]) == 0
    return path


@pytest.fixture(scope="module")
def guarded(db, tmp_path_factory):
    token_file = tmp_path_factory.mktemp("token") / "token"
    token_file.write_text(TOKEN + "\n")
    with ServerProcess(db, "--token-file", str(token_file), "--read-token", "--max-upload-mb", str(SMALL_LIMIT_MB),
                       env={"BIPED_TOKEN": None}) as running:
        yield running


@pytest.fixture(scope="module")
def tokenless(db):
    with ServerProcess(db, env={"BIPED_TOKEN": None}) as running:
        yield running


def test_reads_need_the_token_when_asked_and_health_and_page_stay_open(guarded):
    with httpx.Client(base_url=guarded.url) as http:
        missing = http.get("/api/info")
        assert missing.status_code == 401 and missing.headers["www-authenticate"] == "Bearer"
        assert http.get("/api/info", headers={"Authorization": "Bearer wrong-token-0123456789"}).status_code == 403
        assert http.get("/api/info", headers={"Authorization": "Basic " + TOKEN}).status_code == 401
        info = http.get("/api/info", headers={"Authorization": f"Bearer {TOKEN}"}).json()
        assert info["server"]["read_token"] is True and info["motions"] == 3
        assert http.get("/api/health").status_code == 200 and http.get("/").status_code == 200


def test_a_server_without_a_token_takes_no_writes_but_reads(tokenless):
    with httpx.Client(base_url=tokenless.url) as http:
        refused = http.delete("/api/motions/1", headers={"Authorization": f"Bearer {TOKEN}"})
        assert refused.status_code == 403 and "takes no writes" in refused.json()["error"]["message"]
        assert http.post("/api/motions", content=b"HIERARCHY").status_code == 403
        assert http.get("/api/motions/1").status_code == 200
    assert "writes refused (no token given)" in tokenless.stderr and "127.0.0.1" in tokenless.stderr


@pytest.mark.parametrize("declared", [True, False])
def test_a_body_above_the_limit_is_413_declared_or_streamed(guarded, declared):
    body = b"HIERARCHY\n" + b"x" * 20_000
    auth = {"Authorization": f"Bearer {TOKEN}"}
    with httpx.Client(base_url=guarded.url) as http:
        if declared:
            response = http.post("/api/query", content=body, headers=auth)
        else:  # chunked, no Content-Length: the server counts what arrives
            response = http.post("/api/query", content=iter([body[:5000], body[5000:]]), headers=auth)
            assert "content-length" not in response.request.headers
        assert response.status_code == 413 and "upload limit of 10485 bytes" in response.json()["error"]["message"]
        small = http.post("/api/query", params={"name": "x.bvh"}, content=b"HIERARCHY\n", headers=auth)
        assert small.status_code == 400  # within the limit: read, and refused as a motion file


def test_no_cors_headers_and_no_preflight(tokenless):
    with httpx.Client(base_url=tokenless.url) as http:
        response = http.get("/api/info", headers={"Origin": "http://evil.example"})
        assert response.status_code == 200
        assert not [h for h in response.headers if h.lower().startswith("access-control-")]
        preflight = http.request("OPTIONS", "/api/motions", headers={
            "Origin": "http://evil.example", "Access-Control-Request-Method": "POST",
            "Access-Control-Request-Headers": "authorization"})
        assert preflight.status_code == 405
        assert not [h for h in preflight.headers if h.lower().startswith("access-control-")]


@pytest.mark.parametrize("host", ["evil.example", "evil.example:80", "127.0.0.2:1", ""])
def test_a_request_for_another_host_is_403(tokenless, host):
    with httpx.Client(base_url=tokenless.url) as http:
        response = http.get("/api/health", headers={"Host": host})
        assert response.status_code == 403 and "does not answer to host" in response.json()["error"]["message"]


def test_loopback_names_are_answered(tokenless):
    for host in ("127.0.0.1", "localhost", f"localhost:{tokenless.port}", f"127.0.0.1:{tokenless.port}"):
        assert httpx.get(f"{tokenless.url}/api/health", headers={"Host": host}).status_code == 200


@pytest.mark.parametrize("args, env, words", [
    (["--host", "0.0.0.0", "--port", "0"], {}, "is not a loopback address: give a token"),
    (["--host", "192.168.1.10", "--port", "0"], {}, "is not a loopback address"),
    (["--port", "0"], {"BIPED_TOKEN": "short"}, "at least 16 characters"),
    (["--port", "0", "--token-file", "/nonexistent/token"], {}, "--token-file /nonexistent/token: cannot read it"),
    (["--port", "70000"], {}, "--port must be"),
    (["--port", "0", "--max-upload-mb", "0"], {}, "--max-upload-mb must be"),
    (["--port", "0", "--preset", "mocap"], {}, "holds codebooks made with"),
    (["--port", "0", "--amc-fps", "-1"], {}, "--amc-fps must be"),
])
def test_refused_starts_say_why_in_one_line(db, args, env, words, monkeypatch, capsys):
    from engine.cli import main

    monkeypatch.delenv("BIPED_TOKEN", raising=False)
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    assert main(["serve", str(db), "--quiet", *args]) == 2  # refused before anything is bound
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("biped: error: ") and words in err


def test_off_loopback_reads_need_the_token_too():
    from engine.errors import ConfigError
    from engine.serve.security import Access

    with pytest.raises(ConfigError, match="not a loopback address"):
        Access.for_bind("10.0.0.1", 8000, None, False)
    network = Access.for_bind("10.0.0.1", 8000, TOKEN, False)
    assert network.read_token and network.check(None, write=False)[0] == 401
    assert Access.for_bind("::1", 8000, None, False).check(None, write=False) is None


def test_tokens_are_compared_in_constant_time(monkeypatch):
    import hmac

    from engine.serve.security import Access

    compared = []
    original = hmac.compare_digest
    monkeypatch.setattr(hmac, "compare_digest", lambda a, b: compared.append((a, b)) or original(a, b))
    access = Access(TOKEN, False)
    assert access.check(f"Bearer {TOKEN}", write=True) is None
    assert access.check("Bearer nope-nope-nope-nope", write=True)[0] == 403
    assert compared == [(TOKEN.encode(), TOKEN.encode()), (b"nope-nope-nope-nope", TOKEN.encode())]


@pytest.mark.parametrize("given, kept", [
    ("../../etc/passwd", "passwd"), ("C:\\Users\\x\\walk.bvh", "walk.bvh"), ("/abs/run.bvh", "run.bvh"),
    ("..", "upload"), ("a\x00b\nc.bvh", "abc.bvh"), ("", "upload"), ("x" * 300, "x" * 255),
])
def test_a_client_file_name_is_reduced_to_a_bare_name(given, kept):
    from engine.serve.uploads import safe_name

    assert safe_name(given) == kept


def test_the_openapi_document_describes_every_route_and_only_those(tokenless):
    from engine.database import MotionDatabase
    from engine.serve.app import create_app
    from engine.serve.context import ServerConfig
    from engine.serve.security import Access
    from engine.serve.session import SharedDatabase

    with MotionDatabase.open(":memory:") as memory:
        app = create_app(SharedDatabase(memory), ServerConfig(Access(None, False)))
        routes = {(path, method.lower()) for path, methods in app.routes_table.items() for method in methods}
    document = httpx.get(f"{tokenless.url}/api/openapi.json").json()
    described = {(path, method) for path, item in document["paths"].items() for method in item}
    assert described == routes
    assert document["openapi"].startswith("3.")


def test_a_password_in_a_database_url_never_reaches_a_reader():
    from engine.serve.handling import without_passwords

    assert without_passwords("no motion 3 in postgresql://bob:s3cr%40t@db:5432/m") == \
        "no motion 3 in postgresql://bob:***@db:5432/m"
    assert without_passwords("postgresql://bob@db/m and m.db") == "postgresql://bob@db/m and m.db"


def test_sigterm_stops_cleanly_and_the_saved_index_is_loaded_next_time(db):
    with ServerProcess(db, env={"BIPED_TOKEN": None}) as first:
        httpx.get(f"{first.url}/api/health")
    assert first.process.returncode == 0 and "biped: stopped" in first.stderr
    with ServerProcess(db, env={"BIPED_TOKEN": None}) as second:
        assert httpx.get(f"{second.url}/api/info").json()["index_status"] == "loaded"


def test_settings_flags_reach_the_served_database(db, tmp_path):
    config = tmp_path / "k3.toml"
    config.write_text("[search]\nk = 3\n")
    with ServerProcess(db, "--host", "localhost", "--backend", "kdtree", "--config", str(config),
                       env={"BIPED_TOKEN": None}) as running:
        url = f"http://localhost:{running.port}"
        assert httpx.get(f"{url}/api/info").json()["backend"] == "kdtree"
        assert len(httpx.get(f"{url}/api/query", params={"id": 1}).json()["hits"]) == 2  # k = 3 of 3, less itself
    assert f"on http://localhost:{running.port}/" in running.stderr


def tiny_amc(frames: int, comment: str = "") -> bytes:
    lines = [f"# {comment}", ":FULLY-SPECIFIED", ":DEGREES"]
    for frame in range(1, frames + 1):
        lines += [str(frame), "root 0 10 0 0 0 0", f"upper {30 * (frame % 7) / 7:.3f} 0", f"lower {-20 * (frame % 5) / 5:.3f}"]
    return ("\n".join(lines) + "\n").encode()


def test_an_amc_upload_with_its_asf_part_and_the_amc_fps_flag(tmp_path):
    from engine.cli import main

    empty = tmp_path / "amc.db"
    assert main(["init", str(empty), "--quiet"]) == 0
    auth = {"Authorization": f"Bearer {TOKEN}"}
    with ServerProcess(empty, "--amc-fps", "30", env={"BIPED_TOKEN": TOKEN}) as running, \
            httpx.Client(base_url=running.url) as http:
        at_30 = http.post("/api/motions", headers=auth,
                          files={"file": ("02_01.amc", tiny_amc(120)), "asf": ("02.asf", TINY_ASF)})
        assert at_30.status_code == 201, at_30.text
        at_120 = http.post("/api/motions", params={"amc_fps": 120}, headers=auth,
                           files={"file": ("02_02.amc", tiny_amc(120, "again")), "asf": ("02.asf", TINY_ASF)})
        assert at_120.status_code == 201, at_120.text
        times = [http.get(f"/api/motions/{r.json()['id']}", params={"poses": 0}).json()["times_s"]
                 for r in (at_30, at_120)]
        # 120 frames: 3.97 s at the server's --amc-fps 30, 0.99 s at the upload's amc_fps=120
        assert 3.5 < times[0][-1] <= 119 / 30 and 0.5 < times[1][-1] <= 119 / 120
        hits = http.post("/api/query", params={"k": 1}, files={"file": ("x.amc", tiny_amc(120)),
                                                                "asf": ("x.asf", TINY_ASF)}).json()["hits"]
        assert hits[0]["id"] == at_30.json()["id"] and hits[0]["distance"] == pytest.approx(0.0, abs=1e-9)
