"""Stick figures: the geometry is right (a walk stands on its feet, bones keep their lengths,
the figure faces right), the pictures are written as promised, and without matplotlib the
commands say how to install it."""

import json
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from support import BANDAI, ROOT

from engine import synthetic
from engine.cli import main
from engine.errors import MissingDependencyError
from engine.body import body_of
from engine.features import state_dimension, state_vectors
from engine.settings import FeatureSpec
from engine.render import INSTALL_HINT, StickMotion, pick_keyframes, require_matplotlib, save_gif, save_strip

PIL = pytest.importorskip("PIL.Image", reason="pictures need matplotlib (which brings Pillow)")
pytest.importorskip("matplotlib")

FEET = ("l_foot", "l_toe", "r_foot", "r_toe")


def bone_lengths(stick: StickMotion, positions: np.ndarray) -> np.ndarray:
    """Length of every drawn bone on every frame, shape (frames, bones)."""
    return np.stack([np.linalg.norm(positions[:, c] - positions[:, p], axis=-1) for p, c in stick.bones], axis=1)


def offset_lengths(stick: StickMotion) -> np.ndarray:
    return np.array([np.linalg.norm(stick.skeleton.joints[c].offset) for _, c in stick.bones])


# -- geometry -------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", [1, 7, 23])
def test_a_walk_stands_on_its_feet(seed):
    stick = StickMotion.from_motion(synthetic.generate("walk", seed))
    names = [j.name for j in stick.skeleton.joints]
    feet = [names.index(n) for n in FEET]
    grounded = stick.grounded()
    # on every keyframe the lowest point is a foot or a toe, and it is on the ground line
    lowest = np.nanargmin(grounded[..., 1], axis=1)
    assert set(names[j] for j in lowest) <= set(FEET)
    assert np.allclose(grounded[:, feet, 1].min(axis=1), 0.0, atol=1e-9)
    # nothing goes below the ground, and the pelvis rides at a steady height (it bobs, it does not fly)
    assert np.nanmin(grounded[..., 1]) >= -1e-9
    pelvis_height = grounded[:, body_of(stick.skeleton).pelvis, 1]
    leg = 42 + 41 + 6  # thigh, shin and hip drop of the default biped, cm
    assert pelvis_height.min() > 0.85 * leg and np.ptp(pelvis_height) < 0.1 * leg
    # upright and facing right (+Z): head above pelvis, toes ahead of the ankles
    assert np.all(grounded[:, names.index("head"), 1] > pelvis_height + 40)
    for side in "lr":
        assert np.mean(grounded[:, names.index(f"{side}_toe"), 2] - grounded[:, names.index(f"{side}_foot"), 2]) > 8
    # the legs alternate: each foot is the lowest on some keyframes of a full gait cycle
    if stick.times_s[-1] - stick.times_s[0] > 1.6:
        assert {names[j][0] for j in lowest} == {"l", "r"}


def test_bones_keep_their_lengths_in_every_feature_kind():
    motion = synthetic.generate("kick", 3)
    reference = None
    for spec in (FeatureSpec("angles"), FeatureSpec("expmap"), FeatureSpec("positions", {"scale": 2.5})):
        stick = StickMotion(motion.skeleton, spec, state_vectors(motion, spec), motion.times_s, motion.name)
        positions = stick.positions()
        assert np.allclose(bone_lengths(stick, positions), offset_lengths(stick), atol=1e-6)
        if reference is None:
            reference = positions
        # the three kinds describe the same pose: they are drawn alike
        assert np.allclose(positions, reference, atol=1e-6, equal_nan=True), spec.kind
    # between keyframes (the GIF), interpolated angles still give rigid bones
    times = np.linspace(motion.times_s[0], motion.times_s[-1], 37)
    stick = StickMotion.from_motion(motion)
    assert np.allclose(bone_lengths(stick, stick.positions(times)), offset_lengths(stick), atol=1e-6)
    assert np.allclose(stick.positions(motion.times_s), stick.positions())


def test_a_stored_motion_is_drawn_like_the_motion_itself(tmp_path):
    from engine.database import MotionDatabase
    from engine.settings import Settings

    walk = synthetic.generate("walk", 4)
    for kind in ("angles", "expmap"):
        with MotionDatabase.open(tmp_path / f"{kind}.db", Settings(feature=FeatureSpec(kind)), create=True) as db:
            stored = db.get(db.add(walk))
        drawn = StickMotion.from_stored(stored)
        assert drawn.feature.kind == kind and drawn.name == "walk-0004" and drawn.label == "walk"
        assert np.allclose(drawn.grounded(), StickMotion.from_motion(walk).grounded(), atol=1e-3, equal_nan=True)


@pytest.mark.skipif(not BANDAI.is_dir(), reason="shared Bandai Namco data not present")
def test_a_captured_walk_looks_like_a_walk():
    from engine.ingest import load_motion

    motion, _ = load_motion(BANDAI / "dataset-1_walk_normal_001.bvh")
    stick = StickMotion.from_motion(motion)
    names = [j.name for j in motion.skeleton.joints]
    grounded = stick.grounded()
    lowest = [names[j] for j in np.nanargmin(grounded[..., 1], axis=1)]
    assert sum(n.startswith(("Foot", "Toes")) for n in lowest) >= 0.95 * len(lowest)
    assert np.allclose(bone_lengths(stick, grounded), offset_lengths(stick), atol=1e-4)
    assert stick.sides[names.index("UpperLeg_L")] == "left" and stick.sides[names.index("Hand_R")] == "right"
    toes_ahead = grounded[:, names.index("Toes_L"), 2] - grounded[:, names.index("Foot_L"), 2]
    assert np.mean(toes_ahead) > 5  # faces right
    assert np.all(grounded[:, names.index("Head"), 1] > grounded[:, names.index("Hips"), 1])


def test_pick_keyframes_spreads_evenly():
    assert pick_keyframes(5, 12).tolist() == [0, 1, 2, 3, 4]
    assert pick_keyframes(21, 5).tolist() == [0, 5, 10, 15, 20]


# -- pictures -------------------------------------------------------------------------------

def ink(path: Path) -> np.ndarray:
    """RGB pixels of a picture as an array."""
    return np.asarray(PIL.open(path).convert("RGB"), dtype=np.int16)


def test_strip_png_is_drawn_at_one_scale(tmp_path):
    stick = StickMotion.from_motion(synthetic.generate("walk", 7))
    eight = save_strip(stick, tmp_path / "eight.png", frames=8)
    four = save_strip(stick, tmp_path / "four.png", frames=4)
    assert eight.frames == 8 and four.frames == 4 and eight.format == "png"
    pixels = ink(tmp_path / "eight.png")
    assert pixels.shape == (eight.height_px, eight.width_px, 3) == (328, eight.width_px, 3)
    inked = (pixels < 235).any(axis=-1)
    assert 0.01 < inked.mean() < 0.3  # drawn, not blank, not a blot
    red = (pixels[..., 0] > 150) & (pixels[..., 1] < 110) & (pixels[..., 2] < 110)
    blue = (pixels[..., 2] > 150) & (pixels[..., 0] < 120)
    assert red.sum() > 200 and blue.sum() > 200  # right and left limbs
    grey_rows = ((abs(pixels[..., 0] - 140) < 30) & (abs(pixels[..., 0] - pixels[..., 2]) < 8)).mean(axis=1)
    assert grey_rows.max() > 0.9  # the ground line spans the strip
    # the same scale: twice the poses, twice the width (less the 20 px margins)
    assert abs((eight.width_px - 20) / (four.width_px - 20) - 2.0) < 0.02


def test_gif_plays_the_motion(tmp_path):
    stick = StickMotion.from_motion(synthetic.generate("jump", 2))
    picture = save_gif(stick, tmp_path / "deep" / "jump.gif", fps=10)
    image = PIL.open(picture.path)
    duration = stick.times_s[-1] - stick.times_s[0]
    assert picture.format == "gif" and picture.frames == image.n_frames == int(duration * 10) + 1
    assert image.size == (picture.width_px, picture.height_px) and image.info["loop"] == 0


def test_render_and_show_from_the_command_line(tmp_path, capsys):
    from engine.formats import Clip, write_bvh

    db = tmp_path / "m.db"
    main(["init", str(db)])
    main(["add", str(db), "--synthetic", "walk", "--count", "3"])
    main(["add", str(db), "--synthetic", "run", "--count", "2"])
    capsys.readouterr()
    assert main(["render", str(db), "2", "--out", str(tmp_path / "two.png"), "--frames", "5", "--json"]) == 0
    written = json.loads(capsys.readouterr().out)
    assert written == {"path": str(tmp_path / "two.png"), "format": "png", "width_px": written["width_px"],
                       "height_px": 328, "frames": 5}
    assert PIL.open(tmp_path / "two.png").size == (written["width_px"], 328)

    assert main(["render", "--synthetic", "kick", "--seed", "3", "--out", str(tmp_path / "kick.gif")]) == 0
    assert "frames of kick-0003" in capsys.readouterr().out and PIL.open(tmp_path / "kick.gif").n_frames > 5

    walk = synthetic.generate("walk", 9)
    write_bvh(Clip(walk.skeleton, 1 / 30, walk.angles_deg, name="walk9"), tmp_path / "walk9.bvh")
    assert main(["render", str(tmp_path / "walk9.bvh"), "--out", str(tmp_path / "file.png")]) == 0
    assert "keyframes of walk9" in capsys.readouterr().out

    assert main(["query", str(db), "--id", "1", "-k", "3", "--show", str(tmp_path / "sheet.png")]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("rank") and out.splitlines()[-1].startswith(f"wrote {tmp_path / 'sheet.png'}")
    width, height = PIL.open(tmp_path / "sheet.png").size
    assert height == 52 + 4 * 150 and width > 600  # header, the query and 3 hits


@pytest.mark.parametrize("argv, message", [
    (["render", "{db}", "--out", "x.png"], "is a database: give the ID"),
    (["render", "{db}", "9", "--out", "x.png"], "no motion with id 9"),
    (["render", "{db}", "--synthetic", "walk", "--out", "x.png"], "give one motion"),
    (["render", "--out", "x.png"], "give the motion to draw"),
    (["render", "--synthetic", "walk", "--frames", "0", "--out", "x.png"], "frames must be an integer from 1 to 200"),
    (["render", "{missing}", "--out", "x.png"], "cannot read the file"),
])
def test_render_errors_are_one_line(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    main(["init", "m.db"])
    capsys.readouterr()
    argv = [a.format(db="m.db", missing="absent.bvh") for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "x.png").exists()


def test_without_matplotlib_the_commands_say_how_to_install_it(tmp_path, capsys, monkeypatch):
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    extra = next(name for name, deps in pyproject["project"]["optional-dependencies"].items()
                 if any(d.startswith("matplotlib") for d in deps))
    assert f"pip install '{pyproject['project']['name']}[{extra}]'" in INSTALL_HINT

    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(MissingDependencyError, match=r"needs matplotlib: pip install 'biped-retrieval\[plot\]'"):
        require_matplotlib()
    with pytest.raises(MissingDependencyError):
        save_strip(StickMotion.from_motion(synthetic.generate("walk", 1)), tmp_path / "w.png")

    assert main(["render", "--synthetic", "walk", "--out", str(tmp_path / "w.png")]) == 2
    err = capsys.readouterr().err
    assert err == f"biped: error: {INSTALL_HINT}\n" and not (tmp_path / "w.png").exists()
    db = tmp_path / "m.db"
    main(["init", str(db)])
    main(["add", str(db), "--synthetic", "walk", "--count", "2"])
    capsys.readouterr()
    assert main(["query", str(db), "--id", "1", "--show", str(tmp_path / "s.png")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "needs matplotlib" in err  # refused before the query ran


def test_velocities_and_column_weights_do_not_change_the_drawing():
    motion = synthetic.generate("run", 5)
    width = 2 * state_dimension(FeatureSpec("expmap"), motion.skeleton)
    weights = np.linspace(0.5, 2.0, width).tolist()
    spec = FeatureSpec("expmap", {"velocity_horizon_s": 0.2, "column_weights": weights})
    stick = StickMotion(motion.skeleton, spec, state_vectors(motion, spec), motion.times_s)
    assert np.allclose(stick.positions(), StickMotion.from_motion(motion).positions(), atol=1e-6, equal_nan=True)
