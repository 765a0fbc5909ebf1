"""ASF/AMC reader: skeleton, motion, pairing, frame rate, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from support import SHARED_DATA, TINY_ASF

from engine.body.canonical import map_rig
from engine.errors import FormatError
from engine.formats import read_clip
from engine.formats.asfamc import DEFAULT_AMC_FPS, asfamc_to_clip, find_asf, read_amc, read_asf, read_asfamc
from engine.formats.detect import detect_format
from engine.ingest import expand_paths, read_motion_file

CMU = SHARED_DATA / "cmu-asfamc-02"

AMC = b"""# comment
:FULLY-SPECIFIED
:DEGREES
1
root 1 2 3 0 0 0
upper 90 0
lower 10
2
root 1 2 3 0 0 0
upper 0 0
lower 20
"""


def test_skeleton_units_dof_limits_and_motion():
    asf = read_asf(TINY_ASF, "tiny.asf")
    assert asf.length == 0.5 and asf.bones["upper"].dof == ("rx", "rz")
    assert asf.bones["upper"].limits == [(-90.0, 90.0), (-45.0, 45.0)]
    amc = read_amc(AMC, "tiny_01.amc", asf)
    clip = asfamc_to_clip(asf, amc)
    assert clip.frame_time_s == pytest.approx(1 / DEFAULT_AMC_FPS)
    joints = {j.name: j for j in clip.skeleton.joints}
    assert joints["upper"].axes == "ZX"           # native dof, R = Rz Rx (rx applied first)
    assert joints["lower"].axes == "ZYX"          # a rotated axis frame: three channels
    assert joints["lower"].offset == pytest.approx((0.0, 4.0, 0.0))  # length 2 / scale 0.5
    positions = clip.skeleton.forward_kinematics(clip.rotations_deg)
    # frame 1: upper turned 90 degrees about X: the bone points along +Z
    assert positions[0, 2] == pytest.approx([0.0, 0.0, 4.0], abs=1e-9)
    assert np.allclose(clip.root_positions[0], [2, 4, 6])
    assert asfamc_to_clip(asf, amc, fps=30).frame_time_s == pytest.approx(1 / 30)


def test_detection_and_pairing(tmp_path):
    assert detect_format(TINY_ASF) == "asf" and detect_format(AMC) == "amc"
    (tmp_path / "tiny.asf").write_bytes(TINY_ASF)
    (tmp_path / "tiny_01.amc").write_bytes(AMC)
    assert find_asf(tmp_path / "tiny_01.amc").name == "tiny.asf"
    loaded = read_motion_file(tmp_path / "tiny_01.amc")
    assert loaded.format == "amc" and loaded.clip.n_frames == 2
    with pytest.raises(FormatError, match="skeleton without motion"):
        read_motion_file(tmp_path / "tiny.asf")
    (tmp_path / "other.asf").write_bytes(TINY_ASF)
    (tmp_path / "x_01.amc").write_bytes(AMC)
    with pytest.raises(FormatError, match=r"x_01.amc: an AMC motion needs its ASF skeleton.*other.asf, tiny.asf"):
        find_asf(tmp_path / "x_01.amc")


@pytest.mark.parametrize("bad, message", [
    (AMC.replace(b"lower 20", b"lower x"), r"tiny_01.amc line 11: bone 'lower': 'x' is not a number"),
    (AMC.replace(b"lower 20", b"lower 1 2"), r"line 11: bone 'lower' needs 1 numbers, found 2"),
    (AMC.replace(b"lower 20\n", b""), r"line 8: frame 2 has no values for bone\(s\) lower"),
    (AMC.replace(b"\n2\n", b"\n5\n"), r"line 8: frame 5 follows frame 1"),
    (AMC.replace(b"upper 0 0", b"elbow 0 0"), r"line 10: unknown bone 'elbow'"),
])
def test_amc_errors_name_file_and_line(bad, message):
    asf = read_asf(TINY_ASF, "tiny.asf")
    with pytest.raises(FormatError, match=message):
        read_amc(bad, "tiny_01.amc", asf)


@pytest.mark.parametrize("bad, message", [
    (TINY_ASF.replace(b"angle deg", b"angle grad"), r"tiny.asf line 6: units angle must be deg or rad"),
    (TINY_ASF.replace(b"dof rx\n", b"dof rx l\n"), r"line 28: dof 'l' of bone 'lower' is not supported"),
    (TINY_ASF.replace(b"upper lower", b"upper elbow"), r"line 33: hierarchy names unknown bone 'elbow'"),
    (TINY_ASF.replace(b"length 1\n", b"length one\n"), r"line 26: length: 'one' is not a number"),
    (b"hello", r"tiny.asf line 1: not an ASF skeleton"),
])
def test_asf_errors_name_file_and_line(bad, message):
    with pytest.raises(FormatError, match=message):
        read_asf(bad, "tiny.asf")


def test_size_limit(tmp_path):
    (tmp_path / "tiny.asf").write_bytes(TINY_ASF)
    (tmp_path / "tiny_01.amc").write_bytes(AMC)
    with pytest.raises(FormatError, match=r"^tiny.asf: the file is .*larger than the limit"):
        read_asfamc(tmp_path / "tiny_01.amc", max_bytes=100)


def test_binary_data_is_refused():
    with pytest.raises(FormatError, match=r"tiny.asf line 2: binary data"):
        read_asf(TINY_ASF.replace(b":name tiny", b":name \x00"), "tiny.asf")


def test_folders_read_clip_and_text(tmp_path):
    (tmp_path / "tiny.asf").write_bytes(TINY_ASF)
    (tmp_path / "tiny_01.amc").write_bytes(AMC)
    assert expand_paths([tmp_path]) == [tmp_path / "tiny_01.amc"]  # the .asf is no motion
    assert read_clip(tmp_path / "tiny_01.amc").n_frames == 2
    assert read_motion_file(tmp_path / "tiny_01.amc", amc_fps=60).clip.frame_time_s == pytest.approx(1 / 60)


def test_radians():
    asf = read_asf(TINY_ASF.replace(b"angle deg", b"angle rad"), "tiny.asf")
    amc = read_amc(AMC.replace(b":DEGREES", b":RADIANS").replace(b"upper 90 0", b"upper 1.5707963267948966 0"),
                   "t.amc", asf)
    clip = asfamc_to_clip(asf, amc)
    assert clip.skeleton.forward_kinematics(clip.rotations_deg)[0, 2] == pytest.approx([0, 0, 4.0], abs=1e-9)


@pytest.mark.skipif(not CMU.is_dir(), reason="shared CMU data absent")
def test_cmu_subject_02():
    clip = read_asfamc(CMU / "02_01.amc")
    assert clip.n_frames == 343 and len(clip.skeleton.joints) == 31
    rig = map_rig(clip.skeleton)
    assert set(rig.how.values()) == {"name"}
    assert clip.skeleton.joints[rig.joints["l_knee"]].name == "ltibia"
    world = clip.skeleton.forward_kinematics(clip.rotations_deg[:1])[0]
    head, toe = world[rig.joints["head"]], world[rig.joints["l_toe"]]
    assert head[1] - toe[1] > 50  # standing upright, Y up, in inches (length 0.45 scale)
