"""``bench segments`` on a small run: planted ground truth judged, window indexes checked
against brute force, strict JSON."""

import json

from bench.cli import main


def test_bench_segments_small_run(tmp_path, capsys):
    code = main(["segments", "--takes", "2", "--sizes", "400", "--backends", "fastscan,kdtree", "--queries", "4",
                 "--out", str(tmp_path / "out"), "--json"])
    out = capsys.readouterr().out
    assert code == 0
    document = json.loads(out)
    (planted,) = document["planted"]
    assert planted["dataset"] == "synthetic" and planted["queries"] == 16 and 0 <= planted["top1_content_accuracy"] <= 1
    assert planted["median_time_error_s"] >= 0 and planted["windows"] > planted["planted"]
    rows = {r["backend"]: r for r in document["rows"]}
    assert set(rows) == {"numpy-brute-force", "fastscan", "kdtree"}
    assert rows["fastscan"]["agreement"] == 1.0 and rows["kdtree"]["agreement"] == 1.0
    assert (tmp_path / "out" / "results.json").exists() and (tmp_path / "out" / "planted" / "results.csv").exists()


def test_bench_segments_refuses_bad_flags(tmp_path, capsys):
    assert main(["segments", "--sizes", "0", "--out", str(tmp_path)]) == 2
    assert "must be positive" in capsys.readouterr().err
