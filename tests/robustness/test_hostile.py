"""Hostile values and files: each refused with one clear line, the database exactly as before.

Angles of 1e308, NaN in the middle of a clip, a million-joint (and million-bone) header, a
skeleton with a cycle, a database file that is a text file, an index file from another
database or hand-made with a valid checksum, outside SQL that leaves a saved index looking
current; then the rules that keep loading safe: nothing is unpickled, index files are checked
before use, SQL takes values only through placeholders. ``biped check`` (engine/database/check.py) is
exercised here on the databases those cases leave.
"""

from __future__ import annotations

import hashlib
import json
import re
import sqlite3
import struct
import time
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest

from engine import MotionDatabase, Settings
from engine.database.check import check_database
from engine.cli import main
from engine.codebook.distances import hausdorff
from engine.errors import FormatError, InvalidMotionError, NotADatabaseError, SkeletonError
from engine.settings import FeatureSpec, QuantizerParams
from engine.formats import Clip, read_bvh, read_milkshape, write_bvh, write_milkshape
from engine.formats.clip import MAX_JOINTS
from engine.motion import Motion
from engine.codebook.quantize import quantize
from engine.body.skeleton import Joint, Skeleton
from engine.store import pack_array, unpack_array
from engine.synthetic import generate, generate_many
from indexes.errors import IndexFileError
from indexes.registry import backend_class
from indexes.search import as_stored
from support import ROOT, files_beside, memory_cap, snapshot  # noqa: F401  (autouse: a regression here must not exhaust the machine)



@pytest.fixture
def filled(tmp_path) -> Path:
    path = tmp_path / "library.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add_many(generate_many(6, seed=2))
    return path


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def clip_of(kind: str, seed: int) -> Clip:
    motion = generate(kind, seed, n_keyframes=10)
    return Clip(skeleton=motion.skeleton, frame_time_s=1 / 30, rotations_deg=motion.angles_deg)


def with_value(text: str, line_no: int, column: int, value: str) -> str:
    """``text`` with the ``column``-th number of line ``line_no`` (1-based) replaced."""
    lines = text.split("\n")
    fields = lines[line_no - 1].split()
    fields[column] = value
    lines[line_no - 1] = " ".join(fields)
    return "\n".join(lines)


def frame_line(text: str, frame: int) -> int:
    """The 1-based line number of BVH frame ``frame`` (0-based)."""
    lines = text.split("\n")
    return next(i for i, line in enumerate(lines) if line.startswith("Frame Time:")) + 2 + frame


def write_bvh_with_value(path: Path, clip: Clip, frame: int, column: int, value: str) -> int:
    """``clip`` written as BVH to ``path`` with number ``column`` of frame ``frame`` (0-based)
    replaced by ``value``; returns the 1-based number of that line."""
    write_bvh(clip, path)
    text = path.read_text()
    line = frame_line(text, frame)
    path.write_text(with_value(text, line, column, value))
    return line


def write_milkshape_with_key(path: Path, clip: Clip, key: str) -> int:
    """``clip`` written as a MilkShape text file to ``path`` with its first key at frame 5
    replaced by ``key``; returns the 0-based index of that line."""
    write_milkshape(clip, path)
    lines = path.read_text().split("\n")
    index = next(i for i, s in enumerate(lines) if re.fullmatch(r"5 \S+ \S+ \S+", s))  # a key at frame 5
    lines[index] = key
    path.write_text("\n".join(lines))
    return index


def assert_add_refused(capsys, db: Path, file: Path, message: str) -> None:
    """``biped add DB FILE`` fails that file with one line naming it, and changes nothing."""
    before = snapshot(db)
    code, out, err = run(capsys, "add", db, file, "--quiet")
    assert code == 1 and "Traceback" not in err
    assert re.search(message, err), err
    assert err.splitlines()[0].startswith(f"{file}") and len(err.splitlines()) == 1
    assert snapshot(db) == before


# -- values ---------------------------------------------------------------------------------------
def test_angles_of_1e308_are_refused_and_nothing_changes(filled, tmp_path, capsys):
    bvh = tmp_path / "spin.bvh"
    line = write_bvh_with_value(bvh, clip_of("walk", 4), 4, 5, "1e308")
    with pytest.raises(FormatError, match=rf"^spin\.bvh line {line}: value 6 of frame 5 is 1e308; values must be"
                                          r" within ±1e\+09"):
        read_bvh(bvh)
    assert_add_refused(capsys, filled, bvh, rf"spin\.bvh line {line}: value 6 of frame 5 is 1e308")

    ms3d = tmp_path / "spin.txt"
    key = write_milkshape_with_key(ms3d, clip_of("walk", 4), "5 1e308 0 0")
    with pytest.raises(FormatError, match=rf"^spin\.txt line {key + 1}: .*1e308 is out of range"):
        read_milkshape(ms3d)
    assert_add_refused(capsys, filled, ms3d, r"1e308 is out of range")


def test_huge_offsets_cannot_reach_the_database_through_a_feature(filled):
    """Finite but huge offsets make the positions feature overflow float32 codewords: refused
    before the write, so the database still opens (it once took the motion, then failed)."""
    motion = generate("kick", 3)
    joints = tuple(Joint(j.name, j.parent, j.axes, (0.0, 1e30, 0.0)) for j in motion.skeleton.joints)
    huge = Motion(Skeleton(motion.skeleton.name, joints), motion.times_s, motion.angles_deg, name="huge")
    path = filled.parent / "positions.db"
    settings = Settings(feature=FeatureSpec("positions"))
    with MotionDatabase.open(path, settings, create=True) as db:
        db.add(generate("kick", 4))
    before = snapshot(path)
    with MotionDatabase.open(path, settings) as db:
        with pytest.raises(InvalidMotionError, match=r"motion 'huge': its positions state vectors hold values beyond"
                                                     r" ±1e\+09 \(or not finite\); nothing was stored"):
            db.add(huge)
    assert snapshot(path) == before
    with MotionDatabase.open(path, settings) as db:
        assert len(db) == 1 and db.query_id(1, k=1, include_self=True).hits[0].distance == 0.0


def test_nan_in_the_middle_of_a_clip_is_refused_and_nothing_changes(filled, tmp_path, capsys):
    bvh = tmp_path / "glitch.bvh"
    line = write_bvh_with_value(bvh, clip_of("run", 6), 5, 9, "nan")
    with pytest.raises(FormatError, match=rf"^glitch\.bvh line {line}: value 10 of frame 6 is nan; values must be finite"):
        read_bvh(bvh)
    assert_add_refused(capsys, filled, bvh, rf"glitch\.bvh line {line}: value 10 of frame 6 is nan")

    ms3d = tmp_path / "glitch.txt"
    key = write_milkshape_with_key(ms3d, clip_of("run", 6), "5 0 nan 0")
    assert_add_refused(capsys, filled, ms3d, rf"glitch\.txt line {key + 1}: .*nan is not a finite number")

    motion = generate("run", 6)
    angles = np.array(motion.angles_deg)
    angles[5, 7] = np.nan
    with pytest.raises(InvalidMotionError, match=r"non-finite value \(nan\) at keyframe 5"):
        Motion(motion.skeleton, motion.times_s, angles, name="glitch")


def million_joint_bvh() -> bytes:
    parts = ["HIERARCHY\nROOT j0\n{\n\tOFFSET 0 0 0\n\tCHANNELS 3 Zrotation Xrotation Yrotation\n"]
    parts += [f"\tJOINT j{i}\n\t{{\n\t\tOFFSET 0 1 0\n\t\tCHANNELS 1 Xrotation\n\t}}\n" for i in range(1, 1_000_000)]
    parts.append("}\nMOTION\nFrames: 1\nFrame Time: 0.0333\n" + " ".join(["0"] * 1_000_002) + "\n")
    return "".join(parts).encode()


def million_bone_milkshape() -> bytes:
    bones = ['"b0"\n""\n0 0 0 0 0 0 0\n0\n0\n']
    bones += [f'"b{i}"\n"b0"\n0 0 1 0 0 0 0\n0\n0\n' for i in range(1, 1_000_000)]
    return ("// MilkShape 3D ASCII\nFrames: 30\nFrame: 1\nMeshes: 0\nMaterials: 0\nBones: 1000000\n"
            + "".join(bones)).encode()


@pytest.mark.parametrize("name, make, message", [
    ("million.bvh", million_joint_bvh, rf"^million\.bvh line \d+: more than {MAX_JOINTS} joints; this reader accepts"),
    ("million.txt", million_bone_milkshape, rf"^million\.txt line 6: 'Bones: 1000000' is more than the {MAX_JOINTS}"),
])
def test_a_million_joint_header_is_refused_quickly(filled, tmp_path, capsys, name, make, message):
    path = tmp_path / name
    path.write_bytes(make())
    assert path.stat().st_size > 20 * 2**20
    from engine.ingest import load_motion

    started = time.perf_counter()
    with pytest.raises(FormatError, match=message):
        load_motion(path)
    assert time.perf_counter() - started < 10.0  # refused at the limit, not after parsing a million joints
    assert_add_refused(capsys, filled, path, message.lstrip("^"))


def milkshape_text(frames: str | None, last_key: str = "10") -> str:
    head = "// MilkShape 3D ASCII\n" + (f"Frames: {frames}\n" if frames is not None else "")
    return head + f'Bones: 1\n"hips"\n""\n8 0 90 0 0 0 0\n0\n2\n1 0 0 0\n{last_key} 0.5 0 0\n'


@pytest.mark.parametrize("name, text, message", [
    ("frames.txt", milkshape_text("1000000000000"),
     r"^frames\.txt: sampling 1000000000000 frames of 1 bone\(s\) would make 1000000000000 bone poses, more than the"
     r" limit of 2000000"),
    ("key.txt", milkshape_text(None, last_key="900000000"), r"^key\.txt: sampling 900000000 frames of 1 bone"),
    ("keys.txt", milkshape_text("30").replace("\n2\n1 0 0 0", "\n999999999999\n1 0 0 0"),
     r"^keys\.txt line 8: bone 'hips' declares 999999999999 rotation keys but the file has only 2 more lines"),
    ("frames.bvh", "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 999999999999\n"
                   "Frame Time: 0.1\n1\n2\n", r"^frames\.bvh line 11: the file ends after 2 of 999999999999 frames"),
    ("channels.bvh", "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1000000000 Xrotation\n}\nMOTION\n",
     r"^channels\.bvh line 5: CHANNELS declares 1000000000 channels but lists 1"),
], ids=["Frames 1e12", "key time 9e8", "key count 1e12", "BVH Frames 1e12", "CHANNELS 1e9"])
def test_huge_counts_are_refused_before_anything_is_allocated(filled, tmp_path, capsys, name, text, message):
    from engine.ingest import load_motion

    path = tmp_path / name
    path.write_text(text)
    started = time.perf_counter()
    with pytest.raises(FormatError, match=message):
        load_motion(path)
    assert time.perf_counter() - started < 2.0
    assert_add_refused(capsys, filled, path, message.lstrip("^"))


def test_a_skeleton_with_a_cycle_is_refused(filled, tmp_path, capsys):
    model = tmp_path / "loop.txt"
    model.write_text('Frames: 2\nBones: 3\n"root"\n""\n0 0 0 0 0 0 0\n0\n0\n'
                     '"a"\n"b"\n0 0 1 0 0 0 0\n0\n0\n"b"\n"a"\n0 0 1 0 0 0 0\n0\n0\n')
    with pytest.raises(FormatError, match=r"^loop\.txt line 8: bones 'a' -> 'b' -> 'a' form a cycle of parents"):
        read_milkshape(model)
    assert_add_refused(capsys, filled, model, r"loop\.txt line 8: bones 'a' -> 'b' -> 'a' form a cycle")
    with pytest.raises(SkeletonError, match=r"form a cycle"):
        Skeleton.from_unordered("loop", [Joint("root", None, "X"), Joint("a", "b", "X"), Joint("b", "a", "X")])

    # a stored skeleton edited into a cycle by outside SQL: reading it is refused, check says so
    with closing(sqlite3.connect(filled)) as db, db:
        (definition,) = db.execute("SELECT definition FROM skeleton").fetchone()
        tree = json.loads(definition)
        tree["joints"][1]["parent"] = tree["joints"][2]["name"]
        db.execute("UPDATE skeleton SET definition = ?", (json.dumps(tree),))
    before = snapshot(filled)
    with MotionDatabase.open(filled) as db, pytest.raises(SkeletonError, match="not declared before it"):
        db.get(1)
    code, out, _ = run(capsys, "check", filled)
    assert code == 1 and "cannot be made whole: its skeleton definition is not valid" in out
    assert snapshot(filled) == before  # a check without --repair changes nothing


# -- files ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("content", [b"walk, run, jump\n" * 50, b"", b"\x89PNG\r\n\x1a\n" + bytes(200),
                                     b"SQLite format 3\x00" + bytes(100)], ids=["text", "empty", "png", "torn"])
@pytest.mark.parametrize("command", [["list"], ["info"], ["check"], ["check", "--repair"], ["add", "--synthetic", "walk"],
                                     ["query", "--id", "1"], ["remove", "1"]])
def test_a_file_that_is_not_a_database_is_refused_and_untouched(tmp_path, capsys, content, command):
    path = tmp_path / "notes.db"
    path.write_bytes(content)
    code, out, err = run(capsys, command[0], path, *command[1:])
    assert code == 2 and err.startswith("biped: error: ") and err.count("\n") == 1, err
    assert "not a motion database" in err or "not a database" in err
    assert files_beside(path) == {"notes.db": content}  # no -wal, no -shm, no index, same bytes


def test_an_index_file_from_another_database_is_refused_and_rebuilt(filled, tmp_path, caplog, capsys):
    other = tmp_path / "other.db"
    with MotionDatabase.open(other, create=True) as db:
        db.add_many(generate_many(4, seed=99))
    stranger = (Path(f"{other}.fastscan.index")).read_bytes()
    Path(f"{filled}.fastscan.index").write_bytes(stranger)
    before, before_other = snapshot(filled), snapshot(other)
    code, out, _ = run(capsys, "check", filled)
    assert code == 0 and "library.db.fastscan.index belongs to another database" in out
    with MotionDatabase.open(filled) as db:
        assert db.index_status == "rebuilt" and db.index.n_motions == 6
        assert sorted(int(i) for i in db.index.motion_ids()) == [row.id for row in db.list()]
    assert "stale or from another database; rebuilding it" in caplog.text
    assert snapshot(filled) == before and snapshot(other) == before_other
    with pytest.raises(IndexFileError, match="belongs to back-end 'fastscan', not 'kdtree'"):
        backend_class("kdtree").load(Path(f"{filled}.fastscan.index"))


def resealed(data: bytes, edit) -> bytes:
    """An index file with its JSON header changed by ``edit`` and a correct checksum again:
    what a hand-made (or maliciously made) file looks like."""
    magic_len = 8
    version, header_len = struct.unpack_from("<II", data, magic_len)
    start = magic_len + 8
    header = json.loads(data[start:start + header_len])
    edit(header)
    blob = json.dumps(header).encode()
    body = data[:magic_len] + struct.pack("<II", version, len(blob)) + blob + data[start + header_len:-32]
    return body + hashlib.sha256(body).digest()


@pytest.mark.parametrize("edit, why", [
    (lambda h: h["options"].update(bogus=1), r"corrupt \(bad header: .*bogus"),
    (lambda h: h.update(dim="many"), r"corrupt \(bad header: invalid literal"),
    (lambda h: h["arrays"][0].update(dtype="|O"), r"corrupt \(bad header: "),
    (lambda h: h["arrays"][0].update(shape=[10**12, 36]), r"corrupt \(bad header: "),
    (lambda h: h["arrays"][1].update(offset=-64), r"corrupt \(array ids lies outside the payload\)"),
    (lambda h: h.update(arrays={"vectors": 1}), r"corrupt \(bad header: "),
], ids=["unknown option", "dim text", "object dtype", "huge shape", "negative offset", "arrays not a list"])
def test_a_hand_made_index_file_with_a_valid_checksum_cannot_break_opening(filled, caplog, edit, why):
    path = Path(f"{filled}.fastscan.index")
    path.write_bytes(resealed(path.read_bytes(), edit))
    before = snapshot(filled)
    with pytest.raises(IndexFileError, match=why):
        backend_class("fastscan").load(path)
    with MotionDatabase.open(filled) as db:  # the token is current, so only the checks below it refuse
        assert db.index_status == "rebuilt" and db.index.n_motions == 6
    assert snapshot(filled) == before


def test_outside_sql_that_keeps_the_generation_is_found_by_content_and_repaired(filled, capsys):
    """The known gap: an external tool rewrites a motion's codebook consistently (with another
    seed) and does not bump the generation, so the saved index still carries a current token.
    Opening trusts it; ``biped check`` compares contents and finds it; --repair rebuilds."""
    with closing(sqlite3.connect(filled)) as db, db:
        (blob,) = db.execute("SELECT state_vectors FROM animation WHERE number_animation = 3").fetchone()
        book = quantize(unpack_array(blob), QuantizerParams(seed=12345))
        db.execute("DELETE FROM representation WHERE number_animation = 3")
        db.executemany("INSERT INTO representation VALUES (3, ?, ?)",
                       [(n, pack_array(np.asarray(v, dtype=np.float32))) for n, v in enumerate(book.codewords)])
        db.execute("UPDATE codebook SET n_codewords = ?, distortion = ?, index_sequence = ?, quantizer = ?"
                   " WHERE number_animation = 3", (len(book.codewords), book.distortion,
                                                    pack_array(np.asarray(book.assignment, dtype=np.int32)),
                                                    # the recipe's parameters, so that only the index
                                                    # content tells (a codebook made by another recipe
                                                    # is a finding of its own)
                                                    json.dumps(QuantizerParams().to_dict(), sort_keys=True)))
    with MotionDatabase.open(filled) as db:
        assert db.index_status == "loaded"  # the gap: the token looks current
        assert not np.array_equal(db.index.codewords(3), book.codewords)
    code, out, _ = run(capsys, "check", filled)
    assert code == 1
    assert "library.db.fastscan.index looks current" in out and "codewords of motion 3 differ" in out
    code, out, _ = run(capsys, "check", filled, "--repair")
    assert code == 0 and "repair: rebuilt library.db.fastscan.index from the database" in out
    with MotionDatabase.open(filled) as db:
        assert db.index_status == "loaded" and np.array_equal(db.index.codewords(3), book.codewords)
        query = db.get(1).record.codewords
        hits = db.query_id(1, radius=1e9, include_self=True).hits
        truth = {m: hausdorff(as_stored(query), as_stored(db.get(m).record.codewords)) for m in range(1, 7)}
        assert {h.id: h.distance for h in hits} == pytest.approx(truth, rel=1e-9)


def test_check_repair_makes_motions_whole_and_says_what_it_did(filled, capsys):
    with MotionDatabase.open(filled) as db:
        original = db.get(2).record.codewords
    with closing(sqlite3.connect(filled)) as db, db:
        db.execute("PRAGMA foreign_keys = OFF")
        db.execute("UPDATE representation SET codeword = X'00' WHERE number_animation = 2 AND number_representation = 0")
        db.execute("UPDATE animation SET state_vectors = ? WHERE number_animation = 4",
                   (pack_array(np.zeros((3, 36))),))  # the wrong number of keyframes
        db.execute("DELETE FROM codebook WHERE number_animation = 5")
        db.execute("INSERT INTO representation VALUES (77, 0, ?)", (pack_array(np.zeros(36, dtype=np.float32)),))
        db.execute("INSERT INTO codebook VALUES (78, '{}', 1, 0.0, X'00')")
    before = snapshot(filled)
    code, out, _ = run(capsys, "check", filled)
    assert code == 1 and snapshot(filled) == before
    for expected in ("motion 2 ('", "codeword 0 is a malformed array", "motion 4 ('", "cannot be made whole",
                     "motion 5 ('", "its codebook row is missing", "belong to motion 77, which does not exist",
                     "a codebook row belongs to motion 78"):
        assert expected in out, expected
    code, out, _ = run(capsys, "check", filled, "--repair", "--json")
    report = json.loads(out)
    assert code == 0 and report["healthy"] and report["remaining"] == []
    actions = "\n".join(report["actions"])
    assert "removed motion 4" in actions and "quantized motion 2" in actions and "quantized motion 5" in actions
    assert "orphan rows of missing motion 77" in actions and "orphan rows of missing motion 78" in actions
    with MotionDatabase.open(filled) as db:
        assert [row.id for row in db.list()] == [1, 2, 3, 5, 6]
        assert np.array_equal(db.get(2).record.codewords, original)  # quantized again: the same codebook
        assert db.index_status == "loaded"
    assert run(capsys, "check", filled)[0] == 0


def test_a_corrupt_page_fails_the_integrity_check_and_repair_leaves_it_alone(tmp_path, capsys):
    path = tmp_path / "damaged.db"
    with MotionDatabase.open(path, create=True) as db:
        db.add_many(generate_many(40, seed=8))
    with closing(sqlite3.connect(path)) as db:
        db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        page_size = db.execute("PRAGMA page_size").fetchone()[0]
    data = bytearray(path.read_bytes())
    pages = len(data) // page_size
    middle = (pages // 2) * page_size
    data[middle + 8: middle + page_size] = bytes(np.random.default_rng(1).integers(0, 256, page_size - 8, np.uint8))
    path.write_bytes(bytes(data))
    code, out, err = run(capsys, "check", path)
    assert code == 1 and not err and "SQLite integrity check FAILED" in out
    assert re.search(r"^problem: SQLite integrity check: \S", out, flags=re.M), out
    before = path.read_bytes()
    code, out, err = run(capsys, "check", path, "--repair")
    assert code == 1 and "repair: nothing changed in the database: SQLite reports corruption" in out
    assert path.read_bytes() == before


def test_garbage_in_meta_is_refused_clearly_and_repaired(filled, capsys):
    with closing(sqlite3.connect(filled)) as db, db:
        db.execute("UPDATE meta SET value = 'many' WHERE key = 'generation'")
    code, _, err = run(capsys, "list", filled)
    assert code == 2 and "meta generation is 'many', not a number" in err and err.count("\n") == 1
    code, out, _ = run(capsys, "check", filled, "--repair")
    assert code == 0 and "reset the generation counter" in out
    assert run(capsys, "list", filled)[0] == 0


# -- loading and SQL rules --------------------------------------------------------------------------
SOURCES = sorted(p for folder in ("engine", "indexes", "bench") for p in (ROOT / folder).rglob("*.py"))


def test_nothing_is_unpickled():
    unsafe = re.compile(r"\bimport pickle\b|\bpickle\.|\bcPickle\b|\bmarshal\.loads?\b|\bshelve\b|allow_pickle\s*=\s*True"
                        r"|\bnp\.load\(|\bnumpy\.load\(|\btorch\.load\(|\bjoblib\.load\(|\beval\(|\bexec\(")
    found = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}" for p in SOURCES
             for n, line in enumerate(p.read_text().splitlines(), 1) if unsafe.search(line)]
    assert SOURCES and not found, found
    with pytest.raises(NotADatabaseError, match="object arrays are not allowed"):
        unpack_array(b"NPA1" + bytes([3]) + b"|O8" + bytes([1]) + struct.pack("<q", 1) + bytes(8))


def test_sql_takes_values_only_through_placeholders():
    """Every SQL string is a literal; the only interpolations are the PRAGMA constants
    SQLite cannot take as parameters."""
    allowed = {"BUSY_TIMEOUT_MS", "APPLICATION_ID", "SCHEMA_VERSION"}
    call = r"\.(?:execute|executemany|executescript)\(\s*"
    formatted = re.compile(call + r"""f(["'])(.*?)\1""")
    concatenated = re.compile(call + r"""(["'])[^"']*\1\s*(?:%|\.format\b|\+)""")
    problems, pragmas = [], 0
    for path in SOURCES:
        text = path.read_text()
        for match in formatted.finditer(text):
            if set(re.findall(r"\{(\w+)\}", match.group(2))) <= allowed and match.group(2).startswith("PRAGMA"):
                pragmas += 1
            else:
                problems.append(f"{path.relative_to(ROOT)}: {match.group(0)[:90]!r}")
        problems += [f"{path.relative_to(ROOT)}: {m.group(0)[:90]!r}" for m in concatenated.finditer(text)]
    assert not problems, problems
    assert pragmas == 4  # busy_timeout, application_id, user_version (create and migrate): the scan does see f-strings


def test_quotes_and_sql_in_names_are_only_data(tmp_path):
    path = tmp_path / "names.db"
    name = "walk'); DROP TABLE animation; --"
    motion = generate("walk", 1)
    motion = Motion(motion.skeleton, motion.times_s, motion.angles_deg, name=name, label='l"a\'b', source="x'y")
    with MotionDatabase.open(path, create=True) as db:
        motion_id = db.add(motion)
    with MotionDatabase.open(path) as db:
        stored = db.get(motion_id).record
        assert (stored.name, stored.label, stored.file) == (name, 'l"a\'b', "x'y")
    assert check_database(path).healthy


def test_a_motion_built_in_code_refuses_absurd_angles():
    import numpy as np

    from engine.errors import InvalidMotionError
    from engine.motion import Motion
    from engine.body.skeleton import default_biped

    skeleton = default_biped()
    angles = np.zeros((3, skeleton.dof))
    angles[1, 4] = 1e308
    with pytest.raises(InvalidMotionError, match=r"angle of 1e\+308 degrees at keyframe 1"):
        Motion(skeleton, np.arange(3.0), angles)
    angles[1, 4] = 720.0  # two turns: a real angle, wrapped
    assert Motion(skeleton, np.arange(3.0), angles).angles_deg[1, 4] == 0.0
