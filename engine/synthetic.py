"""Seeded synthetic biped motions: walking, running, jumping and kicking.

Every clip is a deterministic function of ``(kind, seed)``. The generator draws a handful of
per-clip parameters (speed or cycle duration, amplitude, phase, timing, noise level and a few
style values such as arm carriage, trunk lean, step width and stiffness), builds smooth
joint-angle trajectories from them, samples them at 8 to 40 jittered keyframe times and adds a
degree or two of Gaussian noise to every degree of freedom.

Trajectories are written in the biomechanical convention first (hip, knee and elbow
*flexion* positive, ankle *dorsiflexion* positive, abduction positive on both sides) and then
mapped onto the columns of :func:`engine.body.default_biped`, whose signs were read off
its forward kinematics:

==========================  =========================================================
state-vector column          biomechanical angle
==========================  =========================================================
``{s}_thigh.X``              ``-hip flexion`` (negative X swings the knee forward)
``{s}_shin.X``               ``+knee flexion`` (positive X moves the ankle backwards)
``{s}_foot.X``               ``-ankle dorsiflexion`` (negative X lifts the toe)
``{s}_upper_arm.X``          ``-shoulder flexion`` (negative X swings the arm forward)
``{s}_forearm.X``            ``-elbow flexion`` (negative X bends the forearm forward)
``hips.X``, ``spine.X`` ...  ``+forward lean`` of the pelvis / trunk segment
``hips.Z``                   ``+`` lifts the character's left side
Y and Z of limbs             multiplied by +1 on the left, -1 on the right, so that
                             abduction / external rotation is positive on both sides
==========================  =========================================================

So a knee can only bend the natural way when ``{s}_shin.X >= 0`` and an elbow when
``{s}_forearm.X <= 0``; the generator keeps both within :data:`HYPEREXTENSION_DEG` of
straight, and every column within :data:`JOINT_LIMITS`.

Per-clip parameters (all kept in ``Motion.meta`` as plain floats):

- every kind: ``noise_deg`` U(0.5, 2) (Gaussian noise on every DOF and keyframe),
  ``posture_deg`` U(0.5, 4.5) (a constant per-DOF offset, the character's own posture, mostly
  left/right symmetric), style values ``arm_abduction`` U(4, 14), ``step_width`` U(0, 5),
  ``stiffness`` U(0, 1), ``toe_out`` U(-3, 10), ``arm_rotation`` U(-14, 2),
  ``wrist_flexion`` U(-5, 15), ``shrug`` U(-2, 4), ``head_pitch`` N(0, 3); ``amplitude``,
  ``phase`` and ``duration_s``. Keyframes: U{8..40}, evenly spread with each interior time
  jittered by up to a third of the spacing.
- walk: ``speed_mps`` U(0.8, 2.2), gait cycle (0.75 + 0.5 v) / v s (1.55 to 0.8 s),
  ``amplitude`` U(0.85, 1.15), ``phase`` U(0, 1) (0 = left heel strike), ``cycles``
  U(0.7, 2.5); hip +24..32 / -10..-18 deg, knee swing peak ~56-64 with a 10-18 deg stance
  bump, arm swing +-14..22, elbows 5-30 deg plus up to 50 when fast (a quarter of walkers hold
  their arms bent, 45-90 deg, with little swing), trunk lean -3..9.
- run: ``speed_mps`` U(1.7, 4.5), cycle (0.55 + 0.55 v) / v s (0.87 to 0.67 s),
  ``cycles`` U(0.7, 3); hip +34..54 / -6..-16, knee swing peak ~72-113, stance 27-42,
  elbows N(68 + 20 f, 10) clipped to 45-100, arm swing +-24..40, trunk lean 3-16.
- jump: ``depth`` triangular(0.45, 1, 1.2) (crouch knee 85 x depth), ``arm_swing``
  (back -55, up to 150 deg at take-off; a fifth of jumps keep the arms bent at the sides),
  ``tuck`` U(0.6, 1.2) (flight knee 45 x tuck), ``flight_s`` ~0.3-0.55, ``tempo``
  U(0.8, 1.25), standing lead-in and tail U(0.1, 0.8) s each (``phase`` = lead-in fraction).
- kick: ``kick_side`` +1 (left leg) / -1 (right), ``kick_height`` triangular(45, 80, 105) deg
  of hip flexion with the knee at ``top_knee`` U(0, 12), ``arm_out`` U(0.2, 1) (up to
  55 deg extra abduction), ``lean_back`` U(4, 14), ``support_knee`` U(8, 20), ``tempo``
  U(0.8, 1.25).

The classes overlap a little on purpose, as real clips do: the fastest walks (power walking,
bent elbows, long strides) come close to the slowest jogs, a low kick with little arm action
resembles an exaggerated walking step, a small hop with the arms held resembles a bouncy
stride, and clips of less than a cycle or with long standing parts blur the averages. A
1-nearest-neighbour classifier on each clip's mean pose (leave-one-out over clips of
:func:`generate_many`) is right most of the time but not always (docs/synthetic.md has the
measured figure); mostly walks are mistaken for jumps or kicks and back.

Examples
--------
>>> clip = generate("walk", 7)
>>> clip.name, clip.label, clip.source
('walk-0007', 'walk', 'synthetic:walk:7')
>>> 8 <= clip.n_keyframes <= 40
True
>>> [len([m for m in named_set("30motions") if m.label == k]) for k in KINDS]
[9, 8, 7, 6]
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Iterable, Sequence
from numbers import Integral

import numpy as np

from engine.errors import ConfigError, SkeletonMismatchError
from engine.motion import Motion
from engine.body.skeleton import Skeleton, default_biped

SYNTHETIC_PREFIX = "synthetic:"
"""What a generated clip records as its source (``synthetic:KIND:SEED``): no file holds it."""

__all__ = ["KINDS", "TRAVEL_KINDS", "TRAVEL_SET_KINDS", "KEYFRAME_RANGE", "NAMED_SETS", "THIRTY_MOTIONS_SEED", "THIRTY_MOTIONS_SIZES",
           "JOINT_LIMITS", "HYPEREXTENSION_DEG", "generate", "generate_many", "named_set"]

KINDS: tuple[str, ...] = ("walk", "run", "jump", "kick")

#: Keyframe count drawn uniformly from this inclusive range unless ``n_keyframes`` is given.
KEYFRAME_RANGE: tuple[int, int] = (8, 40)

#: Class sizes of the ``30motions`` database (the paper's 30 motions).
THIRTY_MOTIONS_SIZES: dict[str, int] = {"walk": 9, "run": 8, "jump": 7, "kick": 6}

#: Master seed of the ``30motions`` database.
THIRTY_MOTIONS_SEED: int = 30

#: How far past straight (degrees) a knee or elbow may go: real joints show a little.
HYPEREXTENSION_DEG: float = 2.0

_LEFT_RIGHT = (("l", 1.0), ("r", -1.0))

#: Plausible range of every state-vector column of the default biped, in the skeleton's own
#: sign convention (see the module docstring); every generated angle lies inside.
JOINT_LIMITS: dict[str, tuple[float, float]] = {
    "hips.X": (-25.0, 30.0), "hips.Z": (-20.0, 20.0),
    "spine.X": (-30.0, 45.0), "spine.Y": (-30.0, 30.0), "spine.Z": (-20.0, 20.0),
    "chest.X": (-30.0, 45.0), "chest.Y": (-30.0, 30.0), "chest.Z": (-20.0, 20.0),
    "neck.X": (-45.0, 45.0), "neck.Y": (-45.0, 45.0),
    "head.X": (-45.0, 45.0), "head.Y": (-45.0, 45.0),
}
for _side, _sign in _LEFT_RIGHT:
    def _sided(low: float, high: float, sign: float = _sign) -> tuple[float, float]:
        """An abduction-style range (low, high) in the column's sign on this side."""
        return (low, high) if sign > 0 else (-high, -low)
    JOINT_LIMITS.update({
        f"{_side}_clavicle.Z": _sided(-15.0, 25.0),
        f"{_side}_upper_arm.X": (-180.0, 60.0),        # flexion up to 180, extension 60
        f"{_side}_upper_arm.Y": _sided(-60.0, 60.0),
        f"{_side}_upper_arm.Z": _sided(-20.0, 120.0),   # abduction up to 120
        f"{_side}_forearm.X": (-150.0, HYPEREXTENSION_DEG),
        f"{_side}_hand.X": (-70.0, 70.0),
        f"{_side}_thigh.X": (-125.0, 30.0),            # flexion up to 125, extension 30
        f"{_side}_thigh.Y": _sided(-40.0, 40.0),
        f"{_side}_thigh.Z": _sided(-25.0, 45.0),
        f"{_side}_shin.X": (-HYPEREXTENSION_DEG, 150.0),
        f"{_side}_foot.X": (-30.0, 50.0),              # dorsiflexion 30, plantarflexion 50
        f"{_side}_foot.Z": _sided(-25.0, 25.0),
    })
del _side, _sign, _sided

_DEFAULT_SKELETON = default_biped()
_DOF_NAMES: tuple[str, ...] = tuple(_DEFAULT_SKELETON.dof_names)
_LIMITS_LOW = np.array([JOINT_LIMITS[n][0] for n in _DOF_NAMES])
_LIMITS_HIGH = np.array([JOINT_LIMITS[n][1] for n in _DOF_NAMES])
# hinge joints that only bend one way: their posture offset goes the way they bend
_KNEES = np.array([_DOF_NAMES.index(f"{side}_shin.X") for side, _ in _LEFT_RIGHT])
_ELBOWS = np.array([_DOF_NAMES.index(f"{side}_forearm.X") for side, _ in _LEFT_RIGHT])
# left columns, their right mirror columns, and the sign that mirrors a value (Y, Z flip)
_LEFT_COLUMNS = np.array([i for i, n in enumerate(_DOF_NAMES) if n.startswith("l_")])
_RIGHT_COLUMNS = np.array([_DOF_NAMES.index("r_" + _DOF_NAMES[i][2:]) for i in _LEFT_COLUMNS])
_MIRROR_SIGN = np.array([1.0 if _DOF_NAMES[i].endswith(".X") else -1.0 for i in _LEFT_COLUMNS])
_POSTURE_SYMMETRY = 0.75   # correlation of a character's left and right posture offsets


# -- interpolation -----------------------------------------------------------------------------
def _pchip(knots: np.ndarray, values: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Shape-preserving piecewise-cubic Hermite interpolation (Fritsch-Carlson): no overshoot,
    so a curve never leaves the range of its control points.

    Batched: column ``j`` of ``values`` (k, m) is one curve with knots ``knots[:, j]`` (or the
    shared ``knots`` (k,)), evaluated at ``x[:, j]`` (x has shape (n, m)). Knots increase
    strictly down each column; ``x`` is clipped to the knot range and the end slopes are zero
    (a clip eases in and out of its first and last pose). Returns (n, m).
    """
    y = np.asarray(values, dtype=np.float64)
    k = np.asarray(knots, dtype=np.float64)
    if k.ndim == 1:
        k = np.broadcast_to(k[:, None], y.shape)
    h = k[1:] - k[:-1]
    delta = (y[1:] - y[:-1]) / h
    left, right = delta[:-1], delta[1:]
    w1 = 2.0 * h[1:] + h[:-1]
    w2 = h[1:] + 2.0 * h[:-1]
    same_sign = left * right > 0
    # weighted harmonic mean of the neighbouring slopes where they agree in sign, else flat
    denominator = np.where(same_sign, w1 * right + w2 * left, 1.0)
    slopes = np.zeros_like(y)
    slopes[1:-1] = np.where(same_sign, (w1 + w2) * left * right / denominator, 0.0)
    xq = np.minimum(np.maximum(np.asarray(x, dtype=np.float64), k[0]), k[-1])
    i = (xq[:, None, :] >= k[None, 1:-1, :]).sum(axis=1)       # interval of each query
    k0 = np.take_along_axis(k, i, axis=0)
    width = np.take_along_axis(h, i, axis=0)
    t = (xq - k0) / width
    t2 = t * t
    t3 = t2 * t
    return ((2 * t3 - 3 * t2 + 1) * np.take_along_axis(y, i, axis=0)
            + (t3 - 2 * t2 + t) * width * np.take_along_axis(slopes, i, axis=0)
            + (3 * t2 - 2 * t3) * np.take_along_axis(y, i + 1, axis=0)
            + (t3 - t2) * width * np.take_along_axis(slopes, i + 1, axis=0))


def _cycles(curves: Sequence[tuple[Sequence[float], Sequence[float], np.ndarray]]) -> list[np.ndarray]:
    """Periodic shape-preserving interpolation of several curves on a unit cycle at once.

    Each curve is ``(knots, values, phase)``: control points at ``knots`` in [0, 1) (strictly
    increasing) and the phases (any real numbers, shape (n,)) to evaluate at. Every curve is
    unrolled over enough periods (from -1 on) that all have the same knot count.
    """
    size = 3 * max(len(knots) for knots, _, _ in curves)
    all_knots = np.empty((size, len(curves)))
    all_values = np.empty((size, len(curves)))
    for column, (knots, values, _) in enumerate(curves):
        copies = -(-size // len(knots))
        all_knots[:, column] = (np.asarray(knots, dtype=np.float64)[None, :]
                                + np.arange(-1.0, copies - 1.0)[:, None]).ravel()[:size]
        all_values[:, column] = np.tile(np.asarray(values, dtype=np.float64), copies)[:size]
    phases = np.mod(np.stack([np.asarray(phase, dtype=np.float64) for _, _, phase in curves], axis=1), 1.0)
    out = _pchip(all_knots, all_values, phases)
    return [out[:, column] for column in range(len(curves))]


def _timed(p: dict[str, float], timeline: np.ndarray) -> dict[str, float]:
    """``p`` with an action's timeline recorded: its duration, the share of the clip before the
    action (``phase``) and each time of the timeline as ``t0``, ``t1``, ..."""
    p["duration_s"] = float(timeline[-1])
    p["phase"] = float(timeline[1] / timeline[-1])
    for i, value in enumerate(timeline):
        p[f"t{i}"] = float(value)
    return p


def _timeline(p: dict[str, float]) -> np.ndarray:
    """The times of an action's timeline, as :func:`_timed` recorded them."""
    times: list[float] = []
    while f"t{len(times)}" in p:
        times.append(p[f"t{len(times)}"])
    return np.array(times)


def _gait(p: dict[str, float], t: np.ndarray, slowest_mps: float, span_mps: float) -> tuple:
    """What a gait's pose reads from its draw: how fast it goes (0 at the slowest speed drawn,
    1 at the fastest), its amplitude and stiffness, and its phase in cycles at times ``t``."""
    return (p["speed_mps"] - slowest_mps) / span_mps, p["amplitude"], p["stiffness"], p["phase"] + t / p["cycle_s"]


def _legs(phase: np.ndarray, keys: Sequence[tuple[Sequence[float], Sequence[float]]]) -> list[tuple]:
    """The two legs of a gait cycle, the left at ``phase`` and the right half a cycle later: per
    leg its side, its phase and its hip flexion, knee flexion, dorsiflexion and abduction, the
    curves through the four ``(knots, values)`` of ``keys`` (:func:`_cycles`)."""
    sides = (("l", 0.0), ("r", 0.5))
    curves = _cycles([(knots, values, phase - offset) for _, offset in sides for knots, values in keys])
    return [(side, phase - offset, *curves[4 * n: 4 * n + 4]) for n, (side, offset) in enumerate(sides)]


def _wave(phase: np.ndarray, peak_at: float) -> np.ndarray:
    """cos wave on the unit cycle, +1 at ``peak_at``."""
    return np.cos(2.0 * np.pi * (np.asarray(phase) - peak_at))


# -- writing biomechanical angles into state-vector columns --------------------------------------
_Pose = dict[str, np.ndarray]


def _trunk(pose: _Pose, *, tilt, roll, lean, twist, side_bend, head_pitch, head_turn=0.0) -> None:
    """Pelvis pitch/roll, trunk forward lean (total, shared by pelvis, spine and chest), spine
    twist and side bend, and a head that keeps the gaze roughly level."""
    rest = np.asarray(lean) - np.asarray(tilt)
    pose["hips.X"] = tilt
    pose["hips.Z"] = roll
    pose["spine.X"] = 0.45 * rest
    pose["chest.X"] = 0.55 * rest
    pose["spine.Y"] = 0.4 * np.asarray(twist)
    pose["chest.Y"] = 0.6 * np.asarray(twist)
    pose["spine.Z"] = 0.5 * np.asarray(side_bend)
    pose["chest.Z"] = 0.5 * np.asarray(side_bend)
    level = -0.6 * np.asarray(lean) + head_pitch
    pose["neck.X"] = 0.5 * level
    pose["head.X"] = 0.5 * level
    pose["neck.Y"] = -0.3 * np.asarray(twist) + 0.5 * np.asarray(head_turn)
    pose["head.Y"] = -0.2 * np.asarray(twist) + 0.5 * np.asarray(head_turn)


def _leg(pose: _Pose, side: str, *, flexion, abduction, rotation, knee, dorsiflexion, eversion) -> None:
    sign = 1.0 if side == "l" else -1.0
    pose[f"{side}_thigh.X"] = -np.asarray(flexion)
    pose[f"{side}_thigh.Y"] = sign * np.asarray(rotation)
    pose[f"{side}_thigh.Z"] = sign * np.asarray(abduction)
    pose[f"{side}_shin.X"] = np.asarray(knee)
    pose[f"{side}_foot.X"] = -np.asarray(dorsiflexion)
    pose[f"{side}_foot.Z"] = sign * np.asarray(eversion)


def _arm(pose: _Pose, side: str, *, flexion, abduction, rotation, elbow, wrist, shrug) -> None:
    sign = 1.0 if side == "l" else -1.0
    pose[f"{side}_clavicle.Z"] = sign * np.asarray(shrug)
    pose[f"{side}_upper_arm.X"] = -np.asarray(flexion)
    pose[f"{side}_upper_arm.Y"] = sign * np.asarray(rotation)
    pose[f"{side}_upper_arm.Z"] = sign * np.asarray(abduction)
    pose[f"{side}_forearm.X"] = -np.asarray(elbow)
    pose[f"{side}_hand.X"] = -np.asarray(wrist)


# -- per-kind parameter draws and trajectories ---------------------------------------------------
# Each kind has a draw function (rng -> dict of plain floats, including "duration_s") and a
# pose function (params, times in seconds -> {column name: angles}).

def _draw_common_style(rng: np.random.Generator) -> dict[str, float]:
    return {
        "noise_deg": rng.uniform(0.5, 2.0),
        "head_pitch": rng.normal(0.0, 3.0),
        "arm_abduction": rng.uniform(4.0, 14.0),   # arm carriage away from the body
        "step_width": rng.uniform(0.0, 5.0),       # hip abduction offset
        "stiffness": rng.uniform(0.0, 1.0),        # 1 = stiff: less knee and arm motion
        "toe_out": rng.uniform(-3.0, 10.0),        # hip external rotation
        "arm_rotation": rng.uniform(-14.0, 2.0),   # shoulder internal (-) / external (+) rotation
        "wrist_flexion": rng.uniform(-5.0, 15.0),
        "shrug": rng.uniform(-2.0, 4.0),           # clavicle elevation
        # the character's own posture: a constant offset on every DOF, N(0, posture_deg)
        "posture_deg": rng.uniform(0.5, 4.5),
    }


def _draw_walk(rng: np.random.Generator) -> dict[str, float]:
    p = _draw_common_style(rng)
    speed = rng.uniform(0.8, 2.2)                 # m/s; above ~1.9 a brisk power walk
    fast = (speed - 0.8) / 1.4
    cycle = (0.75 + 0.5 * speed) / speed          # stride length / speed (two steps)
    p.update({
        "speed_mps": speed, "cycle_s": cycle,
        "amplitude": rng.uniform(0.85, 1.15),
        "phase": rng.uniform(0.0, 1.0),
        "cycles": rng.uniform(0.7, 2.5),
        "trunk_lean": float(np.clip(rng.normal(2.0, 2.0) + 3.0 * fast, -3.0, 9.0)),
        "pelvis_tilt": rng.uniform(0.0, 5.0),
        "arm_swing": rng.uniform(0.7, 1.3),
        # elbows: nearly straight at a stroll, bent (power walking) when fast
        "elbow_flexion": rng.uniform(5.0, 30.0) + 50.0 * fast ** 2,
    })
    if rng.uniform() < 0.25:  # arms held bent (carrying something, a brisk style): little swing
        p["elbow_flexion"] = max(p["elbow_flexion"], rng.uniform(45.0, 90.0))
        p["arm_swing"] *= rng.uniform(0.3, 0.7)
    p["duration_s"] = p["cycles"] * cycle
    return p


def _pose_walk(p: dict[str, float], t: np.ndarray) -> _Pose:
    pose: _Pose = {}
    fast, a, stiff, phase = _gait(p, t, 0.8, 1.4)     # phase 0 = left heel strike
    flex_peak = (24.0 + 8.0 * fast) * a
    ext_peak = -(10.0 + 8.0 * fast) * a
    knee_peak = (56.0 + 8.0 * fast) * a * (1.0 - 0.12 * stiff)
    knee_bump = (10.0 + 8.0 * fast) * a * (1.0 - 0.35 * stiff)
    keys = [([0.0, 0.1, 0.3, 0.5, 0.6, 0.75, 0.87],                                        # hip flexion
             [0.93 * flex_peak, 0.88 * flex_peak, 0.5 * (flex_peak + ext_peak), ext_peak,
              0.25 * flex_peak + 0.75 * ext_peak, 0.7 * flex_peak + 0.3 * ext_peak, flex_peak]),
            ([0.0, 0.15, 0.4, 0.6, 0.72, 0.86, 0.95],                                      # knee flexion
             [4.0, knee_bump, 3.0, 0.6 * knee_peak, knee_peak, 0.5 * knee_peak, 3.0]),
            ([0.0, 0.07, 0.45, 0.62, 0.75, 0.9], [0.0, -6.0, 10.0, -18.0, -4.0, 1.0]),       # dorsiflexion
            ([0.0, 0.2, 0.5, 0.75], [0.0, -1.0, 0.0, 0.7])]                                  # abduction
    for side, ph, flexion, knee, dorsi, abduction in _legs(phase, keys):
        dorsi = a * dorsi
        abduction = p["step_width"] + 4.0 * a * abduction
        _leg(pose, side, flexion=flexion, abduction=abduction,
             rotation=p["toe_out"] + 4.0 * _wave(ph, 0.6),
             knee=knee, dorsiflexion=dorsi, eversion=3.0 * _wave(ph, 0.3))
        # the arm swings with the opposite leg: forward when that leg is forward
        swing = (14.0 + 8.0 * fast) * p["arm_swing"] * a * (1.0 - 0.25 * stiff)
        forward = _wave(ph, 0.52)
        _arm(pose, side, flexion=3.0 + swing * forward, abduction=p["arm_abduction"] + 2.0 * _wave(ph, 0.25),
             rotation=p["arm_rotation"] + 3.0 * forward,
             elbow=p["elbow_flexion"] + 0.35 * swing * (1.0 + forward),
             wrist=p["wrist_flexion"], shrug=p["shrug"] + 1.5 * _wave(ph, 0.5))
    roll = 4.0 * a * _wave(phase, 0.2)                  # the swing side drops
    _trunk(pose, tilt=p["pelvis_tilt"] + 1.5 * _wave(2.0 * phase, 0.1), roll=roll,
           lean=p["trunk_lean"] + p["pelvis_tilt"] + 1.5 * _wave(2.0 * phase, 0.1),
           twist=-(5.0 + 3.0 * fast) * a * _wave(phase, 0.52), side_bend=-0.6 * roll,
           head_pitch=p["head_pitch"])
    return pose


def _draw_run(rng: np.random.Generator) -> dict[str, float]:
    p = _draw_common_style(rng)
    speed = rng.uniform(1.7, 4.5)                 # m/s; below ~2.3 a slow jog
    fast = (speed - 1.7) / 2.8
    cycle = (0.55 + 0.55 * speed) / speed
    p.update({
        "speed_mps": speed, "cycle_s": cycle,
        "amplitude": rng.uniform(0.9, 1.1),
        "phase": rng.uniform(0.0, 1.0),
        "cycles": rng.uniform(0.7, 3.0),
        "trunk_lean": float(np.clip(4.0 + 9.0 * fast + rng.normal(0.0, 2.0), 3.0, 16.0)),
        "pelvis_tilt": rng.uniform(2.0, 8.0),
        "arm_swing": rng.uniform(0.75, 1.25),
        "elbow_flexion": float(np.clip(rng.normal(68.0 + 20.0 * fast, 10.0), 45.0, 100.0)),
    })
    p["duration_s"] = p["cycles"] * cycle
    return p


def _pose_run(p: dict[str, float], t: np.ndarray) -> _Pose:
    pose: _Pose = {}
    fast, a, stiff, phase = _gait(p, t, 1.7, 2.8)     # phase 0 = left foot strike
    toe_off = 0.42 - 0.08 * fast                     # stance gets shorter with speed
    flex_peak = (34.0 + 20.0 * fast) * a
    ext_peak = -(6.0 + 10.0 * fast) * a
    knee_peak = (78.0 + 32.0 * fast) * (1.0 + 0.5 * (a - 1.0)) * (1.0 - 0.08 * stiff)
    knee_stance = (27.0 + 15.0 * fast) * a
    keys = [([0.0, 0.5 * toe_off, toe_off, toe_off + 0.08, 0.65, 0.83],                    # hip flexion
             [0.85 * flex_peak, 0.45 * flex_peak + 0.55 * ext_peak, ext_peak,
              0.9 * ext_peak + 0.1 * flex_peak, 0.6 * flex_peak, flex_peak]),
            ([0.0, 0.4 * toe_off, toe_off, 0.56, 0.7, 0.88],                               # knee flexion
             [18.0, knee_stance, 14.0, 0.6 * knee_peak, knee_peak, 0.4 * knee_peak]),
            ([0.0, 0.4 * toe_off, toe_off, 0.52, 0.75, 0.92],                              # dorsiflexion
             [4.0, 18.0, -22.0, -12.0, 4.0, 8.0]),
            ([0.0, 0.2, 0.5, 0.75], [0.0, -1.0, 0.0, 0.8])]                                  # abduction
    for side, ph, flexion, knee, dorsi, abduction in _legs(phase, keys):
        dorsi = a * dorsi
        abduction = p["step_width"] * 0.6 + 5.0 * abduction
        _leg(pose, side, flexion=flexion, abduction=abduction,
             rotation=p["toe_out"] + 5.0 * _wave(ph, 0.6),
             knee=knee, dorsiflexion=dorsi, eversion=4.0 * _wave(ph, 0.25))
        swing = (24.0 + 16.0 * fast) * p["arm_swing"] * a * (1.0 - 0.2 * stiff)
        forward = _wave(ph, 0.5)
        _arm(pose, side, flexion=8.0 + swing * forward, abduction=p["arm_abduction"] + 4.0 + 3.0 * _wave(ph, 0.25),
             rotation=p["arm_rotation"] - 3.0 + 5.0 * forward, elbow=p["elbow_flexion"] + 10.0 * forward,
             wrist=p["wrist_flexion"] + 3.0, shrug=p["shrug"] + 2.0 + 2.0 * _wave(ph, 0.5))
    roll = 5.0 * a * _wave(phase, 0.15)
    _trunk(pose, tilt=p["pelvis_tilt"] + 2.0 * _wave(2.0 * phase, 0.1), roll=roll,
           lean=p["trunk_lean"] + 2.0 * _wave(2.0 * phase, 0.1),
           twist=-(8.0 + 6.0 * fast) * a * _wave(phase, 0.5), side_bend=-0.5 * roll,
           head_pitch=p["head_pitch"])
    return pose


def _draw_jump(rng: np.random.Generator) -> dict[str, float]:
    p = _draw_common_style(rng)
    depth = rng.triangular(0.45, 1.0, 1.2)        # crouch depth (~0.5 is a small hop)
    # arm swing: most jumps swing the arms back, then up; some (a hop) keep them bent at the sides
    arm_swing = rng.triangular(0.15, 1.0, 1.05) if rng.uniform() >= 0.2 else rng.uniform(0.0, 0.2)
    flight = 0.18 + 0.3 * depth * rng.uniform(0.85, 1.15)   # ballistic: not scaled by tempo
    tempo = rng.uniform(0.8, 1.25)                # > 1: a brisker jumper
    timeline = np.cumsum(np.array([
        0.0,
        rng.uniform(0.1, 0.8),                    # standing before the countermovement
        rng.uniform(0.35, 0.6),                   # countermovement down to the deepest crouch
        rng.uniform(0.18, 0.28),                  # push-off to take-off
        0.5 * flight * tempo, 0.5 * flight * tempo,   # apex, touchdown
        rng.uniform(0.12, 0.2),                   # landing crouch
        rng.uniform(0.3, 0.6),                    # recovery to standing
        rng.uniform(0.1, 0.8),                    # standing after
    ]) / tempo)
    p.update({
        "amplitude": depth, "depth": depth, "arm_swing": arm_swing, "flight_s": flight, "tempo": tempo,
        "tuck": rng.uniform(0.6, 1.2),
        "trunk_lean": rng.uniform(-1.0, 4.0),
        "elbow_flexion": rng.uniform(5.0, 20.0) + 55.0 * (1.0 - arm_swing),
        "asymmetry": rng.uniform(-0.06, 0.06),
    })
    return _timed(p, timeline)


def _pose_jump(p: dict[str, float], t: np.ndarray) -> _Pose:
    pose: _Pose = {}
    knots = _timeline(p)
    d, arms, tuck, lean0 = p["depth"], p["arm_swing"], p["tuck"], p["trunk_lean"]
    e0 = p["elbow_flexion"]
    stand_knee = 3.0 + 3.0 * p["stiffness"]
    crouch_knee, land_knee = 85.0 * d, 72.0 * d
    crouch_dorsi, land_dorsi = min(28.0, 24.0 * d + 2.0), min(26.0, 20.0 * d + 2.0)
    # knots:     stand       start       crouch        take-off  apex        touchdown  landing      recover     stand
    knee = [stand_knee, stand_knee, crouch_knee, 3.0, 45.0 * tuck, 20.0, land_knee, 8.0, stand_knee]
    dorsi = [1.0, 1.0, crouch_dorsi, -35.0, -18.0, -8.0, land_dorsi, 3.0, 1.0]
    # world angle of the thigh (forward of vertical); with the foot flat it is knee - dorsiflexion
    flat = [k - a for k, a in zip(knee, dorsi)]
    thigh = [flat[0], flat[1], flat[2], -3.0, 35.0 * tuck, 15.0, flat[6], flat[7], flat[8]]
    # world trunk lean: forward over the feet in the crouches (the body's balance)
    lean = [lean0, lean0, lean0 + 0.6 * flat[2], 3.0, lean0 + 8.0, 10.0, lean0 + 0.6 * flat[6], lean0 + 3.0, lean0]
    tilt = [0.45 * x for x in lean]
    hip = [th + ti for th, ti in zip(thigh, tilt)]                 # hip flexion relative to the pelvis
    abduction = [0.0, 0.0, 4.0, 0.0, 3.0, 2.0, 4.0, 1.0, 0.0]
    shoulder = [0.0, 0.0, -55.0 * arms, 150.0 * arms, 140.0 * arms, 95.0 * arms, 35.0 * arms, 5.0, 0.0]
    arm_out = [0.0, 0.0, 8.0, 10.0, 12.0, 15.0, 12.0, 4.0, 0.0]
    elbow = [e0, e0, e0 + 10, e0 + 5, e0 + 15, e0 + 20, e0 + 25, e0 + 5, e0]
    limb = np.array([hip, knee, dorsi, abduction, shoulder, arm_out, elbow]).T       # (knots, 7)
    # one batched evaluation: trunk at t, each side slightly shifted (a little asymmetry)
    shift = 0.2 * p["asymmetry"]
    values = np.hstack([np.array([lean, tilt]).T, limb, limb])
    at = np.repeat(np.stack([t, t - shift, t + shift], axis=1), [2, 7, 7], axis=1)
    curves = _pchip(knots, values, at)
    zeros = np.zeros_like(t)
    _trunk(pose, tilt=curves[:, 1], roll=zeros, lean=curves[:, 0], twist=zeros, side_bend=zeros,
           head_pitch=p["head_pitch"])
    for n, (side, sign) in enumerate(_LEFT_RIGHT):
        c = curves[:, 2 + 7 * n: 9 + 7 * n]
        scale = 1.0 + sign * p["asymmetry"]
        _leg(pose, side, flexion=c[:, 0] * scale, abduction=p["step_width"] + c[:, 3],
             rotation=np.full_like(t, p["toe_out"]), knee=c[:, 1] * scale,
             dorsiflexion=c[:, 2] * scale, eversion=zeros)
        _arm(pose, side, flexion=c[:, 4], abduction=p["arm_abduction"] + c[:, 5],
             rotation=np.full_like(t, p["arm_rotation"]), elbow=c[:, 6],
             wrist=np.full_like(t, p["wrist_flexion"]), shrug=p["shrug"] + 0.05 * np.maximum(c[:, 4], 0.0))
    return pose


def _draw_kick(rng: np.random.Generator) -> dict[str, float]:
    p = _draw_common_style(rng)
    height = rng.triangular(45.0, 80.0, 105.0)       # peak hip flexion of the kicking leg
    tempo = rng.uniform(0.8, 1.25)                  # > 1: a snappier kick
    timeline = np.cumsum(np.array([
        0.0,
        rng.uniform(0.1, 0.7),                    # standing
        rng.uniform(0.25, 0.4),                   # weight shift onto the support leg
        rng.uniform(0.15, 0.25),                  # wind-up: thigh back, knee bent
        rng.uniform(0.12, 0.2),                   # chamber: thigh forward, knee still bent
        rng.uniform(0.08, 0.15),                  # extension: top of the kick, knee straight
        rng.uniform(0.15, 0.25),                  # rebound: knee bends again
        rng.uniform(0.2, 0.35),                   # foot back on the ground
        rng.uniform(0.2, 0.4),                    # weight back to both feet
        rng.uniform(0.1, 0.7),                    # standing after
    ]) / tempo)
    p.update({
        "kick_side": 1.0 if rng.uniform() < 0.5 else -1.0,   # +1 left leg kicks, -1 right
        "kick_height": height, "tempo": tempo,
        "amplitude": height / 80.0,
        "arm_out": rng.uniform(0.2, 1.0),         # arms out for balance
        "lean_back": rng.uniform(4.0, 14.0),
        "support_knee": rng.uniform(8.0, 20.0),
        "top_knee": rng.uniform(0.0, 12.0),       # residual knee flexion at the top
        "elbow_flexion": rng.uniform(15.0, 45.0),
    })
    return _timed(p, timeline)


def _pose_kick(p: dict[str, float], t: np.ndarray) -> _Pose:
    pose: _Pose = {}
    knots = _timeline(p)
    h, top_knee, sk = p["kick_height"], p["top_knee"], p["support_knee"]
    back, out, e0 = p["lean_back"], p["arm_out"], p["elbow_flexion"]
    kick = "l" if p["kick_side"] > 0 else "r"
    support = "r" if kick == "l" else "l"
    ks = p["kick_side"]                       # roll sign: lift the kicking side
    #        stand  shift   wind-up  chamber    top        rebound    down   both   recover stand
    trunk = np.array([
        [1.0,  2.0,    4.0,     -0.4 * back, -back,    -0.5 * back, 2.0,  2.0,  1.0,  1.0],  # lean
        [1.0,  1.0,    2.0,     -3.0,      -7.0,       -3.0,       1.0,  1.0,  1.0,  1.0],   # pelvis tilt
        [0.0,  2.0 * ks, 4.0 * ks, 5.0 * ks, 6.0 * ks, 4.0 * ks,   1.0 * ks, 0.0, 0.0, 0.0],  # roll
        [0.0,  0.0,    4.0 * ks, -4.0 * ks, -8.0 * ks, -3.0 * ks,  0.0,  0.0,  0.0,  0.0],   # twist
    ]).T
    kicking = np.array([
        [3.0,  2.0,  -18.0,      0.6 * h,  h,        0.5 * h,   8.0,  3.0,  3.0,  3.0],   # hip flexion
        [4.0,  6.0,  70.0,       85.0,     top_knee, 60.0,      12.0, 5.0,  4.0,  4.0],   # knee flexion
        [1.0,  0.0,  -25.0,      -30.0,    -35.0,    -15.0,     2.0,  1.0,  1.0,  1.0],   # dorsiflexion
        [0.0,  1.0,  2.0,        3.0,      4.0,      3.0,       1.0,  0.0,  0.0,  0.0],   # abduction
    ]).T
    # the support foot stays flat: hip flexion = pelvis tilt + knee flexion - dorsiflexion
    support_knee = np.array([4.0, 8.0, sk, sk, sk, sk, 10.0, 6.0, 4.0, 4.0])
    support_dorsi = np.array([1.0, 4.0, 0.6 * sk, 0.6 * sk, 0.6 * sk, 0.6 * sk, 5.0, 2.0, 1.0, 1.0])
    standing = np.array([
        trunk[:, 1] + support_knee - support_dorsi,                          # hip flexion
        support_knee,                                                       # knee flexion
        support_dorsi,                                                      # dorsiflexion
        [0.0, -3.0, -4.0, -5.0, -6.0, -4.0, -1.0, 0.0, 0.0, 0.0],          # abduction (against the roll)
    ]).T
    # arms: out to the sides; the arm opposite the kicking leg swings forward, the other back
    opposite = np.array([
        [0.0,  5.0,  -10.0,      25.0 * out + 10, 35.0 * out + 10, 20.0, 5.0, 2.0, 0.0, 0.0],  # flexion
        [0.0,  10 * out, 30 * out, 45 * out,  55 * out,  40 * out,  15 * out, 5.0, 0.0, 0.0],  # extra abduction
        [e0,   e0,   e0 + 5,     e0 + 10,  e0 + 10,   e0 + 5,    e0,  e0,   e0,   e0],        # elbow
    ]).T
    same = opposite.copy()
    same[:, 0] = [0.0, 0.0, 15.0, -15.0 * out, -25.0 * out - 5, -10.0, 0.0, 0.0, 0.0, 0.0]
    curves = _pchip(knots, np.hstack([trunk, kicking, standing, opposite, same]),
                    np.broadcast_to(t[:, None], (len(t), 18)))
    tr = curves[:, 0:4]
    _trunk(pose, tilt=tr[:, 1], roll=tr[:, 2], lean=tr[:, 0] + tr[:, 1], twist=tr[:, 3],
           side_bend=-0.5 * tr[:, 2], head_pitch=p["head_pitch"] + 0.4 * np.maximum(-tr[:, 0], 0.0))
    for side, lg in ((kick, curves[:, 4:8]), (support, curves[:, 8:12])):
        _leg(pose, side, flexion=lg[:, 0], abduction=p["step_width"] + lg[:, 3],
             rotation=np.full_like(t, p["toe_out"]), knee=lg[:, 1], dorsiflexion=lg[:, 2],
             eversion=np.zeros_like(t))
    for side, ar in ((support, curves[:, 12:15]), (kick, curves[:, 15:18])):
        _arm(pose, side, flexion=ar[:, 0], abduction=p["arm_abduction"] + ar[:, 1],
             rotation=np.full_like(t, p["arm_rotation"]), elbow=ar[:, 2],
             wrist=np.full_like(t, p["wrist_flexion"]), shrug=p["shrug"] + 0.1 * ar[:, 1])
    return pose


_KIND_FUNCTIONS: dict[str, tuple[Callable[[np.random.Generator], dict], Callable[[dict, np.ndarray], _Pose]]] = {
    "walk": (_draw_walk, _pose_walk),
    "run": (_draw_run, _pose_run),
    "jump": (_draw_jump, _pose_jump),
    "kick": (_draw_kick, _pose_kick),
}


# -- contents that differ by direction of travel, turning, and acting side -----------------------
# The trajectory of every kind (pelvis position and heading per keyframe) is a deterministic
# function of the drawn parameters: no random number is drawn for it, so the angles of the
# original kinds (and the ``30motions`` set) are bit-identical to what they were.

#: Kinds added for the trajectory block (not in :data:`KINDS`, so ``generate_many`` and the
#: named sets keep their clips): walking backwards and sideways, turning, and one-sided actions.
TRAVEL_KINDS: tuple[str, ...] = ("walk-back", "walk-left", "walk-right", "turn-left", "turn-right",
                                 "kick-left", "kick-right", "wave-left", "wave-right")

#: The contents of the travel set (``bench accuracy --data synthetic-travel:N``): the original
#: walk, run and jump (the two-sided kick is replaced by its sided versions) and every travel kind.
TRAVEL_SET_KINDS: tuple[str, ...] = ("walk", "run", "jump", *TRAVEL_KINDS)

#: Rest height of the synthetic biped's pelvis (its units, cm), and gravity in cm/s^2.
_PELVIS_HEIGHT = 94.0
_GRAVITY = 981.0


def _draw_walk_back(rng: np.random.Generator) -> dict[str, float]:
    p = _draw_walk(rng)
    p["speed_mps"] *= 0.6                           # backwards: shorter, slower steps
    p["direction"] = 180.0
    return p


def _pose_walk_back(p: dict[str, float], t: np.ndarray) -> _Pose:
    return _pose_walk(p, -np.asarray(t))            # the gait cycle run backwards


def _draw_side(side: float) -> Callable[[np.random.Generator], dict]:
    def draw(rng: np.random.Generator) -> dict[str, float]:
        p = _draw_walk(rng)
        p["speed_mps"] = rng.uniform(0.4, 1.0)
        p["side_step"] = rng.uniform(12.0, 22.0)    # hip abduction of the leading leg, degrees
        p["direction"] = 90.0 * side                # +90: to the character's left
        return p
    return draw


def _pose_side(p: dict[str, float], t: np.ndarray) -> _Pose:
    pose = _pose_walk(p, t)
    phase = p["phase"] + np.asarray(t) / p["cycle_s"]
    lead = "l" if p["direction"] > 0 else "r"
    trail = "r" if lead == "l" else "l"
    for name in ("l_thigh.X", "r_thigh.X", "l_upper_arm.X", "r_upper_arm.X"):
        pose[name] = 0.3 * pose[name]               # little swing forward and back
    for side, offset in ((lead, 0.0), (trail, 0.5)):
        sign = 1.0 if side == "l" else -1.0
        amount = p["side_step"] * np.maximum(_wave(phase, offset), 0.0) * (1.0 if side == lead else 0.6)
        pose[f"{side}_thigh.Z"] = pose[f"{side}_thigh.Z"] + sign * amount
    return pose


def _draw_turn(side: float) -> Callable[[np.random.Generator], dict]:
    def draw(rng: np.random.Generator) -> dict[str, float]:
        p = _draw_walk(rng)
        p["speed_mps"] = min(p["speed_mps"], 1.4)
        p["turn_rate_dps"] = side * rng.uniform(45.0, 90.0)   # +: to the left (counter-clockwise from above)
        return p
    return draw


def _draw_kick_side(side: float) -> Callable[[np.random.Generator], dict]:
    def draw(rng: np.random.Generator) -> dict[str, float]:
        p = _draw_kick(rng)
        p["kick_side"] = side
        return p
    return draw


def _draw_wave(side: float) -> Callable[[np.random.Generator], dict]:
    def draw(rng: np.random.Generator) -> dict[str, float]:
        p = _draw_common_style(rng)
        p.update({"wave_side": side, "wave_hz": rng.uniform(1.5, 3.0), "raise_deg": rng.uniform(130.0, 170.0),
                  "wave_deg": rng.uniform(20.0, 40.0), "amplitude": 1.0, "phase": rng.uniform(0.0, 1.0),
                  "lead_s": rng.uniform(0.2, 0.5), "duration_s": rng.uniform(1.5, 3.0),
                  "elbow_flexion": rng.uniform(10.0, 30.0)})
        return p
    return draw


def _pose_wave(p: dict[str, float], t: np.ndarray) -> _Pose:
    pose: _Pose = {}
    t = np.asarray(t, dtype=np.float64)
    zero = np.zeros_like(t)
    _trunk(pose, tilt=zero + 2.0, roll=zero, lean=zero + 3.0, twist=zero, side_bend=zero,
           head_pitch=p["head_pitch"])
    for side in ("l", "r"):
        _leg(pose, side, flexion=zero + 4.0, abduction=zero + p["step_width"], rotation=zero + p["toe_out"],
             knee=zero + 4.0 + 3.0 * p["stiffness"], dorsiflexion=zero, eversion=zero)
    up = np.clip(t / p["lead_s"], 0.0, 1.0)            # the arm rises, then waves
    waving = "l" if p["wave_side"] > 0 else "r"
    for side in ("l", "r"):
        if side == waving:
            swing = p["wave_deg"] * up * np.sin(2 * np.pi * (p["wave_hz"] * t + p["phase"]))
            _arm(pose, side, flexion=up * p["raise_deg"], abduction=p["arm_abduction"] + 15.0 * up + 0.3 * swing,
                 rotation=zero + p["arm_rotation"], elbow=p["elbow_flexion"] + 25.0 * up + swing.clip(-20, 40),
                 wrist=zero + p["wrist_flexion"], shrug=p["shrug"] + 4.0 * up)
        else:
            _arm(pose, side, flexion=zero + 3.0, abduction=zero + p["arm_abduction"], rotation=zero + p["arm_rotation"],
                 elbow=zero + p["elbow_flexion"], wrist=zero + p["wrist_flexion"], shrug=zero + p["shrug"])
    return pose


_KIND_FUNCTIONS.update({
    "walk-back": (_draw_walk_back, _pose_walk_back),
    "walk-left": (_draw_side(1.0), _pose_side),
    "walk-right": (_draw_side(-1.0), _pose_side),
    "turn-left": (_draw_turn(1.0), _pose_walk),
    "turn-right": (_draw_turn(-1.0), _pose_walk),
    "kick-left": (_draw_kick_side(1.0), _pose_kick),
    "kick-right": (_draw_kick_side(-1.0), _pose_kick),
    "wave-left": (_draw_wave(1.0), _pose_wave),
    "wave-right": (_draw_wave(-1.0), _pose_wave),
})


def _trajectory(kind: str, p: dict[str, float], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pelvis position (keyframes, 3; cm, Y up, facing +Z at heading 0, +X to the left) and
    heading (degrees) of a clip, from its parameters: travel at ``speed_mps`` in the
    direction ``direction`` (degrees from forward) turning at ``turn_rate_dps``, with a
    vertical bob of the gait; a jump's pelvis follows its crouch and a ballistic flight."""
    t = np.asarray(t, dtype=np.float64)
    height = np.full_like(t, _PELVIS_HEIGHT)
    heading = np.zeros_like(t)
    position = np.zeros((len(t), 3))
    if "speed_mps" in p:
        speed = 100.0 * p["speed_mps"]
        rate = np.radians(p.get("turn_rate_dps", 0.0))
        direction = np.radians(p.get("direction", 0.0))
        heading = rate * t
        # the travel direction turns with the heading: integrate the velocity in closed form
        angle0 = direction
        if abs(rate) > 1e-12:
            position[:, 0] = speed * (np.cos(angle0) - np.cos(angle0 + rate * t)) / rate
            position[:, 2] = speed * (np.sin(angle0 + rate * t) - np.sin(angle0)) / rate
        else:
            position[:, 0] = speed * np.sin(angle0) * t
            position[:, 2] = speed * np.cos(angle0) * t
        bob = (5.0 if kind == "run" else 2.0) * p.get("amplitude", 1.0)
        height = height - bob * (1 + np.cos(4 * np.pi * (p["phase"] + t / p["cycle_s"]))) / 2
    elif "depth" in p:  # a jump: stand, crouch, push off, fly, land, recover
        knots = _timeline(p)
        apex = _GRAVITY * (p["flight_s"] / 2) ** 2 / 2
        values = np.array([0.0, 0.0, -25.0 * p["depth"], 0.0, apex, 0.0, -15.0 * p["depth"], 0.0, 0.0])
        height = height + _pchip(knots, values[:, None], t[:, None])[:, 0]
    position[:, 1] = height
    return position, np.degrees(heading)


# -- public API --------------------------------------------------------------------------------
def _check_kind(kind: object) -> str:
    if not isinstance(kind, str) or kind not in _KIND_FUNCTIONS:
        raise ConfigError(f"unknown motion kind {kind!r}; valid kinds: {', '.join(KINDS + TRAVEL_KINDS)}")
    return kind


def _check_seed(seed: object, what: str = "seed") -> int:
    if isinstance(seed, bool) or not isinstance(seed, Integral) or int(seed) < 0:
        raise ConfigError(f"{what} must be a non-negative integer, got {seed!r}")
    return int(seed)


def _keyframe_times(rng: np.random.Generator, duration: float, count: int) -> np.ndarray:
    """``count`` strictly increasing times over [0, duration]: an even spread with each interior
    time jittered by up to a third of the spacing (the ends stay on the clip's ends)."""
    if count == 1:
        return np.zeros(1)
    times = np.linspace(0.0, duration, count)
    spacing = duration / (count - 1)
    times[1:-1] += rng.uniform(-1.0 / 3.0, 1.0 / 3.0, count - 2) * spacing
    return times


def _columns_for(skeleton: Skeleton) -> np.ndarray | None:
    """Column of each generator DOF in ``skeleton``, or None when it is the default layout."""
    if skeleton is _DEFAULT_SKELETON or skeleton.layout_hash == _DEFAULT_SKELETON.layout_hash:
        return None
    names = skeleton.dof_names
    missing = [n for n in _DOF_NAMES if n not in names]
    if missing:
        raise SkeletonMismatchError(
            f"skeleton {skeleton.name!r} lacks {len(missing)} degrees of freedom the synthetic"
            f" biped drives: {', '.join(missing[:6])}{' ...' if len(missing) > 6 else ''}")
    return np.array([names.index(n) for n in _DOF_NAMES])


def generate(kind: str, seed: int, *, n_keyframes: int | None = None,
             skeleton: Skeleton | None = None) -> Motion:
    """One synthetic clip of ``kind`` (one of :data:`KINDS`), a pure function of ``(kind, seed)``.

    ``n_keyframes`` overrides the drawn keyframe count (8 to 40); the motion itself (its
    parameters) does not depend on it. ``skeleton`` defaults to :func:`default_biped`; another
    skeleton must carry all of its degrees of freedom (by name), extra ones stay at zero.
    ``meta`` holds the drawn parameters as plain floats.
    """
    kind = _check_kind(kind)
    seed = _check_seed(seed)
    if n_keyframes is not None:
        if isinstance(n_keyframes, bool) or not isinstance(n_keyframes, Integral) or n_keyframes < 1:
            raise ConfigError(f"n_keyframes must be a positive integer, got {n_keyframes!r}")
        n_keyframes = int(n_keyframes)
    skeleton = _DEFAULT_SKELETON if skeleton is None else skeleton
    columns = _columns_for(skeleton)

    draw, pose_of = _KIND_FUNCTIONS[kind]
    # independent streams: the motion's parameters, its keyframe sampling, its noise
    params_seq, times_seq, noise_seq = np.random.SeedSequence([zlib.crc32(kind.encode()), seed]).spawn(3)
    params_rng = np.random.default_rng(params_seq)
    params = {key: float(value) for key, value in draw(params_rng).items()}
    posture = params_rng.normal(0.0, params["posture_deg"], len(_DOF_NAMES))
    posture[_RIGHT_COLUMNS] = _MIRROR_SIGN * (_POSTURE_SYMMETRY * posture[_LEFT_COLUMNS]
                                              + np.sqrt(1.0 - _POSTURE_SYMMETRY ** 2) * posture[_RIGHT_COLUMNS])
    posture[_KNEES] = np.abs(posture[_KNEES])
    posture[_ELBOWS] = -np.abs(posture[_ELBOWS])
    times_rng = np.random.default_rng(times_seq)
    count = int(times_rng.integers(KEYFRAME_RANGE[0], KEYFRAME_RANGE[1] + 1))
    if n_keyframes is not None:
        count = n_keyframes
    times = _keyframe_times(times_rng, params["duration_s"], count)

    pose = pose_of(params, times)
    angles = np.zeros((count, len(_DOF_NAMES)))
    for column, name in enumerate(_DOF_NAMES):
        if name in pose:
            angles[:, column] = pose[name]
    angles += posture
    angles += np.random.default_rng(noise_seq).normal(0.0, params["noise_deg"], angles.shape)
    np.clip(angles, _LIMITS_LOW, _LIMITS_HIGH, out=angles)

    if columns is not None:
        full = np.zeros((count, skeleton.dof))
        full[:, columns] = angles
        angles = full
    meta = {key: value for key, value in params.items() if not (key[0] == "t" and key[1:].isdigit())}
    pelvis, heading = _trajectory(kind, params, times)  # draws no random number: the angles stay as drawn
    return Motion(skeleton=skeleton, times_s=times, angles_deg=angles, name=f"{kind}-{seed:04d}",
                  label=kind, source=f"{SYNTHETIC_PREFIX}{kind}:{seed}", meta=meta, pelvis_positions=pelvis,
                  heading_deg=heading)


def _clip_seeds(count: int, seed: int) -> list[int]:
    """``count`` distinct clip seeds derived from ``seed`` (so clip names never repeat)."""
    state = np.random.SeedSequence([0x5EED, seed]).generate_state(count + 16, dtype=np.uint32)
    seen: set[int] = set()
    out: list[int] = []
    extra = 0
    while len(out) < count:
        if not len(state):
            extra += 1
            state = np.random.SeedSequence([0x5EED, seed, extra]).generate_state(count, dtype=np.uint32)
        value, state = int(state[0]), state[1:]
        if value not in seen:
            seen.add(value)
            out.append(value)
    return out


def generate_many(count: int, seed: int, kinds: Iterable[str] = KINDS) -> list[Motion]:
    """``count`` clips, kinds cycled in the order given, each from its own seed derived from
    ``seed`` (its name and source carry it, so any clip can be regenerated alone)."""
    if isinstance(count, bool) or not isinstance(count, Integral) or count < 0:
        raise ConfigError(f"count must be a non-negative integer, got {count!r}")
    seed = _check_seed(seed)
    kinds = tuple(_check_kind(k) for k in ([kinds] if isinstance(kinds, str) else kinds))
    if not kinds:
        raise ConfigError(f"kinds is empty; valid kinds: {', '.join(KINDS)}")
    seeds = _clip_seeds(int(count), seed)
    return [generate(kinds[i % len(kinds)], s) for i, s in enumerate(seeds)]


def _thirty_motions() -> list[Motion]:
    clips: list[Motion] = []
    for kind, size in THIRTY_MOTIONS_SIZES.items():
        # clip seeds 3001.. for walks, 3101.. for runs ...: readable and stable
        base = THIRTY_MOTIONS_SEED * 100 + 100 * KINDS.index(kind)
        clips += [generate(kind, base + i + 1) for i in range(size)]
    return clips


#: Named, fixed clip sets: name -> builder.
NAMED_SETS: dict[str, Callable[[], list[Motion]]] = {"30motions": _thirty_motions}


def named_set(name: str) -> list[Motion]:
    """A named, fixed set of clips (see :data:`NAMED_SETS`), e.g. ``"30motions"``: walk 9,
    run 8, jump 7, kick 6 (:data:`THIRTY_MOTIONS_SIZES`)."""
    if not isinstance(name, str) or name not in NAMED_SETS:
        raise ConfigError(f"unknown motion set {name!r}; valid sets: {', '.join(NAMED_SETS)}")
    return NAMED_SETS[name]()
