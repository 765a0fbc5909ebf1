"""Limits that hold: every number a user or a file controls has a bound checked up front
(engine/limits.py), and the costs that grew faster than the input are now in proportion to it.

Each test reproduces one case that used to crash, hang or exhaust memory: an
identity-sized PCA basis for a 10,000-joint rig, a quadratic pelvis scan, a frame time of
1e-310, a bad value at the end of a large BVH read line by line, hostile back-end options
(one segfaulted libspatialindex), a deeply nested TOML config, an unbounded LBG run, and faiss
blobs handed to FAISS's C++ deserializer.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from engine import MotionDatabase
from engine.cli import main
from engine.settings import KeyframeSpec, QuantizerParams, Settings, load_settings, settings_from_mapping
from engine.errors import ConfigError, FormatError
from engine.body import body_of
from engine.formats import read_bvh
from engine.limits import MAX_CONFIG_DEPTH, MAX_ITERATIONS, bounded, nesting_depth
from engine.body.skeleton import Joint, Skeleton
from engine.synthetic import generate, generate_many
from indexes.bounds import pca_basis
from indexes.errors import IndexOptionError
from indexes.persist import write_index_file
from indexes.registry import backend_class, create_index
from indexes.summaries import MotionSummaries
from support import ROOT, memory_cap  # noqa: F401  (memory_cap is autouse: a regression here must not exhaust the machine)




def _one_line_error(capsys, code: int) -> str:
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    return err


# -- the helper ---------------------------------------------------------------------------------
def test_bounded_names_key_value_and_range():
    assert bounded("n", 5, low=1, high=8, integer=True) == 5
    assert bounded("x", 2, low=0, high=3.5) == 2.0
    for value in (0, 9, 2.0, True, "3", None):
        with pytest.raises(ConfigError, match=r"n must be a positive integer \(at most 8\), got"):
            bounded("n", value, low=1, high=8, integer=True)
    for value in (float("nan"), float("inf"), -1, 4):
        with pytest.raises(ConfigError, match=r"x must be a number >= 0 \(at most 3.5\)"):
            bounded("x", value, low=0, high=3.5)
    with pytest.raises(FormatError, match="f line 3: t must be a number of seconds from 1e-06 to 3600, got 0"):
        bounded("t", 0, low=1e-6, high=3600, unit="seconds", error=FormatError, what="f line 3")
    assert nesting_depth({"a": [1, [2, {"b": 3}]]}) == 4 and nesting_depth(3) == 0


# -- item 3: a 10,000-joint rig -------------------------------------------------------------------
def test_pca_basis_allocates_no_identity_of_the_dimension():
    dim = 30_000  # np.eye(30000) alone is 7.2 GB; the cap is 2 GB
    for rows in (1, 2, 5):
        centre, basis = pca_basis(np.random.default_rng(0).normal(size=(rows, dim)).astype(np.float32), 8)
        assert basis.shape == (dim, 8) and centre.shape == (dim,)
        np.testing.assert_allclose(basis.T @ basis, np.eye(8), atol=1e-9)
    summaries = MotionSummaries(dim)  # what every back-end builds when the index opens
    assert summaries.directions.shape[1] == dim


def test_pca_basis_few_rows_keeps_their_principal_axis():
    rng = np.random.default_rng(1)
    direction = rng.normal(size=50)
    direction /= np.linalg.norm(direction)
    points = np.outer(np.arange(6.0), direction) + 3.0
    _, basis = pca_basis(points, 4)
    assert abs(abs(float(basis[:, 0] @ direction)) - 1.0) < 1e-9
    np.testing.assert_allclose(basis.T @ basis, np.eye(4), atol=1e-9)


def test_forward_axis_is_linear_in_the_pelvis_children():
    joints = [Joint("root", None, "ZXY"), Joint("pelvis", "root", "ZXY")]
    joints += [Joint(f"c{i}", "pelvis", "X", (float(i % 7) - 3.0, 1.0 + i % 3, 0.5)) for i in range(10_000)]
    skeleton = Skeleton("flat", tuple(joints))
    start = time.perf_counter()
    body = body_of(skeleton)
    assert time.perf_counter() - start < 3.0  # was 118 s
    assert body.forward.shape == (3,)


def test_forward_axis_of_a_biped_unchanged():
    from engine.body.skeleton import default_biped
    forward = body_of(default_biped()).forward
    assert np.allclose(np.abs(forward), np.abs(np.round(forward)))  # an axis of the rig


# -- item 4: frame time and keyframe step ---------------------------------------------------------
def _bvh(frame_time: str, frames: int = 2, last: str = "0.0") -> bytes:
    rows = ["0.0 0.0 0.0 1.0 2.0 3.0 4.0 5.0 6.0"] * (frames - 1) + [f"0.0 0.0 0.0 1.0 2.0 3.0 4.0 5.0 {last}"]
    return ("HIERARCHY\nROOT hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition"
            " Zrotation Xrotation Yrotation\n  JOINT leg\n  {\n    OFFSET 0 -1 0\n    CHANNELS 3 Zrotation"
            " Xrotation Yrotation\n    End Site\n    {\n      OFFSET 0 -1 0\n    }\n  }\n}\nMOTION\n"
            f"Frames: {frames}\nFrame Time: {frame_time}\n" + "\n".join(rows) + "\n").encode()


@pytest.mark.parametrize("frame_time", ["1e-310", "1e-7", "3601", "1e300"])
def test_frame_time_out_of_range_is_a_format_error(frame_time):
    with pytest.raises(FormatError, match=r"line 18: Frame Time: .*; expected a positive number of seconds from 1e-06 to 3600"):
        read_bvh(_bvh(frame_time))


def test_frame_time_bounds_accepted():
    assert read_bvh(_bvh("1e-6")).frame_time_s == 1e-6
    assert read_bvh(_bvh("3600")).frame_time_s == 3600.0


@pytest.mark.parametrize("command", [["query", "{db}", "{file}"], ["render", "{file}", "--out", "{png}"],
                                     ["add", "{db}", "{file}"]])  # add: exit 1 or 2 (a run that failed)
def test_cli_refuses_a_tiny_frame_time_in_one_line(tmp_path, capsys, command):
    pytest.importorskip("matplotlib")
    file = tmp_path / "tiny.bvh"
    file.write_bytes(_bvh("1e-310"))
    db = tmp_path / "m.db"
    assert main(["init", str(db)]) == 0
    capsys.readouterr()
    args = [a.format(db=db, file=file, png=tmp_path / "x.png") for a in command]
    code = main(args)
    err = _one_line_error(capsys, 2 if command[0] == "add" and code in (1, 2) else code)
    assert "Frame Time" in err


@pytest.mark.parametrize("step", [1e308, 3601.0, -1.0, float("nan")])
def test_keyframe_step_out_of_range_is_a_config_error(step):
    with pytest.raises(ConfigError, match=r"step_s must be a number of seconds >= 0 \(at most 3600\)"):
        KeyframeSpec(step_s=step)


def test_keyframe_step_config_refused_up_front(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[features.keyframes]\nstep_s = 1e308\n")
    with pytest.raises(ConfigError, match="step_s"):
        load_settings(path, env={})


# -- item 10: refusing a large bad BVH costs about what reading it does -----------------------------
def test_a_bad_value_at_the_end_of_a_large_bvh_is_refused_fast(tmp_path):
    frames = 60_000  # about 3.5 MB
    good = _bvh("0.0333", frames=frames)
    bad = _bvh("0.0333", frames=frames, last="6.0x")
    start = time.perf_counter()
    read_bvh(good)
    read_s = time.perf_counter() - start
    start = time.perf_counter()
    with pytest.raises(FormatError) as caught:
        read_bvh(bad)
    refuse_s = time.perf_counter() - start
    assert f"line {18 + frames}: value 9 of frame {frames}, '6.0x', is not a number" in str(caught.value)
    assert refuse_s < 3 * read_s + 0.2, (read_s, refuse_s)


@pytest.mark.parametrize("last, message", [
    ("nan", "value 9 of frame {frames} is nan; values must be finite"),
    ("1e10", "value 9 of frame {frames} is 1e10; values must be within ±1e+09"),
    ("1 2", "expected 9 values per frame, found 10"),
])
def test_large_bvh_diagnosis_names_the_line(last, message):
    frames = 20_000
    with pytest.raises(FormatError) as caught:
        read_bvh(_bvh("0.0333", frames=frames, last=last))
    assert f"line {18 + frames}: " + message.format(frames=frames) in str(caught.value)


def test_bvh_diagnosis_of_an_early_bad_line_and_extra_frames():
    data = _bvh("0.0333", frames=5).replace(b"4.0 5.0 6.0\n", b"4.0 5.0 six\n", 1)
    with pytest.raises(FormatError, match=r"line 19: value 9 of frame 1, 'six', is not a number"):
        read_bvh(data)
    data = _bvh("0.0333", frames=5) + b"1 2 3 4 5 6 7 8 9\n"
    with pytest.raises(FormatError, match=r"line 24: more frame lines than the 5 declared"):
        read_bvh(data)
    data = _bvh("0.0333", frames=5).replace(b"Frames: 5", b"Frames: 7")
    with pytest.raises(FormatError, match=r"line 23: the file ends after 5 of 7 frames"):
        read_bvh(data)


# -- item 11: hostile configuration values ---------------------------------------------------------
HOSTILE_OPTIONS = [
    ("rtree", {"leaf_capacity": 9223372036854775807}, "rtree option leaf_capacity must be an integer from 2 to"),
    ("rtree", {"leaf_capacity": 1}, "rtree option leaf_capacity must be an integer from 2 to"),
    ("rtree", {"dims": 10_000}, "rtree option dims must be a positive integer (at most 32)"),
    ("kdtree", {"dims": 10_000}, "kdtree option dims must be a positive integer (at most 32)"),
    ("kdtree", {"pending": 1e300}, "kdtree option pending must be a positive number (at most 100)"),
    ("fastscan", {"probes": 1_000_000_000_000}, "fastscan option probes must be a positive integer (at most"),
    ("fastscan", {"probes": 1e12}, "fastscan option probes must be a positive integer (at most"),
    ("fastscan", {"group_size": 10**12}, "fastscan option group_size must be a positive integer (at most"),
    ("faiss", {"threads": 10**9}, "faiss option threads must be a positive integer (at most"),
    ("faiss", {"query_probes": 10**9}, "faiss option query_probes must be a positive integer (at most"),
    ("faiss-hnsw", {"M": 1e9}, "faiss option M must be an integer from 2 to"),
    ("faiss-hnsw", {"M": 1_000_000_000}, "faiss option M must be an integer from 2 to"),
    ("faiss-hnsw", {"ef_search": 10**12}, "faiss option ef_search must be a positive integer (at most"),
]


@pytest.mark.parametrize("backend, options, message", HOSTILE_OPTIONS)
def test_hostile_backend_options_are_config_errors(backend, options, message):
    try:
        backend_class(backend)
    except ImportError:
        pytest.skip(f"{backend} is not installed")
    with pytest.raises(IndexOptionError) as caught:
        create_index(backend, 36, **options)
    assert message in str(caught.value)
    assert repr(next(iter(options.values()))) in str(caught.value)


def test_rtree_huge_leaf_capacity_does_not_crash_the_cli(tmp_path):
    pytest.importorskip("rtree")
    db = tmp_path / "m.db"
    config = tmp_path / "c.toml"
    config.write_text('[index]\nbackend = "rtree"\n[index.options]\nleaf_capacity = 9223372036854775807\n')
    biped = [sys.executable, "-m", "engine.cli"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run(biped + ["init", str(db)], check=True, capture_output=True, env=env, cwd=ROOT)
    for command in (["add", str(db), "--synthetic", "walk", "--count", "2"], ["list", str(db)],
                    ["query", str(db), "--synthetic", "walk", "-k", "1"]):
        run = subprocess.run(biped + command + ["--config", str(config)], capture_output=True, text=True,
                             env=env, cwd=ROOT, timeout=60)
        assert run.returncode not in (-11, 139), run.stderr
        if command[0] != "list":
            assert run.returncode == 2, run.stderr
            assert "Traceback" not in run.stderr and "leaf_capacity" in run.stderr
            assert len(run.stderr.strip().splitlines()) == 1, run.stderr
    with MotionDatabase.open(db) as database:  # add refused before committing anything
        assert len(database) == 0


@pytest.mark.parametrize("section, key, value", [
    ("quantizer", "max_iterations", 10_000),
    ("quantizer", "size", 10**9),
    ("quantizer", "target_distortion", 1e300),
    ("quantizer", "improvement_threshold", 1e300),
    ("search", "k", 10**12),
    ("search", "radius", 1e300),
    ("features.keyframes", "max_keyframes", 10**12),
    ("features.params", "velocity_horizon_s", 1e300),
])
def test_hostile_numbers_in_a_config_are_config_errors(tmp_path, section, key, value):
    path = tmp_path / "c.toml"
    path.write_text(f"[{section}]\n{key} = {value!r}\n")
    with pytest.raises(ConfigError) as caught:
        load_settings(path, env={})
    assert key in str(caught.value) and "at most" in str(caught.value)


def test_unbounded_lbg_run_refused():
    with pytest.raises(ConfigError, match=f"max_iterations must be a positive integer \\(at most {MAX_ITERATIONS}\\)"):
        QuantizerParams(max_iterations=10_000, improvement_threshold=0.0)
    with pytest.raises(ConfigError, match="max_iterations"):
        settings_from_mapping({"quantizer": {"max_iterations": 10_000, "improvement_threshold": 0}})


@pytest.mark.parametrize("kind", ["array", "table"])
def test_deeply_nested_config_is_a_config_error(tmp_path, capsys, kind):
    depth = 3000
    value = "[" * depth + "]" * depth if kind == "array" else "{a = " * depth + "1" + "}" * depth
    path = tmp_path / "deep.toml"
    path.write_text(f"[index.options]\nprobes = {value}\n")
    with pytest.raises(ConfigError, match=f"nest.*at most {MAX_CONFIG_DEPTH}"):
        load_settings(path, env={})
    with pytest.raises(ConfigError, match="nest"):
        load_settings(env={"BIPED_CONFIG": str(path)})
    db = tmp_path / "m.db"
    main(["init", str(db)])
    capsys.readouterr()
    os.environ["BIPED_CONFIG"] = str(path)
    try:
        code = main(["list", str(db)])
    finally:
        del os.environ["BIPED_CONFIG"]
    assert "nest" in _one_line_error(capsys, code)


def test_moderately_nested_config_still_reads(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[features.params]\ncolumn_weights = []\n")
    assert isinstance(load_settings(path, env={}), Settings)


# -- item 12: no faiss blob reaches FAISS's deserializer ----------------------------------------------
def _codebooks(dim: int = 36, count: int = 20):
    rng = np.random.default_rng(3)
    return {i: rng.normal(size=(8, dim)).astype(np.float32) for i in range(count)}


@pytest.mark.parametrize("backend", ["faiss", "faiss-hnsw"])
def test_faiss_index_file_holds_no_faiss_blob(tmp_path, monkeypatch, backend):
    faiss = pytest.importorskip("faiss")
    index = create_index(backend, 36)
    index.build(_codebooks())
    path = tmp_path / "x.index"
    index.save(path, token="t")
    data = path.read_bytes()
    (length,) = struct.unpack("<I", data[12:16])
    header = json.loads(data[16:16 + length])
    assert not any(a["name"] == "state.faiss" for a in header["arrays"])

    def refuse(*args, **kwargs):
        raise AssertionError("faiss.deserialize_index called on an index file's bytes")

    monkeypatch.setattr(faiss, "deserialize_index", refuse)
    loaded = type(index).load(path, token="t")
    query = _codebooks()[4]
    before, after = index.nearest_codewords(query, 3), loaded.nearest_codewords(query, 3)
    np.testing.assert_array_equal(before.ids, after.ids)  # HNSW too: the same graph is restored
    assert loaded._faiss.ntotal == len(index)


def test_handmade_faiss_blob_with_a_valid_checksum_is_never_deserialized(tmp_path, monkeypatch):
    faiss = pytest.importorskip("faiss")
    index = create_index("faiss", 36)
    index.build(_codebooks())
    vectors, ids = index.table.live()
    blob = np.frombuffer(b"\xff" * 4096, dtype=np.uint8)  # arbitrary bytes for the C++ reader
    arrays = {"vectors": vectors, "ids": ids, "state.faiss": blob,
              "state.geometry": np.zeros(38)}
    header = {"backend": "faiss", "dim": 36, "token": "t", "options": index.options}
    path = tmp_path / "x.index"
    write_index_file(path, header, arrays)  # the file format's own writer: a valid checksum
    called = []
    monkeypatch.setattr(faiss, "deserialize_index", lambda *a, **k: called.append(1))
    loaded = type(index).load(path, token="t")
    assert not called

    hnsw = create_index("faiss-hnsw", 36)
    hnsw.build(_codebooks())
    hnsw.save(path, token="t")
    data = bytearray(path.read_bytes())  # a neighbour id far outside the graph, checksum made valid
    (length,) = struct.unpack("<I", data[12:16])
    header = json.loads(data[16:16 + length])
    entry = next(a for a in header["arrays"] if a["name"] == "state.neighbors")
    at = 16 + length + entry["offset"]
    data[at: at + 4] = struct.pack("<i", 10**9)
    data[-32:] = hashlib.sha256(bytes(data[:-32])).digest()
    path.write_bytes(bytes(data))
    rebuilt = type(hnsw).load(path, token="t")  # refused as a graph, rebuilt from the codewords
    assert rebuilt._faiss.ntotal == len(hnsw) and int(faiss.vector_to_array(rebuilt._faiss.hnsw.neighbors).max()) < len(hnsw)
    np.testing.assert_array_equal(loaded.nearest_codewords(vectors[:2], 2).ids, index.nearest_codewords(vectors[:2], 2).ids)


def test_a_real_database_round_trips_on_every_backend(tmp_path):
    """The bounds leave the defaults and the documented values working."""
    for backend in ("fastscan", "kdtree", "rtree", "faiss", "faiss-hnsw"):
        try:
            backend_class(backend)
        except ImportError:
            continue
        settings = Settings(backend=backend)
        with MotionDatabase.open(tmp_path / f"{backend}.db", create=True, settings=settings) as db:
            db.add_many(generate_many(3, seed=1))
        with MotionDatabase.open(tmp_path / f"{backend}.db", settings=settings) as db:
            assert len(db.query(generate("walk", seed=9), k=2).hits) == 2
