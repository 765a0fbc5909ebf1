"""One :class:`QueryRequest` checks every query option: the same rule and the same words from
the library, ``biped query`` and ``biped serve``."""

from __future__ import annotations

import httpx
import pytest

from engine.cli import main
from engine.database import MotionDatabase, QueryRequest
from engine.errors import QueryError
from engine.settings.query import (MAX_TIME_S, k_from_text, per_motion_from_text, radius_from_text,
                                   seconds_from_text)
from engine.errors import InvalidMotionError
from engine.limits import MAX_K, MAX_RADIUS
from engine.serve.process import ServerProcess

# (request options, words of the refusal) -- every rule of the request
REFUSED = [
    ({"k": 0}, "k must be a positive integer (at most 100000), got 0"),
    ({"k": MAX_K + 1}, f"k must be a positive integer (at most 100000), got {MAX_K + 1}"),
    ({"k": 2.5}, "k must be a positive integer"),
    ({"k": True}, "k must be a positive integer"),
    ({"k": "3"}, "k must be a positive integer"),
    ({"radius": -1.0}, 'radius must be a number >= 0 or "auto" (at most 1e+12), got -1.0'),
    ({"radius": float("inf")}, "radius must be a number >= 0"),
    ({"radius": float("nan")}, "radius must be a number >= 0"),
    ({"radius": MAX_RADIUS * 10}, "radius must be a number >= 0"),
    ({"radius": "wide"}, "radius must be a number >= 0"),
    ({"radius": True}, "radius must be a number >= 0"),
    ({"k": 3, "radius": 2.0}, "give k or radius, not both"),
    ({"start_s": 1.0}, "from goes with segments"),
    ({"end_s": 1.0, "per_motion": 2}, "to, per_motion go with segments"),
    ({"segments": True, "radius": "auto"}, 'radius "auto" is calibrated on whole motions'),
    ({"segments": True, "start_s": -1.0}, "from must be a number of seconds >= 0 (at most 86400), got -1.0"),
    ({"segments": True, "end_s": MAX_TIME_S + 1}, "to must be a number of seconds >= 0"),
    ({"segments": True, "start_s": 2.0, "end_s": 1.0}, "from (2 s) must come before to (1 s)"),
    ({"segments": True, "per_motion": 0}, "per_motion must be a positive integer (at most 100000), got 0"),
    ({"segments": "yes"}, "segments must be true or false"),
    ({"include_self": 1}, "include_self must be true or false"),
]


@pytest.mark.parametrize("options, words", REFUSED)
def test_a_request_refuses_a_bad_option_naming_it(options, words):
    with pytest.raises(QueryError, match=_literal(words)):
        QueryRequest(**options)
    assert issubclass(QueryError, InvalidMotionError)


def test_a_valid_request_keeps_its_options_and_takes_defaults_from_settings():
    from engine.settings import Settings

    asked = QueryRequest(segments=True, start_s=0, end_s=1, per_motion=2)
    assert (asked.start_s, asked.end_s, asked.per_motion) == (0.0, 1.0, 2)
    assert QueryRequest(radius=0).radius == 0.0 and QueryRequest(radius="auto").radius == "auto"
    assert QueryRequest().with_defaults(Settings(k=4)).k == 4
    threshold = QueryRequest().with_defaults(Settings(radius=3.0, threshold=True))
    assert (threshold.k, threshold.radius) == (None, 3.0)
    assert QueryRequest(k=2).with_defaults(Settings(k=4)).k == 2


@pytest.mark.parametrize("parse, text, words", [
    (k_from_text, "two", "k must be a positive integer (at most 100000), got 'two'"),
    (k_from_text, "0", "k must be a positive integer (at most 100000), got 0"),
    (radius_from_text, "wide", "radius must be a number >= 0 or \"auto\" (at most 1e+12), got 'wide'"),
    (radius_from_text, "inf", "radius must be a number >= 0"),
    (per_motion_from_text, "x", "per_motion must be a positive integer"),
    (lambda text: seconds_from_text("from", text), "nan", "from must be a number of seconds >= 0"),
])
def test_options_given_as_text_are_refused_in_the_same_words(parse, text, words):
    with pytest.raises(QueryError, match=_literal(words)):
        parse(text)
    assert k_from_text("7") == 7 and radius_from_text("auto") == "auto" and radius_from_text("2.5") == 2.5


# -- the library --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A database of three walks, saved to a file the command line and the server open too."""
    from engine import synthetic

    path = tmp_path_factory.mktemp("query") / "q.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add_many([synthetic.generate("walk", seed) for seed in range(3)])
    return path


LIBRARY = [
    ("query_id", {"k": 0}, "k must be a positive integer"),
    ("query_id", {"k": MAX_K + 1}, "k must be a positive integer (at most 100000)"),
    ("query_id", {"radius": float("inf")}, "radius must be a number >= 0"),
    ("query_id", {"radius": -1.0}, "radius must be a number >= 0"),
    ("query_id", {"k": 2, "radius": 1.0}, "give k or radius, not both"),
    ("query_segments_id", {"radius": "auto"}, "calibrated on whole motions"),
    ("query_segments_id", {"start_s": 2.0, "end_s": 1.0}, "from (2 s) must come before to (1 s)"),
    ("query_segments_id", {"per_motion": 0}, "per_motion must be a positive integer"),
]


@pytest.mark.parametrize("method, options, words", LIBRARY)
def test_the_library_refuses_with_the_request_rules(stored, method, options, words):
    with MotionDatabase.open(stored) as db:
        with pytest.raises(QueryError, match=_literal(words)):
            getattr(db, method)(1, **options)
        by_motion = db.query if method == "query_id" else db.query_segments
        with pytest.raises(QueryError, match=_literal(words)):
            by_motion(_walk(), **options)


def test_answer_runs_a_request_as_the_query_methods_do(stored):
    with MotionDatabase.open(stored) as db:
        assert db.answer(QueryRequest(k=2), motion_id=1).to_dict()["hits"] == db.query_id(1, k=2).to_dict()["hits"]
        assert [h.id for h in db.answer(QueryRequest(k=2, include_self=True), motion_id=1).hits][0] == 1
        with pytest.raises(InvalidMotionError, match="a motion or a motion_id"):
            db.answer(QueryRequest(k=2))


# -- the command line ---------------------------------------------------------------------------
CLI = [
    (["-k", "0"], "argument -k: k must be a positive integer (at most 100000), got 0"),
    (["-k", "two"], "argument -k: k must be a positive integer"),
    (["-k", str(MAX_K + 1)], "argument -k: k must be a positive integer (at most 100000)"),
    (["--radius", "inf"], "argument --radius: radius must be a number >= 0"),
    (["--radius", "-1"], "argument --radius: radius must be a number >= 0"),
    (["--radius", "wide"], "argument --radius: radius must be a number >= 0"),
    (["-k", "2", "--radius", "1"], "not allowed with argument"),
    (["--from", "1"], "from goes with segments"),
    (["--to", "1", "--per-motion", "2"], "to, per_motion go with segments"),
    (["--segments", "--radius", "auto"], 'radius "auto" is calibrated on whole motions'),
    (["--segments", "--from", "-1"], "from must be a number of seconds >= 0"),
    (["--segments", "--from", "2", "--to", "1"], "from (2 s) must come before to (1 s)"),
    (["--segments", "--per-motion", "0"], "argument --per-motion: per_motion must be a positive integer"),
]


@pytest.mark.parametrize("flags, words", CLI)
def test_biped_query_refuses_with_the_request_rules(stored, capsys, flags, words):
    try:
        code = main(["query", str(stored), "--id", "1", *flags])
    except SystemExit as stop:  # argparse refuses a flag's value itself
        code = stop.code
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("biped: error: ") and words in err, err


# -- the server ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def client(stored):
    with ServerProcess(stored) as running, httpx.Client(base_url=running.url, timeout=60) as http:
        yield http


SERVER = [
    ({"k": "0"}, "k must be a positive integer (at most 100000), got 0"),
    ({"k": "nan"}, "k must be a positive integer"),
    ({"k": str(MAX_K + 1)}, "k must be a positive integer (at most 100000)"),
    ({"radius": "inf"}, "radius must be a number >= 0"),
    ({"radius": "-1"}, "radius must be a number >= 0"),
    ({"radius": str(MAX_RADIUS * 10)}, "radius must be a number >= 0"),
    ({"k": "2", "radius": "1"}, "give k or radius, not both"),
    ({"from": "1"}, "from goes with segments"),
    ({"to": "1", "per_motion": "2"}, "to, per_motion go with segments"),
    ({"segments": "1", "radius": "auto"}, 'radius "auto" is calibrated on whole motions'),
    ({"segments": "1", "from": "-1"}, "from must be a number of seconds >= 0"),
    ({"segments": "1", "from": "2", "to": "1"}, "from (2 s) must come before to (1 s)"),
    ({"segments": "1", "per_motion": "0"}, "per_motion must be a positive integer"),
    ({"include_self": "maybe"}, "include_self must be true or false"),
]


@pytest.mark.parametrize("params, words", SERVER)
def test_the_server_refuses_with_the_request_rules(client, params, words):
    response = client.get("/api/query", params={"id": 1, **params})
    assert response.status_code == 400 and words in response.json()["error"]["message"], response.text


def test_the_server_answers_a_valid_request_as_the_library(client, stored):
    served = client.get("/api/query", params={"id": 1, "k": 2}).json()
    with MotionDatabase.open(stored) as db:
        assert [h["id"] for h in served["hits"]] == [h.id for h in db.query_id(1, k=2).hits]


def _walk():
    from engine import synthetic

    return synthetic.generate("walk", 99)


def _literal(words: str) -> str:
    import re

    return re.escape(words)
