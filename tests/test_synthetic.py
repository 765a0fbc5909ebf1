"""Tests of the seeded synthetic motion generator (engine/synthetic.py)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.errors import ConfigError, SkeletonMismatchError
from engine.body.skeleton import Joint, Skeleton, default_biped
from engine.synthetic import (HYPEREXTENSION_DEG, JOINT_LIMITS, KEYFRAME_RANGE, KINDS, NAMED_SETS,
                              THIRTY_MOTIONS_SIZES, generate, generate_many, named_set)

SKELETON = default_biped()
NAMES = SKELETON.dof_names
COL = {name: i for i, name in enumerate(NAMES)}
SEEDS = range(60)  # per kind, for the range checks


def column(motion, name):
    return motion.angles_deg[:, COL[name]]


@pytest.fixture(scope="module")
def many_clips():
    """60 clips of each kind, dense enough to see every phase of the motion."""
    return {kind: [generate(kind, seed) for seed in SEEDS] for kind in KINDS}


# -- API, naming, determinism --------------------------------------------------------------------
def test_kinds_and_named_sets_are_published():
    assert KINDS == ("walk", "run", "jump", "kick")
    assert "30motions" in NAMED_SETS
    assert THIRTY_MOTIONS_SIZES == {"walk": 9, "run": 8, "jump": 7, "kick": 6}
    assert sum(THIRTY_MOTIONS_SIZES.values()) == 30
    assert KEYFRAME_RANGE == (8, 40)


@pytest.mark.parametrize("kind", KINDS)
def test_name_label_source_and_meta(kind):
    clip = generate(kind, 42)
    assert clip.name == f"{kind}-0042"
    assert clip.label == kind
    assert clip.source == f"synthetic:{kind}:42"
    assert clip.skeleton.layout_hash == SKELETON.layout_hash
    for key in ("amplitude", "phase", "noise_deg", "duration_s", "posture_deg", "stiffness"):
        assert key in clip.meta
    assert all(type(value) is float for value in clip.meta.values()), clip.meta
    assert ("speed_mps" in clip.meta) == (kind in ("walk", "run"))
    assert generate(kind, 123456).name == f"{kind}-123456"


@pytest.mark.parametrize("kind", KINDS)
def test_same_seed_gives_identical_clips(kind):
    a, b = generate(kind, 7), generate(kind, 7)
    np.testing.assert_array_equal(a.angles_deg, b.angles_deg)
    np.testing.assert_array_equal(a.times_s, b.times_s)
    assert a.meta == b.meta and a.name == b.name


@pytest.mark.parametrize("kind", KINDS)
def test_different_seeds_differ(kind):
    clips = [generate(kind, seed) for seed in range(10)]
    metas = {tuple(sorted(c.meta.items())) for c in clips}
    assert len(metas) == 10
    for a, b in zip(clips, clips[1:]):
        if a.n_keyframes == b.n_keyframes:
            assert not np.allclose(a.angles_deg, b.angles_deg)


def test_same_seed_different_kinds_are_independent():
    walk, run = generate("walk", 5), generate("run", 5)
    assert walk.meta["phase"] != run.meta["phase"]
    assert walk.meta["noise_deg"] != run.meta["noise_deg"]


@pytest.mark.parametrize("kind", KINDS)
def test_keyframe_count_override_keeps_the_motion(kind):
    base = generate(kind, 11)
    dense = generate(kind, 11, n_keyframes=40)
    sparse = generate(kind, 11, n_keyframes=3)
    assert dense.n_keyframes == 40 and sparse.n_keyframes == 3
    assert base.meta == dense.meta == sparse.meta
    assert dense.duration_s == pytest.approx(base.duration_s)
    single = generate(kind, 11, n_keyframes=1)
    assert single.n_keyframes == 1 and single.times_s[0] == 0.0


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10"])
def test_bad_keyframe_count_is_a_config_error(bad):
    with pytest.raises(ConfigError, match="n_keyframes"):
        generate("walk", 1, n_keyframes=bad)


@pytest.mark.parametrize("bad", [-1, 1.5, None, False])
def test_bad_seed_is_a_config_error(bad):
    with pytest.raises(ConfigError, match="seed"):
        generate("walk", bad)


@pytest.mark.parametrize("kind", ["dance", "", "Walk", None])
def test_unknown_kind_lists_valid_kinds(kind):
    with pytest.raises(ConfigError, match="valid kinds: walk, run, jump, kick"):
        generate(kind, 1)


def test_unknown_set_lists_valid_sets():
    with pytest.raises(ConfigError, match=r"unknown motion set 'thirty'.*30motions"):
        named_set("thirty")


# -- shapes, timing ------------------------------------------------------------------------------
def test_keyframe_counts_are_uniform_in_8_to_40():
    counts = [generate(kind, seed).n_keyframes for kind in KINDS for seed in range(150)]
    assert min(counts) == 8 and max(counts) == 40
    assert len(set(counts)) == 33          # every count in 8..40 occurs


@pytest.mark.parametrize("kind", KINDS)
def test_shapes_finiteness_and_times(kind, many_clips):
    for clip in many_clips[kind]:
        n = clip.n_keyframes
        assert clip.angles_deg.shape == (n, SKELETON.dof) == (n, 36)
        assert np.all(np.isfinite(clip.angles_deg))
        assert clip.times_s.shape == (n,)
        assert clip.times_s[0] == 0.0
        assert np.all(np.diff(clip.times_s) > 0)
        assert clip.duration_s == pytest.approx(clip.meta["duration_s"])
        # jittered, not a perfectly even grid (for more than a couple of keyframes)
        assert n < 4 or np.ptp(np.diff(clip.times_s)) > 1e-6


def test_durations_and_cycles_are_plausible(many_clips):
    for clip in many_clips["walk"]:
        assert 0.8 <= clip.meta["cycle_s"] <= 1.6
        assert 0.8 <= clip.meta["speed_mps"] <= 2.2
    for clip in many_clips["run"]:
        assert 0.6 <= clip.meta["cycle_s"] <= 0.9
        assert 1.7 <= clip.meta["speed_mps"] <= 4.5
    walk_cycle = np.mean([c.meta["cycle_s"] for c in many_clips["walk"]])
    run_cycle = np.mean([c.meta["cycle_s"] for c in many_clips["run"]])
    assert run_cycle < walk_cycle
    for kind in ("jump", "kick"):
        for clip in many_clips[kind]:
            assert 1.0 <= clip.duration_s <= 5.0


# -- anatomy: joints bend the right way and stay in range ------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_knees_and_elbows_never_bend_backwards(kind, many_clips):
    for clip in many_clips[kind]:
        for side in "lr":
            knee = column(clip, f"{side}_shin.X")        # + is flexion (FK: ankle goes back)
            elbow = -column(clip, f"{side}_forearm.X")   # - is flexion (FK: hand goes forward)
            assert knee.min() >= -3.0, (clip.name, side, knee.min())
            assert elbow.min() >= -3.0, (clip.name, side, elbow.min())
    assert HYPEREXTENSION_DEG <= 3.0


def _bend_sines(positions, top, middle, bottom):
    """Signed sine of the bend at ``middle`` about the X (left) axis: > 0 when the lower bone
    swings backwards relative to the upper one."""
    upper = positions[:, middle] - positions[:, top]
    lower = positions[:, bottom] - positions[:, middle]
    cross_x = upper[:, 1] * lower[:, 2] - upper[:, 2] * lower[:, 1]
    return cross_x / (np.linalg.norm(upper, axis=1) * np.linalg.norm(lower, axis=1))


@pytest.mark.parametrize("kind", KINDS)
def test_forward_kinematics_confirms_bend_directions(kind):
    """Independent of the sign conventions: in world space the shin folds back behind the
    thigh, and the forearm folds forward in front of the upper arm."""
    joint = SKELETON.joint_index
    limit = np.sin(np.radians(5.0))
    for seed in range(25):
        clip = generate(kind, seed, n_keyframes=40)
        positions = SKELETON.forward_kinematics(clip.angles_deg)
        for side in "lr":
            knee = _bend_sines(positions, joint(f"{side}_thigh"), joint(f"{side}_shin"), joint(f"{side}_foot"))
            elbow = _bend_sines(positions, joint(f"{side}_upper_arm"), joint(f"{side}_forearm"),
                                joint(f"{side}_hand"))
            assert knee.min() >= -limit, (clip.name, side)
            assert elbow.max() <= limit, (clip.name, side)


# generous anatomical ranges, written independently of the module (biomechanical sign:
# flexion / dorsiflexion / abduction positive), and how to read each from a state vector
ANATOMY = {
    "hip flexion": (lambda m, s: -column(m, f"{s}_thigh.X"), -35.0, 130.0),
    "hip abduction": (lambda m, s: (1 if s == "l" else -1) * column(m, f"{s}_thigh.Z"), -30.0, 50.0),
    "knee flexion": (lambda m, s: column(m, f"{s}_shin.X"), -3.0, 140.0),
    "ankle dorsiflexion": (lambda m, s: -column(m, f"{s}_foot.X"), -55.0, 35.0),
    "shoulder flexion": (lambda m, s: -column(m, f"{s}_upper_arm.X"), -65.0, 180.0),
    "shoulder abduction": (lambda m, s: (1 if s == "l" else -1) * column(m, f"{s}_upper_arm.Z"), -25.0, 125.0),
    "elbow flexion": (lambda m, s: -column(m, f"{s}_forearm.X"), -3.0, 150.0),
}
TRUNK = {"hips.X": 30.0, "hips.Z": 20.0, "spine.X": 45.0, "spine.Y": 30.0, "spine.Z": 20.0,
         "chest.X": 45.0, "chest.Y": 30.0, "chest.Z": 20.0, "neck.X": 45.0, "neck.Y": 45.0,
         "head.X": 45.0, "head.Y": 45.0}


@pytest.mark.parametrize("kind", KINDS)
def test_angles_stay_in_plausible_joint_ranges(kind, many_clips):
    for clip in many_clips[kind]:
        for label, (read, low, high) in ANATOMY.items():
            for side in "lr":
                values = read(clip, side)
                assert low <= values.min() and values.max() <= high, (clip.name, label, side)
        for name, bound in TRUNK.items():
            assert np.abs(column(clip, name)).max() <= bound, (clip.name, name)
        for name, (low, high) in JOINT_LIMITS.items():
            values = column(clip, name)
            assert low - 1e-9 <= values.min() and values.max() <= high + 1e-9, (clip.name, name)


def test_joint_limits_cover_every_column():
    assert set(JOINT_LIMITS) == set(NAMES)
    assert all(low < high for low, high in JOINT_LIMITS.values())


# -- realism of each kind ------------------------------------------------------------------------
def _dense(kind, seed):
    return generate(kind, seed, n_keyframes=40)


def test_walk_gait_features():
    for seed in range(20):
        clip = _dense("walk", seed)
        hip = -column(clip, "l_thigh.X")
        knee = column(clip, "l_shin.X")
        if clip.meta["cycles"] >= 1.0:   # a full cycle: swing peak and hip range are sampled
            assert 15.0 <= hip.max() <= 45.0 and -30.0 <= hip.min() <= -3.0, clip.name
            assert 40.0 <= knee.max() <= 80.0, clip.name
        # the arm swings against the leg on its own side
        shoulder = -column(clip, "l_upper_arm.X")
        assert np.corrcoef(hip, shoulder)[0, 1] < -0.3, clip.name
        # the legs alternate
        assert np.corrcoef(hip, -column(clip, "r_thigh.X"))[0, 1] < -0.3, clip.name


def test_run_differs_from_walk_as_expected():
    walks = [_dense("walk", s) for s in range(30)]
    runs = [_dense("run", s) for s in range(30)]
    knee_peak = lambda clips: np.median([max(column(c, "l_shin.X").max(), column(c, "r_shin.X").max())
                                         for c in clips])
    elbow = lambda clips: np.median([-column(c, "l_forearm.X").mean() for c in clips])
    lean = lambda clips: np.median([c.meta["trunk_lean"] for c in clips])
    assert knee_peak(runs) >= 85.0 > knee_peak(walks) + 15.0
    assert elbow(runs) > elbow(walks) + 25.0 and elbow(runs) >= 65.0
    assert 5.0 <= lean(runs) <= 15.0 and lean(runs) > lean(walks)
    assert max(column(c, "l_shin.X").max() for c in runs) <= 125.0


def test_jump_is_one_crouch_flight_landing():
    for seed in range(20):
        clip = _dense("jump", seed)
        knees = column(clip, "l_shin.X")
        assert knees.max() >= 30.0, clip.name
        # standing at both ends, with both legs moving together
        assert knees[0] < 15.0 and knees[-1] < 15.0, clip.name
        assert np.corrcoef(knees, column(clip, "r_shin.X"))[0, 1] > 0.9, clip.name
        if clip.meta["arm_swing"] > 0.6:    # arms swing back, then up
            shoulder = -column(clip, "l_upper_arm.X")
            assert shoulder.min() < -15.0 and shoulder.max() > 80.0, clip.name
            assert np.argmin(shoulder) < np.argmax(shoulder), clip.name


def test_kick_uses_one_leg_and_both_sides_occur():
    sides = set()
    for seed in range(30):
        clip = _dense("kick", seed)
        side = "l" if clip.meta["kick_side"] > 0 else "r"
        other = "r" if side == "l" else "l"
        sides.add(side)
        kick_hip = -column(clip, f"{side}_thigh.X")
        support_hip = -column(clip, f"{other}_thigh.X")
        assert kick_hip.max() >= 35.0, clip.name
        assert support_hip.max() < 30.0, clip.name
        assert kick_hip.max() > support_hip.max() + 20.0, clip.name
        # arms out for balance at the top of the kick
        top = np.argmax(kick_hip)
        assert abs(column(clip, "l_upper_arm.Z")[top]) + abs(column(clip, "r_upper_arm.Z")[top]) > 15.0
    assert sides == {"l", "r"}


def test_classes_overlap_a_little():
    """1-nearest-neighbour on mean poses (leave-one-out): high, but not perfect."""
    clips = generate_many(200, 0)
    labels = np.array([c.label for c in clips])
    means = np.array([c.angles_deg.mean(axis=0) for c in clips])
    distances = ((means[:, None, :] - means[None, :, :]) ** 2).sum(axis=-1)
    np.fill_diagonal(distances, np.inf)
    accuracy = float((labels[distances.argmin(axis=1)] == labels).mean())
    assert 0.8 <= accuracy <= 0.98, accuracy


# -- sets ------------------------------------------------------------------------------------------
def test_thirty_motions():
    clips = named_set("30motions")
    assert len(clips) == 30
    assert {kind: sum(c.label == kind for c in clips) for kind in KINDS} == THIRTY_MOTIONS_SIZES
    assert len({c.name for c in clips}) == 30
    again = named_set("30motions")
    for a, b in zip(clips, again):
        assert a.name == b.name
        np.testing.assert_array_equal(a.angles_deg, b.angles_deg)
    # every clip can be regenerated from its source alone
    for clip in clips[::7]:
        _, kind, seed = clip.source.split(":")
        np.testing.assert_array_equal(generate(kind, int(seed)).angles_deg, clip.angles_deg)


def test_generate_many_cycles_kinds_and_is_seeded():
    clips = generate_many(10, 3)
    assert [c.label for c in clips] == [KINDS[i % 4] for i in range(10)]
    assert len({c.name for c in clips}) == 10
    again = generate_many(10, 3)
    assert [c.name for c in again] == [c.name for c in clips]
    other = generate_many(10, 4)
    assert {c.name for c in other}.isdisjoint({c.name for c in clips})
    for clip in clips[:4]:
        _, kind, seed = clip.source.split(":")
        np.testing.assert_array_equal(generate(kind, int(seed)).angles_deg, clip.angles_deg)
    # a prefix is stable: asking for more clips does not change the first ones
    assert [c.name for c in generate_many(4, 3)] == [c.name for c in clips[:4]]


def test_generate_many_kinds_and_errors():
    assert {c.label for c in generate_many(6, 1, kinds=("jump",))} == {"jump"}
    assert [c.label for c in generate_many(4, 1, kinds="kick")] == ["kick"] * 4
    assert generate_many(0, 1) == []
    with pytest.raises(ConfigError, match="valid kinds"):
        generate_many(3, 1, kinds=("walk", "swim"))
    with pytest.raises(ConfigError, match="kinds is empty"):
        generate_many(3, 1, kinds=())
    with pytest.raises(ConfigError, match="count"):
        generate_many(-1, 1)


def test_generate_many_thousand_is_fast():
    start = time.perf_counter()
    clips = generate_many(1000, 2024)
    elapsed = time.perf_counter() - start
    assert len(clips) == 1000 and len({c.name for c in clips}) == 1000
    assert elapsed < 5.0, f"generate_many(1000) took {elapsed:.2f}s"


# -- skeletons ---------------------------------------------------------------------------------------
def test_same_layout_other_offsets_is_accepted():
    tall = Skeleton("tall", tuple(Joint(j.name, j.parent, j.axes, tuple(1.2 * v for v in j.offset))
                                  for j in SKELETON.joints))
    clip = generate("run", 9, skeleton=tall)
    assert clip.skeleton is tall
    np.testing.assert_array_equal(clip.angles_deg, generate("run", 9).angles_deg)


def test_extra_dofs_stay_zero_and_missing_dofs_are_refused():
    joints = list(SKELETON.joints) + [Joint("tail", "hips", "X", (0.0, 0.0, -10.0))]
    with_tail = Skeleton("tailed", tuple(joints))
    clip = generate("walk", 2, skeleton=with_tail)
    assert clip.angles_deg.shape[1] == 37
    np.testing.assert_array_equal(clip.angles_deg[:, with_tail.dof_names.index("tail.X")], 0.0)
    arm = Skeleton("arm", (Joint("shoulder", None, "XZ"), Joint("elbow", "shoulder", "X")))
    with pytest.raises(SkeletonMismatchError, match="lacks"):
        generate("walk", 2, skeleton=arm)


# -- property ------------------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(kind=st.sampled_from(KINDS), seed=st.integers(0, 2**32 - 1),
       n=st.one_of(st.none(), st.integers(1, 80)))
def test_any_seed_gives_a_valid_clip(kind, seed, n):
    clip = generate(kind, seed, n_keyframes=n)
    if n is None:
        assert KEYFRAME_RANGE[0] <= clip.n_keyframes <= KEYFRAME_RANGE[1]
    else:
        assert clip.n_keyframes == n
    assert np.all(np.isfinite(clip.angles_deg))
    assert np.all(np.diff(clip.times_s) > 0)
    for name, (low, high) in JOINT_LIMITS.items():
        values = column(clip, name)
        assert low - 1e-9 <= values.min() and values.max() <= high + 1e-9
