"""``biped query --segments``, ``biped windows``, ``biped render --from --to`` and their refusals
(one line, exit 2, the database exactly as before)."""

import json

import pytest

from engine.formats.bvh import write_bvh
from engine.formats.clip import Clip
from support import files_beside, long_take, snapshot
from support import run_cli as run


@pytest.fixture
def takes_db(tmp_path, capsys):
    from engine import MotionDatabase

    path = tmp_path / "takes.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add_many([long_take(["walk", "run", "jump", "kick"], seed=i) for i in range(3)])
    code, out, _ = run(capsys, "windows", path, "--window", "1.5", "--hop", "0.5", "--json")
    assert code == 0 and json.loads(out)["windows_made"] > 10
    return path


def test_segment_query_json_has_time_ranges(takes_db, capsys):
    code, out, _ = run(capsys, "query", takes_db, "--id", "1", "--segments", "-k", "2", "--from", "1", "--to", "2.5",
                       "--json")
    found = json.loads(out)
    assert code == 0 and found["segments"] and len(found["hits"]) == 2
    assert {"id", "name", "label", "start_s", "end_s", "distance", "window_id"} <= set(found["hits"][0])
    assert all(h["id"] != 1 and h["end_s"] > h["start_s"] for h in found["hits"])
    assert 1.0 <= found["query_start_s"] < found["query_end_s"] <= 2.5
    code, out, _ = run(capsys, "query", takes_db, "--id", "1", "--segments", "-k", "4", "--per-motion", "3", "--json")
    hits = json.loads(out)["hits"]
    assert len(hits) == 4 and len({h["id"] for h in hits}) < 4  # a motion gave several, none overlapping
    for a in hits:
        for b in hits:
            if a is not b and a["id"] == b["id"]:
                assert a["end_s"] <= b["start_s"] or b["end_s"] <= a["start_s"]


def test_segment_query_table_csv_and_sheet(takes_db, tmp_path, capsys):
    code, out, _ = run(capsys, "query", takes_db, "--synthetic", "run", "--segments", "-k", "2")
    assert code == 0 and out.splitlines()[0].split() == ["rank", "id", "name", "label", "from", "s", "to", "s", "distance"]
    assert "segment hit(s) for" in out.splitlines()[-1]
    code, out, _ = run(capsys, "query", takes_db, "--id", "2", "--segments", "--radius", "1e9", "--csv")
    assert code == 0 and out.splitlines()[0] == "rank,id,name,label,start_s,end_s,distance"
    assert len(out.splitlines()) == 1 + 2  # every other take once: one hit a motion
    sheet = tmp_path / "sheet.png"
    code, out, _ = run(capsys, "query", takes_db, "--id", "2", "--segments", "-k", "2", "--show", sheet)
    assert code == 0 and sheet.stat().st_size > 0


def test_a_file_query_with_a_range(takes_db, tmp_path, capsys):
    take = long_take(["jump", "walk"], seed=7)
    path = tmp_path / "q.bvh"
    write_bvh(Clip(take.skeleton, 1 / 30, take.angles_deg, name="q"), path)
    code, out, _ = run(capsys, "query", takes_db, path, "--segments", "-k", "1", "--from", "0.2", "--to", "1.4", "--json")
    assert code == 0 and len(json.loads(out)["hits"]) == 1


def test_render_a_stretch(takes_db, tmp_path, capsys):
    code, out, _ = run(capsys, "render", takes_db, "1", "--from", "1.0", "--to", "2.0", "--out", tmp_path / "a.png",
                       "--json")
    part = json.loads(out)
    code, out, _ = run(capsys, "render", takes_db, "1", "--out", tmp_path / "b.png", "--json", "--frames", "200")
    whole = json.loads(out)
    assert code == 0 and 0 < part["frames"] < whole["frames"]


@pytest.mark.parametrize("argv, message", [
    (["query", "DB", "--id", "1", "--segments", "--from", "2", "--to", "1"], "from (2 s) must come before to (1 s)"),
    (["query", "DB", "--id", "1", "--segments", "--from", "0", "--to", "999"], "lies outside the motion"),
    (["query", "DB", "--id", "1", "--from", "1"], "from goes with segments"),
    (["query", "DB", "--id", "1", "--segments", "--radius", "auto"], "radius \"auto\" is calibrated on whole motions"),
    (["windows", "DB", "--hop", "0"], "hop_s must be more than 0"),
    (["windows", "DB", "--hop", "0.25"], "a database has one window spec"),
    (["render", "DB", "1", "--from", "5", "--to", "4", "--out", "PIC"], "must come before --to"),
])
def test_bad_input_is_one_line_and_changes_nothing(takes_db, tmp_path, capsys, argv, message):
    before, files = snapshot(takes_db), files_beside(takes_db)
    argv = [takes_db if a == "DB" else tmp_path / "x.png" if a == "PIC" else a for a in argv]
    code, out, err = run(capsys, *argv)
    assert code == 2 and err.count("\n") == 1 and err.startswith("biped: error: ") and message in err, err
    assert snapshot(takes_db) == before and files_beside(takes_db) == files


def test_a_window_longer_than_every_motion_is_refused(tmp_path, capsys):
    path = tmp_path / "short.db"
    assert run(capsys, "init", path)[0] == 0
    assert run(capsys, "add", path, "--synthetic", "walk", "--count", "3")[0] == 0
    before, files = snapshot(path), files_beside(path)
    code, _, err = run(capsys, "windows", path, "--window", "30")
    assert code == 2 and "longer than every motion" in err and err.count("\n") == 1
    assert snapshot(path) == before and files_beside(path) == files
    code, _, err = run(capsys, "query", path, "--id", "1", "--segments")
    assert code == 2 and "keeps no windows" in err
