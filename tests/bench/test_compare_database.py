"""``bench compare --db PATH``: the back-ends compared on a user's own database:
its stored codebooks, each stored motion a leave-one-out query."""

import json

import pytest

from bench.cli import main
from engine.database import MotionDatabase
from engine.synthetic import generate_many
from indexes.search import brute_force
from engine.codebook.distances import get_distance


@pytest.fixture(scope="module")
def database(tmp_path_factory):
    path = tmp_path_factory.mktemp("db") / "mine.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add_many(generate_many(12, seed=3))
    return path


def test_compare_runs_on_a_database_file(database, tmp_path, capsys):
    before = {p.name: p.read_bytes() for p in database.parent.iterdir()}
    out = tmp_path / "results"
    code = main(["compare", "--db", str(database), "--backends", "fastscan,kdtree", "--out", str(out), "--json",
                 "--quiet"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    document = json.loads(captured.out)
    assert document["database"] == str(database) and document["motions"] == 12 and document["repeats"] == 1
    assert [r["backend"] for r in document["rows"]] == ["fastscan", "kdtree"]
    for row in document["rows"]:
        assert row["queries"] == 12 and row["agreement"] == 1.0
    assert {p.name: p.read_bytes() for p in database.parent.iterdir()} == before  # read only, nothing beside it
    # the codebooks compared are the stored ones, not new quantizations of the motions
    with MotionDatabase.open(database) as db:
        codebooks = dict(db.store.codebooks())
        labels = {row.id: row.label for row in db.list()}
    assert document["codewords_per_repeat"] == sum(len(c) for c in codebooks.values())
    assert document["classes"] == {label: list(labels.values()).count(label) for label in set(labels.values())}
    distance = get_distance(document["distance"])
    hits = [brute_force(codebooks, codebooks[q], distance, frozenset({q})) for q in codebooks]
    expected = sum(sum(m.distance <= document["radius"] for m in h) for h in hits) / len(hits)
    assert document["rows"][0]["retrieved_per_query"] == pytest.approx(expected)


def test_compare_on_a_database_prints_its_table(database, tmp_path, capsys):
    code = main(["compare", "--db", str(database), "--repeats", "2", "--backends", "fastscan",
                 "--out", str(tmp_path), "--quiet"])
    stdout = capsys.readouterr().out
    assert code == 0
    assert stdout.startswith(f"database {database}: 12 motions")
    assert json.loads((tmp_path / "results.json").read_text())["rows"][0]["queries"] == 24


def test_a_missing_file_or_unknown_name_is_one_line_listing_the_data_sets(tmp_path, capsys):
    for name in (str(tmp_path / "missing.db"), "40motions"):
        assert main(["compare", "--db", name, "--out", str(tmp_path / "r"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1
        assert f"unknown data set {name!r}" in err and "30motions" in err and "synthetic-N" in err
        assert "database file" in err


def test_a_file_that_is_not_a_database_is_refused(tmp_path, capsys):
    other = tmp_path / "notes.txt"
    other.write_text("not a database\n")
    assert main(["compare", "--db", str(other), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
