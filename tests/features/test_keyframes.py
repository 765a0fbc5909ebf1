"""Keyframe selection: the fixed step, the adaptive rule, the cap, settings, sparse files."""

import numpy as np
import pytest

from engine.settings import KeyframeSpec, load_settings
from engine.errors import ConfigError
from engine.formats import Clip, write_milkshape
from engine.formats.milkshape import MilkshapeBone, MilkshapeModel
from engine.ingest import motion_from_clip, read_motion_file
from engine.features.keyframes import select_keyframes, simplify
from engine.settings.keyframes import DEFAULT_STEP_S
from engine.body.skeleton import Joint, Skeleton


def test_fixed_step_takes_every_nth_frame():
    assert select_keyframes(31, 1 / 30, KeyframeSpec(step_s=0.1)).tolist() == list(range(0, 31, 3))
    assert select_keyframes(10, 1 / 30).tolist() == [0, 5]  # default: 1/6 s = every 5th frame at 30 fps
    assert DEFAULT_STEP_S == pytest.approx(1 / 6)
    assert select_keyframes(7, 1 / 120, KeyframeSpec(step_s=0.0)).tolist() == list(range(7))
    assert select_keyframes(1, 1 / 30).tolist() == [0]
    assert select_keyframes(5, 1 / 30, KeyframeSpec(step_s=10.0)).tolist() == [0]


def test_max_keyframes_lengthens_the_step():
    frames = select_keyframes(100_000, 1 / 120, KeyframeSpec(step_s=0.0, max_keyframes=1000))
    assert len(frames) == 1000 and frames[1] == 100
    adaptive = select_keyframes(5000, 1 / 30, KeyframeSpec("adaptive", step_s=0.0, max_keyframes=50),
                                np.random.default_rng(0).normal(size=(5000, 3)))
    assert len(adaptive) == 50


def test_adaptive_keeps_the_turning_points():
    t = np.arange(61)
    # a triangle wave: straight runs between corners at frames 0, 20, 35, 60
    corners = np.interp(t, [0, 20, 35, 60], [0.0, 10.0, -5.0, 5.0])
    poses = np.column_stack([corners, 0.5 * corners])
    assert simplify(poses, 4).tolist() == [0, 20, 35, 60]
    chosen = select_keyframes(61, 1 / 30, KeyframeSpec("adaptive", step_s=0.5), poses)
    fixed = select_keyframes(61, 1 / 30, KeyframeSpec("fixed", step_s=0.5))
    assert len(chosen) == len(fixed) == 5 and {0, 20, 35, 60} <= set(chosen.tolist())


def test_adaptive_puts_more_keyframes_where_the_pose_moves_fast():
    t = np.linspace(0, 1, 301)
    pose = np.where(t < 0.5, 0.0, np.sin(40 * (t - 0.5)))[:, None]  # still, then shaking
    chosen = select_keyframes(301, 1 / 300, KeyframeSpec("adaptive", step_s=0.02), pose)
    assert (chosen >= 150).sum() > 4 * (chosen < 150).sum()


def test_adaptive_clip_selection_in_feature_space():
    skeleton = Skeleton("arm", (Joint("shoulder", None, "XZ"), Joint("elbow", "shoulder", "X", (0, -30, 0))))
    frames = 90
    angles = np.zeros((frames, 3))
    angles[45:, 2] = np.linspace(0, 90, 45)  # the elbow bends in the second half only
    clip = Clip(skeleton=skeleton, frame_time_s=1 / 30, rotations_deg=angles)
    motion = motion_from_clip(clip, keyframes=KeyframeSpec("adaptive", step_s=0.5))
    assert motion.n_keyframes == 6 and motion.times_s[0] == 0.0
    assert motion.meta["keyframes"]["rule"] == "adaptive"
    fixed = motion_from_clip(clip)
    assert fixed.n_keyframes == 18 and np.allclose(np.diff(fixed.times_s), 1 / 6)


def test_keyframe_settings_from_config(tmp_path):
    path = tmp_path / "biped.toml"
    path.write_text("[features]\nkind = 'positions'\n[features.keyframes]\nrule = 'adaptive'\nstep_s = 0.25\n")
    settings = load_settings(path, env={})
    assert settings.keyframes == KeyframeSpec("adaptive", 0.25) and settings.feature.kind == "positions"
    for text, message in [("[features.keyframes]\nstep = 1\n", r"unknown key\(s\) \['step'\] in \[features.keyframes\]"),
                          ("[features.keyframes]\nrule = 'smart'\n", "unknown keyframe rule 'smart'; valid: fixed, adaptive"),
                          ("[features.keyframes]\nstep_s = -1\n", "step_s must be a number of seconds >= 0"),
                          ("[features.keyframes]\nmax_keyframes = 0\n", "max_keyframes must be a positive integer")]:
        path.write_text(text)
        with pytest.raises(ConfigError, match=message):
            load_settings(path, env={})


def test_sparse_milkshape_keys_are_kept(tmp_path):
    keys = np.array([[1.0, 0.1, 0.0, 0.0], [10.0, 0.5, 0.2, 0.0], [25.0, -0.3, 0.0, 0.1]])
    bones = (MilkshapeBone("root", None, rotation_keys=keys, position_keys=np.array([[1.0, 0, 0, 0], [25.0, 5, 0, 0]])),
             MilkshapeBone("arm", "root", rest_position=(0.0, 2.0, 0.0), rotation_keys=keys[[0, 2]]))
    path = tmp_path / "sparse.dat"  # the suffix does not matter: the content does
    write_milkshape(MilkshapeModel(bones, frames=25), path)
    loaded = read_motion_file(path)
    assert loaded.format == "milkshape" and loaded.clip.n_frames == 25
    motion = motion_from_clip(loaded.clip, key_times_s=loaded.key_times_s, key_rotations_deg=loaded.key_rotations_deg)
    assert motion.n_keyframes == 3 and np.allclose(motion.times_s, [0.0, 9 / 30, 24 / 30])
    assert motion.meta["keyframes"] == "file"
    np.testing.assert_allclose(motion.angles_deg[1, :3], np.degrees([0.0, 0.2, 0.5]), atol=1e-7)  # ZYX order
