"""``bench serve`` end to end on a small database for a few seconds: the phases run, the
checks hold, the results are strict JSON, and the written motions are removed again."""

import json

from bench.cli import main


def test_bench_serve_smoke(tmp_path, capsys):
    db, out = tmp_path / "serve.db", tmp_path / "out"
    code = main(["serve", "--db", str(db), "--motions", "30", "--clients", "3", "--seconds", "1.5", "--kills", "1",
                 "--kill-after", "1", "--out", str(out), "--json", "--quiet"])
    document = json.loads(capsys.readouterr().out)
    assert code == 0 and document["passed"], document
    read, write = document["rows"]
    assert read["errors"] == 0 and read["requests"] > 0 and read["p99_ms"] >= read["p50_ms"] > 0
    assert write["errors"] == 0 and write["writes_acknowledged"] > 0 and write["writes_missing"] == 0
    (kill,) = document["kill_rows"]
    assert kill["check_healthy"] and kill["lost"] == 0 and kill["in_flight"] in ("absent", "whole")
    assert document["motions_after"] == 30  # the cache is left as it was found
    assert {p.name for p in out.iterdir()} >= {"results.json", "results.csv", "kills.csv"}
    json.loads((out / "results.json").read_text(), parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
