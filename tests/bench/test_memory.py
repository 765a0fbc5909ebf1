"""``bench memory`` at a tiny size: its result files, its strict JSON document with the fields
docs/robustness.md quotes, and one line with exit status 2 for a bad flag value."""

import csv
import json

import pytest

from bench.cli import main

ROW_FIELDS = {"format", "file_mb", "peak_mb", "baseline_mb", "goal_mb", "ratio", "frames", "seconds"}


def _refuse(constant):
    raise ValueError(f"not JSON (RFC 8259): {constant}")


def test_bench_memory_writes_its_results_and_strict_json(tmp_path, capsys):
    out = tmp_path / "memory"
    code = main(["memory", "--sizes", "0.2", "--formats", "bvh,amc", "--out", str(out), "--json", "--quiet"])
    assert code == 0
    document = json.loads(capsys.readouterr().out, parse_constant=_refuse)
    assert document["benchmark"] == "memory" and document["goal"] == "peak <= 3 x file + 200 MB"
    assert [row["format"] for row in document["rows"]] == ["bvh", "amc"]
    for row in document["rows"]:
        assert ROW_FIELDS <= row.keys()
        assert 0.15 < row["file_mb"] < 0.25 and row["frames"] > 0
        assert row["peak_mb"] >= row["baseline_mb"] > 0
        assert row["goal_mb"] == pytest.approx(3 * row["file_mb"] + 200)
        assert row["ratio"] == pytest.approx(row["peak_mb"] / row["goal_mb"])
    assert json.loads((out / "results.json").read_text(), parse_constant=_refuse)["rows"] == document["rows"]
    with open(out / "results.csv", newline="") as handle:
        assert [row["format"] for row in csv.DictReader(handle)] == ["bvh", "amc"]


@pytest.mark.parametrize("flags, problem", [
    (["--sizes", "0,x"], "--sizes '0,x': expected comma-separated sizes in MB"),
    (["--sizes", "600"], "--sizes '600': every size must be positive and at most 512 MB"),
    (["--formats", "gif"], "--formats 'gif': expected some of bvh, amc, milkshape"),
])
def test_a_bad_flag_value_is_one_line_and_exit_2(tmp_path, capsys, flags, problem):
    code = main(["memory", *flags, "--out", str(tmp_path / "memory"), "--quiet"])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.err.startswith(f"bench: error: {problem}") and captured.err.count("\n") == 1
    assert captured.out == "" and not (tmp_path / "memory").exists()
