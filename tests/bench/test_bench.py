"""``bench compare`` end to end on the 30-motion set (few repetitions: behaviour, not speed)."""

import csv
import json

from bench.cli import main
from bench.metrics import average_precision, precision_at, same_ranking
from indexes import available_backends


def test_compare_writes_json_csv_and_plot_and_every_exact_backend_agrees(tmp_path, capsys):
    out = tmp_path / "results"
    code = main(["compare", "--db", "30motions", "--repeats", "2", "--out", str(out), "--quiet"])
    stdout = capsys.readouterr().out
    assert code == 0
    assert stdout.startswith("dataset 30motions: 30 motions")
    document = json.loads((out / "results.json").read_text())
    assert document["motions"] == 30 and document["repeats"] == 2 and document["dof"] == 36
    assert [r["backend"] for r in document["rows"]] == available_backends()
    for row in document["rows"]:
        assert row["queries"] == 60
        if row["exact"]:
            assert row["agreement"] == 1.0
        assert 0.0 <= row["map"] <= 1.0 and 0.0 <= row["precision_at_k"] <= 1.0
    with open(out / "results.csv") as f:
        assert len(list(csv.DictReader(f))) == len(document["rows"])
    assert (out / "latency.png").stat().st_size > 1000


def test_compare_json_flag_prints_only_json(tmp_path, capsys):
    code = main(["compare", "--repeats", "1", "--backends", "fastscan", "--out", str(tmp_path), "--json", "--quiet"])
    assert code == 0
    assert json.loads(capsys.readouterr().out)["rows"][0]["backend"] == "fastscan"


def test_unknown_dataset_and_backend_are_usage_errors(tmp_path, capsys):
    assert main(["compare", "--db", "40motions", "--out", str(tmp_path), "--quiet"]) == 2
    assert "unknown data set '40motions'" in capsys.readouterr().err
    assert main(["compare", "--backends", "kd", "--repeats", "1", "--out", str(tmp_path), "--quiet"]) == 2
    assert "unknown back-end 'kd'" in capsys.readouterr().err


def test_metrics():
    assert average_precision([True, False, True], 2) == (1 + 2 / 3) / 2
    assert average_precision([False, False], 2) == 0.0
    assert precision_at([True, False, True, True], 2) == 0.5
    assert same_ranking([1.0, 2.0, 2.0], [5, 7, 6], [1.0, 2.0, 2.0], [5, 6, 7])
    assert not same_ranking([1.0, 2.0], [5, 7], [1.0, 2.0], [7, 5])
    assert not same_ranking([1.0], [5], [1.0, 2.0], [5, 6])


def test_scale_runs_every_backend_against_brute_force_and_writes_a_plot(tmp_path, capsys):
    out = tmp_path / "scale"
    code = main(["scale", "--sizes", "30,300", "--queries", "3", "--backends", "fastscan,kdtree,faiss-hnsw",
                 "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    document = json.loads((out / "results.json").read_text())
    rows = {(r["n"], r["backend"]): r for r in document["rows"]}
    assert set(rows) == {(n, b) for n in (30, 300) for b in ("numpy-brute-force", "fastscan", "kdtree", "faiss-hnsw")}
    for (n, backend), row in rows.items():
        if row["exact"]:
            assert row["agreement"] == 1.0 and row["recall"] == 1.0
        assert row["topk_ms_p50"] > 0 and row["speedup_topk"] > 0
    assert (out / "latency-vs-n.png").stat().st_size > 1000
    assert "N" in captured.out and "results written to" in captured.out


def test_scale_skips_a_backend_over_the_budget(tmp_path, capsys):
    code = main(["scale", "--sizes", "30,3000", "--queries", "2", "--backends", "fastscan", "--budget-s", "0.0001",
                 "--out", str(tmp_path), "--json", "--quiet"])
    document = json.loads(capsys.readouterr().out)
    assert code == 0
    assert [s["n"] for s in document["skipped"]] == [3000]
    assert "exceeds the 0 s budget" in document["skipped"][0]["reason"]
