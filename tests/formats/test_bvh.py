"""BVH reader and writer: layout tolerance, every error path, round trips (hand-written,
property-based and the Bandai Namco files)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from support import BANDAI
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from engine.errors import FormatError, InvalidMotionError
from engine.formats import Clip, read_bvh, read_clip, write_bvh
from engine.formats.files import DEFAULT_MAX_BYTES
from engine.body.skeleton import Joint, Skeleton


# Mixed channel orders and counts, 6-channel joints, names with spaces, colons and dots,
# tabs, runs of spaces, an End Site, a tab after "Frame Time:"; CRLF is added by the tests.
SNIPPET = """HIERARCHY
ROOT mixamorig:Hips
{
\tOFFSET 0.5   90.0 -1.25
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Left Up.Leg
\t{
\t\tOFFSET\t9 -6 0
\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -42 0.5
\t\t}
\t}
  JOINT  spine 01
  {
      OFFSET 0 12 0
      CHANNELS 6 Zrotation Xposition Yrotation Yposition Xrotation Zposition
      JOINT head.top
      {
        OFFSET 0 10 0
        CHANNELS 2 Yrotation Xrotation
      }
  }
}
MOTION
Frames: 2
Frame Time:\t0.0333333
1 2 3 10 20 30 11 12 13 21 0.5 22 1.5 23 24 31 32
-1 -2 -3 -10 -20 -30 -11 -12 -13 -21 -0.5 -22 -1.5 -23 -24 -31 -32

"""


def crlf(text: str) -> str:
    return text.replace("\n", "\r\n")


def test_reads_hand_written_file_with_crlf_tabs_and_odd_names():
    clip = read_bvh(crlf(SNIPPET))
    joints = clip.skeleton.joints
    assert [j.name for j in joints] == ["mixamorig:Hips", "Left Up.Leg", "spine 01", "head.top"]
    assert [j.parent for j in joints] == [None, "mixamorig:Hips", "mixamorig:Hips", "spine 01"]
    assert [j.axes for j in joints] == ["ZXY", "XYZ", "ZYX", "YX"]
    assert joints[0].offset == (0.5, 90.0, -1.25) and joints[1].offset == (9.0, -6.0, 0.0)
    assert clip.channel_layout[2] == ("Zrotation", "Xposition", "Yrotation", "Yposition", "Xrotation", "Zposition")
    assert clip.end_sites == {"Left Up.Leg": (0.0, -42.0, 0.5)}
    assert clip.frame_time_s == 0.0333333
    assert clip.n_frames == 2 and clip.rotations_deg.shape == (2, clip.skeleton.dof) == (2, 11)
    np.testing.assert_array_equal(clip.rotations_deg[0], [10, 20, 30, 11, 12, 13, 21, 22, 23, 31, 32])
    np.testing.assert_array_equal(clip.root_positions[0], [1, 2, 3])
    assert set(clip.positions_channels) == {"spine 01"}
    np.testing.assert_array_equal(clip.positions_channels["spine 01"][1], [-0.5, -1.5, -24])
    np.testing.assert_allclose(clip.times_s, [0.0, 0.0333333])
    assert clip.name == "" and clip.source == ""


def test_lf_crlf_bytes_and_path_give_the_same_clip(tmp_path):
    path = tmp_path / "snippet.bvh"
    path.write_bytes(crlf(SNIPPET).encode())
    from_path = read_bvh(path)
    assert from_path.name == "snippet" and from_path.source == str(path)
    for other in (read_bvh(SNIPPET), read_bvh(SNIPPET.encode()), read_bvh(str(path)), read_clip(path)):
        assert from_path.allclose(other, rtol=0)


def test_writer_round_trips_the_snippet_and_reemits_end_sites(tmp_path):
    clip = read_bvh(SNIPPET)
    out = tmp_path / "out.bvh"
    write_bvh(clip, out)
    text = out.read_text()
    assert "\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 -42 0.5\n\t\t}\n\t}\n\tJOINT spine 01\n" in text
    assert "\tCHANNELS 6 Zrotation Xposition Yrotation Yposition Xrotation Zposition\n" in text
    assert "\nFrame Time: 0.0333333\n" in text
    again = read_bvh(out)
    assert again.allclose(clip, rtol=0)
    assert again.skeleton.joints == clip.skeleton.joints
    # A second pass gives the very same bytes.
    write_bvh(again, tmp_path / "again.bvh")
    assert (tmp_path / "again.bvh").read_text() == text


def test_partial_and_missing_position_channels():
    text = """HIERARCHY
ROOT root
{
 OFFSET 0 0 0
 CHANNELS 2 Yposition Yrotation
 JOINT slider
 {
  OFFSET 1 0 0
  CHANNELS 2 Zposition Xrotation
  End Site
  {
   OFFSET 1 0 0
  }
 }
}
MOTION
Frames: 1
Frame Time: 0.01
5 45 7 90
"""
    clip = read_bvh(text)
    np.testing.assert_array_equal(clip.root_positions, [[0, 5, 0]])
    np.testing.assert_array_equal(clip.positions_channels["slider"], [[0, 0, 7]])
    np.testing.assert_array_equal(clip.rotations_deg, [[45, 90]])
    assert clip.channel_layout == (("Yposition", "Yrotation"), ("Zposition", "Xrotation"))


def test_rotation_only_root_has_zero_root_positions(tmp_path):
    text = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 zrotation xrotation yrotation\n}\nmotion\nframes: 1\nframe time: 0.5\n1 2 3\n"
    clip = read_bvh(text)
    np.testing.assert_array_equal(clip.root_positions, np.zeros((1, 3)))
    assert clip.channel_layout == (("Zrotation", "Xrotation", "Yrotation"),)
    write_bvh(clip, tmp_path / "r.bvh")
    assert read_bvh(tmp_path / "r.bvh").allclose(clip, rtol=0)


def test_clip_built_in_code_gets_a_default_layout_and_writes(tmp_path):
    skeleton = Skeleton("s", (Joint("hips", None, "XZ"), Joint("knee", "hips", "X", (0.0, -40.0, 0.0)),
                              Joint("toe", "knee", "", (0.0, -5.0, 14.0))))
    rotations = np.arange(9, dtype=float).reshape(3, 3)
    clip = Clip(skeleton, 1 / 30, rotations, name="synthetic")
    assert clip.channel_layout == (("Xposition", "Yposition", "Zposition", "Xrotation", "Zrotation"),
                                   ("Xrotation",), ())
    write_bvh(clip, tmp_path / "s.bvh")
    assert "CHANNELS 0\n" in (tmp_path / "s.bvh").read_text()
    back = read_bvh(tmp_path / "s.bvh")
    assert back.allclose(clip, rtol=0) and back.frame_time_s == 1 / 30


def test_clip_rejects_joint_orders_bvh_cannot_express():
    joints = (Joint("a", None, "X"), Joint("b", "a", "X"), Joint("c", "a", "X"), Joint("d", "b", "X"))
    with pytest.raises(InvalidMotionError, match="depth-first order"):
        Clip(Skeleton("s", joints), 0.1, np.zeros((1, 4)))
    with pytest.raises(InvalidMotionError, match="at least one frame"):
        Clip(Skeleton("s", joints[:2]), 0.1, np.zeros((0, 2)))


def test_clip_rejects_translations_its_layout_cannot_hold():
    skeleton = Skeleton("s", (Joint("root", None, "X"),))
    with pytest.raises(InvalidMotionError, match="non-zero Z translations but its channel layout has no Zposition"):
        Clip(skeleton, 0.1, np.zeros((1, 1)), [[0.0, 0.0, 1.0]], channel_layout=(("Xposition", "Xrotation"),))


def test_writer_refuses_names_it_cannot_keep(tmp_path):
    clip = Clip(Skeleton("s", (Joint(" padded", None, "X"),)), 0.1, np.zeros((1, 1)))
    with pytest.raises(FormatError, match="cannot be written to BVH"):
        write_bvh(clip, tmp_path / "bad.bvh")
    assert not list(tmp_path.iterdir())


# -- errors -------------------------------------------------------------------------------------

def _replace(old: str, new: str, count: int = 1) -> str:
    assert old in SNIPPET
    return SNIPPET.replace(old, new, count)


ERRORS = [
    ("unknown channel", _replace("Yrotation Zrotation", "Yrotation Wrotation"),
     r"^<text> line 9: unknown channel 'Wrotation' in joint 'Left Up.Leg'"),
    ("channel count", _replace("CHANNELS 3 Xrotation", "CHANNELS 4 Xrotation"),
     r"^<text> line 9: CHANNELS declares 4 channels but lists 3"),
    ("repeated channel", _replace("Yrotation Zrotation", "Yrotation Yrotation"),
     r"^<text> line 9: channel Yrotation is listed twice"),
    ("zero frames", _replace("Frames: 2", "Frames: 0"),
     r"^<text> line 27: Frames: 0; a clip needs at least one frame"),
    ("frames not a number", _replace("Frames: 2", "Frames: two"),
     r"^<text> line 27: Frames: 'two' is not a whole number"),
    ("bad frame time", _replace("0.0333333", "-1"),
     r"^<text> line 28: Frame Time: -1; expected a positive number"),
    ("missing frame time", _replace("Frame Time:\t0.0333333\n", ""),
     r"^<text> line 28: expected 'Frame Time:', found '1 2 3"),
    ("short line", _replace(" 31 32\n", " 31\n"),
     r"^<text> line 29: expected 17 values per frame, found 16$"),
    ("long line", _replace(" 31 32\n", " 31 32 33\n"),
     r"^<text> line 29: expected 17 values per frame, found 18$"),
    ("non-numeric value", _replace(" 21 0.5 ", " 21 abc "),
     r"^<text> line 29: value 11 of frame 1, 'abc', is not a number"),
    ("nan value", _replace(" 21 0.5 ", " 21 nan "),
     r"^<text> line 29: value 11 of frame 1 is nan; values must be finite"),
    ("extra frame", SNIPPET.rstrip() + "\n0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n",
     r"^<text> line 31: more frame lines than the 2 declared by 'Frames:' on line 27"),
    ("truncated data", SNIPPET[:SNIPPET.index("-1 -2")],
     r"^<text> line 29: the file ends after 1 of 2 frames \(declared on line 27\): expected 34 values, found 17"),
    ("cut mid-line", SNIPPET[:SNIPPET.index("-12 -13")],
     r"^<text> line 30: expected 17 values per frame, found 7$"),
    ("truncated hierarchy", SNIPPET[:SNIPPET.index("  JOINT  spine")],
     r"^<text> line 14: the file ends where '}' closing joint 'mixamorig:Hips' was expected"),
    ("missing open brace", _replace("\t{\n\t\tOFFSET\t9", "\t\tOFFSET\t9"),
     r"^<text> line 7: expected '\{' to open 'Left Up.Leg', found 'OFFSET\\t9 -6 0'"),
    ("missing close brace", _replace("      }\n  }\n}\n", "      }\n  }\n"),
     r"^<text> line 25: MOTION before the '}' that closes joint 'mixamorig:Hips': a brace is missing"),
    ("repeated name", _replace("JOINT head.top", "JOINT Left Up.Leg"),
     r"^<text> line 19: joint name 'Left Up.Leg' is repeated \(first on line 6\); joint names must be unique"),
    ("no offset", _replace("        OFFSET 0 10 0\n", ""),
     r"^<text> line 22: joint 'head.top' \(line 19\) has no OFFSET"),
    ("offset needs three numbers", _replace("OFFSET 0 12 0", "OFFSET 0 12"),
     r"^<text> line 17: OFFSET of joint 'spine 01' needs 3 numbers, found 2"),
    ("end site with channels", _replace("\t\t\tOFFSET 0 -42 0.5\n", "\t\t\tOFFSET 0 -42 0.5\n\t\t\tCHANNELS 1 Xrotation\n"),
     r"^<text> line 13: End Site of 'Left Up.Leg' has CHANNELS"),
    ("second root", _replace("MOTION", "ROOT other\n{\n}\nMOTION"),
     r"^<text> line 26: a second ROOT; only one skeleton per file is supported"),
    ("unexpected keyword", _replace("  JOINT  spine 01", "  BONE  spine 01"),
     r"^<text> line 15: unexpected 'BONE  spine 01' in joint 'mixamorig:Hips'"),
    ("not BVH text", "just some\nrandom text\n", r"^<text> line 1: expected HIERARCHY, found 'just some'; this is not a BVH file"),
    ("empty", "\n\n", r"^<text> line 2: the file ends where HIERARCHY was expected"),
    ("only positions", "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1 Xposition\n}\nMOTION\nFrames: 1\nFrame Time: 1\n0\n",
     r"^<text> line 2: no joint has a rotation channel, so the clip has no degrees of freedom"),
]


@pytest.mark.parametrize("text, message", [e[1:] for e in ERRORS], ids=[e[0] for e in ERRORS])
def test_errors_name_line_and_cause(text, message, tmp_path):
    with pytest.raises(FormatError, match=message):
        read_bvh(text)
    path = tmp_path / "broken.bvh"
    path.write_bytes(crlf(text).encode())
    with pytest.raises(FormatError, match=message.replace("<text>", r"broken\.bvh")):
        read_bvh(path)


def test_error_message_names_the_file(tmp_path):
    path = tmp_path / "dataset-1_walk.bvh"
    path.write_text(crlf(_replace(" 31 32\n", " 31\n")))
    with pytest.raises(FormatError, match=r"^dataset-1_walk\.bvh line 29: expected 17 values per frame, found 16$"):
        read_bvh(path)


def test_png_is_refused(tmp_path):
    path = tmp_path / "picture.bvh"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x10" + bytes(range(256)))
    with pytest.raises(FormatError, match=r"^picture\.bvh line 1: expected HIERARCHY, found '\\x89PNG'"):
        read_bvh(path)
    path.write_bytes(b"HIERARCHY\n\x89PNG\x00\x00\n")
    with pytest.raises(FormatError, match=r"^picture\.bvh line 2: binary data \(NUL bytes\)"):
        read_bvh(path)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(FormatError, match=r"^absent\.bvh: cannot read the file: No such file"):
        read_bvh(tmp_path / "absent.bvh")
    with pytest.raises(FormatError, match="not a regular file"):
        read_bvh(tmp_path)
    with pytest.raises(FormatError, match=r"unknown motion file type '\.fbx'"):
        read_clip(tmp_path / "a.fbx")


def test_size_limit_small(tmp_path):
    path = tmp_path / "small.bvh"
    path.write_text(SNIPPET)
    with pytest.raises(FormatError, match=r"^small\.bvh: the file is \d+ bytes, larger than the limit of 100 bytes \(max_bytes=100\)"):
        read_bvh(path, max_bytes=100)
    with pytest.raises(FormatError, match="larger than the limit"):
        read_bvh(SNIPPET, max_bytes=100)
    assert read_bvh(path, max_bytes=len(SNIPPET)).n_frames == 2


def test_size_limit_refuses_a_huge_file_without_reading_it(tmp_path):
    path = tmp_path / "huge.bvh"
    with open(path, "wb") as handle:
        handle.truncate(3 * 2**30)  # sparse: no disk space used
    start = time.perf_counter()
    with pytest.raises(FormatError, match=r"^huge\.bvh: the file is 3 GiB, larger than the limit of 512 MiB"):
        read_bvh(path)
    assert time.perf_counter() - start < 1.0
    assert DEFAULT_MAX_BYTES == 512 * 2**20


@settings(max_examples=150, deadline=None)
@given(st.integers(0, len(SNIPPET) - 1), st.sampled_from(list("{}\n \t:.-e0x")))
def test_corrupted_text_parses_or_is_a_format_error(position, character):
    text = SNIPPET[:position] + character + SNIPPET[position + 1:]
    try:
        read_bvh(text)
    except FormatError:
        pass


# -- property-based round trip ------------------------------------------------------------------

NAME_CHARS = st.sampled_from(list("abcXYZ019_-.:|#{}") + [" ", "\t", "é"])


@st.composite
def clips(draw):
    count = draw(st.integers(1, 6))
    names = draw(st.lists(st.text(NAME_CHARS, min_size=1, max_size=8).map(str.strip).filter(bool),
                          min_size=count, max_size=count, unique=True))
    parents = [-1]
    chain = [0]  # ancestors of the last joint, so the tree is in depth-first order
    for j in range(1, count):
        parent = draw(st.sampled_from(chain))
        chain = chain[:chain.index(parent) + 1] + [j]
        parents.append(parent)
    coordinate = st.floats(-1e3, 1e3, allow_nan=False, allow_subnormal=False)
    joints, layout, positions = [], [], {}
    frames = draw(st.integers(1, 4))
    for j in range(count):
        rotations = [f"{a}rotation" for a in draw(st.permutations("XYZ"))]
        channels = rotations + (list(("Xposition", "Yposition", "Zposition")) if draw(st.booleans()) else [])
        channels = draw(st.permutations(channels))
        axes = "".join(c[0] for c in channels if c.endswith("rotation"))
        offset = tuple(draw(coordinate) for _ in range(3))
        joints.append(Joint(names[j], None if j == 0 else names[parents[j]], axes, offset))
        layout.append(tuple(channels))
        if j > 0 and len(channels) == 6:
            positions[names[j]] = draw(arrays((frames, 3)))
    skeleton = Skeleton("random", tuple(joints))
    ends = {names[j]: tuple(draw(coordinate) for _ in range(3)) for j in range(count) if draw(st.booleans())}
    root = draw(arrays((frames, 3))) if len(layout[0]) == 6 else np.zeros((frames, 3))
    return Clip(skeleton, draw(st.floats(1e-4, 1.0)), draw(arrays((frames, skeleton.dof))),
                root, positions, tuple(layout), ends)


def arrays(shape):
    value = st.floats(-1e4, 1e4, allow_nan=False, allow_subnormal=False)
    return st.lists(value, min_size=int(np.prod(shape)), max_size=int(np.prod(shape))).map(
        lambda v: np.array(v, dtype=float).reshape(shape))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(clip=clips())
def test_random_clips_round_trip(clip, tmp_path):
    path = tmp_path / "random.bvh"
    write_bvh(clip, path)
    back = read_bvh(path)
    assert back.skeleton.joints == clip.skeleton.joints
    assert back.channel_layout == clip.channel_layout
    assert back.end_sites == clip.end_sites
    assert back.frame_time_s == clip.frame_time_s
    assert back.allclose(clip, rtol=1e-9)
    assert read_bvh(path.read_text()).allclose(back, rtol=0)


# -- scale and real data ------------------------------------------------------------------------

def test_large_clip_parses_quickly(tmp_path):
    template = read_bvh(SNIPPET)
    rng = np.random.default_rng(0)
    frames = 20_000
    clip = Clip(template.skeleton, 1 / 120, rng.normal(0, 90, (frames, template.skeleton.dof)),
                rng.normal(0, 100, (frames, 3)), {"spine 01": rng.normal(0, 10, (frames, 3))},
                template.channel_layout, template.end_sites)
    path = tmp_path / "long.bvh"
    write_bvh(clip, path)
    start = time.perf_counter()
    back = read_bvh(path)
    assert time.perf_counter() - start < 10.0
    assert back.n_frames == frames and back.allclose(clip, rtol=1e-9)


def test_bandai_namco_files_read_and_round_trip(tmp_path):
    if not BANDAI.is_dir():
        pytest.skip(f"{BANDAI} is not there")
    files = sorted(BANDAI.glob("*.bvh"))
    if not files:
        pytest.skip(f"no .bvh files in {BANDAI}")
    for path in files:
        clip = read_bvh(path)
        assert len(clip.skeleton.joints) == len(clip.channel_layout)
        assert all(len(channels) == 6 for channels in clip.channel_layout)
        assert clip.rotations_deg.shape == (clip.n_frames, 3 * len(clip.skeleton.joints))
        out = tmp_path / path.name
        write_bvh(clip, out)
        back = read_bvh(out)
        assert back.skeleton.joints == clip.skeleton.joints, path.name
        assert back.end_sites == clip.end_sites and back.frame_time_s == clip.frame_time_s
        assert back.allclose(clip, rtol=1e-9, atol=1e-12), path.name
        out.unlink()
