"""``biped add FILES`` and ``biped query FILE``: detection by content, duplicates, labels, bad
files (one clear line each, nothing partial stored), and every file of the shared data set."""

import json
import shutil
import sqlite3
import time
from pathlib import Path

import numpy as np
import pytest
from support import BANDAI, write_bvh_files

from engine import MotionDatabase, Settings
from engine.cli import main
from engine.errors import FormatError
from engine.formats import Clip, write_bvh, write_milkshape
from engine.formats.detect import detect_format
from engine.database.writes import ingest_files
from engine.ingest import expand_paths, read_motion_file
from engine.settings import QuantizerParams
from engine.body.skeleton import Joint, Skeleton



def rig() -> Skeleton:
    return Skeleton("rig", (
        Joint("Hips", None, "ZYX"), Joint("Spine", "Hips", "ZYX", (0.0, 15.0, 0.0)),
        Joint("LeftLeg", "Hips", "ZYX", (9.0, -5.0, 0.0)), Joint("LeftShin", "LeftLeg", "ZYX", (0.0, -40.0, 0.0)),
        Joint("RightLeg", "Hips", "ZYX", (-9.0, -5.0, 0.0)), Joint("RightShin", "RightLeg", "ZYX", (0.0, -40.0, 0.0))))


def clip(seed: int, frames: int = 30, skeleton: Skeleton | None = None) -> Clip:
    skeleton = skeleton or rig()
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, frames)[:, None]
    angles = rng.uniform(-30, 30, skeleton.dof) + 20 * np.sin(t + rng.uniform(0, 6, skeleton.dof))
    root = np.column_stack([np.linspace(0, 100, frames), np.full(frames, 90.0), np.zeros(frames)])
    return Clip(skeleton=skeleton, frame_time_s=1 / 30, rotations_deg=angles, root_positions=root, name=f"c{seed}")


def bvh(folder: Path, name: str, seed: int, **kwargs) -> Path:
    path = folder / name
    write_bvh(clip(seed, **kwargs), path)
    return path


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def counts(db_path):
    with sqlite3.connect(db_path) as db:
        return tuple(db.execute(sql).fetchone()[0] for sql in (
            "SELECT count(*) FROM animation", "SELECT count(*) FROM codebook",
            "SELECT count(DISTINCT number_animation) FROM representation",
            "SELECT count(*) FROM representation r LEFT JOIN animation a USING (number_animation)"
            " WHERE a.number_animation IS NULL"))


def test_formats_are_detected_by_content(tmp_path):
    as_txt = bvh(tmp_path, "really-bvh.txt", 1)
    as_bvh = tmp_path / "really-milkshape.bvh"
    write_milkshape(clip(2), as_bvh)
    assert read_motion_file(as_txt).format == "bvh"
    assert read_motion_file(as_bvh).format == "milkshape"
    assert detect_format(b"\xef\xbb\xbf\r\n  hierarchy\r\nROOT x") == "bvh"
    assert detect_format(b"// MilkShape 3D ASCII\n\nFrames: 30\nFrame: 1\n") == "milkshape"
    with pytest.raises(FormatError, match=r"^x.json line 1: not a motion file \(BVH or Milkshape 3D ASCII\): it starts with '\{\"a\": 1\}'"):
        detect_format(b'{"a": 1}\n', "x.json")
    with pytest.raises(FormatError, match="x line 1: not a motion file .*binary data"):
        detect_format(b"\x89PNG\r\n\x1a\n\x00\x00", "x")


def test_add_files_labels_duplicates_and_query_by_file(tmp_path, capsys, db_path):
    files = [bvh(tmp_path, f"set_{label}_{i}.bvh", 10 * k + i) for k, label in enumerate(["wave", "kick"]) for i in range(3)]
    milkshape = tmp_path / "set_wave_9.txt"
    write_milkshape(clip(99), milkshape)
    assert run(capsys, "init", db_path)[0] == 0
    code, out, err = run(capsys, "add", db_path, *files, milkshape, "--label-pattern", r"set_([a-z]+)_")
    assert (code, err) == (0, "") and out.startswith("added 7, skipped 0 duplicates, failed 0")
    # the same bytes again, under any name: duplicates, found before parsing
    copy = tmp_path / "copy_of_first.bvh"
    shutil.copy(files[0], copy)
    code, out, err = run(capsys, "add", db_path, tmp_path, "--json")  # a folder: its .bvh and .txt files
    found = json.loads(out)
    assert code == 0 and {k: found[k] for k in ("added", "skipped_duplicates", "failed", "ids")} == \
        {"added": 0, "skipped_duplicates": 8, "failed": [], "ids": []}
    assert len(found["duplicates"]) == 8 and found["skipped_not_motion"] == []  # each duplicate named
    listing = json.loads(run(capsys, "list", db_path, "--json")[1])
    assert [r["label"] for r in listing] == ["wave"] * 3 + ["kick"] * 3 + ["wave"]
    assert listing[0]["name"] == "set_wave_0" and listing[0]["file"] == str(files[0]) and listing[0]["n_keyframes"] == 6
    with MotionDatabase.open(db_path) as db:
        assert db.find(content_hash=read_motion_file(files[2]).sha256) == 3
    code, out, _ = run(capsys, "query", db_path, files[4], "-k", "2", "--json")
    hits = json.loads(out)["hits"]
    assert code == 0 and hits[0]["id"] == 5 and hits[0]["distance"] == 0.0
    # a file that does not match the label pattern fails alone, with its reason
    odd = bvh(tmp_path, "unlabelled.bvh", 77)
    code, out, err = run(capsys, "add", db_path, odd, bvh(tmp_path, "set_wave_50.bvh", 50), "--label-pattern", r"set_([a-z]+)_")
    assert code == 1 and out.startswith("added 1, skipped 0 duplicates, failed 1")
    assert err == f"{odd}: the file name does not match --label-pattern 'set_([a-z]+)_'\n"


def test_feature_flag_and_the_databases_own_feature(tmp_path, capsys, db_path):
    files = [bvh(tmp_path, f"f{i}.bvh", i) for i in range(3)]
    run(capsys, "init", db_path)
    assert run(capsys, "add", db_path, *files[:2], "--feature", "positions", "--step", "0.1")[0] == 0
    info = json.loads(run(capsys, "info", db_path, "--json")[1])
    assert info["layout"]["feature"] == {"kind": "positions", "params": {"scale": 1.0, "velocity_horizon_s": 0.0, "column_weights": []}} and info["layout"]["dimension"] == 15
    assert info["keyframes"] == 20
    assert run(capsys, "add", db_path, files[2])[0] == 0  # no flag: the database's own feature
    code, _, err = run(capsys, "query", db_path, files[0], "--feature", "angles")
    # refused before the file is read, saying what the database holds
    assert code == 2 and "holds codebooks made with feature 'positions'" in err and "feature 'angles'" in err
    code, out, err = run(capsys, "add", db_path, bvh(tmp_path, "other.bvh", 5, skeleton=Skeleton("two", (
        Joint("a", None, "ZYX"), Joint("b", "a", "X", (0.0, 1.0, 0.0))))))
    assert code == 1 and "other.bvh: motion 'other' has 4 DOF but the database skeleton" in err


BAD_BVH = {
    "truncated.bvh": lambda text: text[: int(len(text) * 0.7)].rsplit("\n", 1)[0] + "\n",
    "short-frame.bvh": lambda text: "\n".join(line.rsplit(" ", 1)[0] if k == len(text.split("\n")) - 5 else line
                                             for k, line in enumerate(text.split("\n"))),
    "unknown-channel.bvh": lambda text: text.replace("Zrotation Yrotation Xrotation", "Zrotation Wrotation Xrotation", 2),
    "zero-frames.bvh": lambda text: text.split("Frames:")[0] + "Frames: 0\nFrame Time: 0.0333333\n",
}
EXPECTED = {
    "truncated.bvh": r"truncated\.bvh line \d+: the file ends after \d+ of 30 frames",
    "short-frame.bvh": r"short-frame\.bvh line \d+: expected 21 values per frame, found 20",
    "unknown-channel.bvh": r"unknown-channel\.bvh line \d+: unknown channel 'Wrotation'",
    "zero-frames.bvh": r"zero-frames\.bvh line \d+: Frames: 0; a clip needs at least one frame",
    "picture.png": r"picture\.png line 1: not a motion file \(BVH or Milkshape 3D ASCII\)",
    "ghost-parent.txt": r"ghost-parent\.txt line \d+: bone .Spine. names parent .Ghost.",
    "cycle.txt": r"cycle\.txt line \d+: .*cycle",
}


def bad_files(folder: Path) -> dict[str, Path]:
    text = (bvh(folder, "template.bvh", 123)).read_text()
    paths = {}
    for name, corrupt in BAD_BVH.items():
        paths[name] = folder / name
        paths[name].write_text(corrupt(text))
    paths["picture.png"] = folder / "picture.png"
    paths["picture.png"].write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(range(256)))
    milkshape = folder / "template.txt"
    write_milkshape(clip(124), milkshape)
    lines = milkshape.read_text().split("\n")
    parents = [i for i, line in enumerate(lines) if line == '"Hips"']  # the lines naming Hips as a parent
    ghost = list(lines)
    ghost[parents[1]] = '"Ghost"'
    paths["ghost-parent.txt"] = folder / "ghost-parent.txt"
    paths["ghost-parent.txt"].write_text("\n".join(ghost))
    cycle = list(lines)
    root = cycle.index('"Hips"')  # the root's own name; its parent line follows
    cycle[root + 1] = '"Spine"'
    paths["cycle.txt"] = folder / "cycle.txt"
    paths["cycle.txt"].write_text("\n".join(cycle))
    return paths


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_a_bad_file_gets_one_line_and_the_others_go_in(name, tmp_path, capsys, db_path):
    bad = bad_files(tmp_path)[name]
    good = [bvh(tmp_path, f"good{i}.bvh", i) for i in range(2)]
    run(capsys, "init", db_path)
    code, out, err = run(capsys, "add", db_path, good[0], bad, good[1])
    assert code == 1
    assert out.startswith("added 2, skipped 0 duplicates, failed 1")
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{bad} line ")
    import re
    assert re.search(EXPECTED[name], lines[0]), lines[0]
    assert counts(db_path) == (2, 2, 2, 0)


def test_a_failure_while_storing_leaves_no_partial_motion(tmp_path, db_path, monkeypatch):
    from engine.errors import DatabaseError
    from engine.store import SQLiteStore

    files = [bvh(tmp_path, f"g{i}.bvh", i) for i in range(3)]
    original = SQLiteStore._insert

    def failing(self, db, record, layout):
        motion_id = original(self, db, record, layout)  # rows written, then the transaction fails
        if record.name == "g1":
            raise DatabaseError("disk full")
        return motion_id

    monkeypatch.setattr(SQLiteStore, "_insert", failing)
    with MotionDatabase.open(db_path, create=True) as db:
        report = ingest_files(db, files)
        assert [f for f, _ in report.failed] == [str(files[1])] and "disk full" in report.failed[0][1]
        assert len(report.added) == 2 and db.index.n_motions == 2
    assert counts(db_path) == (2, 2, 2, 0)


def test_paths_folders_and_quoted_globs(tmp_path):
    (tmp_path / "sub").mkdir()
    a, b = bvh(tmp_path, "a.bvh", 1), bvh(tmp_path / "sub", "b.BVH", 2)
    (tmp_path / "notes.json").write_text("{}")
    assert expand_paths([tmp_path]) == [a, b]
    assert expand_paths([str(tmp_path / "**" / "*.[bB][vV][hH]")]) == [a, b]
    assert expand_paths([a, a, tmp_path / "absent.bvh"]) == [a, tmp_path / "absent.bvh"]


def test_usage_errors(tmp_path, capsys, db_path):
    run(capsys, "init", db_path)
    code, _, err = run(capsys, "add", db_path)
    assert code == 2 and "give motion FILEs or --synthetic KIND" in err
    code, _, err = run(capsys, "add", db_path, tmp_path / "x.bvh", "--synthetic", "walk")
    assert code == 2 and "not both" in err
    code, _, err = run(capsys, "add", db_path, tmp_path / "x.bvh", "--label-pattern", "no-group")
    assert code == 2 and "needs a group in parentheses" in err
    code, out, err = run(capsys, "add", db_path, tmp_path / "absent.bvh")
    assert code == 1 and err.startswith(f"{tmp_path / 'absent.bvh'}: cannot read the file")


@pytest.mark.skipif(not BANDAI.is_dir(), reason="shared Bandai Namco data not present")
def test_every_shared_bvh_file_ingests(tmp_path):
    files = sorted(BANDAI.glob("*.bvh"))
    assert len(files) == 174
    # the quantizer is not what is tested here: a small fixed-size LBG keeps this fast
    settings = Settings(quantizer=QuantizerParams(method="lbg", size=4))
    started = time.perf_counter()
    with MotionDatabase.open(tmp_path / "bandai.db", settings, create=True) as db:
        report = ingest_files(db, files, label_pattern=r"dataset-1_([^_]+)_")
        assert report.failed == [] and len(report.added) == 174
        assert db.store.layout().dimension == 63
        labels = {row.label for row in db.list()}
        assert {"walk", "walk-back", "run", "bow", "dance-short"} <= labels
        again = ingest_files(db, files[:5])
        assert len(again.duplicates) == 5 and not again.added
    assert time.perf_counter() - started < 60


def test_duplicates_are_named_and_a_readme_in_a_folder_is_skipped(tmp_path, capsys):
    clips = write_bvh_files(tmp_path / "clips", 2)
    (tmp_path / "clips" / "README.txt").write_text("these are my clips\n")
    path = tmp_path / "d.db"
    run(capsys, "init", path)
    code, out, err = run(capsys, "add", path, tmp_path / "clips", "--json")
    result = json.loads(out)
    assert code == 0 and result["added"] == 2 and result["failed"] == []
    assert result["skipped_not_motion"] == [str(tmp_path / "clips" / "README.txt")]
    assert "skipped 1 file(s) that are not motion files" in err
    code, out, err = run(capsys, "add", path, clips[0])
    assert code == 0 and f"{clips[0]}: same bytes as stored motion " in err
    code, out, _ = run(capsys, "add", path, clips[1], "--json")
    [duplicate] = json.loads(out)["duplicates"]
    assert duplicate["file"] == str(clips[1]) and duplicate["id"] in (1, 2)
    code, _, err = run(capsys, "add", path, tmp_path / "clips" / "README.txt")  # named: it fails
    assert code == 1 and "not a motion file" in err
