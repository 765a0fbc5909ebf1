"""One library for every rig: canonical body mapping, rig-free features, mixed databases.

The same synthetic motions are written out as BVH under several naming conventions, with extra
twist bones, other units (cm, m, inches), other Euler orders, another rest pose (T-pose) and a
drifting heading; their rig-free (``canonical``) state vectors agree within TOLERANCE.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from support import SHARED_DATA as SHARED

from engine.body import Joint, Skeleton, axis_rotation, matrices_to_euler_deg
from engine.body.canonical import POINTS, canonical_positions, load_joint_map, map_rig, split_name
from engine.settings import FeatureSpec, Settings
from engine.database import MotionDatabase
from engine.errors import ConfigError, SkeletonMismatchError
from engine.features import state_vectors
from engine.formats.bvh import read_bvh, write_bvh
from engine.formats.clip import Clip
from engine.ingest import motion_from_clip
from engine.synthetic import generate

#: Largest difference of canonical positions (in leg lengths) between rigs of one motion:
#: BVH text keeps 10 significant digits, Euler decompositions round to ~1e-12.
TOLERANCE = 1e-6

# default-biped joint -> name template per convention ({Side} Left/Right, {S} L/R, {s} l/r)
CONVENTIONS = {
    "cmu": ["Hips", "Spine", "Spine1", "Neck", "Head", "{Side}Shoulder", "{Side}Arm", "{Side}ForeArm", "{Side}Hand",
            "{Side}UpLeg", "{Side}Leg", "{Side}Foot", "{Side}ToeBase"],
    "mixamo": ["mixamorig:Hips", "mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Neck", "mixamorig:Head",
               "mixamorig:{Side}Shoulder", "mixamorig:{Side}Arm", "mixamorig:{Side}ForeArm", "mixamorig:{Side}Hand",
               "mixamorig:{Side}UpLeg", "mixamorig:{Side}Leg", "mixamorig:{Side}Foot", "mixamorig:{Side}ToeBase"],
    "unreal": ["pelvis", "spine_01", "spine_02", "neck_01", "head", "clavicle_{s}", "upperarm_{s}", "lowerarm_{s}",
               "hand_{s}", "thigh_{s}", "calf_{s}", "foot_{s}", "ball_{s}"],
    "unity": ["Hips", "Spine", "Chest", "Neck", "Head", "{Side}Shoulder", "{Side}UpperArm", "{Side}LowerArm",
              "{Side}Hand", "{Side}UpperLeg", "{Side}LowerLeg", "{Side}Foot", "{Side}Toes"],
    "humanik": ["Character1_Hips", "Character1_Spine", "Character1_Spine1", "Character1_Neck", "Character1_Head",
                "Character1_{Side}Shoulder", "Character1_{Side}Arm", "Character1_{Side}ForeArm",
                "Character1_{Side}Hand", "Character1_{Side}UpLeg", "Character1_{Side}Leg", "Character1_{Side}Foot",
                "Character1_{Side}ToeBase"],
    "max": ["Bip01 Pelvis", "Bip01 Spine", "Bip01 Spine1", "Bip01 Neck", "Bip01 Head", "Bip01 {S} Clavicle",
            "Bip01 {S} UpperArm", "Bip01 {S} Forearm", "Bip01 {S} Hand", "Bip01 {S} Thigh", "Bip01 {S} Calf",
            "Bip01 {S} Foot", "Bip01 {S} Toe0"],
    "bandai": ["Hips", "Spine", "Chest", "Neck", "Head", "Shoulder_{S}", "UpperArm_{S}", "LowerArm_{S}", "Hand_{S}",
               "UpperLeg_{S}", "LowerLeg_{S}", "Foot_{S}", "Toes_{S}"],
    "asf": ["root", "lowerback", "thorax", "lowerneck", "head", "{s}clavicle", "{s}humerus", "{s}radius", "{s}wrist",
            "{s}femur", "{s}tibia", "{s}foot", "{s}toes"],
    "opaque": [f"bone{i:02d}" for i in range(5)] + ["{s}b5", "{s}b6", "{s}b7", "{s}b8", "{s}b9", "{s}b10", "{s}b11",
                                                     "{s}b12"],
}
_BASE = ["hips", "spine", "chest", "neck", "head", "clavicle", "upper_arm", "forearm", "hand", "thigh", "shin", "foot",
         "toe"]


def _names(convention: str) -> dict[str, str]:
    out = {}
    for base, template in zip(_BASE, CONVENTIONS[convention]):
        if "{" not in template:
            out[base] = template
            continue
        for s, side, cap in (("l", "Left", "L"), ("r", "Right", "R")):
            out[f"{s}_{base}"] = template.format(s=s, Side=side, S=cap)
    return out


def restyle(motion, convention: str, *, units: float = 1.0, order: str = "ZXY", tpose: bool = False,
            twist: bool = False, top: str | None = None, heading_deg_per_s: float = 0.0) -> Clip:
    """The motion as a clip of another rig: the same world pose, other names, units, Euler
    order, rest pose, extra twist bones (turning about their bone) and a static top joint."""
    src = motion.skeleton
    names = _names(convention)
    frames = motion.n_keyframes
    local = src.local_rotations(motion.angles_deg)
    heading = axis_rotation("Y", heading_deg_per_s * (motion.times_s - motion.times_s[0]))
    local[:, 0] = heading @ local[:, 0]
    rest = {j.name: np.eye(3) for j in src.joints}
    if tpose:
        for s, sign in (("l", -1), ("r", 1)):
            for part in ("upper_arm", "forearm", "hand"):
                rest[f"{s}_{part}"] = axis_rotation("Z", [sign * 90.0])[0]
    parent_of = {j.name: j.parent for j in src.joints}
    index = {j.name: k for k, j in enumerate(src.joints)}
    children = {j.name: [c.name for c in src.joints if c.parent == j.name] for j in src.joints}
    joints: list[Joint] = []
    columns: list[np.ndarray] = []

    def emit(name, parent, offset, rotation):
        joints.append(Joint(name, parent, order, tuple(float(v) for v in offset * units)))
        columns.append(matrices_to_euler_deg(rotation, order))

    if top:
        joints.append(Joint(top, None, "XYZ", (0.0, 0.0, 0.0)))
        columns.append(np.zeros((frames, 3)))
    stack = [(src.joints[0].name, top)]
    while stack:
        name, new_parent = stack.pop()
        j = index[name]
        parent = parent_of[name]
        c_p = rest[parent] if parent else np.eye(3)
        offset = c_p.T @ np.array(src.joints[j].offset)
        rotation = c_p.T @ local[:, j] @ rest[name]
        if twist and name.endswith("forearm"):  # a twist bone half way along the upper arm
            axis = offset / np.linalg.norm(offset)
            angle = np.radians(25.0 * np.sin(np.linspace(0, 3, frames)))
            k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            turn = np.eye(3) + np.sin(angle)[:, None, None] * k + (1 - np.cos(angle))[:, None, None] * (k @ k)
            twist_name = names[name].replace("ForeArm", "ArmTwist").replace("lowerarm", "upperarm_twist_01") \
                if convention in ("cmu", "mixamo", "unreal", "humanik") else names[name] + " Twist"
            emit(twist_name, names[new_parent] if new_parent in names else new_parent, offset / 2, turn)
            emit(names[name], twist_name, offset / 2, np.swapaxes(turn, -1, -2) @ rotation)
        else:
            emit(names[name], names.get(new_parent, new_parent), offset, rotation)
        for child in reversed(children[name]):
            stack.append((child, name))
    skeleton = Skeleton(f"{convention}-rig", tuple(joints))
    return Clip(skeleton, 1 / 30, np.hstack(columns), name=f"{motion.name}-{convention}")


VARIANTS = {
    "cmu-cm": dict(convention="cmu"),
    "mixamo-m-twist": dict(convention="mixamo", units=0.01, twist=True, order="XYZ"),
    "unreal-inch-tpose": dict(convention="unreal", units=1 / 2.54, tpose=True, order="YXZ", twist=True),
    "unity-heading": dict(convention="unity", order="ZYX", heading_deg_per_s=40.0),
    "humanik-m": dict(convention="humanik", units=0.01, order="YZX"),
    "max-top": dict(convention="max", top="Bip01", order="XZY", tpose=True),
    "bandai-top": dict(convention="bandai", top="joint_Root", twist=True),
    "asf": dict(convention="asf", units=1 / 2.54 / 0.45),
    "opaque-topology": dict(convention="opaque", order="ZXY"),
}


@pytest.fixture(scope="module")
def walk():
    return generate("walk", 3)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_same_motion_same_canonical_vectors_through_bvh(tmp_path, walk, variant):
    clip = restyle(walk, **VARIANTS[variant])
    path = tmp_path / f"{variant}.bvh"
    write_bvh(clip, path)
    back = read_bvh(path)
    mine = canonical_positions(back.skeleton, back.rotations_deg)
    reference = canonical_positions(walk.skeleton, walk.angles_deg)
    assert np.max(np.abs(mine - reference)) < TOLERANCE
    rig = map_rig(back.skeleton)
    expected = "topology" if variant.startswith("opaque") else "name"
    assert set(rig.how.values()) <= {expected, "topology"}


def test_every_point_by_name_for_each_convention(walk):
    for convention in CONVENTIONS:
        if convention == "opaque":
            continue
        rig = map_rig(restyle(walk, convention, twist=True).skeleton)
        by_name = [p for p in POINTS if rig.how[p] == "name"]
        assert len(by_name) >= 17, (convention, rig.how)  # chest by the arms' branch where no name says it
        names = [j.name for j in rig.skeleton.joints]
        assert not any("Twist" in names[rig.joints[p]] or "twist" in names[rig.joints[p]] for p in POINTS)


def test_split_name_conventions():
    assert split_name("mixamorig:LeftForeArm")[:2] == ("l", "forearm")
    assert split_name("Bip01 R Thigh")[:2] == ("r", "thigh")
    assert split_name("calf_r")[:2] == ("r", "calf")
    assert split_name("upper_arm.L")[:2] == ("l", "upperarm")
    assert split_name("rtibia")[:2] == ("r", "tibia")
    assert split_name("Character1_RightToeBase")[:2] == ("r", "toebase")
    assert split_name("LeftArmRoll")[3] and split_name("upperarm_twist_01_l")[3]


def test_state_vectors_rig_free_with_velocities(walk):
    spec = FeatureSpec("canonical", {"velocity_horizon_s": 0.5})
    clip = restyle(walk, "unreal", units=0.01, tpose=True, twist=True, order="XYZ")
    other = motion_from_clip(clip, key_times_s=walk.times_s, key_rotations_deg=clip.rotations_deg)
    a, b = state_vectors(walk, spec), state_vectors(other, spec)
    assert a.shape == b.shape == (walk.n_keyframes, 2 * 3 * (len(POINTS) - 1))
    assert np.max(np.abs(a - b)) < 100 * TOLERANCE * 10  # scale 100: percent of leg length


def test_unmappable_rig_names_the_point_and_the_joints():
    skeleton = Skeleton("stick", (Joint("a", None, "XYZ"), Joint("b", "a", "X", (0, 10, 0)),
                                  Joint("c", "b", "X", (0, 10, 0))))
    with pytest.raises(SkeletonMismatchError, match=r"cannot find the body point\(s\) .*l_shoulder.*its joints: a, b, c"):
        map_rig(skeleton)


def test_user_map_wins(tmp_path, walk):
    skeleton = restyle(walk, "cmu").skeleton
    path = tmp_path / "map.toml"
    path.write_text('# a map\n[joints]\nchest = "Spine"\n')
    rig = map_rig(skeleton, load_joint_map(path))
    assert rig.how["chest"] == "map" and rig.how["spine"] == "name"
    path.write_text('l_toe = "LeftFoot"\nl_ankle = "LeftLeg"\n')
    rig = map_rig(skeleton, load_joint_map(path))
    assert rig.how["l_toe"] == "map" and rig.skeleton.joints[rig.joints["l_toe"]].name == "LeftFoot"
    path.write_text('elbow = "LeftForeArm"\n')
    with pytest.raises(ConfigError, match="unknown body point 'elbow'"):
        load_joint_map(path)


def _motions(convention_kwargs: dict, kinds=("walk", "run", "jump", "kick"), seeds=(0, 1, 2)):
    out = []
    for kind in kinds:
        for seed in seeds:
            source = generate(kind, seed)
            clip = restyle(source, **convention_kwargs)
            motion = motion_from_clip(clip, key_times_s=source.times_s, key_rotations_deg=clip.rotations_deg,
                                      name=f"{kind}-{seed}", label=kind)
            out.append(motion)
    return out


def test_mixed_database_returns_the_same_motion_from_another_rig():
    settings = Settings(feature=FeatureSpec("canonical"))
    stored = _motions(dict(convention="bandai", top="joint_Root")) + _motions(dict(convention="cmu"), seeds=(5,))
    queries = _motions(dict(convention="unreal", units=0.01, tpose=True, twist=True, order="XYZ"), seeds=(1,))
    with MotionDatabase.open(":memory:", settings) as db:
        db.add_many(stored[:3])
        for motion in stored[3:]:
            db.add(motion)
        assert len(db.info()["rigs"]) == 2
        for query in queries:
            hit = db.query(query, k=1).hits[0]
            assert hit.name == query.name and hit.distance < 1e-3
        record = db.store.rig_of(1)
        assert record["points"]["l_knee"] == {"joint": "LowerLeg_L", "how": "name"}


def test_per_rig_features_keep_the_one_rig_rule():
    settings = Settings(feature=FeatureSpec("positions"))
    with MotionDatabase.open(":memory:", settings) as db:
        db.add(_motions(dict(convention="bandai"), kinds=("walk",), seeds=(0,))[0])
        with pytest.raises(SkeletonMismatchError, match="compares one rig only.*canonical"):
            db.add(_motions(dict(convention="cmu", twist=True), kinds=("walk",), seeds=(0,))[0])


def test_renderer_sides_through_the_mapping(walk):
    from engine.render import StickMotion

    clip = restyle(walk, "cmu", twist=True)
    motion = motion_from_clip(clip, key_times_s=walk.times_s, key_rotations_deg=clip.rotations_deg)
    stick = StickMotion.from_motion(motion)
    names = [j.name for j in motion.skeleton.joints]
    sides = dict(zip(names, stick.sides))
    assert sides["LeftForeArm"] == sides["LeftUpLeg"] == sides["LeftShoulder"] == "left"
    assert sides["RightArmTwist"] == sides["RightToeBase"] == "right"
    assert sides["Head"] == "centre"
    canonical = StickMotion(motion.skeleton, FeatureSpec("canonical"),
                            state_vectors(motion, FeatureSpec("canonical")), motion.times_s)
    assert canonical.sides.count("left") == canonical.sides.count("right") == 7


# -- the shared real files -------------------------------------------------------------------------------

def _shared_files():
    bandai = sorted((SHARED / "bandai-namco-1" / "data").glob("*.bvh"))
    cmu = sorted((SHARED / "cmu-asfamc-02").glob("*.amc"))
    return bandai, cmu


@pytest.mark.skipif(not (SHARED / "bandai-namco-1").is_dir() and not (SHARED / "cmu-asfamc-02").is_dir(),
                    reason="shared data absent")
def test_every_shared_file_maps():
    from engine.ingest import read_motion_file

    bandai, cmu = _shared_files()
    seen = {}
    for path in bandai + cmu:
        skeleton = read_motion_file(path).clip.skeleton
        if skeleton.layout_hash not in seen:
            seen[skeleton.layout_hash] = map_rig(skeleton)
    assert len(seen) >= (1 if bandai else 0) + (1 if cmu else 0)


@pytest.mark.skipif(not (SHARED / "bandai-namco-1").is_dir() or not (SHARED / "cmu-asfamc-02").is_dir(),
                    reason="shared data absent")
def test_bandai_and_cmu_in_one_database():
    from engine.database.writes import ingest_files

    bandai, cmu = _shared_files()
    picked = [p for p in bandai if "_normal_001" in p.name][:6] + cmu[:4]
    settings = Settings(feature=FeatureSpec("canonical"))
    with MotionDatabase.open(":memory:", settings) as db:
        report = ingest_files(db, picked)
        assert not report.failed and len(report.added) == len(picked)
        assert len(db.info()["rigs"]) == 2
        walk = next(p for p in picked if "02_02" in p.name or "walk" in p.name)
        from engine.ingest import load_motion

        query, _ = load_motion(cmu[1] if len(cmu) > 1 else walk)
        assert db.query(query, k=3).hits


def test_v1_database_is_migrated_on_open_and_answers(tmp_path):
    """A schema-1 file (today's tables without ``rig``, user_version 1) opens, is migrated to the
    current schema (4: with windows and kept files) and answers the same as before."""
    import sqlite3

    path = tmp_path / "v1.db"
    with MotionDatabase.open(path, create=True) as db:
        ids = db.add_many([generate("walk", s) for s in range(3)] + [generate("run", 0)])
        before = db.query_id(ids[0], k=3).hits
    connection = sqlite3.connect(path)
    connection.execute("DROP TABLE rig")
    connection.execute("DROP TABLE motion_window")
    connection.execute("DROP TABLE source")
    connection.execute("DROP INDEX animation_by_hash")
    connection.execute("CREATE INDEX animation_by_hash ON animation(content_hash)")
    connection.execute("PRAGMA user_version = 1")
    connection.commit()
    connection.close()
    with MotionDatabase.open(path) as db:
        assert db.query_id(ids[0], k=3).hits == before
        assert db.info()["rigs"] == {"biped-36": 4}
    connection = sqlite3.connect(path)
    assert connection.execute("PRAGMA user_version").fetchone()[0] == 4
    assert connection.execute("SELECT count(*) FROM sqlite_master WHERE name IN ('rig', 'motion_window', 'source')"
                              ).fetchone()[0] == 3
    connection.close()


def test_cli_rig_and_joint_map(tmp_path, capsys, walk):
    import json

    from engine.cli import main

    clip = restyle(walk, "opaque")
    path = tmp_path / "opaque.bvh"
    write_bvh(clip, path)
    assert main(["rig", str(path), "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    assert {v["how"] for v in found["points"].values()} == {"topology"}
    jmap = tmp_path / "map.toml"
    jmap.write_text('head = "bone03"\n')
    assert main(["rig", str(path), "--joint-map", str(jmap)]) == 0
    assert "head        bone03  (map)" in capsys.readouterr().out


# -- the rig table in check and repair ------------------------------------------------------------------

@pytest.fixture
def canonical_file(tmp_path):
    """A database file of the rig-free feature: five synthetic motions, each with its rig row."""
    path = tmp_path / "rigs.db"
    with MotionDatabase.open(path, Settings(feature=FeatureSpec("canonical")), create=True) as db:
        db.add_many([generate(kind, seed) for kind in ("walk", "run") for seed in range(2)] + [generate("jump", 0)])
    return path


def _sql(path, *statements):
    import sqlite3
    from contextlib import closing

    with closing(sqlite3.connect(path)) as db, db:
        db.execute("PRAGMA foreign_keys = OFF")
        return [db.execute(*statement).fetchall() for statement in statements]


def test_check_reports_and_repairs_an_orphan_rig_row(canonical_file):
    from support import files_beside

    from engine.database.check import check_database

    assert check_database(canonical_file).healthy
    _sql(canonical_file, ("INSERT INTO rig VALUES (99, 'ghost', '{}')",))
    report = check_database(canonical_file)
    assert [f.message for f in report.problems] == ["a rig row belongs to motion 99, which does not exist"]
    files = files_beside(canonical_file)
    dry = check_database(canonical_file, repair=True, dry_run=True)
    assert files_beside(canonical_file) == files  # a dry run writes nothing, not even the backup
    assert "deleted the orphan rows of missing motion 99" in dry.actions and dry.backup
    real = check_database(canonical_file, repair=True)
    assert real.healthy and real.backup and [a for a in real.actions if "orphan" in a] == \
        ["deleted the orphan rows of missing motion 99"]
    assert _sql(canonical_file, ("SELECT count(*) FROM rig WHERE number_animation = 99",))[0] == [(0,)]
    assert _sql(real.backup, ("SELECT count(*) FROM rig WHERE number_animation = 99",))[0] == [(1,)]


def test_a_motion_removed_by_repair_or_remove_takes_its_rig_row(canonical_file):
    from engine.database.check import check_database

    _sql(canonical_file, ("UPDATE animation SET state_vectors = x'00' WHERE number_animation = 2",))
    report = check_database(canonical_file, repair=True)
    assert report.healthy and any("removed motion 2" in a for a in report.actions)
    rows = _sql(canonical_file, ("SELECT number_animation FROM rig ORDER BY 1",))[0]
    assert rows == [(1,), (3,), (4,), (5,)]
    with MotionDatabase.open(canonical_file) as db:
        db.remove(3)
        assert db.store.rig_of(3) is None and db.store.rig_of(4)["rig"] == "biped-36"
    assert check_database(canonical_file).healthy


def test_joint_map_from_the_config_and_the_command_line(tmp_path, walk, capsys):
    from engine.cli import main
    from engine.settings import settings_from_mapping

    assert settings_from_mapping({"features": {"joint_map": "map.toml"}}).joint_map == "map.toml"
    with pytest.raises(ConfigError, match="joint_map must be a file path"):
        settings_from_mapping({"features": {"joint_map": 3}})
    clip = restyle(walk, "cmu")
    path = tmp_path / "cmu.bvh"
    write_bvh(clip, path)
    jmap = tmp_path / "map.toml"
    jmap.write_text('chest = "Spine"\n')
    db = tmp_path / "mapped.db"
    assert main(["init", str(db), "--quiet"]) == 0
    assert main(["add", str(db), str(path), "--feature", "canonical", "--joint-map", str(jmap), "--quiet"]) == 0
    assert main(["query", str(db), str(path), "--joint-map", str(jmap), "-k", "1", "--json", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["info", str(db), "--json"]) == 0
    assert list(json.loads(capsys.readouterr().out)["rigs"].values()) == [1]
    with MotionDatabase.open(db) as opened:
        assert opened.store.rig_of(1)["points"]["chest"] == {"joint": "Spine", "how": "map"}


def test_check_takes_a_mixed_rig_database_as_whole(tmp_path):
    """Motions of several rigs share the rig-free feature: the check finds nothing to remove,
    and a damaged meta layout is restored from them (not their rigs' one-rig rule)."""
    from engine.database.check import check_database

    path = tmp_path / "mixed.db"
    stored = _motions(dict(convention="bandai", top="joint_Root"), kinds=("walk", "run"), seeds=(0, 1)) \
        + _motions(dict(convention="cmu"), kinds=("walk",), seeds=(5,))
    with MotionDatabase.open(path, Settings(feature=FeatureSpec("canonical")), create=True) as db:
        db.add_many(stored[:4])
        db.add(stored[4])
        assert len(db.info()["rigs"]) == 2
    assert check_database(path).healthy
    layout = json.loads(_sql(path, ("SELECT value FROM meta WHERE key = 'layout'",))[0][0][0])
    _sql(path, ("UPDATE meta SET value = ? WHERE key = 'layout'", (json.dumps({**layout, "dimension": 7}),)))
    report = check_database(path, repair=True)
    assert report.healthy and not any("removed motion" in a for a in report.actions)
    assert any("restored the meta layout" in a for a in report.actions)
    assert json.loads(_sql(path, ("SELECT value FROM meta WHERE key = 'layout'",))[0][0][0])["dimension"] == 54
