"""``biped check --repair`` never destroys what it can keep.

Damaged shared metadata (the ``meta`` layout, the skeleton row's layout hash) is repaired from
the motions, never by removing them; an undecidable layout is refused with nothing removed; a
state-vector value out of range is the motion's own broken data (not a distortion mismatch);
``--dry-run`` changes nothing; a backup is written before anything is deleted; a crash inside
the repair transaction leaves the database as it was.
"""

from __future__ import annotations

import json
import re
import sqlite3
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest

from engine import MotionDatabase
from engine.database.check import check_database
from engine.database.index_cache import index_files, leftover_files
from engine.cli import main
from engine.body.skeleton import Joint, Skeleton, default_biped
from engine.store import SQLiteStore, pack_array, unpack_array
from engine.synthetic import generate, generate_many
from support import snapshot

N = 30


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("pristine") / "library.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add_many(generate_many(N, seed=1))
    return path


@pytest.fixture
def library(pristine, tmp_path) -> Path:
    """A fresh copy of a 30-motion database with its saved index."""
    path = tmp_path / "library.db"
    for file in pristine.parent.iterdir():
        if file.name.startswith(pristine.name) and file.is_file():
            (tmp_path / file.name).write_bytes(file.read_bytes())
    return path


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err and err.count("\n") <= 1, err
    return code, out, err


def sql(path: Path, *statements: tuple) -> None:
    with closing(sqlite3.connect(path)) as db, db:
        db.execute("PRAGMA foreign_keys = OFF")
        for statement in statements:
            db.execute(*statement)


def layout_of(path: Path) -> dict:
    with closing(sqlite3.connect(path)) as db:
        return json.loads(db.execute("SELECT value FROM meta WHERE key = 'layout'").fetchone()[0])


def set_layout(path: Path, layout: dict) -> None:
    sql(path, ("UPDATE meta SET value = ? WHERE key = 'layout'", (json.dumps(layout, sort_keys=True),)))


def answers(path: Path) -> list[tuple[int, float]]:
    with MotionDatabase.open(path) as db:
        return [(h.id, round(h.distance, 9)) for h in db.query(generate("walk", seed=7), k=5).hits]


def motion_ids(path: Path) -> list[int]:
    with closing(sqlite3.connect(path)) as db:
        return [row[0] for row in db.execute("SELECT number_animation FROM animation ORDER BY 1")]


def files_beside(path: Path) -> dict[str, bytes]:
    return {f.name: f.read_bytes() for f in sorted(path.parent.iterdir()) if f.name.startswith(path.name)}


def flip_bit(text: str) -> str:
    """``text`` with one bit of its first digit flipped (a hex digit stays a hex digit)."""
    at = next(i for i, c in enumerate(text) if c.isdigit() and c != "9")
    return text[:at] + chr(ord(text[at]) ^ 1) + text[at + 1:]


def _layout_hash_flipped(layout):
    return {**layout, "layout_hash": flip_bit(layout["layout_hash"])}


META_DAMAGE = {
    "layout_hash bit flip": _layout_hash_flipped,
    "dimension changed": lambda layout: {**layout, "dimension": layout["dimension"] - 1},
    "skeleton name changed": lambda layout: {**layout, "skeleton": layout["skeleton"] + "x"},
    "dof changed": lambda layout: {**layout, "dof": layout["dof"] + 1},
    "feature changed": lambda layout: {**layout, "feature": {"kind": "expmap", "params": {}}},
}


# -- item 1: damaged meta never removes intact motions ------------------------------------------
@pytest.mark.parametrize("damage", list(META_DAMAGE), ids=list(META_DAMAGE))
def test_damaged_meta_layout_is_repaired_from_the_motions(library, capsys, damage):
    before_answers = answers(library)
    good = layout_of(library)
    set_layout(library, META_DAMAGE[damage](good))
    code, out, _ = run(capsys, "check", library)
    assert code == 1
    assert "--repair restores it from the motions" in out, out
    assert "cannot be made whole" not in out, out
    code, out, _ = run(capsys, "check", library, "--repair")
    assert code == 0, out
    assert "removed motion" not in out, out
    assert re.search(r"^repair: restored the meta layout from the motions", out, flags=re.M), out
    assert motion_ids(library) == list(range(1, N + 1))
    assert layout_of(library) == good
    assert answers(library) == before_answers
    assert run(capsys, "check", library)[0] == 0


def test_missing_layout_is_restored_from_the_motions(library, capsys):
    before_answers = answers(library)
    good = layout_of(library)
    sql(library, ("DELETE FROM meta WHERE key = 'layout'",))
    code, out, _ = run(capsys, "check", library, "--repair")
    assert code == 0 and "removed motion" not in out, out
    assert layout_of(library) == good and motion_ids(library) == list(range(1, N + 1))
    assert answers(library) == before_answers


def test_an_unreadable_layout_is_restored_from_the_motions(library, capsys):
    sql(library, ("UPDATE meta SET value = substr(value, 1, 40) WHERE key = 'layout'",))
    good_ids = motion_ids(library)
    code, out, _ = run(capsys, "check", library, "--repair")
    assert code == 0 and "removed motion" not in out, out
    assert motion_ids(library) == good_ids and run(capsys, "check", library)[0] == 0


def test_the_skeleton_rows_layout_hash_flipped_is_recomputed_not_a_reason_to_remove(library, capsys):
    before_answers = answers(library)
    with closing(sqlite3.connect(library)) as db:
        (stored,) = db.execute("SELECT layout_hash FROM skeleton").fetchone()
    sql(library, ("UPDATE skeleton SET layout_hash = ?", (flip_bit(stored),)))
    code, out, _ = run(capsys, "check", library, "--repair")
    assert code == 0 and "removed motion" not in out, out
    assert motion_ids(library) == list(range(1, N + 1)) and answers(library) == before_answers


def other_skeleton() -> Skeleton:
    """The default biped with one joint renamed: the same DOF, another layout hash."""
    joints = [Joint("pelvis" if j.name == "hips" else j.name,
                    "pelvis" if j.parent == "hips" else j.parent, j.axes, j.offset) for j in default_biped().joints]
    return Skeleton("other-36", tuple(joints))


def test_an_undecidable_layout_is_refused_and_nothing_is_removed(library, capsys):
    """Half the motions on another skeleton layout and a meta layout that matches neither:
    which is the database's cannot be decided, so repair removes nothing."""
    other = other_skeleton()
    definition = json.dumps(other.to_dict(), sort_keys=True)
    layout = layout_of(library)
    sql(library, ("INSERT INTO skeleton(name, layout_hash, definition) VALUES (?, ?, ?)",
                  (other.name, other.layout_hash, definition)),
        ("UPDATE animation SET skeleton_id = (SELECT skeleton_id FROM skeleton WHERE name = 'other-36')"
         " WHERE number_animation % 2 = 0",))
    set_layout(library, _layout_hash_flipped(layout))
    before = snapshot(library)
    code, out, _ = run(capsys, "check", library, "--repair")
    assert code == 1
    assert "cannot decide" in out and "nothing was removed" in out, out
    assert snapshot(library) == before
    assert not list(library.parent.glob("library.db.backup-*"))


# -- item 9: a state-vector value out of range ------------------------------------------------------
def test_a_state_vector_value_of_1e300_is_the_motions_own_broken_data(library, capsys):
    with closing(sqlite3.connect(library)) as db:
        (blob,) = db.execute("SELECT state_vectors FROM animation WHERE number_animation = 3").fetchone()
    vectors = np.array(unpack_array(blob))
    vectors[1, 4] = 1e300
    sql(library, ("UPDATE animation SET state_vectors = ? WHERE number_animation = 3", (pack_array(vectors),)))
    code, out, _ = run(capsys, "check", library)
    assert code == 1
    assert "distortion" not in out, out
    assert re.search(r"motion 3 .*state vectors hold 1e\+300 .*beyond ±1e\+09", out), out
    with _no_warnings():
        code, out, _ = run(capsys, "check", library, "--repair", "--json")
    report = json.loads(out)
    assert code == 0 and report["healthy"], report
    assert any(a.startswith("removed motion 3 ") for a in report["actions"]), report["actions"]
    assert "inf" not in out
    assert motion_ids(library) == [i for i in range(1, N + 1) if i != 3]
    before = snapshot(library)
    code, out, _ = run(capsys, "check", library, "--repair")  # nothing left to do: no loop, no new generation
    assert code == 0 and "repair:" not in out.replace("repair: removed", ""), out
    assert snapshot(library) == before


class _no_warnings:
    def __enter__(self):
        import warnings
        self._catch = warnings.catch_warnings()
        self._catch.__enter__()
        warnings.simplefilter("error", RuntimeWarning)

    def __exit__(self, *exc):
        return self._catch.__exit__(*exc)


# -- dry run, backup, atomicity --------------------------------------------------------------------
def break_several(path: Path) -> None:
    """A broken codebook (quantized again), a motion with the wrong keyframe count (removed), an
    orphan codeword row (deleted) and a flipped layout hash (restored)."""
    sql(path, ("UPDATE representation SET codeword = X'00' WHERE number_animation = 2 AND number_representation = 0",),
        ("UPDATE animation SET state_vectors = ? WHERE number_animation = 4", (pack_array(np.zeros((3, 36))),)),
        ("INSERT INTO representation VALUES (77, 0, ?)", (pack_array(np.zeros(36, dtype=np.float32)),)))
    set_layout(path, _layout_hash_flipped(layout_of(path)))


def _without_backup_times(actions: list[str]) -> list[str]:
    return [re.sub(r"backup-\d{8}T\d{6}(-\d+)?", "backup-T", a) for a in actions]


def test_dry_run_shows_the_actions_and_changes_nothing(library, capsys):
    break_several(library)
    files = files_beside(library)
    code, out, _ = run(capsys, "check", library, "--repair", "--dry-run", "--json")
    dry = json.loads(out)
    assert code == 1 and not dry["repaired"]
    assert files_beside(library) == files  # the same files, byte for byte
    code, text, _ = run(capsys, "check", library, "--repair", "--dry-run")
    assert code == 1 and "dry run" in text and files_beside(library) == files
    for action in dry["actions"]:
        assert action in text.replace("\n", " ") or action.split(" to ")[0] in text, action
    code, out, _ = run(capsys, "check", library, "--repair", "--json")
    real = json.loads(out)
    assert code == 0 and real["healthy"]
    assert _without_backup_times(dry["actions"]) == _without_backup_times(real["actions"])
    assert any("removed motion 4" in a for a in real["actions"])


def test_a_backup_is_written_before_a_deletion_and_holds_what_was_removed(library, capsys):
    break_several(library)
    code, out, _ = run(capsys, "check", library, "--repair", "--json")
    report = json.loads(out)
    assert code == 0
    backups = sorted(library.parent.glob("library.db.backup-*"))
    assert len(backups) == 1 and report["backup"] == str(backups[0])
    assert any(str(backups[0]) in a for a in report["actions"])
    with closing(sqlite3.connect(backups[0])) as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert [r[0] for r in db.execute("SELECT number_animation FROM animation ORDER BY 1")] == list(range(1, N + 1))
        assert db.execute("SELECT count(*) FROM representation WHERE number_animation = 77").fetchone()[0] == 1
    assert 4 not in motion_ids(library)
    # the backup, and an index saved beside it, are never taken for the database's own files
    index = Path(f"{library}.fastscan.index").read_bytes()
    Path(f"{backups[0]}.fastscan.index").write_bytes(index)
    Path(f"{backups[0]}.fastscan.index.x1y2.tmp").write_bytes(index)
    assert all(".backup-" not in f.name for f in index_files(library).values())
    assert all(".backup-" not in f.name for f in leftover_files(library))
    assert run(capsys, "check", library)[0] == 0
    # a second repair that deletes something writes another backup, not over the first
    sql(library, ("INSERT INTO representation VALUES (78, 0, ?)", (pack_array(np.zeros(36, dtype=np.float32)),)))
    assert run(capsys, "check", library, "--repair")[0] == 0
    assert len(sorted(library.parent.glob("library.db.backup-*[0-9]"))) == 2


def test_no_backup_when_nothing_is_deleted(library, capsys):
    set_layout(library, _layout_hash_flipped(layout_of(library)))
    assert run(capsys, "check", library, "--repair")[0] == 0
    assert not list(library.parent.glob("library.db.backup-*"))


def test_a_crash_inside_the_repair_transaction_leaves_the_database_as_it_was(library, monkeypatch):
    break_several(library)
    before = snapshot(library)
    calls = []
    original = SQLiteStore.repair_remove_motion

    def crash_on_second(self, *args, **kwargs):
        calls.append(args)
        original(self, *args, **kwargs)
        raise RuntimeError("killed halfway through the repair")

    monkeypatch.setattr(SQLiteStore, "repair_remove_motion", crash_on_second)
    with pytest.raises(RuntimeError, match="killed halfway"):
        check_database(library, repair=True)
    assert calls and snapshot(library) == before
    monkeypatch.undo()
    assert check_database(library, repair=True).healthy
