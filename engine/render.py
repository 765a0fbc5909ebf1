"""Stick figures of motions: a PNG strip of keyframes, an animated GIF, and the query sheet.

People choose clips by looking at them, so a motion is drawn from what the database compares:
its state vectors, turned back into joint positions by forward kinematics from the skeleton's
offsets (:class:`StickMotion`). A motion read from a file or generated is drawn from its
``angles`` state vectors; a stored motion from the state vectors stored with it, whatever
their feature kind (``angles``, ``expmap`` or ``positions``).

What the pictures show, and why:

* **Side view.** Y is up. Global heading is not part of a pose (docs/concepts.md), so every
  figure is turned to face right: the screen shows the forward axis (Z) left to right and Y
  upwards, seen from the character's right side. Right limbs (near) are drawn red over the
  trunk, left limbs (far) blue behind it.
* **In place, on the ground.** Global translation is not part of a pose either, so a figure
  walks on the spot, like on a treadmill: every pose is lifted or lowered so that its lowest
  joint touches the ground line, and it is centred on its pelvis.
* **One scale.** All poses of a picture share one scale (pixels per centimetre), the query
  sheet included, so a long stride looks long and a small character small.
* A strip shows up to ``frames`` keyframes, evenly chosen; a GIF plays the motion at a fixed
  frame rate, interpolating the state vectors linearly between keyframes (the state vectors
  are continuous in time, so this is the motion the codebook was made from).

matplotlib is an optional dependency (the ``plot`` extra); without it every drawing function
raises :class:`~engine.errors.MissingDependencyError` saying how to install it.

>>> from engine import synthetic
>>> stick = StickMotion.from_motion(synthetic.generate("walk", 7))
>>> save_strip(stick, "walk.png").width_px > 0              # doctest: +SKIP
True
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Sequence

import numpy as np

from engine.errors import InvalidMotionError, MissingDependencyError, MotionError
from engine.body import Skeleton, axis_rotation, body_of, canonical_skeleton, forward_kinematics, rig_sides, rotation_exp
from engine.features import state_dimension, state_vectors
from engine.settings import FeatureSpec
from engine.motion import Motion

log = logging.getLogger(__name__)

#: What a missing matplotlib tells the user.
INSTALL_HINT = "drawing needs matplotlib: pip install 'biped-retrieval[plot]' (or pip install matplotlib)"

LEFT_COLOUR, RIGHT_COLOUR, CENTRE_COLOUR = "#4a7fc1", "#c8423b", "#2b2b2b"
GROUND_COLOUR = "#8c8c8c"
#: Sibling offsets that are reflections of each other within this share of their distance start two limbs.
_MIRROR_TOLERANCE = 0.1
#: Head circle radius as a share of the figure's height.
_HEAD_SHARE = 0.065
DEFAULT_FRAMES = 12
MAX_FRAMES = 200
MAX_GIF_FRAMES = 450


def require_matplotlib():
    """matplotlib's ``Figure`` class, or :class:`MissingDependencyError` with the install line."""
    try:
        import matplotlib  # noqa: F401
        from matplotlib.figure import Figure
    except ImportError:
        raise MissingDependencyError(INSTALL_HINT) from None
    return Figure


# -- poses ------------------------------------------------------------------------------------

class StickMotion:
    """A motion as joint positions ready to draw.

    Built from a skeleton, a feature kind and one state vector per keyframe (what the database
    stores), so what is drawn is exactly what is compared. Positions are in the *view frame*:
    pelvis at the origin, Y up, the character facing +Z, in the skeleton's units.

    Parameters
    ----------
    skeleton, feature, vectors
        The skeleton (for its offsets), the feature kind the vectors are in, and the vectors,
        shape (keyframes, ``state_dimension(feature, skeleton)``); velocity columns, when the feature
        has them, are ignored, and column weights are divided out.
    times_s
        Keyframe times, strictly increasing.
    name, label
        Shown in the pictures.
    """

    def __init__(self, skeleton: Skeleton, feature: FeatureSpec | dict, vectors: np.ndarray,
                 times_s: np.ndarray, name: str = "", label: str = "") -> None:
        self.feature = feature if isinstance(feature, FeatureSpec) else FeatureSpec.from_dict(feature)
        if self.feature.kind == "canonical":  # rig-free vectors are drawn on the canonical body
            skeleton = canonical_skeleton()
        self.skeleton = skeleton
        if not self.feature.resolved:
            raise InvalidMotionError("an expmap reference still to be fitted cannot be drawn; draw the stored motion")
        self.vectors = np.asarray(vectors, dtype=np.float64)
        self.times_s = np.asarray(times_s, dtype=np.float64)
        self.name, self.label = name, label
        width = state_dimension(self.feature, skeleton)
        if self.vectors.ndim != 2 or self.vectors.shape[0] == 0 or self.vectors.shape[1] != width:
            raise InvalidMotionError(
                f"motion {name!r}: state vectors of shape {self.vectors.shape} do not fit feature"
                f" {self.feature.kind!r} on skeleton {skeleton.name!r} ({width} values per keyframe)")
        if self.times_s.shape != (self.vectors.shape[0],) or np.any(np.diff(self.times_s) <= 0):
            raise InvalidMotionError(f"motion {name!r}: keyframe times must match the vectors and increase")
        weights = np.asarray(self.feature.params.get("column_weights") or [], dtype=np.float64)
        if weights.size:  # undo the per-column scaling; a column weighted 0 is lost and drawn at 0
            self.vectors = np.where(weights > 0, self.vectors / np.where(weights > 0, weights, 1.0), 0.0)
        if self.feature.params.get("velocity_horizon_s"):
            self.vectors = self.vectors[:, : width // 2]  # the pose; the appended velocities are not drawn

    @classmethod
    def from_motion(cls, motion: Motion, spec: FeatureSpec | None = None) -> StickMotion:
        """A motion from a file or the generator, drawn from its ``angles`` state vectors
        (or those of ``spec``: a query sheet draws the query like its hits)."""
        spec = spec or FeatureSpec("angles")
        return cls(motion.skeleton, spec, state_vectors(motion, spec), motion.times_s, motion.name, motion.label)

    @classmethod
    def from_stored(cls, stored) -> StickMotion:
        """A stored motion (:meth:`engine.database.MotionDatabase.get`), from its stored vectors."""
        record = stored.record
        return cls(record.skeleton, record.feature, record.state_vectors, record.times_s, record.name, record.label)

    @property
    def n_keyframes(self) -> int:
        return int(self.vectors.shape[0])

    def between(self, start_s: float | None, end_s: float | None) -> StickMotion:
        """The keyframes from ``start_s`` to ``end_s`` (``biped render --from --to``,
        a segment hit on the query sheet); a range that is reversed, outside the motion or holds
        no keyframe is an InvalidMotionError."""
        from engine.segments.windows import keyframe_range

        if start_s is None and end_s is None:
            return self
        rows = keyframe_range(self.times_s, start_s, end_s, f"motion {self.name!r}")
        part = object.__new__(StickMotion)
        part.__dict__.update(self.__dict__)
        part.vectors, part.times_s = self.vectors[rows], self.times_s[rows]
        return part

    # -- geometry -------------------------------------------------------------------------------
    def positions(self, times_s: np.ndarray | None = None) -> np.ndarray:
        """Joint positions (frames, joints, 3) in the view frame, at the keyframes or, with
        ``times_s``, at those times (state vectors interpolated linearly). Joints above the
        pelvis (a static root chain) are not part of any pose and are NaN."""
        vectors = self.vectors if times_s is None else self._interpolate(np.asarray(times_s, dtype=np.float64))
        positions, _ = self._forward(vectors)
        return positions @ self._turn.T

    def grounded(self, times_s: np.ndarray | None = None) -> np.ndarray:
        """:meth:`positions` with every pose moved up or down so its lowest joint is at Y = 0."""
        positions = self.positions(times_s)
        return positions - np.array([0.0, 1.0, 0.0]) * np.nanmin(positions[..., 1], axis=1)[:, None, None]

    def _interpolate(self, times: np.ndarray) -> np.ndarray:
        if self.n_keyframes == 1:
            return np.repeat(self.vectors, len(times), axis=0)
        return np.stack([np.interp(times, self.times_s, column) for column in self.vectors.T], axis=1)

    def _forward(self, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Positions from state vectors, and the pelvis' orientation (None for ``positions``)."""
        skeleton, spec = self.skeleton, self.feature
        body = body_of(skeleton)
        frames, joints = vectors.shape[0], len(skeleton.joints)
        below = list(body.below)
        if spec.kind in ("positions", "canonical"):
            positions = np.full((frames, joints, 3), np.nan)
            positions[:, body.pelvis] = 0.0
            positions[:, below] = vectors.reshape(frames, len(below), 3) / spec.params["scale"]
            return positions, None
        if spec.kind == "angles":
            full = np.zeros((frames, skeleton.dof))
            full[:, body.angle_columns] = vectors
            local = skeleton.local_rotations(full)
        else:
            local = np.broadcast_to(np.eye(3), (frames, joints, 3, 3)).copy()
            rotations = rotation_exp(np.radians(vectors.reshape(frames, len(body.rotating), 3)))
            reference = spec.params["reference"]
            for k, j in enumerate(body.rotating):
                if isinstance(reference, dict):
                    rotations[:, k] = rotation_exp(np.radians(reference[skeleton.joints[j].name])) @ rotations[:, k]
                local[:, j] = rotations[:, k]
        _, positions = forward_kinematics(local, skeleton.parent_indices, skeleton.offsets,
                                          start=body.pelvis, joints=below)
        return positions, local[:, body.pelvis]

    @cached_property
    def _turn(self) -> np.ndarray:
        """The constant yaw that makes the pelvis face +Z on average (identity when it does)."""
        _, pelvis = self._forward(self.vectors)
        if pelvis is None:
            return np.eye(3)
        forward = (pelvis @ body_of(self.skeleton).forward).mean(axis=0)
        if math.hypot(forward[0], forward[2]) < 1e-9:
            return np.eye(3)
        return axis_rotation("Y", [-math.degrees(math.atan2(forward[0], forward[2]))])[0]

    @cached_property
    def height(self) -> float:
        """The figure's typical height (median over keyframes of its vertical extent)."""
        y = self.positions()[..., 1]
        return max(float(np.median(np.nanmax(y, axis=1) - np.nanmin(y, axis=1))), 1e-6)

    @cached_property
    def _mean_position(self) -> np.ndarray:
        """Each joint's mean position over the keyframes (zeros for joints not drawn)."""
        body = body_of(self.skeleton)
        drawn = [body.pelvis, *body.below]
        mean = np.zeros((len(self.skeleton.joints), 3))
        mean[drawn] = self.positions()[:, drawn].mean(axis=0)
        return mean

    @cached_property
    def bones(self) -> list[tuple[int, int]]:
        """(parent, child) joint pairs drawn as segments: every joint from the pelvis down."""
        parents = self.skeleton.parent_indices
        return [(int(parents[j]), j) for j in body_of(self.skeleton).below]

    @cached_property
    def sides(self) -> list[str]:
        """``"left"``, ``"right"`` or ``"centre"`` per joint. A limb starts at a joint whose
        offset mirrors a sibling's (same parent, the same vector reflected across one axis:
        the two thighs, the two clavicles); of the pair, the one further along X on average is
        the left (X is the character's left in the view frame). Joints below keep its side.
        A rig the canonical body maps onto takes its sides from the mapping instead."""
        mapped = rig_sides(self.skeleton)
        if mapped is not None:
            return mapped
        mean_x = self._mean_position[:, 0]
        joints = self.skeleton.joints
        parents = self.skeleton.parent_indices
        children: dict[int, list[int]] = {}
        for parent, child in self.bones:
            children.setdefault(parent, []).append(child)
        sides = ["centre"] * len(joints)
        for j in body_of(self.skeleton).below:
            parent = int(parents[j])
            if sides[parent] != "centre":
                sides[j] = sides[parent]
                continue
            mine = np.array(joints[j].offset)
            for k in children[parent]:
                other = np.array(joints[k].offset)
                gap = float(np.linalg.norm(mine - other))
                if k != j and gap > 1e-6 and any(
                        np.linalg.norm(mine - other * flip) < _MIRROR_TOLERANCE * gap for flip in np.eye(3) * -2 + 1):
                    sides[j] = "left" if mean_x[j] > mean_x[k] else "right"
                    break
        return sides

    @cached_property
    def head(self) -> tuple[int, int] | None:
        """(neck, head) joints: the highest mid-plane leaf above the pelvis, or None."""
        body = body_of(self.skeleton)
        has_child = {p for p, _ in self.bones}
        mean_y = self._mean_position[:, 1]
        leaves = [j for j in body.below if j not in has_child and self.sides[j] == "centre" and mean_y[j] > 0]
        if not leaves:
            return None
        head = max(leaves, key=lambda j: mean_y[j])
        return int(self.skeleton.parent_indices[head]), head


def pick_keyframes(count: int, wanted: int) -> np.ndarray:
    """Indices of ``wanted`` keyframes spread evenly over ``count`` (all when fewer)."""
    if wanted >= count:
        return np.arange(count)
    return np.unique(np.round(np.linspace(0, count - 1, wanted)).astype(int))


def _check_frames(frames: int) -> int:
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or not 1 <= frames <= MAX_FRAMES:
        raise MotionError(f"frames must be an integer from 1 to {MAX_FRAMES}, got {frames!r}")
    return int(frames)


# -- drawing ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Picture:
    """A written picture: where, what format, its size in pixels and how many poses it shows."""

    path: str
    format: str
    width_px: int
    height_px: int
    frames: int

    def to_dict(self) -> dict:
        return {"path": self.path, "format": self.format, "width_px": self.width_px,
                "height_px": self.height_px, "frames": self.frames}


@dataclass(frozen=True)
class _Frame:
    """The extent every pose of a picture is fitted into (view-frame units)."""

    slot: float      # horizontal room per pose
    bottom: float    # below the ground line (room for time labels)
    top: float       # above it

    @classmethod
    def around(cls, sticks: Sequence[tuple[StickMotion, np.ndarray]]) -> _Frame:
        """Room for every grounded pose given: (motion, its grounded positions)."""
        height = max(stick.height for stick, _ in sticks)
        reach = max(float(np.nanmax(np.abs(p[..., 2]))) for _, p in sticks)
        top = max(float(np.nanmax(p[..., 1])) for _, p in sticks) + 2.2 * _HEAD_SHARE * height
        return cls(slot=max(2.0 * reach + 0.12 * height, 0.35 * height),
                   bottom=0.12 * height, top=top + 0.04 * height)

    @property
    def tall(self) -> float:
        return self.bottom + self.top


def _draw_poses(ax, stick: StickMotion, poses: np.ndarray, offsets: Sequence[float], linewidth: float,
                names: bool, fontsize: float) -> list:
    """Poses (frames, joints, 3) as segments in the (Z, Y) plane, pose k shifted right by
    ``offsets[k]``: one line collection per side (left behind, right in front) and one for the
    heads, so a strip of many poses draws fast. Returns the artists."""
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.patches import Circle

    shift = np.asarray(offsets, dtype=np.float64)[:, None]
    artists = []
    for order, (side, colour) in enumerate((("left", LEFT_COLOUR), ("centre", CENTRE_COLOUR),
                                            ("right", RIGHT_COLOUR))):
        bones = [(p, c) for p, c in stick.bones if stick.sides[c] == side]
        if not bones:
            continue
        parents, children = [p for p, _ in bones], [c for _, c in bones]
        start = np.stack([poses[:, parents, 2] + shift, poses[:, parents, 1]], axis=-1)
        end = np.stack([poses[:, children, 2] + shift, poses[:, children, 1]], axis=-1)
        segments = np.stack([start, end], axis=-2).reshape(-1, 2, 2)
        lines = LineCollection(segments, colors=colour, linewidths=linewidth, capstyle="round",
                               alpha=0.8 if side == "left" else 1.0, zorder=2 + order)
        ax.add_collection(lines)
        artists.append(lines)
    if stick.head is not None:
        neck, head = stick.head
        radius = _HEAD_SHARE * stick.height
        direction = poses[:, head, 1:][:, ::-1] - poses[:, neck, 1:][:, ::-1]  # (z, y)
        norm = np.linalg.norm(direction, axis=1, keepdims=True)
        step = np.where(norm > 1e-9, direction / np.where(norm > 1e-9, norm, 1.0) * radius * 0.9, [0.0, radius])
        centres = poses[:, head, 1:][:, ::-1] + step + np.hstack([shift, np.zeros_like(shift)])
        heads = PatchCollection([Circle(tuple(c), radius) for c in centres], facecolors="none",
                                edgecolors=CENTRE_COLOUR, linewidths=linewidth, zorder=3)
        ax.add_collection(heads)
        artists.append(heads)
    if names:  # left joints named on the left, the others on the right; _spread_names keeps them apart
        for j in [body_of(stick.skeleton).pelvis] + [child for _, child in stick.bones]:
            left = stick.sides[j] == "left"
            name = stick.skeleton.joints[j].name
            artists.append(ax.text(poses[0, j, 2] + shift[0, 0], poses[0, j, 1], f"{name} " if left else f" {name}",
                                   fontsize=fontsize, color="#555555", zorder=6, va="center",
                                   ha="right" if left else "left", gid=f"joint-name:{'left' if left else 'right'}"))
    return artists


def _spread_names(fig, texts: Sequence) -> None:
    """Move joint names apart vertically so that no two boxes overlap: from the top down, a
    name whose box reaches into one placed above it moves down just below that one (until
    nothing placed is in its way)."""
    placed = []
    names = [t for t in texts if (t.get_gid() or "").startswith("joint-name:")]
    for text in sorted(names, key=lambda t: -t.get_position()[1]):
        for _ in range(len(names)):
            box = text.get_window_extent()
            clash = [p for p in placed if p.x0 < box.x1 and box.x0 < p.x1 and p.y0 < box.y1 and box.y0 < p.y1]
            if not clash:
                break
            drop = box.y1 - min(p.y0 for p in clash) + 1.0  # pixels
            to_data = text.axes.transData.inverted()
            ydrop = to_data.transform((0, drop))[1] - to_data.transform((0, 0))[1]
            x, y = text.get_position()
            text.set_position((x, y - ydrop))
        placed.append(text.get_window_extent())


def _strip_axes(ax, frame: _Frame, count: int) -> None:
    ax.set_xlim(-frame.slot / 2, (count - 0.5) * frame.slot)
    ax.set_ylim(-frame.bottom, frame.top)
    ax.set_axis_off()
    ax.plot([-frame.slot / 2, (count - 0.5) * frame.slot], [0, 0], color=GROUND_COLOUR, linewidth=1.0, zorder=1)


def _draw_strip(ax, stick: StickMotion, poses: np.ndarray, times: np.ndarray, frame: _Frame, row_px: float,
                names: bool) -> None:
    _strip_axes(ax, frame, len(poses))
    linewidth = max(1.0, row_px / 110)
    _draw_poses(ax, stick, poses, [k * frame.slot for k in range(len(poses))], linewidth, names, fontsize=6)
    for k, time in enumerate(times):
        ax.text(k * frame.slot, -frame.bottom * 0.45, f"{time:.2f} s", ha="center", va="center",
                fontsize=7, color="#666666")


def _write(fig, path: Path, fmt: str) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, format=fmt, dpi=fig.dpi)
    except OSError as exc:
        raise MotionError(f"cannot write {path}: {exc.strerror or exc}") from None


def save_strip(stick: StickMotion, path: str | Path, *, frames: int = DEFAULT_FRAMES, names: bool = False,
               height_px: int = 300) -> Picture:
    """A PNG strip of ``frames`` keyframes (evenly chosen; all when the motion has fewer), side
    by side at one scale on a ground line, each labelled with its time.

    The picture is ``height_px`` pixels for the poses plus a 28-pixel title band; its width
    follows from the scale.
    """
    fig, picture = strip_figure(stick, path, frames=frames, names=names, height_px=height_px)
    _write(fig, Path(path), "png")
    return picture


def strip_figure(stick: StickMotion, path: str | Path = "", *, frames: int = DEFAULT_FRAMES, names: bool = False,
                 height_px: int = 300):
    """The figure :func:`save_strip` writes, not yet written, and its :class:`Picture`."""
    figure_class = require_matplotlib()
    frames = _check_frames(frames)
    chosen = pick_keyframes(stick.n_keyframes, frames)
    poses = stick.grounded()[chosen]
    frame = _Frame.around([(stick, poses)])
    scale = height_px / frame.tall
    title_px, pad_px = 28, 10
    width_px = int(round(len(chosen) * frame.slot * scale)) + 2 * pad_px
    total_px = height_px + title_px
    fig = figure_class(figsize=(width_px / 100, total_px / 100), dpi=100)
    ax = fig.add_axes((pad_px / width_px, 0, 1 - 2 * pad_px / width_px, height_px / total_px))
    _draw_strip(ax, stick, poses, stick.times_s[chosen], frame, height_px, names)
    if names:
        _spread_names(fig, ax.texts)
    what = f"{len(chosen)} of {stick.n_keyframes} keyframes" if len(chosen) < stick.n_keyframes \
        else f"{stick.n_keyframes} keyframes"
    duration = float(stick.times_s[-1] - stick.times_s[0])
    fig.text(pad_px / width_px, 1 - 6 / total_px, _title(stick) + f"  ·  {what}, {duration:.2f} s",
             fontsize=9, va="top", ha="left")
    return fig, Picture(str(path), "png", width_px, total_px, len(chosen))


def save_gif(stick: StickMotion, path: str | Path, *, fps: float = 15.0, names: bool = False,
             height_px: int = 240) -> Picture:
    """An animated GIF of the motion at ``fps`` frames a second, state vectors interpolated
    between keyframes; a clip longer than allows at most 450 frames plays at a lower rate."""
    figure_class = require_matplotlib()
    from matplotlib.animation import PillowWriter

    if not (isinstance(fps, (int, float)) and not isinstance(fps, bool) and 0 < fps <= 60):
        raise MotionError(f"fps must be a number in (0, 60], got {fps!r}")
    duration = float(stick.times_s[-1] - stick.times_s[0])
    count = max(1, int(math.floor(duration * fps)) + 1)
    if count > MAX_GIF_FRAMES:
        count = MAX_GIF_FRAMES
        fps = (count - 1) / duration
        log.warning("%s lasts %.1f s: the GIF plays %d frames at %.1f fps", stick.name or "the motion", duration,
                    count, fps)
    times = stick.times_s[0] + np.arange(count) / fps
    poses = stick.grounded(times)
    frame = _Frame.around([(stick, poses)])
    scale = height_px / frame.tall
    title_px = 24
    width_px = max(int(round(frame.slot * scale)), 240)
    # a wide motion keeps its scale: the room beside the pose grows instead
    total_px = height_px + title_px
    fig = figure_class(figsize=(width_px / 100, total_px / 100), dpi=100)
    fig.patch.set_facecolor("white")
    ax = fig.add_axes((0, 0, 1, height_px / total_px))
    half = width_px / scale / 2
    ax.set_xlim(-half, half)
    ax.set_ylim(-frame.bottom, frame.top)
    ax.set_axis_off()
    ax.plot([-half, half], [0, 0], color=GROUND_COLOUR, linewidth=1.0, zorder=1)
    fig.text(6 / width_px, 1 - 5 / total_px, _title(stick), fontsize=8, va="top", ha="left")
    clock = ax.text(half * 0.95, -frame.bottom * 0.45, "", ha="right", va="center", fontsize=7, color="#666666")
    linewidth = max(1.0, height_px / 110)
    writer = PillowWriter(fps=fps)
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        writer.setup(fig, target, dpi=100)
        for pose, time in zip(poses, times):
            artists = _draw_poses(ax, stick, pose[None], [0.0], linewidth, names, fontsize=5)
            clock.set_text(f"{time - times[0]:.2f} s")
            writer.grab_frame()
            for artist in artists:
                artist.remove()
        writer.finish()
    except OSError as exc:
        raise MotionError(f"cannot write {target}: {exc.strerror or exc}") from None
    return Picture(str(path), "gif", width_px, total_px, count)


def _title(stick: StickMotion) -> str:
    from engine.store import shown_text  # a name from a file name that is not UTF-8: \xNN escapes

    name = shown_text(stick.name or "motion")
    return f"{name} ({shown_text(stick.label)})" if stick.label else name


# -- the query sheet ------------------------------------------------------------------------

@dataclass(frozen=True)
class SheetRow:
    """One hit of the query sheet: its rank, id, name, label, distance and poses."""

    rank: int
    id: int
    distance: float
    stick: StickMotion
    segment: tuple[float, float] | None = None
    """Issue 16: the time range of a segment hit (its stick is that stretch); None for a whole motion."""


def save_query_sheet(query: StickMotion, hits: Sequence[SheetRow], path: str | Path, *,
                     frames: int = 6, row_px: int = 150, caption: str = "", total_hits: int | None = None,
                     query_id: int | None = None, query_segment: tuple[float, float] | None = None) -> Picture:
    """The query and its hits in one PNG: one row each, a table of rank, id, name, label and
    distance on the left (the paper's Table 1) and ``frames`` poses of the motion on the right
    (its Figure 8), every row at the same scale. A hit whose label equals the query's is
    marked green, another red. ``total_hits`` (when more hits were found than are shown)
    adds a line saying how many."""
    fig, picture = query_sheet_figure(query, hits, path, frames=frames, row_px=row_px, caption=caption,
                                      total_hits=total_hits, query_id=query_id, query_segment=query_segment)
    _write(fig, Path(path), "png")
    return picture


SHEET_COLUMNS = ("rank", "id", "name", "label", "distance")
NAME_LIMIT = 64
"""Characters of a motion's name the query sheet shows (a longer one ends in an ellipsis)."""


def query_sheet_figure(query: StickMotion, hits: Sequence[SheetRow], path: str | Path = "", *,
                       frames: int = 6, row_px: int = 150, caption: str = "", total_hits: int | None = None,
                       query_id: int | None = None, query_segment: tuple[float, float] | None = None):
    """The figure :func:`save_query_sheet` writes, not yet written, and its :class:`Picture`.
    Every column of the table is as wide as its widest cell (measured as drawn) plus a gap,
    so no label runs into the distance and no name is cut short of :data:`NAME_LIMIT`; each
    table cell's text has the gid ``cell:ROW:COLUMN``."""
    figure_class = require_matplotlib()
    from engine.store import shown_text

    frames = _check_frames(frames)
    rows = [(None, query_id, None, query)] + [(h.rank, h.id, h.distance, h.stick) for h in hits]
    segments = any(h.segment is not None for h in hits)  # segment hits get a column of time ranges
    titles = SHEET_COLUMNS + (("segment",) if segments else ())
    ranges = [_span(query_segment)] + [_span(h.segment) for h in hits]
    chosen = [pick_keyframes(stick.n_keyframes, frames) for *_, stick in rows]
    poses = [stick.grounded()[c] for (*_, stick), c in zip(rows, chosen)]
    frame = _Frame.around([(stick, p) for (*_, stick), p in zip(rows, poses)])
    frame = replace(frame, slot=max(frame.slot, 0.5 * frame.tall))  # a pose is never narrower than half its height
    scale = row_px / frame.tall
    pad_px, header_px, gap_px = 10, 52, 18
    footer_px = 22 if total_hits is not None and total_hits > len(hits) else 0
    strip_px = int(round(frames * frame.slot * scale))
    table = [["query" if rank is None else f"#{rank}", "" if motion_id is None else str(motion_id),
              _shorten(shown_text(stick.name or "-"), NAME_LIMIT), shown_text(stick.label or "-"),
              "" if distance is None else f"{distance:.2f}"] + ([shown] if segments else [])
             for (rank, motion_id, distance, stick), shown in zip(rows, ranges)]
    fig = figure_class(figsize=(1, 1), dpi=100)
    widths = [max(_text_px(fig, title, fontsize=8),
                  *(_text_px(fig, cells[c], fontsize=9, weight=_cell_weight(rank is None, title))
                    for cells, (rank, *_) in zip(table, rows)))
              for c, title in enumerate(titles)]
    lefts = np.concatenate([[0.0], np.cumsum([w + gap_px for w in widths])])
    table_px = int(math.ceil(lefts[-1]))
    caption = shown_text(caption or f"query {query.name}")
    width_px = max(table_px + strip_px + 2 * pad_px, int(math.ceil(_text_px(fig, caption, fontsize=10, weight="bold"))) + 2 * pad_px)
    height_px = header_px + len(rows) * row_px + footer_px
    fig.set_size_inches(width_px / 100, height_px / 100)

    def fx(px: float) -> float:
        return px / width_px

    def fy(px_from_top: float) -> float:
        return 1 - px_from_top / height_px

    fig.text(fx(pad_px), fy(8), caption, fontsize=10, va="top", ha="left", weight="bold")
    # the distance column is right-aligned at its right edge, the others left-aligned
    columns = [(title, (lefts[c] + widths[c]) if title == "distance" else lefts[c], "right" if title == "distance" else "left")
               for c, title in enumerate(titles)]
    for title, x, align in columns:
        fig.text(fx(pad_px + x), fy(header_px - 10), title, fontsize=8, color="#555555", va="center", ha=align)
    for number, ((rank, motion_id, distance, stick), picked, pose, cells) in enumerate(zip(rows, chosen, poses, table)):
        top = header_px + number * row_px
        middle = fy(top + row_px / 2)
        if number:
            fig.add_artist(_hline(fig, fy(top), fx(pad_px), fx(width_px - pad_px)))
        for column, ((title, x, align), cell) in enumerate(zip(columns, cells)):
            colour = "black"
            if title == "label" and rank is not None and query.label and stick.label:
                colour = "#2e7d32" if stick.label == query.label else "#c62828"
            fig.text(fx(pad_px + x), middle, cell, fontsize=9, va="center", ha=align, color=colour,
                     weight=_cell_weight(rank is None, title), gid=f"cell:{number}:{column}")
        ax = fig.add_axes((fx(pad_px + table_px), fy(top + row_px), fx(strip_px), row_px / height_px))
        _draw_strip(ax, stick, pose, stick.times_s[picked] - stick.times_s[0], frame, row_px, False)
    if footer_px:
        fig.text(fx(pad_px), fy(height_px - footer_px / 2), f"showing {len(hits)} of {total_hits} hits",
                 fontsize=8, color="#555555", va="center", ha="left")
    return fig, Picture(str(path), "png", width_px, height_px, len(rows))


def _span(segment: tuple[float, float] | None) -> str:
    """A segment's time range as the sheet shows it ("" for a whole motion)."""
    return "" if segment is None else f"{segment[0]:.2f}-{segment[1]:.2f} s"


def _cell_weight(query_row: bool, column: str) -> str:
    return "bold" if query_row or column == "distance" else "normal"


def _text_px(fig, text: str, *, fontsize: float, weight: str = "normal") -> float:
    """The width in pixels of ``text`` as ``fig`` draws it."""
    if not text:
        return 0.0
    artist = fig.text(0, 0, text, fontsize=fontsize, weight=weight)
    try:
        return float(artist.get_window_extent().width)
    finally:
        artist.remove()


def _hline(fig, y: float, x0: float, x1: float):
    from matplotlib.lines import Line2D

    return Line2D([x0, x1], [y, y], transform=fig.transFigure, color="#dddddd", linewidth=0.8)


def _shorten(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"
