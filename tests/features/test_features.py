"""Feature kinds: heading and translation removed, wrap-around, continuity, kinematics."""

from pathlib import Path

import numpy as np
import pytest
from support import BANDAI

from engine import MotionDatabase, Settings
from engine.errors import ConfigError, SkeletonMismatchError
from engine.body import body_of, euler_deg, joint_rotations, rotation_log
from engine.features import resolve_feature, state_column_names, state_dimension, state_vectors
from engine.settings.feature import FEATURE_KINDS
from engine.settings import FeatureSpec, KeyframeSpec
from engine.formats import Clip, read_bvh
from engine.ingest import motion_from_clip
from engine.motion import Motion
from engine.body import Joint, Skeleton, axis_rotation, default_biped
from engine.synthetic import generate

EVERY_FRAME = KeyframeSpec(step_s=0.0)


def rig(static_root: bool, order: str = "ZXY") -> Skeleton:
    """A small file-like skeleton: hips with spine and two legs, every joint 3 axes in
    ``order``; with ``static_root`` a helper joint above the hips, as Bandai Namco has."""
    joints = [Joint("Hips", None, order, (0.0, 0.0, 0.0))]
    if static_root:
        joints = [Joint("Root", None, order, (0.0, 0.0, 0.0)), Joint("Hips", "Root", order, (0.0, 90.0, 0.0))]
    joints += [Joint("Spine", "Hips", order, (0.0, 15.0, 0.0)), Joint("Head", "Spine", order, (0.0, 30.0, 0.0)),
               Joint("LeftLeg", "Hips", order, (9.0, -5.0, 0.0)), Joint("LeftShin", "LeftLeg", order, (0.0, -40.0, 0.0)),
               Joint("RightLeg", "Hips", order, (-9.0, -5.0, 0.0)), Joint("RightShin", "RightLeg", order, (0.0, -40.0, 0.0))]
    return Skeleton("rig", tuple(joints))


def random_clip(skeleton: Skeleton, seed: int, frames: int = 40) -> Clip:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, frames)[:, None]
    base = rng.uniform(-60, 60, skeleton.dof)
    swing = rng.uniform(-40, 40, skeleton.dof) * np.sin(t + rng.uniform(0, 6, skeleton.dof))
    angles = base + swing
    if skeleton.joints[0].name == "Root":
        angles[:, :3] = rng.uniform(-20, 20, 3)  # a helper root that is not quite static
    root = np.column_stack([np.linspace(0, 300, frames), np.full(frames, 90.0), np.linspace(0, -100, frames)])
    return Clip(skeleton=skeleton, frame_time_s=1 / 30, rotations_deg=angles, root_positions=root, name=f"clip{seed}")


def turned(clip: Clip, yaw_deg: float, shift) -> Clip:
    """The same clip with the whole character turned by ``yaw_deg`` about Y and moved."""
    axes = clip.skeleton.joints[0].axes
    root_rotation = joint_rotations(axes, clip.rotations_deg[:, :3])
    new = euler_deg(axis_rotation("Y", np.full(clip.n_frames, yaw_deg)) @ root_rotation, axes)
    angles = clip.rotations_deg.copy()
    angles[:, :3] = new + 360.0 * np.array([1, -1, 0])  # and written with other, equivalent values
    turn = axis_rotation("Y", np.array([yaw_deg]))[0]
    return Clip(skeleton=clip.skeleton, frame_time_s=clip.frame_time_s, rotations_deg=angles,
                root_positions=clip.root_positions @ turn.T + np.asarray(shift), name=clip.name)


@pytest.mark.parametrize("kind", [k for k in FEATURE_KINDS if k != "canonical"])  # the tiny rig has no arms
@pytest.mark.parametrize("static_root, order", [(False, "ZXY"), (True, "ZXY"), (False, "YXZ"), (False, "XYZ")])
def test_every_kind_ignores_heading_and_translation(kind, static_root, order):
    spec = FeatureSpec(kind)
    clip = random_clip(rig(static_root, order), seed=len(order) + static_root)
    reference = state_vectors(motion_from_clip(clip, keyframes=EVERY_FRAME), spec)
    for yaw in np.random.default_rng(7).uniform(-180, 180, 4):
        other = state_vectors(motion_from_clip(turned(clip, yaw, (123.0, 4.0, -56.0)), keyframes=EVERY_FRAME), spec)
        np.testing.assert_allclose(other, reference, rtol=0, atol=1e-9)


@pytest.mark.skipif(not BANDAI.is_dir(), reason="shared Bandai Namco data not present")
@pytest.mark.parametrize("kind", FEATURE_KINDS)
def test_real_clip_turned_by_its_helper_root_gives_the_same_vectors(kind):
    clip = read_bvh(BANDAI / "dataset-1_walk-left_normal_001.bvh")
    reference = state_vectors(motion_from_clip(clip), FeatureSpec(kind))
    for yaw in (90.0, -137.0):
        other = state_vectors(motion_from_clip(turned(clip, yaw, (10.0, 0.0, 5.0))), FeatureSpec(kind))
        np.testing.assert_allclose(other, reference, rtol=0, atol=1e-9)
    assert reference.shape[1] == {"angles": 63, "expmap": 63, "positions": 60, "canonical": 54}[kind]


def test_angles_of_the_default_biped_are_its_joint_angles():
    motion = generate("kick", 3)
    assert np.array_equal(state_vectors(motion), motion.angles_deg)
    assert np.array_equal(state_vectors(motion, FeatureSpec("angles")), motion.angles_deg)
    assert body_of(motion.skeleton).remove_heading is False  # hips have no yaw axis
    for kind, width in (("angles", 36), ("expmap", 3 * 19), ("positions", 3 * 20)):
        vectors = state_vectors(motion, FeatureSpec(kind))
        assert vectors.shape == (motion.n_keyframes, width) == (motion.n_keyframes, state_dimension(FeatureSpec(kind), motion.skeleton))
        assert np.isfinite(vectors).all()
    assert state_column_names(FeatureSpec("positions"), motion.skeleton)[:3] == ["spine.x", "spine.y", "spine.z"]


def test_angles_wrap_and_unwrap_along_time():
    arm = Skeleton("arm", (Joint("shoulder", None, "XZ"), Joint("elbow", "shoulder", "X", (0, -30, 0))))
    t = np.arange(12)
    crossing = 178.0 + 3.0 * t              # 178 .. 211: crosses +-180, stored wrapped
    jump = np.where(t < 6, 10.0 + t, 370.0 + t)  # a 360-degree jump written by a file
    angles = np.column_stack([crossing, jump, np.full(12, -179.5)])
    motion = Motion(arm, t / 10.0, angles)
    assert motion.angles_deg[:, 0].max() < 180.0  # Motion keeps them wrapped
    vectors = state_vectors(motion)
    assert np.abs(np.diff(vectors, axis=0)).max() <= 3.0 + 1e-9
    np.testing.assert_allclose(vectors[:, 1], 10.0 + t)
    # the same motion written with other, equivalent values gives the same vectors
    shifted = Motion(arm, t / 10.0, angles + 360.0 * np.array([1, -2, 3]))
    np.testing.assert_allclose(state_vectors(shifted), vectors, atol=1e-9)
    # each channel lands with its mean in [-180, 180]
    assert np.all(np.abs(vectors.mean(axis=0)) <= 180.0)


def test_expmap_is_continuous_through_180_degrees():
    arm = Skeleton("arm", (Joint("base", None, "X"), Joint("shoulder", "base", "XYZ", (0, 10, 0)),
                           Joint("elbow", "shoulder", "X", (0, -30, 0))))
    t = np.arange(40)
    angles = np.column_stack([np.zeros(40), 120.0 + 3 * t, np.full(40, 5.0), np.full(40, -3.0), 170.0 + t])
    vectors = state_vectors(Motion(arm, t / 10.0, angles), FeatureSpec("expmap"))
    assert vectors.shape == (40, 9)
    assert np.linalg.norm(np.diff(vectors, axis=0), axis=1).max() < 4.0
    assert np.linalg.norm(vectors[-1, 3:6]) > 225  # it kept going through 180 instead of flipping
    principal = np.degrees(rotation_log(joint_rotations("XYZ", angles[-1:, 1:4])))[0]
    np.testing.assert_allclose(vectors[-1, 3:6] / np.linalg.norm(vectors[-1, 3:6]),
                               -principal / np.linalg.norm(principal), atol=1e-9)  # the same rotation
    np.testing.assert_allclose(vectors[:, 6], 170.0 + t, atol=1e-9)  # one axis: the angle itself


def test_rotation_log_inverts_rotations():
    rng = np.random.default_rng(3)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0, np.pi, 200)
    angles[:3] = [0.0, 1e-9, np.pi]
    vectors = axes * angles[:, None]
    k = np.zeros((200, 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
    k = k - k.transpose(0, 2, 1)
    matrices = np.eye(3) + np.sin(angles)[:, None, None] * k + (1 - np.cos(angles))[:, None, None] * k @ k
    logs = rotation_log(matrices)
    ok = angles < np.pi - 1e-6
    np.testing.assert_allclose(logs[ok], vectors[ok], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(logs[~ok], axis=1), np.pi, atol=1e-9)


def test_positions_keep_limb_lengths_and_put_the_hips_at_the_origin():
    clip = random_clip(rig(True), seed=11)
    motion = motion_from_clip(clip, keyframes=EVERY_FRAME)
    spec = FeatureSpec("positions")
    positions = state_vectors(motion, spec).reshape(motion.n_keyframes, -1, 3)
    body = body_of(motion.skeleton)
    assert [motion.skeleton.joints[j].name for j in body.below] == ["Spine", "Head", "LeftLeg", "LeftShin", "RightLeg", "RightShin"]
    where = {motion.skeleton.joints[j].name: positions[:, k] for k, j in enumerate(body.below)}
    for joint in motion.skeleton.joints[2:]:
        start = where.get(joint.parent, np.zeros((motion.n_keyframes, 3)))  # the hips are the origin
        np.testing.assert_allclose(np.linalg.norm(where[joint.name] - start, axis=1), np.linalg.norm(joint.offset), rtol=1e-12)
    doubled = state_vectors(motion, FeatureSpec("positions", {"scale": 2.0}))
    np.testing.assert_allclose(doubled, 2 * positions.reshape(motion.n_keyframes, -1))


def test_positions_of_the_default_biped_standing_still():
    skeleton = default_biped()
    rest = Motion(skeleton, np.zeros(1), np.zeros((1, skeleton.dof)))
    positions = state_vectors(rest, FeatureSpec("positions")).reshape(-1, 3)
    np.testing.assert_allclose(positions[:-1], skeleton.forward_kinematics(np.zeros((1, skeleton.dof)))[0, 1:-1])


def test_feature_spec_parameters():
    assert FeatureSpec("positions") == FeatureSpec("positions", {"scale": 1}) != FeatureSpec("positions", {"scale": 2})
    assert FeatureSpec().to_dict() == {"kind": "angles", "params": {"velocity_horizon_s": 0.0, "column_weights": []}}
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\) \['scal'\] for feature kind 'positions'; valid: column_weights, scale, velocity_horizon_s"):
        FeatureSpec("positions", {"scal": 2})
    with pytest.raises(ConfigError, match="scale must be a positive number"):
        FeatureSpec("positions", {"scale": -1})
    with pytest.raises(ConfigError, match="unknown feature kind 'quaternions'; valid: angles, expmap, positions, canonical"):
        FeatureSpec("quaternions")


def test_database_refuses_a_query_in_another_feature_kind():
    motions = [generate("walk", s) for s in range(3)]
    with MotionDatabase.open(":memory:", Settings(feature=FeatureSpec("positions"))) as db:
        db.add_many(motions)
        assert db.dimension == 60 and db.store.layout().feature == {"kind": "positions", "params": {"scale": 1.0, "velocity_horizon_s": 0.0, "column_weights": []}}
        other = MotionDatabase(db.store, Settings(feature=FeatureSpec("angles")))
        with pytest.raises(SkeletonMismatchError, match="query would use feature 'angles' but the database holds 'positions' \\(scale=1.0\\)"):
            other.query(motions[0])
        with pytest.raises(SkeletonMismatchError, match="would use feature 'angles'"):
            other.add(generate("run", 1))


def test_expmap_reference_fitted_on_the_first_motion_keeps_rotations_off_the_cut():
    leg = Skeleton("leg", (Joint("base", None, "X"), Joint("thigh", "base", "ZXY", (0, 10, 0)),
                           Joint("shin", "thigh", "X", (0, -40, 0))))
    t = np.arange(20)

    def motion(center):  # the thigh turned about 180 degrees, as Bandai Namco's thighs are
        angles = np.column_stack([np.zeros(20), center + np.sin(t / 3), 3.0 * np.cos(t / 4),
                                  np.zeros(20), 20 + 10 * np.sin(t / 2)])
        return Motion(leg, t / 10.0, angles)

    a, b = motion(178.0), motion(182.0)  # 4 degrees apart, on either side of 180
    identity = FeatureSpec("expmap")
    far = np.abs(state_vectors(a, identity).mean(0) - state_vectors(b, identity).mean(0)).max()
    fitted = resolve_feature(FeatureSpec("expmap", {"reference": "first-motion"}), a)
    assert fitted.resolved and set(fitted.params["reference"]) == {"base", "thigh", "shin"}
    near = np.abs(state_vectors(a, fitted).mean(0) - state_vectors(b, fitted).mean(0)).max()
    assert far > 300 and near < 10
    # the fitted spec survives the database: stored with the layout, adopted by later queries
    settings = Settings(feature=FeatureSpec("expmap", {"reference": "first-motion"}))
    with MotionDatabase.open(":memory:", settings) as db:
        db.add_many([a, b])
        stored = db.store.layout().feature
        assert stored == fitted.to_dict() and db.get(2).record.feature == stored
        assert db.query(b, k=1).hits[0].distance == 0.0
        np.testing.assert_allclose(db.get(2).record.state_vectors, state_vectors(b, fitted))
        with pytest.raises(SkeletonMismatchError, match="would use feature 'expmap' \\(reference=identity\\)"):
            MotionDatabase(db.store, Settings(feature=identity)).query(a)
    with pytest.raises(ConfigError, match="fitted when the first motion is stored"):
        state_vectors(a, FeatureSpec("expmap", {"reference": "first-motion"}))
    with pytest.raises(ConfigError, match="unknown expmap reference 'mean'"):
        FeatureSpec("expmap", {"reference": "mean"})


def test_expmap_reference_keeps_heading_invariance():
    clip = random_clip(rig(True), seed=5)
    fitted = resolve_feature(FeatureSpec("expmap", {"reference": "first-motion"}), motion_from_clip(clip, keyframes=EVERY_FRAME))
    reference = state_vectors(motion_from_clip(clip, keyframes=EVERY_FRAME), fitted)
    other = state_vectors(motion_from_clip(turned(clip, 71.0, (1.0, 2.0, 3.0)), keyframes=EVERY_FRAME), fitted)
    np.testing.assert_allclose(other, reference, rtol=0, atol=1e-9)
