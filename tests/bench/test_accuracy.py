"""``bench accuracy`` on small folders of files written with our own writers."""

import csv
import json

import numpy as np
import pytest

from bench import accuracy
from bench.accuracy import MethodResult, half_masks, render_synthetic, retrieval_scores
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
    assert stdout.startswith(f"dataset {folder.name}: 16 motions, 4 labels, 3 groups;")
    assert "cross mAP" in stdout and "time/DTW" in stdout and "half A groups:" in stdout
    document = json.loads((out / "results.json").read_text())
    assert document["motions"] == 16 and sum(document["labels"].values()) == 16
    assert [s["file"].endswith("broken_walk_g0_000.bvh") for s in document["skipped"]] == [True]
    methods = [(r["feature"], r["kind"], r["distance"]) for r in document["rows"]]
    assert methods == [(f, "codebook", d) for f in ("angles", "positions") for d in ("hausdorff", "modified_hausdorff")] + [
        (f, k, "") for f in ("angles", "positions") for k in ("dtw", "mean-pose")]
    for row in document["rows"]:
        for key in ("p_at_1", "p_at_5", "p_at_10", "map", "cross_group_map", "precision_at_calibrated",
                    "recall_at_calibrated"):
            assert 0.0 <= row[key] <= 1.0, (row["method"], key)
        assert row["queries"] == 16 and row["latency_ms_p50"] > 0 and row["hits_at_calibrated"] >= 0
        assert row["map"] > 0.4  # four well-separated kinds: far above chance (about 0.25)
    dtw = next(r for r in document["rows"] if r["kind"] == "dtw")
    assert dtw["time_vs_dtw"] == 1.0 and dtw["cross_group_map_vs_dtw"] == 0.0
    codebook = document["rows"][0]
    assert codebook["codewords_mean"] >= 1 and codebook["codewords_min"] <= codebook["codewords_max"]
    assert set(document["group_halves"]["a"]) | set(document["group_halves"]["b"]) == {"g0", "g1", "g2"}
    with open(out / "results.csv") as f:
        assert len(list(csv.DictReader(f))) == len(document["rows"])


def test_presets_levers_weighted_distance_and_reranking(folder, tmp_path, capsys):
    code = main(["accuracy", "--data", str(folder), "--label-pattern", r"set_([^_]+)_", "--preset", "mocap,paper",
                 "--baselines", "mean-pose", "--out", str(tmp_path / "p"), "--json", "--quiet"])
    document = json.loads(capsys.readouterr().out)
    assert code == 0 and [r["method"] for r in document["rows"][:2]] == ["mocap preset", "paper preset"]
    assert document["rows"][0]["feature"] == "positions+v0.5" and document["rows"][1]["feature"] == "angles"
    # the mean pose on positions without velocities, then with, then on angles
    assert [r["feature"] for r in document["rows"][2:]] == ["positions", "positions+v0.5", "angles"]
    code = main(["accuracy", "--data", str(folder), "--label-pattern", r"set_([^_]+)_", "--levers", "--baselines",
                 "none", "--out", str(tmp_path / "l"), "--json", "--quiet"])
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert code == 0 and rows[0]["method"] == "mocap preset" and rows[-1]["method"] == "paper preset"
    by_name = {r["method"]: r for r in rows}
    assert by_name["velocities off"]["feature"] == "positions" and by_name["scaling standardize"]["feature"] == "positions+v0.5+scaled"
    assert by_name["distance weighted modified hausdorff"]["distance"] == "weighted_modified_hausdorff"
    assert by_name["re-rank top 20 by sequence DTW"]["rerank"] == 20
    assert by_name["quantizer lbg 8"]["codewords_max"] <= 8 < by_name["quantizer lbg 32"]["codewords_max"]
    for row in rows:
        assert 0.4 < row["map"] <= 1.0, row["method"]


def test_a_reranked_variant_keeps_the_motions_and_changes_only_the_head(folder, tmp_path, capsys):
    args = ["accuracy", "--data", str(folder), "--label-pattern", r"set_([^_]+)_", "--feature", "positions",
            "--distance", "modified_hausdorff", "--baselines", "none", "--json", "--quiet"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    plain = json.loads(capsys.readouterr().out)["rows"][0]
    assert main(args + ["--rerank", "5", "--out", str(tmp_path / "b")]) == 0
    reranked = json.loads(capsys.readouterr().out)["rows"][0]
    # the threshold is the base distance's, so what it retrieves is the same
    assert reranked["precision_at_calibrated"] == plain["precision_at_calibrated"]
    assert reranked["recall_at_calibrated"] == plain["recall_at_calibrated"]
    assert reranked["queries"] == plain["queries"] == 16


def test_missing_dtw_is_reported_as_skipped(folder, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(accuracy, "dtw_unavailable", lambda: "dtaidistance's compiled C library is missing")
    code = main(["accuracy", "--data", str(folder), "--label-pattern", r"set_([^_]+)_", "--feature", "expmap",
                 "--distance", "hausdorff", "--keyframes", "adaptive", "--step", "0.25", "--out", str(tmp_path), "--json",
                 "--quiet"])
    document = json.loads(capsys.readouterr().out)
    assert code == 0 and [r["kind"] for r in document["rows"]] == ["codebook", "mean-pose"]
    assert document["skipped_methods"] == [{"method": "dtw", "reason": "dtaidistance's compiled C library is missing"}]
    assert document["variants"][0]["keyframes"]["rule"] == "adaptive" and document["rows"][0]["cross_group_map"] is None
    assert document["rows"][0]["time_vs_dtw"] is None  # strict JSON: undefined is null, not NaN


def test_usage_errors(folder, tmp_path, capsys):
    assert main(["accuracy", "--data", str(tmp_path / "absent"), "--label-pattern", "(x)", "--quiet"]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["accuracy", "--data", str(folder), "--label-pattern", "x", "--quiet"]) == 2
    assert "needs a group in parentheses" in capsys.readouterr().err
    assert main(["accuracy", "--data", str(folder), "--label-pattern", "(x)", "--feature", "quats", "--quiet"]) == 2
    assert "unknown feature kind quats; valid: angles, expmap, positions, canonical" in capsys.readouterr().err
    assert main(["accuracy", "--data", str(folder), "--label-pattern", "(zzz)", "--quiet"]) == 2
    assert "0 usable motion file(s)" in capsys.readouterr().err


def test_scores_cross_group_ranking_and_the_calibrated_threshold():
    labels = np.array(["a", "a", "a", "b", "b"])
    groups = np.array(["x", "x", "y", "y", "x"])
    distances = np.array([[0, 1, 3, 2, 4], [1, 0, 1, 5, 5], [3, 1, 0, 5, 5], [2, 5, 5, 0, 1], [4, 5, 5, 1, 0]], float)
    orders = [np.array([1, 3, 2, 4]), np.array([0, 2, 3, 4]), np.array([1, 0, 3, 4]), np.array([4, 0, 1, 2]),
              np.array([3, 0, 1, 2])]
    row = retrieval_scores(MethodResult(orders, distances, [0.001] * 5), labels, groups, 0.4)
    # query 0 (a, x) ranks: 1 (a, x), 3 (b, y), 2 (a, y), 4 (b, x): AP (1 + 2/3) / 2
    assert row["p_at_1"] == 1.0 and row["queries"] == 5
    # pairs: 1,1,1,2,3,4,5,5,5,5 -> the 40% quantile is 2: query 0 retrieves 1 and 3, half relevant
    assert row["calibrated_radius"] == 2.0
    assert row["latency_ms_p50"] == pytest.approx(1.0)
    a, b = half_masks(groups)
    assert a.sum() + b.sum() == 5 and not (a & b).any()
    assert set(groups[a]) != set(groups[b])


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
