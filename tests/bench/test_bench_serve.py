"""``bench serve`` end to end on a small database for a few seconds, on both stores in one run:
the phases run, the checks hold, both stores hold the same motions, the results are strict
JSON, the written motions are removed again, and misused store flags are refused."""

import json

import pytest

from bench.cli import main


def test_bench_serve_smoke_on_both_stores(tmp_path, capsys, monkeypatch, postgres_cluster):
    monkeypatch.chdir(tmp_path)  # the SQLite cache goes to results/cache/ here
    out = tmp_path / "out"
    code = main(["serve", "--stores", "sqlite,postgres", "--motions", "30", "--clients", "3", "--seconds", "1.5",
                 "--kills", "1", "--kill-after", "1", "--out", str(out), "--json", "--quiet"])
    document = json.loads(capsys.readouterr().out)
    assert code == 0 and document["passed"], document
    assert document["stores"] == ["sqlite", "postgres"] and [r["store"] for r in document["rows"]] == \
        ["sqlite", "sqlite", "postgres", "postgres"]
    for store in ("sqlite", "postgres"):
        read, write = [r for r in document["rows"] if r["store"] == store]
        assert read["errors"] == 0 and read["requests"] > 0 and read["p99_ms"] >= read["p50_ms"] > 0
        assert write["errors"] == 0 and write["writes_acknowledged"] > 0 and write["writes_missing"] == 0
        (kill,) = [r for r in document["kill_rows"] if r["store"] == store]
        assert kill["check_healthy"] and kill["lost"] == 0 and kill["in_flight"] in ("absent", "whole")
    assert [run["motions_after"] for run in document["runs"]] == [30, 30]  # each left as it was found
    assert document["runs"][1]["location"].startswith("postgresql://") and "s3cret" not in json.dumps(document)
    assert (tmp_path / "results" / "cache" / "serve-synthetic-30.db").exists()
    assert {p.name for p in out.iterdir()} >= {"results.json", "results.csv", "kills.csv"}
    json.loads((out / "results.json").read_text(), parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))


@pytest.mark.parametrize("flags, words", [
    (["--stores", "sqlite,mysql"], "give each of sqlite, postgres at most once"),
    (["--stores", "sqlite,sqlite"], "at most once"),
    (["--db", "x.db", "--stores", "sqlite"], "does not go with --stores"),
])
def test_bench_serve_refuses_misused_store_flags(tmp_path, capsys, flags, words):
    assert main(["serve", *flags, "--motions", "30", "--seconds", "1", "--out", str(tmp_path / "out")]) == 2
    assert words in capsys.readouterr().err
