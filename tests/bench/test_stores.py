"""``bench stores`` measures both stores on the same motions and checks they give the same hits."""

import json

from bench.cli import main


def test_bench_stores_writes_both_rows_and_checks_the_hits(postgres_url, tmp_path, capsys):
    out = tmp_path / "stores"
    code = main(["stores", "--motions", "12", "--queries", "4", "--repeats", "1", "--url", postgres_url,
                 "--out", str(out), "--json", "--quiet"])
    document = json.loads(capsys.readouterr().out)
    assert code == 0 and document["same_hits"] is True
    assert [row["store"] for row in document["rows"]] == ["sqlite", "postgres"]
    assert all(row["adds_per_s"] > 0 and row["query_p95_ms"] >= row["query_p50_ms"] > 0 for row in document["rows"])
    assert (out / "results.json").is_file() and (out / "results.csv").is_file()
    assert "s3cret" not in (out / "results.json").read_text()
