"""The canonical body: a fixed set of body points found in any humanoid rig (docs/rigs.md).

A :class:`Rig` maps a skeleton's joints onto :data:`POINTS` (pelvis, spine, chest, neck, head
and, per side, shoulder, elbow, wrist, hip, knee, ankle, toe). Each point is found

1. **by a user's map** (a TOML file of ``point = "joint name"``: :func:`load_joint_map`), when
   given and it names joints of this skeleton;
2. **by name**: case- and separator-insensitive, namespace prefixes stripped (``mixamorig:``,
   ``Bip01 ``, ``Character1_``, ``joint_``, anything before a ``:`` or ``|``), side tokens
   recognised (``Left``/``L``/``_l``/``.L``/``Right``/..., and CMU ASF's glued ``l``/``r``),
   the conventions of CMU/Biovision BVH, Mixamo, Unreal, Unity/HumanIK, 3ds Max Biped,
   Bandai Namco and CMU ASF known (:data:`SIDED_NAMES`, :data:`CENTRE_NAMES`). Twist, roll and
   end bones are passed through, never mapped;
3. **by topology** where names fail: the pelvis is :func:`engine.body.rig.body_of`'s; legs are
   the chains that go down from the pelvis in the rest pose (hip, knee, ankle, toe: the toe is
   the last, horizontal bone), arms the two longest chains branching off the spine (shoulder,
   elbow, wrist: the two longest consecutive bones), the chest is where they branch, the head
   the top of the spine; left is the side of ``up x forward``, forward read off the feet
   (ankle to toe) or, without toes, off the pelvis (:attr:`engine.body.rig.Body.forward`).

A point found nowhere is one :class:`~engine.errors.SkeletonMismatchError` naming it and
listing the skeleton's joints.

The rig-free feature kind ``canonical`` (:func:`canonical_vectors`) is the positions of the 18
points other than the pelvis, relative to the pelvis, the heading removed (the heading is read
off the hip points: forward = (left hip - right hip) x up), divided by the body size (times ``scale``, default 100: percent of leg length) : the mean
over both legs of hip-knee plus knee-ankle distance in the rest pose. Units (cm, m, inches),
actor height, joint names, extra bones, Euler orders and rest poses do not change it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from engine.body.rig import body_of, children_of
from engine.body.rotations import axis_rotation
from engine.body.skeleton import Joint, Skeleton
from engine.errors import ConfigError, SkeletonMismatchError
from engine.settings.toml import read_toml_file

CENTRE_POINTS = ("pelvis", "spine", "chest", "neck", "head")
SIDE_POINTS = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle", "toe")
POINTS = CENTRE_POINTS + tuple(f"{s}_{p}" for s in ("l", "r") for p in SIDE_POINTS)
"""Canonical points, in state-vector order (``l_`` left, ``r_`` right)."""
FEATURE_POINTS = POINTS[1:]
"""The points of a canonical state vector (the pelvis is its origin)."""

#: Bones drawn between canonical points (parent point, child point).
BONES = (("pelvis", "spine"), ("spine", "chest"), ("chest", "neck"), ("neck", "head"),
         *[(a.format(s=s), b.format(s=s)) for s in "lr" for a, b in (
             ("chest", "{s}_shoulder"), ("{s}_shoulder", "{s}_elbow"), ("{s}_elbow", "{s}_wrist"),
             ("pelvis", "{s}_hip"), ("{s}_hip", "{s}_knee"), ("{s}_knee", "{s}_ankle"), ("{s}_ankle", "{s}_toe"))])

#: Base names (after namespace, side and separators are removed, lower case) of sided joints:
#: base -> (point, priority; lower wins).
SIDED_NAMES: dict[str, tuple[str, int]] = {
    # shoulder joint (the upper arm's origin); a "shoulder" is a clavicle when an arm exists
    "upperarm": ("shoulder", 0), "arm": ("shoulder", 0), "humerus": ("shoulder", 0), "uparm": ("shoulder", 0),
    "shoulder": ("shoulder", 5),
    "forearm": ("elbow", 0), "lowerarm": ("elbow", 0), "radius": ("elbow", 0), "lowarm": ("elbow", 0),
    "elbow": ("elbow", 1),
    "wrist": ("wrist", 0), "hand": ("wrist", 1),
    "upleg": ("hip", 0), "upperleg": ("hip", 0), "thigh": ("hip", 0), "femur": ("hip", 0), "hip": ("hip", 2),
    "leg": ("knee", 0), "lowerleg": ("knee", 0), "calf": ("knee", 0), "shin": ("knee", 0), "tibia": ("knee", 0),
    "lowleg": ("knee", 0), "knee": ("knee", 1),
    "foot": ("ankle", 0), "ankle": ("ankle", 1),
    "toebase": ("toe", 0), "toes": ("toe", 0), "toe": ("toe", 0), "ball": ("toe", 0),
}
#: Base names of centre joints: base -> (point, priority).
CENTRE_NAMES: dict[str, tuple[str, int]] = {
    "hips": ("pelvis", 0), "pelvis": ("pelvis", 0), "hip": ("pelvis", 1), "root": ("pelvis", 3),
    "spine": ("spine", 0), "lowerback": ("spine", 1), "abdomen": ("spine", 1), "waist": ("spine", 2),
    "chest": ("chest", 0), "upperchest": ("chest", 1), "thorax": ("chest", 0),
    "neck": ("neck", 0), "lowerneck": ("neck", 0),
    "head": ("head", 0),
}
#: CMU ASF glues the side to the bone name (``lfemur``): bases recognised after a leading l/r.
_GLUED = {"femur", "tibia", "foot", "toes", "humerus", "radius", "wrist", "hand", "clavicle", "hipjoint",
          "fingers", "thumb", "upleg", "leg", "arm", "forearm", "shoulder", "toebase"}
_PASS = {"twist", "roll", "end", "nub", "tip", "top", "site", "share", "helper", "ik", "pole", "target"}
_PREFIX = re.compile(r"^(?:mixamorig\d*|bip0*\d+|character\d*|joint|jnt|def|sk|b)(?=[\s_.\-]|$)[\s_.\-]*", re.I)
_LEFT, _RIGHT = {"left", "l", "lt", "lft"}, {"right", "r", "rt", "rgt"}

NAME, TOPOLOGY, MAP = "name", "topology", "map"


def split_name(name: str) -> tuple[str | None, str, int | None, bool]:
    """``(side, base, index, passed)`` of a joint name: side ``"l"``, ``"r"`` or None, the
    base name (lower case, no separators or digits), the first number in it (``spine_02`` ->
    2) and whether it is a twist, roll or end bone (never mapped).

    >>> split_name("mixamorig:LeftUpLeg"), split_name("thigh_l"), split_name("Bip01 L Calf")
    (('l', 'upleg', None, False), ('l', 'thigh', None, False), ('l', 'calf', None, False))
    >>> split_name("lfemur"), split_name("upperarm_twist_01_l")[3]
    (('l', 'femur', None, False), True)
    """
    text = re.split(r"[:|]", name)[-1].strip()
    while True:
        stripped = _PREFIX.sub("", text, count=1)
        if stripped == text or not stripped:
            break
        text = stripped
    text = re.sub(r"([a-z0-9])([A-Z])", r"\1 \2", text)
    text = re.sub(r"([A-Z])([A-Z][a-z])", r"\1 \2", text)
    text = re.sub(r"([A-Za-z])(\d)", r"\1 \2", text)
    text = re.sub(r"(\d)([A-Za-z])", r"\1 \2", text)
    tokens = [t.lower() for t in re.split(r"[^A-Za-z0-9]+", text) if t]
    side = None
    words: list[str] = []
    index = None
    for token in tokens:
        if token in _LEFT and side is None:
            side = "l"
        elif token in _RIGHT and side is None:
            side = "r"
        elif token.isdigit():
            index = int(token) if index is None else index
        else:
            words.append(token)
    if side is None and words:
        first = words[0]
        for prefix, which in (("left", "l"), ("right", "r")):
            if first.startswith(prefix) and len(first) > len(prefix):
                side, words[0] = which, first[len(prefix):]
                break
        else:
            if first[:1] in "lr" and first[1:] in _GLUED:
                side, words[0] = first[0], first[1:]
    passed = any(w in _PASS or "twist" in w or "roll" in w for w in words)
    return side, "".join(words), index, passed


# -- the rig -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Rig:
    """A skeleton's joints mapped onto the canonical points: ``joints[point]`` is a joint
    index, ``how[point]`` one of ``"name"``, ``"topology"``, ``"map"``."""

    skeleton: Skeleton
    joints: dict
    how: dict
    body_size: float

    def to_dict(self) -> dict:
        names = [j.name for j in self.skeleton.joints]
        return {"rig": self.skeleton.name, "body_size": self.body_size,
                "points": {p: {"joint": names[self.joints[p]], "how": self.how[p]} for p in POINTS}}

    def side_of(self) -> list[str]:
        """``"left"``, ``"right"`` or ``"centre"`` per joint: a joint on the path from a limb's
        first point (shoulder, hip) down, and below it, takes that limb's side."""
        sides = ["centre"] * len(self.skeleton.joints)
        parents = self.skeleton.parent_indices
        for side, word in (("l", "left"), ("r", "right")):
            for start in (f"{side}_shoulder", f"{side}_hip"):
                root = self.joints[start]
                for j in range(len(sides)):
                    k = j
                    while k >= 0 and k != root:
                        k = int(parents[k])
                    if k == root:
                        sides[j] = word
                # the joints between the chest/pelvis and the limb (clavicle, hip joint) too
                k = int(parents[root])
                stop = {self.joints["chest"], self.joints["pelvis"], self.joints["spine"]}
                while k >= 0 and k not in stop:
                    sides[k] = word
                    k = int(parents[k])
        return sides


def rest_positions(skeleton: Skeleton) -> np.ndarray:
    """World positions of every joint in the rest pose (all angles zero), shape (joints, 3)."""
    return skeleton.forward_kinematics(np.zeros((1, skeleton.dof)))[0]


def _is_ancestor(parents: np.ndarray, a: int, b: int) -> bool:
    """Whether ``a`` is ``b`` or one of its ancestors."""
    while b >= 0:
        if b == a:
            return True
        b = int(parents[b])
    return False


def _path(parents: np.ndarray, top: int, bottom: int) -> list[int]:
    path = [bottom]
    while path[-1] != top and path[-1] >= 0:
        path.append(int(parents[path[-1]]))
    return path[::-1]


def _by_name(skeleton: Skeleton) -> dict[str, int]:
    """Points found by name (before the structural checks)."""
    found: dict[str, tuple[tuple, int]] = {}
    parents = skeleton.parent_indices
    depth = [0] * len(skeleton.joints)
    for j, p in enumerate(parents):
        depth[j] = 0 if p < 0 else depth[int(p)] + 1
    arms = set()
    for j, joint in enumerate(skeleton.joints):
        side, base, _, passed = split_name(joint.name)
        if not passed and side and SIDED_NAMES.get(base, ("", 9))[0] == "shoulder" and base != "shoulder":
            arms.add(side)
    for j, joint in enumerate(skeleton.joints):
        side, base, index, passed = split_name(joint.name)
        if passed:
            continue
        if side:
            hit = SIDED_NAMES.get(base)
            if hit is None or (base == "shoulder" and side in arms):
                continue
            point = f"{side}_{hit[0]}"
        else:
            hit = CENTRE_NAMES.get(base)
            if hit is None:
                continue
            point = hit[0]
        key = (hit[1], depth[j], index or 0, j)
        if point not in found or key < found[point][0]:
            found[point] = (key, j)
    return {point: j for point, (_, j) in found.items()}


def _distinct_chain(positions: np.ndarray, joints: list[int], start: np.ndarray, skeleton: Skeleton) -> list[int]:
    """The joints of a path at distinct positions (the first of each), twist bones dropped."""
    out: list[int] = []
    last = start
    scale = max(float(np.ptp(positions, axis=0).max()), 1e-9)
    for j in joints:
        if split_name(skeleton.joints[j].name)[3]:
            continue
        if np.linalg.norm(positions[j] - last) > 1e-6 * scale:
            out.append(j)
            last = positions[j]
    return out


def _by_topology(skeleton: Skeleton, pelvis: int | None = None) -> dict[str, int]:
    """Points found from the rest pose's shape (whatever can be found)."""
    found: dict[str, int] = {}
    body = body_of(skeleton)
    pelvis = body.pelvis if pelvis is None else pelvis
    found["pelvis"] = pelvis
    children = children_of(skeleton)
    parents = skeleton.parent_indices
    rest = rest_positions(skeleton)
    extent = max(float(np.ptp(rest, axis=0).max()), 1e-9)

    def subtree(j: int) -> list[int]:
        out, stack = [], [j]
        while stack:
            k = stack.pop()
            out.append(k)
            stack.extend(children[k])
        return out

    base = rest[pelvis]
    legs, ups = [], []
    for child in children[pelvis]:
        members = subtree(child)
        low = min(members, key=lambda k: (rest[k, 1], -len(_path(parents, child, k))))
        high = max(members, key=lambda k: rest[k, 1])
        if rest[low, 1] < base[1] - 0.25 * extent:
            legs.append(_distinct_chain(rest, _path(parents, child, low), base, skeleton))
        elif rest[high, 1] > base[1] + 0.1 * extent:
            ups.append((rest[high, 1], child, high))
    leg_points: list[dict[str, int]] = []
    for chain in sorted(legs, key=len, reverse=True)[:2]:
        points: dict[str, int] = {}
        if len(chain) >= 3:
            last = rest[chain[-1]] - rest[chain[-2]]
            if len(chain) >= 4 and abs(last[1]) < math.hypot(last[0], last[2]):
                points["toe"], points["ankle"] = chain[-1], chain[-2]
                middle = chain[1:-2]
            else:
                points["ankle"] = chain[-1]
                middle = chain[1:-1]
            points["hip"] = chain[0]
            if middle:
                hip, ankle = rest[chain[0]], rest[points["ankle"]]
                points["knee"] = min(middle, key=lambda k: abs(np.linalg.norm(rest[k] - hip)
                                                               - np.linalg.norm(ankle - rest[k])))
            leg_points.append(points)
    arm_points: list[dict[str, int]] = []
    spine_chain: list[int] = []
    if ups:
        _, child, top = max(ups)
        spine_chain = _path(parents, pelvis, top)
        branches = []
        on_chain = set(spine_chain)
        for j in spine_chain[1:]:
            for k in children[j]:
                if k in on_chain:
                    continue
                members = subtree(k)
                far = max(members, key=lambda m: np.linalg.norm(rest[m] - rest[j]))
                reach = float(np.linalg.norm(rest[far] - rest[j]))
                branches.append((reach, j, k, far))
        branches.sort(reverse=True)
        arms = [b for b in branches[:2] if b[0] > 0.15 * extent]
        if len(arms) == 2:
            chest = arms[0][1] if _is_ancestor(parents, arms[0][1], arms[1][1]) else arms[1][1]
            found["chest"] = chest
            for _, j, k, far in arms:
                chain = _distinct_chain(rest, _path(parents, k, far), rest[j], skeleton)
                lengths = [float(np.linalg.norm(rest[b] - rest[a])) for a, b in zip(chain, chain[1:])]
                best = None
                for i in range(len(lengths) - 1):
                    a, b = lengths[i], lengths[i + 1]
                    if min(a, b) > 0.4 * max(a, b) and (best is None or a + b > best[0]):
                        best = (a + b, i)
                if best is not None:
                    i = best[1]
                    arm_points.append({"shoulder": chain[i], "elbow": chain[i + 1], "wrist": chain[i + 2]})
            above = [j for j in spine_chain if not _is_ancestor(parents, j, chest)]
            movable = [j for j in above if skeleton.joints[j].dof > 0] or above
            if movable:
                found["head"] = movable[-1]
            if len(above) >= 2:
                found["neck"] = above[0]
            between = [j for j in spine_chain[1:] if j != chest and _is_ancestor(parents, j, chest)]
            if between:
                found["spine"] = between[0]
    # sides: up x forward is left; forward off the feet, else off the pelvis
    toes = [(p["ankle"], p["toe"]) for p in leg_points if "toe" in p]
    if toes:
        forward = np.mean([rest[t] - rest[a] for a, t in toes], axis=0)
    else:
        forward = np.array(body.forward, dtype=np.float64)
    forward[1] = 0.0
    if np.linalg.norm(forward) < 1e-9:
        forward = np.array([0.0, 0.0, 1.0])
    left = np.cross([0.0, 1.0, 0.0], forward)
    for limbs, first in ((leg_points, "hip"), (arm_points, "shoulder")):
        if len(limbs) != 2:
            continue
        limbs = sorted(limbs, key=lambda p: -float(np.dot(rest[p[first]] - base, left)))
        for side, points in zip("lr", limbs):
            for name, j in points.items():
                found[f"{side}_{name}"] = j
    return found


def _valid(skeleton: Skeleton, points: dict[str, int]) -> dict[str, int]:
    """Points whose structure holds (each below the one it hangs from); others are dropped."""
    parents = skeleton.parent_indices
    chains = [("pelvis", "spine", "chest", "neck", "head")]
    for s in "lr":
        chains += [("pelvis", f"{s}_hip", f"{s}_knee", f"{s}_ankle", f"{s}_toe"),
                   ("chest", f"{s}_shoulder", f"{s}_elbow", f"{s}_wrist")]
    ok = dict(points)
    for chain in chains:
        for upper, lower in zip(chain, chain[1:]):
            if upper in ok and lower in ok and (ok[upper] == ok[lower] or not _is_ancestor(parents, ok[upper], ok[lower])):
                del ok[lower]
    return ok


def applies(skeleton: Skeleton, joint_map: dict | None) -> bool:
    """Whether a user's map is meant for this skeleton: it names at least one of its joints."""
    if not joint_map:
        return False
    names = {j.name for j in skeleton.joints}
    return any(v in names for v in joint_map.values())


def map_rig(skeleton: Skeleton, joint_map: dict | None = None) -> Rig:
    """The canonical points of ``skeleton``: by the user's map (when it names joints of this
    skeleton: then every joint it names must exist), then by name, then by topology.

    Raises
    ------
    SkeletonMismatchError
        When a point is found by none of the rules: names it and lists the joints.
    """
    return _map_rig(skeleton, _frozen(joint_map))


def _frozen(joint_map: dict | None):
    return tuple(sorted((joint_map or {}).items()))


@lru_cache(maxsize=256)
def _map_rig(skeleton: Skeleton, frozen_map: tuple) -> Rig:
    joint_map = dict(frozen_map)
    names = [j.name for j in skeleton.joints]
    joints: dict[str, int] = {}
    how: dict[str, str] = {}
    if applies(skeleton, joint_map):
        for point, joint in joint_map.items():
            if joint not in names:
                raise SkeletonMismatchError(
                    f"the joint map names joint {joint!r} for point {point!r}, but skeleton {skeleton.name!r}"
                    f" has no such joint; its joints: {', '.join(names)}")
            joints[point], how[point] = names.index(joint), MAP
    named = _valid(skeleton, {**_by_name(skeleton), **joints})
    for point, j in named.items():
        if point not in joints:
            joints[point], how[point] = j, NAME
    missing = [p for p in POINTS if p not in joints]
    if missing:
        shaped = _valid(skeleton, {**_by_topology(skeleton, joints.get("pelvis")), **joints})
        for point in missing:
            if point in shaped:
                joints[point], how[point] = shaped[point], TOPOLOGY
    missing = [p for p in POINTS if p not in joints]
    if missing:
        raise SkeletonMismatchError(
            f"skeleton {skeleton.name!r}: cannot find the body point(s) {', '.join(missing)} by name or"
            f" by topology (give a --joint-map, docs/rigs.md); its joints: {', '.join(names)}")
    rest = rest_positions(skeleton)
    legs = [float(np.linalg.norm(rest[joints[f"{s}_knee"]] - rest[joints[f"{s}_hip"]])
                  + np.linalg.norm(rest[joints[f"{s}_ankle"]] - rest[joints[f"{s}_knee"]])) for s in "lr"]
    size = float(np.mean(legs))
    if not size > 1e-9:
        raise SkeletonMismatchError(f"skeleton {skeleton.name!r}: its legs have no length in the rest pose"
                                    " (hip, knee and ankle at one place); the body size is undefined")
    return Rig(skeleton, joints, how, size)


def load_joint_map(path: str | Path | None) -> dict | None:
    """A user's joint map: a TOML file of ``point = "joint name"`` lines (points:
    :data:`POINTS`, e.g. ``l_knee = "Bone.012"``); None for no file."""
    if path is None or path == "":
        return None
    data = read_toml_file(path, "joint map")
    if isinstance(data.get("joints"), dict) and len(data) == 1:
        data = data["joints"]
    out = {}
    for point, joint in data.items():
        if point not in POINTS:
            raise ConfigError(f"{path}: unknown body point {point!r}; valid: {', '.join(POINTS)}")
        if not isinstance(joint, str) or not joint:
            raise ConfigError(f"{path}: point {point!r} must name a joint (a string), got {joint!r}")
        out[point] = joint
    return out


# -- the rig-free feature ---------------------------------------------------------------------------

def canonical_positions(skeleton: Skeleton, angles_deg: np.ndarray, joint_map: dict | None = None,
                        rig: Rig | None = None) -> np.ndarray:
    """World positions of every canonical point (frames, len(POINTS), 3), the pelvis at the
    origin, the heading removed (the hips' line faces +X: forward is +Z), divided by the
    body size."""
    rig = rig or map_rig(skeleton, joint_map)
    world = skeleton.forward_kinematics(np.asarray(angles_deg, dtype=np.float64))
    points = world[:, [rig.joints[p] for p in POINTS]]
    points = points - points[:, :1]
    lateral = points[:, POINTS.index("l_hip")] - points[:, POINTS.index("r_hip")]
    forward = np.cross(lateral, [0.0, 1.0, 0.0])
    heading = np.arctan2(forward[:, 0], forward[:, 2])
    turn = axis_rotation("Y", -np.degrees(heading))
    points = np.einsum("fij,fpj->fpi", turn, points)
    return points / rig.body_size


def canonical_vectors(motion, scale: float = 1.0) -> np.ndarray:
    """The ``canonical`` state vectors of a motion: (keyframes, 3 x 18), the points other than
    the pelvis; the motion's own user map (``motion.meta["joint_map"]``) is used when set."""
    points = canonical_positions(motion.skeleton, motion.angles_deg, motion.meta.get("joint_map"))
    return points[:, 1:].reshape(len(points), -1) * scale


def column_names() -> list[str]:
    return [f"{p}.{a}" for p in FEATURE_POINTS for a in "xyz"]


# -- the user's map on a motion ----------------------------------------------------------------------

def with_joint_map(motion, joint_map: str | Path | dict | None):
    """``motion`` with ``joint_map`` (a mapping, or a TOML file's path) in its meta, unless it
    has one already or the map is not meant for its skeleton (:func:`applies`)."""
    if not joint_map or motion is None or not hasattr(motion, "meta") or motion.meta.get("joint_map"):
        return motion
    mapping = load_joint_map(joint_map) if isinstance(joint_map, (str, Path)) else dict(joint_map)
    if not applies(motion.skeleton, mapping):
        return motion
    from dataclasses import replace
    return replace(motion, meta={**motion.meta, "joint_map": mapping})


def describe_rig(skeleton: Skeleton, joint_map: dict | None = None) -> dict:
    """What ``biped rig`` shows: :meth:`Rig.to_dict` plus the joint count and the joints
    passed through (mapped onto no point)."""
    rig = map_rig(skeleton, joint_map)
    found = rig.to_dict()
    found["joints"] = len(skeleton.joints)
    mapped = {rig.joints[p] for p in POINTS}
    found["passed_through"] = [j.name for k, j in enumerate(skeleton.joints) if k not in mapped]
    return found


# -- drawing -------------------------------------------------------------------------------------

_POINT_PARENT = {child: parent for parent, child in BONES}
_REST = {"spine": (0, 12, 0), "chest": (0, 18, 0), "neck": (0, 16, 0), "head": (0, 10, 0),
         "shoulder": (19, 16, 0), "elbow": (0, -28, 0), "wrist": (0, -25, 0),
         "hip": (9, -6, 0), "knee": (0, -42, 0), "ankle": (0, -41, 0), "toe": (0, -5, 14)}


@lru_cache(maxsize=1)
def canonical_skeleton() -> Skeleton:
    """The canonical body as a skeleton (joints :data:`POINTS`, bones :data:`BONES`, mirror
    image offsets in leg lengths): what the renderer draws ``canonical`` state vectors on."""
    joints = [Joint("pelvis", None, "XYZ")]
    for point in POINTS[1:]:
        side, _, base = point.rpartition("_") if point[:2] in ("l_", "r_") else ("", "", point)
        x, y, z = _REST[base]
        sign = -1.0 if side == "r" else 1.0
        joints.append(Joint(point, _POINT_PARENT[point], "", (sign * x / 83.0, y / 83.0, z / 83.0)))
    return Skeleton("canonical-body", tuple(joints))


def rig_sides(skeleton: Skeleton) -> list[str] | None:
    """Per joint ``"left"``, ``"right"`` or ``"centre"`` through the rig's mapping, or None
    when the skeleton cannot be mapped (the renderer then guesses from mirror offsets)."""
    if skeleton.name == "canonical-body":
        return ["left" if p.startswith("l_") else "right" if p.startswith("r_") else "centre" for p in POINTS]
    try:
        return map_rig(skeleton).side_of()
    except Exception:  # noqa: BLE001 - drawing falls back to its own rule
        return None
