"""Milkshape 3D ASCII: reader tolerance and errors, pose sampling (lerp/slerp, clamping, rest
pose composition), conversion to clips and writer round trips."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from support import MILKSHAPE_MATERIAL
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.errors import FormatError, InvalidMotionError, SkeletonError
from engine.formats import (
    Clip,
    MilkshapeBone,
    MilkshapeModel,
    keyframe_times,
    milkshape_rotation_matrices,
    milkshape_to_clip,
    read_bvh,
    read_clip,
    read_milkshape,
    sample_pose,
    write_milkshape,
)
from engine.body import Joint, Skeleton, axis_rotation, default_biped, matrices_to_euler_deg

# Meshes and materials to read past, a child listed before its parent, comments and blank
# lines inside sections, tabs and runs of spaces, names with spaces, Frames: late, trailers.
MODEL = """// MilkShape 3D ASCII

// meshes first
Meshes: 1
"Body mesh" 0 0
3
0 1.0 2.0 3.0 0.5 0.5 -1
0\t1.0 2.0 3.0 0.5 0.5 0
0 1.0   2.0 3.0 0.5 0.5 1
1
0 1 0
1
0 0 1 2 0 0 0 1

""" + MILKSHAPE_MATERIAL + """
Bones: 3
"left knee"
"left thigh"
8 0 -40 0 0 0 0
0
2
1 0.5 0 0
31 1.0 0 0

// a comment inside the bones section

"hips"
""
8\t0 90 0\t0 0 0
2
1   0 0 0
31  0 0 30
1
1 0 0 0
"left thigh"
"hips"
0 9 -6 0 0 0 1.5707963267948966
0
0

Frames: 30
Frame: 1

GroupComments: 1
0
a group comment
MaterialComments: 0
BoneComments: 1
2
thigh comment
ModelComment: 1
the model
"""


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle of the rotation between matrices a and b, accurate near zero."""
    return np.degrees(2 * np.arcsin(np.clip(np.linalg.norm(a - b, axis=(-2, -1)) / (2 * math.sqrt(2)), 0, 1)))


def test_reads_bones_and_skips_meshes_materials_comments():
    model = read_milkshape(MODEL)
    assert model.bone_names == ("left knee", "hips", "left thigh")
    assert [b.parent for b in model.bones] == ["left thigh", None, "hips"]
    assert [b.flags for b in model.bones] == [8, 8, 0]
    assert model.frames == 30 and model.current_frame == 1
    assert model.n_meshes == 1 and model.n_materials == 1
    thigh = model.bone("left thigh")
    assert thigh.rest_position == (9.0, -6.0, 0.0) and thigh.rest_rotation_rad == (0.0, 0.0, math.pi / 2)
    hips = model.bone("hips")
    np.testing.assert_array_equal(hips.position_keys, [[1, 0, 0, 0], [31, 0, 0, 30]])
    np.testing.assert_array_equal(hips.rotation_keys, [[1, 0, 0, 0]])
    assert thigh.position_keys.shape == thigh.rotation_keys.shape == (0, 4)
    assert model.bones[0].line == 27


def test_crlf_bytes_and_path_read_the_same(tmp_path):
    path = tmp_path / "walk.txt"
    path.write_bytes(MODEL.replace("\n", "\r\n").encode())
    for model in (read_milkshape(path), read_milkshape(MODEL.encode()), read_milkshape(str(path))):
        assert model.bone_names == ("left knee", "hips", "left thigh")
        np.testing.assert_array_equal(model.bone("left knee").rotation_keys, [[1, 0.5, 0, 0], [31, 1.0, 0, 0]])
    assert read_milkshape(path).name == "walk" and read_milkshape(path).source == str(path)
    assert read_clip(path).n_frames == 30


def test_milkshape_euler_convention_is_rz_ry_rx():
    rng = np.random.default_rng(3)
    angles = rng.uniform(-math.pi, math.pi, (50, 3))
    degrees = np.degrees(angles)
    expected = axis_rotation("Z", degrees[:, 2]) @ axis_rotation("Y", degrees[:, 1]) @ axis_rotation("X", degrees[:, 0])
    np.testing.assert_allclose(milkshape_rotation_matrices(angles), expected, atol=1e-14)


def test_sample_pose_interpolates_clamps_and_keeps_rest_pose():
    model = read_milkshape(MODEL)
    pose = sample_pose(model, [0.0, 1.0, 16.0, 31.0, 40.0])
    knee, hips, thigh = 0, 1, 2
    expected_knee = axis_rotation("X", np.degrees([0.5, 0.5, 0.75, 1.0, 1.0]))
    np.testing.assert_allclose(pose.rotations[:, knee], expected_knee, atol=1e-14)
    np.testing.assert_allclose(pose.positions[:, hips], [[0, 90, 0], [0, 90, 0], [0, 90, 15], [0, 90, 30], [0, 90, 30]])
    np.testing.assert_allclose(pose.rotations[:, hips], np.broadcast_to(np.eye(3), (5, 3, 3)), atol=1e-15)
    # No keys: the rest pose at every time.
    np.testing.assert_allclose(pose.rotations[:, thigh], np.broadcast_to(axis_rotation("Z", [90.0])[0], (5, 3, 3)),
                               atol=1e-15)
    np.testing.assert_allclose(pose.positions[:, thigh], np.broadcast_to([9.0, -6.0, 0.0], (5, 3)))
    np.testing.assert_allclose(pose.positions[:, knee], np.broadcast_to([0.0, -40.0, 0.0], (5, 3)))
    assert pose.bone_names == model.bone_names
    np.testing.assert_array_equal(keyframe_times(model), [1.0, 31.0])


def test_keys_apply_on_top_of_the_rest_pose():
    bone = MilkshapeBone("b", None, rest_position=(1.0, 2.0, 3.0), rest_rotation_rad=(0.0, 0.0, math.pi / 2),
                         position_keys=[[1, 1.0, 0.0, 0.0]], rotation_keys=[[1, 0.3, 0.0, 0.0]])
    pose = sample_pose(MilkshapeModel((bone,)), [1.0])
    expected = axis_rotation("Z", [90.0])[0] @ axis_rotation("X", [math.degrees(0.3)])[0]
    np.testing.assert_allclose(pose.rotations[0, 0], expected, atol=1e-15)
    np.testing.assert_allclose(pose.positions[0, 0], [1.0, 3.0, 3.0], atol=1e-14)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6), st.floats(0.0, 1.0))
def test_slerp_moves_at_constant_speed_along_the_shortest_arc(angles, u):
    keys = np.array([[2.0, *angles[:3]], [6.0, *angles[3:]]])
    model = MilkshapeModel((MilkshapeBone("b", None, rotation_keys=keys),))
    r0, r1 = milkshape_rotation_matrices(keys[:, 1:])
    pose = sample_pose(model, [2.0, 6.0, 2.0 + 4.0 * u]).rotations[:, 0]
    np.testing.assert_allclose(pose[0], r0, atol=1e-12)
    np.testing.assert_allclose(pose[1], r1, atol=1e-12)
    total = rotation_angle_deg(r0, r1)
    assert total <= 180.0 + 1e-9
    assert rotation_angle_deg(r0, pose[2]) == pytest.approx(u * total, abs=1e-6)
    assert rotation_angle_deg(pose[2], r1) == pytest.approx((1 - u) * total, abs=1e-6)


def random_model(rng: np.random.Generator, bones: int = 5, keys: int = 4) -> MilkshapeModel:
    made = []
    for b in range(bones):
        parent = None if b == 0 else f"bone {rng.integers(0, b)}"
        times = np.sort(rng.uniform(1, 20, keys))
        made.append(MilkshapeBone(
            f"bone {b}", parent, 8, tuple(rng.normal(0, 10, 3)), tuple(rng.uniform(-1, 1, 3)),
            np.column_stack([times, rng.normal(0, 5, (keys, 3))]) if b % 2 == 0 else None,
            np.column_stack([times, rng.uniform(-math.pi, math.pi, (keys, 3))])))
    return MilkshapeModel(tuple(reversed(made)), frames=20)  # children before parents


@pytest.mark.parametrize("axes", ["".join(p) for p in itertools.permutations("XYZ")])
def test_clip_angles_reproduce_the_sampled_local_rotations(axes):
    model = random_model(np.random.default_rng(7))
    clip = milkshape_to_clip(model, axes=axes)
    assert [j.name for j in clip.skeleton.joints][0] == "bone 0"
    assert all(j.axes == axes for j in clip.skeleton.joints)
    assert clip.n_frames == 20 and clip.frame_time_s == pytest.approx(1 / 30)
    pose = sample_pose(model, np.arange(1, 21))
    order = [model.bone_names.index(j.name) for j in clip.skeleton.joints]
    local = clip.skeleton.local_rotations(clip.rotations_deg)
    assert rotation_angle_deg(local, pose.rotations[:, order]).max() < 1e-9
    np.testing.assert_allclose(clip.root_positions, pose.positions[:, model.bone_names.index("bone 0")])
    assert set(clip.positions_channels) == {"bone 2", "bone 4"}
    for name, values in clip.positions_channels.items():
        np.testing.assert_allclose(values, pose.positions[:, model.bone_names.index(name)])
    assert [j.offset for j in clip.skeleton.joints] == [model.bone(j.name).rest_position for j in clip.skeleton.joints]


def test_euler_extraction_recovers_angles_away_from_gimbal_lock():
    rng = np.random.default_rng(11)
    for axes in ("".join(p) for p in itertools.permutations("XYZ")):
        angles = np.column_stack([rng.uniform(-179, 179, 200), rng.uniform(-89, 89, 200), rng.uniform(-179, 179, 200)])
        skeleton = Skeleton("one", (Joint("j", None, axes),))
        matrices = skeleton.local_rotations(angles)[:, 0]
        np.testing.assert_allclose(matrices_to_euler_deg(matrices, axes), angles, atol=1e-9)
        angles[:, 1] = 90.0  # gimbal lock: still the same rotation
        matrices = skeleton.local_rotations(angles)[:, 0]
        back = skeleton.local_rotations(matrices_to_euler_deg(matrices, axes))[:, 0]
        assert rotation_angle_deg(back, matrices).max() < 1e-9
    with pytest.raises(SkeletonError, match="permutation of 'XYZ'"):
        matrices_to_euler_deg(np.eye(3), "XY")


def test_clip_conversion_needs_even_times_and_one_root():
    model = read_milkshape(MODEL)
    clip = milkshape_to_clip(model, times=[1.0, 1.5, 2.0], fps=60.0)
    assert clip.n_frames == 3 and clip.frame_time_s == pytest.approx(0.5 / 60)
    with pytest.raises(InvalidMotionError, match="evenly spaced"):
        milkshape_to_clip(model, times=[1.0, 2.0, 4.0])
    two_roots = MilkshapeModel((MilkshapeBone("a", None), MilkshapeBone("b", None)), source="/x/two.txt")
    with pytest.raises(FormatError, match=r"^two\.txt: skeleton .* has 2 roots: a, b"):
        milkshape_to_clip(two_roots)


# -- writer round trips -------------------------------------------------------------------------

def test_written_clip_reads_back_with_the_same_angles(tmp_path):
    rng = np.random.default_rng(5)
    joints = (Joint("hips", None, "ZYX"), Joint("spine", "hips", "ZYX", (0.0, 12.0, 0.5)),
              Joint("head top", "spine", "ZYX", (0.0, 20.0, 0.0)), Joint("l:arm", "spine", "ZYX", (4.0, 16.0, 0.0)))
    skeleton = Skeleton("four", joints)
    angles = rng.uniform(-170, 170, (12, skeleton.dof))
    angles[:, 1::3] = rng.uniform(-85, 85, (12, 4))  # the middle angle of Z-Y-X
    clip = Clip(skeleton, 1 / 30, angles, rng.normal(0, 50, (12, 3)),
                {"l:arm": rng.normal(0, 5, (12, 3))}, name="four")
    path = tmp_path / "four.txt"
    write_milkshape(clip, path)
    text = path.read_text()
    assert text.startswith("// MilkShape 3D ASCII\n\nFrames: 12\nFrame: 1\n\nMeshes: 0\n\nMaterials: 0\n\nBones: 4\n")
    assert '"head top"\n"spine"\n8 0 20 0 0 0 0\n0\n12\n1 ' in text
    back = milkshape_to_clip(read_milkshape(path))
    assert back.skeleton.joints == clip.skeleton.joints
    assert back.frame_time_s == pytest.approx(clip.frame_time_s, rel=1e-12)
    np.testing.assert_allclose(back.rotations_deg, clip.rotations_deg, rtol=0, atol=1e-6)
    # Keys hold translation - offset with 10 significant digits.
    np.testing.assert_allclose(back.root_positions, clip.root_positions, rtol=0, atol=1e-7)
    np.testing.assert_allclose(back.positions_channels["l:arm"], clip.positions_channels["l:arm"], rtol=0, atol=1e-7)


MIXED_BVH = """HIERARCHY
ROOT hips
{
	OFFSET 0 90 0
	CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
	JOINT left leg
	{
		OFFSET 9 -6 0
		CHANNELS 3 Xrotation Yrotation Zrotation
		End Site
		{
			OFFSET 0 -42 0
		}
	}
	JOINT neck
	{
		OFFSET 0 50 0
		CHANNELS 6 Zrotation Xposition Yrotation Yposition Xrotation Zposition
	}
}
MOTION
Frames: 3
Frame Time: 0.0333333
1 2 3 10 20 30 11 12 13 21 0 22 50 23 0
-1 -2 -3 -10 -20 -30 -11 -12 -13 -21 0 -22 50 -23 0
5 5 5 170 -80 100 95 -60 175 0 0 89 50 -120 0
"""


@pytest.mark.parametrize("source", ["bvh", "biped"])
def test_any_clip_round_trips_as_rotations(source, tmp_path):
    if source == "bvh":
        clip = read_bvh(MIXED_BVH)  # ZXY, XYZ and a 2-DOF YX joint, 6-channel joints
    else:
        skeleton = default_biped()  # 1-, 2- and 3-DOF joints and 0-DOF toes
        rng = np.random.default_rng(2)
        clip = Clip(skeleton, 1 / 30, rng.uniform(-120, 120, (8, skeleton.dof)), rng.normal(0, 30, (8, 3)))
    path = tmp_path / "clip.txt"
    write_milkshape(clip, path)
    back = milkshape_to_clip(read_milkshape(path))
    assert [(j.name, j.parent, j.offset) for j in back.skeleton.joints] == \
        [(j.name, j.parent, j.offset) for j in clip.skeleton.joints]
    error = rotation_angle_deg(back.skeleton.local_rotations(back.rotations_deg),
                               clip.skeleton.local_rotations(clip.rotations_deg))
    assert error.max() < 1e-6
    np.testing.assert_allclose(back.root_positions, clip.root_positions, rtol=1e-9, atol=1e-9)


def test_retimed_keys_at_30_fps(tmp_path):
    skeleton = Skeleton("s", (Joint("root", None, "ZYX"),))
    angles = np.column_stack([np.linspace(0, 50, 5), np.zeros(5), np.zeros(5)])
    clip = Clip(skeleton, 1 / 60, angles)
    write_milkshape(clip, tmp_path / "s.txt", fps=30)
    model = read_milkshape(tmp_path / "s.txt")
    np.testing.assert_allclose(model.bones[0].rotation_keys[:, 0], [1.0, 1.5, 2.0, 2.5, 3.0])
    assert model.frames == 3
    back = milkshape_to_clip(model, times=model.bones[0].rotation_keys[:, 0])
    assert back.frame_time_s == pytest.approx(1 / 60)
    np.testing.assert_allclose(back.rotations_deg, angles, atol=1e-6)


def test_written_model_reads_back_identically(tmp_path):
    model = random_model(np.random.default_rng(9))
    write_milkshape(model, tmp_path / "m.txt")
    back = read_milkshape(tmp_path / "m.txt")
    assert back.bone_names == model.bone_names and back.frames == model.frames
    for a, b in zip(model.bones, back.bones):
        assert (a.parent, a.flags, a.rest_position, a.rest_rotation_rad) == (b.parent, b.flags, b.rest_position,
                                                                          b.rest_rotation_rad)
        np.testing.assert_allclose(b.position_keys, a.position_keys, rtol=1e-9)
        np.testing.assert_allclose(b.rotation_keys, a.rotation_keys, rtol=1e-9)


def test_writer_refuses_multi_line_names(tmp_path):
    with pytest.raises(FormatError, match="cannot be written"):
        write_milkshape(MilkshapeModel((MilkshapeBone("a\nb", None),)), tmp_path / "x.txt")


# -- errors -------------------------------------------------------------------------------------

BASE = """Frames: 2
Frame: 1
Meshes: 0
Materials: 0
Bones: 2
"a"
""
8 0 0 0 0 0 0
1
1 0 0 0
1
1 0 0 0
"b"
"a"
8 0 1 0 0 0 0
0
0
"""


def _edit(old: str, new: str, text: str = BASE) -> str:
    assert old in text
    return text.replace(old, new, 1)


ERRORS = [
    ("unknown parent", _edit('"b"\n"a"', '"b"\n"zz"'),
     r"^<text> line 13: bone 'b' names parent 'zz', which is not a bone of this file"),
    ("cycle", _edit('"a"\n""', '"a"\n"b"'), r"^<text> line 6: bones 'a' -> 'b' -> 'a' form a cycle of parents"),
    ("own parent", _edit('"a"\n""', '"a"\n"a"'), r"^<text> line 6: bones 'a' -> 'a' form a cycle of parents"),
    ("repeated name", _edit('"b"\n"a"', '"a"\n"a"'), r"^<text> line 13: bone name 'a' is repeated \(first on line 6\)"),
    ("too many keys", _edit("1\n1 0 0 0\n1\n1 0 0 0\n", "2\n1 0 0 0\n1\n1 0 0 0\n"),
     r"^<text> line 11: position keys 2 of 2 of bone 'a' \(time x y z\) needs 4 numbers, found 1"),
    ("huge key count", _edit("1\n1 0 0 0\n\"b\"", "999999999999\n1 0 0 0\n\"b\""),
     r"^<text> line 11: bone 'a' declares 999999999999 rotation keys but the file has only 6 more lines"),
    ("truncated", BASE[:BASE.index('"b"')], r"^<text> line 12: the file ends where the name of bone 2 of 2 was expected"),
    ("non-numeric key", _edit("1\n1 0 0 0\n\"b\"", "1\n1 0 x 0\n\"b\""),
     r"^<text> line 12: rotation keys 1 of 1 of bone 'a' \(time x y z\): 'x' is not a number"),
    ("non-finite key", _edit("1\n1 0 0 0\n\"b\"", "1\n1 0 inf 0\n\"b\""), r"^<text> line 12: .*inf is not a finite number"),
    ("keys out of order", _edit("1\n1 0 0 0\n\"b\"", "2\n5 0 0 0\n4 0 0 0\n\"b\""),
     r"^<text> line 13: rotation keys of bone 'a' go back in time: 4 after 5 on line 12"),
    ("unquoted name", _edit('"b"\n"a"', 'b\n"a"'), r"^<text> line 13: expected the name of bone 2 of 2 in double quotes, found 'b'"),
    ("rest pose fields", _edit("8 0 1 0 0 0 0", "8 0 1 0 0 0"),
     r"^<text> line 15: bone 'b': expected '<flags> px py pz rx ry rz', found 6 fields"),
    ("rest pose number", _edit("8 0 1 0 0 0 0", "8 0 one 0 0 0 0"), r"^<text> line 15: rest pose of bone 'b': 'one' is not a number"),
    ("negative count", _edit("Bones: 2", "Bones: -2"), r"^<text> line 5: 'Bones:' is -2; it cannot be negative"),
    ("count not a number", _edit("Bones: 2", "Bones: two"), r"^<text> line 5: 'Bones:': expected a whole number, found 'two'"),
    ("unknown section", _edit("Materials: 0", "Animations: 0"),
     r"^<text> line 4: expected a section such as 'Bones: <count>', found 'Animations: 0'$"),
    ("repeated section", _edit("Frame: 1", "Frames: 3"), r"^<text> line 2: a second 'Frames:' section \(the first is on line 1\)"),
    ("no bones section", "Frames: 2\nFrame: 1\n", r"^<text> line 2: the file has no 'Bones:' section"),
    ("vertex too short", _edit("Meshes: 0", 'Meshes: 1\n"m" 0 0\n1\n0 1 2 3 0 0\n0\n0'),
     r"^<text> line 6: vertex 1 of 1 of mesh 'm' needs at least 7 numbers, found 6"),
    ("mesh header", _edit("Meshes: 0", "Meshes: 1\nmesh 0 0"),
     r'^<text> line 4: expected a mesh header "<name>" <flags> <material index>, found \'mesh 0 0\''),
    ("material colour", _edit("Materials: 0", 'Materials: 1\n"m"\n1 1 1'),
     r"^<text> line 6: ambient of material 'm' needs 4 numbers, found 3"),
    ("random text", "hello world\nthis is not a model\n",
     r"^<text> line 1: expected a section such as 'Bones: <count>', found 'hello world'; this is not a Milkshape"),
    ("a BVH file", "HIERARCHY\nROOT a\n", r"^<text> line 1: expected a section .* found 'HIERARCHY'"),
]


@pytest.mark.parametrize("text, message", [e[1:] for e in ERRORS], ids=[e[0] for e in ERRORS])
def test_errors_name_file_line_and_cause(text, message, tmp_path):
    with pytest.raises(FormatError, match=message):
        read_milkshape(text)
    path = tmp_path / "model.txt"
    path.write_bytes(text.replace("\n", "\r\n").encode())
    with pytest.raises(FormatError, match=message.replace("<text>", r"model\.txt")):
        read_milkshape(path)


def test_binary_files_and_size_limit(tmp_path):
    path = tmp_path / "picture.txt"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")
    with pytest.raises(FormatError, match=r"^picture\.txt line 3: binary data \(NUL bytes\)"):
        read_milkshape(path)
    path.write_text(MODEL)
    with pytest.raises(FormatError, match=r"^picture\.txt: the file is .* larger than the limit of 64 bytes"):
        read_milkshape(path, max_bytes=64)
    with pytest.raises(FormatError, match=r"^absent\.txt: cannot read the file"):
        read_milkshape(tmp_path / "absent.txt")
