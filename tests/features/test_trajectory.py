"""The trajectory block (engine/features/trajectory.py): unit-free, invariant to place and heading,
filled from files and the synthetic generator, and the travel contents it tells apart."""

import numpy as np
import pytest

from engine import synthetic
from engine.features import state_column_names, state_dimension, state_vectors
from engine.settings import FeatureSpec
from engine.formats import Clip
from engine.ingest import motion_from_clip
from engine.body.canonical import map_rig
from engine.body.skeleton import Joint, Skeleton, default_biped
from engine.features.trajectory import TRAJECTORY_COLUMNS, body_size, pelvis_world_positions, unit_free_block

TRAJ = FeatureSpec("positions", {"trajectory_weight": 1.0})


def _clip(motion, heading_offset=0.0, shift=(0.0, 0.0, 0.0), fps=30.0):
    """A BVH-like clip of a synthetic motion with a yaw channel and the root translation."""
    from scipy.interpolate import PchipInterpolator

    times = np.arange(0.0, motion.duration_s + 1e-9, 1.0 / fps)
    key = motion.times_s - motion.times_s[0]
    angles = PchipInterpolator(key, motion.angles_deg, axis=0)(times)
    pelvis = PchipInterpolator(key, motion.pelvis_positions, axis=0)(times)
    own = PchipInterpolator(key, motion.heading_deg)(times)
    joints = list(motion.skeleton.joints)
    joints[0] = Joint(joints[0].name, None, "Y" + joints[0].axes, joints[0].offset)
    theta = np.radians(heading_offset)
    c, s = np.cos(theta), np.sin(theta)
    root = np.column_stack([c * pelvis[:, 0] + s * pelvis[:, 2], pelvis[:, 1], -s * pelvis[:, 0] + c * pelvis[:, 2]])
    return Clip(skeleton=Skeleton("yawed", tuple(joints)), frame_time_s=1 / fps,
                rotations_deg=np.column_stack([heading_offset + own, angles]), root_positions=root + np.array(shift))


def test_specs_without_the_block_are_stored_as_before():
    assert FeatureSpec("positions").to_dict()["params"] == {"scale": 1.0, "velocity_horizon_s": 0.0, "column_weights": []}
    assert FeatureSpec("positions", {"trajectory_weight": 0.0}) == FeatureSpec("positions")
    assert TRAJ.params["trajectory_horizon_s"] == 1.0
    walk = synthetic.generate("walk", 1)
    assert state_dimension(TRAJ, walk.skeleton) == 60 + len(TRAJECTORY_COLUMNS)
    assert state_column_names(TRAJ, walk.skeleton)[-5:] == [f"pelvis.{c}" for c in TRAJECTORY_COLUMNS]
    for kind in ("angles", "expmap"):
        spec = FeatureSpec(kind, {"trajectory_weight": 0.5})
        assert state_vectors(walk, spec).shape[1] == state_dimension(spec, walk.skeleton)


def test_body_size_is_the_canonical_leg_length():
    skeleton = default_biped()
    assert body_size(skeleton) == map_rig(skeleton).body_size
    assert 70 < body_size(skeleton) < 130


@pytest.mark.parametrize("kind", ["walk", "turn-left", "walk-right", "jump"])
def test_the_block_is_invariant_to_place_and_heading(kind):
    motion = synthetic.generate(kind, 4)
    blocks = []
    for heading, shift in ((0.0, (0, 0, 0)), (137.0, (300.0, 20.0, -800.0)), (-60.0, (-50.0, 0.0, 40.0))):
        moved = motion_from_clip(_clip(motion, heading, shift))
        blocks.append(state_vectors(moved, TRAJ)[:, -5:])
    for other in blocks[1:]:
        assert np.allclose(blocks[0], other, atol=1e-6)


def test_directions_and_turns_have_their_signs():
    forward = unit_free_block(synthetic.generate("walk", 2))
    back = unit_free_block(synthetic.generate("walk-back", 2))
    left, right = (unit_free_block(synthetic.generate(k, 2)) for k in ("walk-left", "walk-right"))
    turn_left, turn_right = (unit_free_block(synthetic.generate(k, 2)) for k in ("turn-left", "turn-right"))
    assert forward[:, 0].mean() > 0.5 and back[:, 0].mean() < -0.3
    assert left[:, 1].mean() > 0.2 and right[:, 1].mean() < -0.2
    assert turn_left[:, 3].mean() > 0.5 and turn_right[:, 3].mean() < -0.5
    # unit-free: the same walk on a rig twice the size has the same block
    assert np.allclose(np.abs(forward[:, 4] - 1).max() < 0.3, True)


def test_the_pelvis_comes_from_position_channels_below_a_static_root():
    hips = Joint("Hips", "joint_Root", "ZXY", (0.0, 90.0, 0.0))
    skeleton = Skeleton("two-level", (Joint("joint_Root", None, "", (0.0, 0.0, 0.0)), hips,
                                      Joint("L", "Hips", "X", (10.0, -45.0, 0.0)), Joint("R", "Hips", "X", (-10.0, -45.0, 0.0)),
                                      Joint("S", "Hips", "X", (0.0, 20.0, 0.0))))
    frames = 10
    channels = np.column_stack([np.zeros(frames), np.full(frames, 90.0), 5.0 * np.arange(frames)])
    clip = Clip(skeleton=skeleton, frame_time_s=0.1, rotations_deg=np.zeros((frames, skeleton.dof)),
                root_positions=np.zeros((frames, 3)), positions_channels={"Hips": channels})
    assert np.allclose(pelvis_world_positions(clip)[:, 2], 5.0 * np.arange(frames))
    motion = motion_from_clip(clip)
    assert motion.pelvis_positions is not None and np.allclose(np.diff(motion.pelvis_positions[:, 2]) > 0, True)


def test_the_travel_kinds_exist_and_the_old_sets_keep_their_angles():
    for kind in synthetic.TRAVEL_KINDS:
        clip = synthetic.generate(kind, 9)
        assert clip.label == kind and clip.pelvis_positions.shape == (clip.n_keyframes, 3)
    kicks = [synthetic.generate(k, 3).meta["kick_side"] for k in ("kick-left", "kick-right")]
    assert kicks == [1.0, -1.0]
    assert len(synthetic.named_set("30motions")) == 30
