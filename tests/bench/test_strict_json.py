"""Every JSON document a bench writes is strict JSON (RFC 8259): no ``NaN`` or ``Infinity``;
a value that is not a number is ``null``."""

import json
import math

import pytest

from bench.accuracy import render_synthetic
from bench.cli import main
from bench import report


def _refuse(constant):
    raise ValueError(f"not JSON (RFC 8259): {constant}")


def strict_loads(text: str):
    return json.loads(text, parse_constant=_refuse)


def test_strict_json_maps_nan_and_infinity_to_null():
    document = {"a": float("nan"), "b": [1.0, float("inf"), -math.inf], "c": {"d": (2, float("nan"))}, "e": "NaN"}
    assert strict_loads(report.strict_json(document)) == {"a": None, "b": [1.0, None, None], "c": {"d": [2, None]}, "e": "NaN"}


def test_write_results_writes_strict_json(tmp_path):
    report.write_results({"rows": [{"x": float("nan")}]}, tmp_path)
    assert strict_loads((tmp_path / "results.json").read_text()) == {"rows": [{"x": None}]}


def test_compare_json_is_strict_when_a_ratio_is_undefined(tmp_path, capsys):
    # a threshold nothing is within: precision at the threshold is 0/0
    code = main(["compare", "--repeats", "1", "--backends", "fastscan", "--radius", "1e-9",
                 "--out", str(tmp_path), "--json", "--quiet"])
    assert code == 0
    printed = strict_loads(capsys.readouterr().out)
    assert printed["rows"][0]["precision_at_radius"] is None
    assert strict_loads((tmp_path / "results.json").read_text())["rows"][0]["precision_at_radius"] is None


def test_accuracy_json_is_strict_without_a_dtw_baseline(tmp_path, capsys):
    folder = tmp_path / "clips"
    for k, path in enumerate(sorted(render_synthetic(folder / "raw", 8, seed=5))):
        path.rename(folder / f"set_{path.name.split('_')[1]}_{k:03d}.bvh")
    out = tmp_path / "out"
    code = main(["accuracy", "--data", str(folder), "--label-pattern", r"set_([^_]+)_", "--baselines", "mean-pose",
                 "--out", str(out), "--json", "--quiet"])
    assert code == 0
    printed = strict_loads(capsys.readouterr().out)
    assert all(row["time_vs_dtw"] is None for row in printed["rows"])
    strict_loads((out / "results.json").read_text())
