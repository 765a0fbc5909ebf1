"""``bench accuracy`` on small folders of files written with our own writers."""

import csv
import json

import numpy as np
import pytest

from bench import accuracy
from bench.accuracy import _Scores, render_synthetic
from bench.baselines import DTWBaseline, MeanPoseBaseline, dtw_unavailable
from bench.cli import main


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """16 synthetic clips rendered to dense BVH, renamed to carry a label and a group."""
    root = tmp_path_factory.mktemp("clips")
    for k, path in enumerate(sorted(render_synthetic(root / "raw", 16, seed=5))):
        kind = path.name.split("_")[1]
        path.rename(root / f"set_{kind}_g{k % 3}_{k:03d}.bvh")
    (root / "set_walk_g0_notes.json").write_text("{}")  # not a motion file suffix: ignored
    (root / "broken_walk_g0_000.bvh").write_text("HIERARCHY\nROOT x\n")  # no label match: skipped
    return root


def test_accuracy_table_json_and_csv(folder, tmp_path, capsys):
    out = tmp_path / "results"
    code = main(["accuracy", "--data", str(folder), "--label-pattern", r"set_([^_]+)_", "--group-pattern",
                 r"set_[^_]+_([^_]+)_", "--feature", "angles,positions", "--out", str(out), "--quiet"])
    stdout = capsys.readouterr().out
    assert code == 0
    assert stdout.startswith(f"dataset {folder.name}: 16 motions, 4 labels, 3 groups; keyframes fixed step 0.1667 s")
    assert "feature positions (60 dims" in stdout and "cross-group mAP" in stdout
    document = json.loads((out / "results.json").read_text())
    assert document["motions"] == 16 and sum(document["labels"].values()) == 16
    assert [s["file"].endswith("broken_walk_g0_000.bvh") for s in document["skipped"]] == [True]
    methods = [(r["feature"], r["kind"], r["distance"]) for r in document["rows"]]
    assert methods == [(f, k, d) for f in ("angles", "positions") for k, d in
                       (("codebook", "hausdorff"), ("codebook", "modified_hausdorff"), ("dtw", ""), ("mean-pose", ""))]
    for row in document["rows"]:
        for key in ("p_at_1", "p_at_5", "p_at_10", "map", "cross_group_map"):
            assert 0.0 <= row[key] <= 1.0, (row["method"], key)
        assert row["queries"] == 16 and row["latency_ms_p50"] > 0
        assert row["map"] > 0.4  # four well-separated kinds: far above chance (about 0.25)
    codebook = document["rows"][0]
    assert codebook["codewords_mean"] >= 1 and codebook["codewords_min"] <= codebook["codewords_max"]
    assert document["features"]["positions"]["dimension"] == 60
    with open(out / "results.csv") as f:
        assert len(list(csv.DictReader(f))) == len(document["rows"])


def test_missing_dtw_is_reported_as_skipped(folder, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(accuracy, "dtw_unavailable", lambda: "dtaidistance's compiled C library is missing")
    code = main(["accuracy", "--data", str(folder), "--label-pattern", r"set_([^_]+)_", "--feature", "expmap",
                 "--distance", "hausdorff", "--keyframes", "adaptive", "--step", "0.25", "--out", str(tmp_path), "--json",
                 "--quiet"])
    document = json.loads(capsys.readouterr().out)
    assert code == 0 and [r["kind"] for r in document["rows"]] == ["codebook", "mean-pose"]
    assert document["skipped_methods"] == [{"method": "dtw", "reason": "dtaidistance's compiled C library is missing"}]
    assert document["keyframes"]["rule"] == "adaptive" and np.isnan(document["rows"][0]["cross_group_map"])


def test_usage_errors(folder, tmp_path, capsys):
    assert main(["accuracy", "--data", str(tmp_path / "absent"), "--label-pattern", "(x)", "--quiet"]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["accuracy", "--data", str(folder), "--label-pattern", "x", "--quiet"]) == 2
    assert "needs a group in parentheses" in capsys.readouterr().err
    assert main(["accuracy", "--data", str(folder), "--label-pattern", "(x)", "--feature", "quats", "--quiet"]) == 2
    assert "unknown feature kind quats; valid: angles, expmap, positions" in capsys.readouterr().err
    assert main(["accuracy", "--data", str(folder), "--label-pattern", "(zzz)", "--quiet"]) == 2
    assert "0 usable motion file(s)" in capsys.readouterr().err


def test_scores_and_cross_group_ranking():
    labels = np.array(["a", "a", "a", "b", "b"])
    groups = np.array(["x", "x", "y", "y", "x"])
    scores = _Scores()
    # query 0 (a, x) ranks: 1 (a, x), 3 (b, y), 2 (a, y), 4 (b, x)
    scores.add(np.array([1, 3, 2, 4]), 0, labels, groups, True)
    row = scores.row()
    assert row["p_at_1"] == 1.0 and row["map"] == pytest.approx((1 + 2 / 3) / 2)
    # group x removed: 3 (b, y), 2 (a, y): the only relevant one is second
    assert row["cross_group_map"] == pytest.approx(0.5)


def test_baselines():
    rng = np.random.default_rng(0)
    sequences = [rng.normal(size=(n, 4)) for n in (5, 7, 3)]
    mean = MeanPoseBaseline(sequences)
    distances = mean.distances(sequences[1])
    assert distances[1] == 0.0 and distances.shape == (3,)
    if dtw_unavailable() is None:
        dtw = DTWBaseline(sequences)
        d = dtw.distances(sequences[0])
        assert d[0] == 0.0 and np.all(d[1:] > 0)
        assert dtw.distances(np.repeat(sequences[2], 2, axis=0))[2] == 0.0  # warping absorbs repeats
