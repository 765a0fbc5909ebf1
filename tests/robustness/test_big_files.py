"""Big and odd motion files: memory bounded by the file's size, error lines cut to a readable
length, numbers in ASCII digits only, and CR CR LF line ends read as line ends.

The memory bound is checked under a hard address-space cap in a fresh interpreter: the cap is
what the interpreter holds once the engine is imported and warm, plus 3x the file's size and a
small margin; a reader that holds the file's numbers as Python objects, or several copies of
them, runs out of memory there. The measured numbers are ``bench memory``'s.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench.memory import write_amc_files, write_bvh_file, write_milkshape_file
from engine.body.skeleton import Joint, Skeleton
from engine.errors import FormatError, InvalidMotionError
from engine.formats import Clip, read_clip
from engine.formats.asfamc import read_asfamc

ROOT = Path(__file__).resolve().parents[2]
_MB = 2**20

_CAPPED = """
import resource, sys
from pathlib import Path
from engine.formats import read_clip
read_clip(sys.argv[2])  # warm: every lazy import done, numpy's pools set up
for line in Path("/proc/self/status").read_text().splitlines():
    if line.startswith("VmSize:"):
        held = int(line.split()[1]) * 1024
size = Path(sys.argv[1]).stat().st_size
limit = held + 3 * size + int(float(sys.argv[3]) * 2**20)
resource.setrlimit(resource.RLIMIT_AS, (limit, resource.getrlimit(resource.RLIMIT_AS)[1]))
clip = read_clip(sys.argv[1])
print(clip.n_frames)
"""


def read_capped(path: Path, warm: Path, margin_mb: float) -> subprocess.CompletedProcess:
    """Read ``path`` in a fresh interpreter capped at its warm size + 3x the file + ``margin_mb``."""
    return subprocess.run([sys.executable, "-c", _CAPPED, str(path), str(warm), str(margin_mb)],
                          capture_output=True, text=True, cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
                          timeout=120, check=False)


def _pair(tmp_path: Path, name: str, write, size: int, suffix: str, **extra) -> tuple[Path, Path]:
    """A big file and a tiny one of the same kind (to warm the capped interpreter)."""
    big, small = tmp_path / f"big-{name}", tmp_path / f"small-{name}"
    big.mkdir()
    small.mkdir()
    if suffix == ".amc":
        return write(big, size), write(small, 20_000)
    write(big / f"bench{suffix}", size, **extra)
    write(small / f"bench{suffix}", 20_000, **({"frames": 100} if suffix == ".txt" else {}))
    return big / f"bench{suffix}", small / f"bench{suffix}"


@pytest.mark.parametrize("name, write, size_mb, suffix, margin_mb", [
    ("bvh", write_bvh_file, 40, ".bvh", 5),  # the file, the clip's arrays and one chunk of rows
    ("amc", write_amc_files, 8, ".amc", 30),
])
def test_a_big_file_reads_within_three_times_its_size(tmp_path, name, write, size_mb, suffix, margin_mb):
    path, warm = _pair(tmp_path, name, write, size_mb * _MB, suffix)
    done = read_capped(path, warm, margin_mb)
    assert done.returncode == 0, done.stderr[-2000:]
    assert int(done.stdout) > 0


def test_milkshape_at_its_pose_limit_samples_in_bounded_memory(tmp_path):
    path, warm = _pair(tmp_path, "ms", write_milkshape_file, 200_000, ".txt", frames=50_000)
    done = read_capped(path, warm, 75)  # the clip's 48 MB of poses (not a copy of them) and one chunk
    assert done.returncode == 0, done.stderr[-2000:]


def _tiny_skeleton() -> Skeleton:
    return Skeleton("s", (Joint("hips", None, "XZ"), Joint("knee", "hips", "X", (0.0, -40.0, 0.0))))


def test_a_clip_copies_a_callers_arrays_unless_they_are_handed_over():
    rotations, root = np.zeros((4, 3)), np.zeros((4, 3))
    kept = Clip(skeleton=_tiny_skeleton(), frame_time_s=0.01, rotations_deg=rotations, root_positions=root)
    rotations[0, 0] = root[0, 0] = 7.0  # the caller's arrays stay its own, and writable
    assert kept.rotations_deg[0, 0] == 0 and kept.root_positions[0, 0] == 0
    adopted = Clip(skeleton=_tiny_skeleton(), frame_time_s=0.01, rotations_deg=rotations, root_positions=root,
                   adopt_arrays=True)
    assert adopted.rotations_deg is rotations and not rotations.flags.writeable
    view = np.zeros((8, 3))[::2]  # not an array of its own: copied even when handed over
    assert Clip(skeleton=_tiny_skeleton(), frame_time_s=0.01, rotations_deg=view, adopt_arrays=True).rotations_deg is not view
    bad = np.zeros((4, 3))
    bad[2, 1] = np.nan
    with pytest.raises(InvalidMotionError, match=r"non-finite value at index \(2, 1\)"):
        Clip(skeleton=_tiny_skeleton(), frame_time_s=0.01, rotations_deg=bad, adopt_arrays=True)


def _bvh_text(tmp_path: Path) -> bytes:
    write_bvh_file(tmp_path / "one.bvh", 20_000)
    return (tmp_path / "one.bvh").read_bytes()


def test_a_huge_single_token_frame_line_gives_a_short_error(tmp_path):
    data = _bvh_text(tmp_path)
    head, _, _ = data.partition(b"Frame Time: 0.008333\n")
    path = tmp_path / "token.bvh"
    path.write_bytes(head + b"Frame Time: 0.008333\n" + b"1" * (5 * _MB) + b" 0" * 62 + b"\n")
    with pytest.raises(FormatError) as caught:
        read_clip(path)
    message = str(caught.value)
    assert len(message) < 600 and "\n" not in message
    assert message.startswith("token.bvh line ") and "characters" in message


def _asfamc(tmp_path: Path) -> Path:
    return write_amc_files(tmp_path, 5_000)


@pytest.mark.parametrize("digit", ["\u00b2", "\u0663", "\uff13"])  # superscript two, Arabic-Indic three, fullwidth three
def test_a_non_ascii_digit_as_an_amc_frame_number_is_one_format_error(tmp_path, digit):
    path = _asfamc(tmp_path)
    text = path.read_text().replace("\n2\n", f"\n{digit}\n", 1)
    path.write_text(text, encoding="utf-8")
    with pytest.raises(FormatError, match=r"^bench\.amc line \d+: "):
        read_asfamc(path)


def _replaced(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


ARABIC_ONE, ARABIC_THREE = "\u0661", "\u0663"


@pytest.mark.parametrize("old, new", [
    ("Frames: ", f"Frames: {ARABIC_THREE}"),
    ("Frame Time: 0.008333", f"Frame Time: 0.00{ARABIC_THREE}"),
    ("CHANNELS 3 ", f"CHANNELS {ARABIC_THREE} "),
    ("OFFSET 0 1 0", f"OFFSET 0 {ARABIC_THREE} 0"),
    ("Frame Time: 0.008333\n", f"Frame Time: 0.008333\n{ARABIC_THREE}"),  # the first frame's first value
], ids=["Frames", "Frame Time", "CHANNELS", "OFFSET", "value"])
def test_a_non_ascii_digit_in_any_bvh_number_is_refused(tmp_path, old, new):
    path = tmp_path / "digits.bvh"
    path.write_text(_replaced(_bvh_text(tmp_path).decode(), old, new), encoding="utf-8")
    with pytest.raises(FormatError, match=r"^digits\.bvh line \d+: "):
        read_clip(path)


@pytest.mark.parametrize("old, new", [
    ("Bones: 20", f"Bones: 2{ARABIC_ONE}"),
    ("8 0 1 0 0 0 0\n", f"8 0 1 0 0 0 0\n{ARABIC_ONE}"),  # the first bone's count of position keys
    ("\n1.0000 ", f"\n{ARABIC_ONE}.0000 "),
    ("\n8 0 1 0", f"\n{ARABIC_ONE} 0 1 0"),
], ids=["Bones", "key count", "key value", "flags"])
def test_a_non_ascii_digit_in_any_milkshape_number_is_refused(tmp_path, old, new):
    path = tmp_path / "digits.txt"
    write_milkshape_file(path, 20_000, frames=100)
    path.write_text(_replaced(path.read_text(), old, new), encoding="utf-8")
    with pytest.raises(FormatError, match=r"^digits\.txt line \d+: "):
        read_clip(path)


def test_a_non_ascii_digit_in_an_asf_number_is_refused(tmp_path):
    path = _asfamc(tmp_path)
    asf = tmp_path / "bench.asf"
    asf.write_text(asf.read_text().replace("length 2", "length \u0662", 1), encoding="utf-8")
    with pytest.raises(FormatError, match=r"^bench\.asf line \d+: "):
        read_asfamc(path)


def _cr_cr_lf(path: Path) -> None:
    path.write_bytes(path.read_bytes().replace(b"\n", b"\r\r\n"))


def test_cr_cr_lf_line_ends_read_as_line_ends(tmp_path):
    (tmp_path / "lf").mkdir()
    (tmp_path / "crcrlf").mkdir()
    for folder in ("lf", "crcrlf"):
        write_bvh_file(tmp_path / folder / "a.bvh", 20_000)
        write_milkshape_file(tmp_path / folder / "a.txt", 20_000, frames=100)
        write_amc_files(tmp_path / folder, 20_000)
    for name in ("a.bvh", "a.txt", "bench.amc", "bench.asf"):
        _cr_cr_lf(tmp_path / "crcrlf" / name)
    for name in ("a.bvh", "a.txt", "bench.amc"):
        plain, odd = read_clip(tmp_path / "lf" / name), read_clip(tmp_path / "crcrlf" / name)
        assert odd.allclose(plain, rtol=0), name
