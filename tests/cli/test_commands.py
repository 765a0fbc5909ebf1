"""The ``biped`` command: every sub-command, JSON output, and one-line errors with exit codes."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from engine.cli import main


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_init_add_list_info_query_remove(capsys, db_path):
    assert run(capsys, "init", db_path)[0] == 0
    code, out, _ = run(capsys, "add", db_path, "--synthetic", "walk", "--count", "4", "--seed", "10")
    assert code == 0 and "added 4 motion(s), skipped 0 duplicate(s)" in out
    code, out, _ = run(capsys, "add", db_path, "--synthetic", "walk", "--count", "2", "--seed", "10", "--json")
    assert json.loads(out) == {"added": 0, "skipped_duplicates": 2, "ids": []}
    run(capsys, "add", db_path, "--synthetic", "kick", "--count", "3", "--label", "kicks")
    code, out, _ = run(capsys, "list", db_path, "--json")
    listing = json.loads(out)
    assert code == 0 and len(listing) == 7 and listing[-1]["label"] == "kicks"
    code, out, _ = run(capsys, "info", db_path, "--json")
    info = json.loads(out)
    assert info["motions"] == 7 and info["labels"] == {"walk": 4, "kicks": 3} and info["layout"]["dof"] == 36
    code, out, _ = run(capsys, "query", db_path, "--id", "1", "-k", "3", "--json")
    result = json.loads(out)
    assert code == 0 and set(result) == {"hits", "backend", "elapsed_ms"}
    assert len(result["hits"]) == 3 and set(result["hits"][0]) == {"id", "name", "label", "distance"}
    assert 1 not in [h["id"] for h in result["hits"]]
    code, out, _ = run(capsys, "query", db_path, "--id", "1", "-k", "3", "--include-self", "--json")
    assert json.loads(out)["hits"][0] == {"id": 1, "name": "walk-0010", "label": "walk", "distance": 0.0}
    code, out, _ = run(capsys, "query", db_path, "--synthetic", "kick", "--seed", "99", "--radius", "1e6")
    assert code == 0 and "7 hit(s)" in out and "rank" in out.splitlines()[0]
    assert run(capsys, "remove", db_path, "2")[0] == 0
    assert len(json.loads(run(capsys, "list", db_path, "--json")[1])) == 6


@pytest.mark.parametrize("argv, code, message", [
    (["list", "{missing}"], 2, "does not exist"),
    (["query", "{db}", "--id", "42"], 2, "no motion with id 42"),
    (["remove", "{db}", "42"], 2, "no motion with id 42"),
    (["query", "{db}", "--id", "1", "--backend", "kd"], 2, "unknown back-end 'kd'; available:"),
    (["list", "{text}"], 2, "not a motion database"),
    (["info", "{db}", "--config", "{badconfig}"], 2, "unknown key"),
])
def test_errors_are_one_line_with_exit_code(capsys, tmp_path, argv, code, message):
    db = tmp_path / "m.db"
    main(["init", str(db)])
    main(["add", str(db), "--synthetic", "run", "--count", "2"])
    (tmp_path / "notes.txt").write_text("not a database")
    (tmp_path / "bad.toml").write_text("[search]\nkay = 1\n")
    capsys.readouterr()
    names = {"missing": tmp_path / "absent.db", "db": db, "text": tmp_path / "notes.txt", "badconfig": tmp_path / "bad.toml"}
    got, out, err = run(capsys, *[a.format(**names) for a in argv])
    assert got == code
    assert message in err and err.startswith("biped: error: ") and err.count("\n") == 1
    assert "Traceback" not in err
    assert not (tmp_path / "absent.db").exists()



def test_generated_clips_another_writer_stored_since_the_look_up_are_skipped_not_failed(capsys, db_path, monkeypatch):
    """A racing writer's clip makes the one transaction of --synthetic refuse it
    (DuplicateMotionError): the command looks again and stores the rest, reporting it skipped."""
    from engine.database import MotionDatabase
    from engine.synthetic import generate

    with MotionDatabase.open(db_path, create=True) as db:
        (stored,) = db.add_many([generate("walk", 11)])  # what the other writer stored
    real_find, looks = MotionDatabase.find, []

    def late_find(self, motion=None, *, content_hash=None):
        looks.append(1)
        return None if len(looks) <= 3 else real_find(self, motion, content_hash=content_hash)

    monkeypatch.setattr(MotionDatabase, "find", late_find)  # the first look-up misses it
    code, out, err = run(capsys, "add", db_path, "--synthetic", "walk", "--count", "3", "--seed", "10", "--json")
    assert code == 0, err
    assert json.loads(out) == {"added": 2, "skipped_duplicates": 1, "ids": [stored + 1, stored + 2]}

def test_console_script_is_installed_and_reports_usage_errors(tmp_path):
    biped = Path(sys.executable).parent / "biped"
    done = subprocess.run([str(biped), "query", str(tmp_path / "x.db")], capture_output=True, text=True)
    assert done.returncode == 2 and "one of the arguments --id --synthetic is required" in done.stderr
    done = subprocess.run([str(biped), "list", str(tmp_path / "x.db")], capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.strip() == f"biped: error: database {tmp_path / 'x.db'} does not exist (create it with: biped init {tmp_path / 'x.db'})"
