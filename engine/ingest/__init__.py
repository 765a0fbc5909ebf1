"""From motion files to stored motions: format detection, keyframes, labels, duplicates.

* :func:`read_motion_file` reads one file, once, into a :class:`LoadedFile`: the clip, the
  SHA-256 of the file's bytes (the bytes parsed), and the key times when the file gives sparse
  keys (Milkshape). The format is told by the content
  (:func:`engine.formats.detect.detect_format`), whatever the file is called.
* :func:`motion_from_clip` turns a clip into a :class:`~engine.motion.Motion`: the file's
  joints with their rotation channels as DOF (position channels are not DOF), at the
  keyframes chosen by :mod:`engine.features.keyframes` (sparse clips keep their keys).
* :func:`ingest_files` adds many files to a database, one transaction per file: a file that
  fails is reported with its reason and the others go on; a file whose bytes are already
  stored (same SHA-256) is skipped as a duplicate before it is even parsed.
* Issue 18: :func:`encode_file` is one file's work (parse, keyframes, state vectors,
  codebook), which needs no database; :mod:`engine.ingest.pools` runs it in this process, in
  worker processes or on Ray, while :func:`ingest_files`, the one writer, commits in input
  order (docs/scaling.md).
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import signal
import threading
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from engine.body.rotations import matrices_to_euler_deg
from engine.body.skeleton import Skeleton
from engine.errors import CorruptDatabaseError, DatabaseReadOnlyError, DuplicateMotionError, FormatError, MotionError
from engine.features import state_vectors
from engine.settings import FeatureSpec, KeyframeSpec
from engine.features import trajectory
from engine.features.keyframes import select_keyframes
from engine.threads import limited
from engine.formats.asfamc import read_asfamc
from engine.formats.bvh import parse_bvh
from engine.formats.clip import Clip
from engine.formats.detect import MOTION_SUFFIXES, detect_format
from engine.formats.files import DEFAULT_MAX_BYTES, read_limited
from engine.formats.milkshape import keyframe_times, milkshape_to_clip, parse_milkshape, sample_pose
from engine.motion import Motion

log = logging.getLogger(__name__)


# -- files -------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class LoadedFile:
    """One motion file as read: the dense clip, the format, the SHA-256 of its bytes, and
    the times (seconds from the first frame) of its keys when the file gives sparse keys."""

    clip: Clip
    format: str
    sha256: str
    key_times_s: np.ndarray | None = None
    key_rotations_deg: np.ndarray | None = None


def read_motion_file(path: str | os.PathLike, *, max_bytes: int = DEFAULT_MAX_BYTES,
                     data: bytes | None = None, amc_fps: float | None = None) -> LoadedFile:
    """Read a BVH, Milkshape 3D ASCII or AMC file, the format told by its content. The file is
    read once: the bytes hashed (``sha256``) are the bytes parsed. ``data``: the file's bytes
    when already read. An AMC motion is read with the ``.asf`` beside it
    (:func:`engine.formats.asfamc.find_asf`) at ``amc_fps`` (default 120, CMU's); an ASF
    alone is a skeleton without motion, an error.

    Milkshape files give keys: when some frame between the first and the last key has no
    key, the file is *sparse* and its keys (the union of all bones' key times) are kept as
    the keyframes; otherwise it is dense like BVH and keyframes are selected.
    """
    path = Path(path)
    if data is None:
        data = read_limited(path, max_bytes)
    digest = hashlib.sha256(data).hexdigest()
    kind = detect_format(data, path.name)
    if kind == "bvh":
        return LoadedFile(parse_bvh(data, path.name, source=str(path)), kind, digest)
    if kind == "asf":
        raise FormatError(f"{path.name}: an ASF file is a skeleton without motion; add its .amc motions"
                          " (each finds its .asf beside it)")
    if kind == "amc":
        return LoadedFile(read_asfamc(path, data=data, fps=amc_fps, max_bytes=max_bytes), kind, digest)
    model = parse_milkshape(data, path.name, source=str(path))
    clip = milkshape_to_clip(model)
    keys = keyframe_times(model)
    if len(keys) >= 1 and not (len(keys) >= 2 and np.allclose(np.diff(keys), 1.0)):
        start = float(clip.times_s[0])
        pose = sample_pose(model, keys)
        order = [model.bone_names.index(j.name) for j in clip.skeleton.joints]
        axes = clip.skeleton.joints[0].axes
        angles = matrices_to_euler_deg(pose.rotations[:, order], axes).reshape(len(keys), -1)
        # Milkshape key times are frame numbers from 1 at 30 fps, as milkshape_to_clip reads them
        times = (keys - 1.0) * clip.frame_time_s - start
        return LoadedFile(clip, kind, digest, times, angles)
    return LoadedFile(clip, kind, digest)


# -- clip -> motion ------------------------------------------------------------------------------

def layout_name(skeleton: Skeleton) -> str:
    """A skeleton name made from its layout, so files with the same joints share one."""
    return f"{skeleton.joints[0].name}-{len(skeleton.joints)}j-{skeleton.layout_hash[:8]}"


def motion_from_clip(clip: Clip, *, keyframes: KeyframeSpec | None = None, feature: FeatureSpec | None = None,
                     key_times_s: np.ndarray | None = None, key_rotations_deg: np.ndarray | None = None,
                     name: str | None = None, label: str = "", source: str | None = None) -> Motion:
    """A :class:`~engine.motion.Motion` from a clip.

    Parameters
    ----------
    clip
        What a reader returned. Its skeleton is kept (joints, rotation channels as axes,
        offsets) under a name made from its layout; of the translations only the pelvis'
        world position is kept (``Motion.pelvis_positions``, for the trajectory block: every
        feature kind removes the rest).
    keyframes
        How to pick keyframes from the dense frames (default: fixed step,
        :data:`engine.features.keyframes.DEFAULT_STEP_S`). ``adaptive`` measures pose change in the
        space of ``feature``.
    feature
        The feature kind the motion will be compared in (used by the adaptive rule only).
    key_times_s, key_rotations_deg
        Sparse keys given by the file: they become the keyframes, and no selection is made.
    name, label, source
        Stored with the motion; name and source default to the clip's.
    """
    keyframes = keyframes or KeyframeSpec()
    skeleton = Skeleton(layout_name(clip.skeleton), clip.skeleton.joints)
    meta = {"frames": clip.n_frames, "frame_time_s": clip.frame_time_s}
    common = dict(name=clip.name if name is None else name, label=label,
                  source=clip.source if source is None else source)
    pelvis = trajectory.pelvis_world_positions(clip)  # issue 13: the pelvis' travel, wherever the chain carries it
    if key_times_s is not None:
        meta["keyframes"] = "file"
        key_times = np.asarray(key_times_s, dtype=np.float64)
        return Motion(skeleton=skeleton, times_s=key_times, angles_deg=key_rotations_deg, meta=meta,
                      pelvis_positions=trajectory.sample_positions(pelvis, clip.times_s, key_times), **common)
    poses = None
    if keyframes.rule == "adaptive" and clip.n_frames > 2:
        dense = Motion(skeleton=skeleton, times_s=clip.times_s, angles_deg=clip.rotations_deg)
        feature = feature or FeatureSpec()
        poses = state_vectors(dense, feature if feature.resolved else FeatureSpec(feature.kind))
    frames = select_keyframes(clip.n_frames, clip.frame_time_s, keyframes, poses)
    meta["keyframes"] = keyframes.to_dict()
    return Motion(skeleton=skeleton, times_s=clip.times_s[frames], angles_deg=clip.rotations_deg[frames],
                  meta=meta, pelvis_positions=pelvis[frames], **common)


def load_motion(path: str | os.PathLike, *, keyframes: KeyframeSpec | None = None,
                feature: FeatureSpec | None = None, label: str = "",
                amc_fps: float | None = None) -> tuple[Motion, str]:
    """Read a file and make its motion; returns the motion and the file's SHA-256."""
    loaded = read_motion_file(path, amc_fps=amc_fps)
    motion = motion_from_clip(loaded.clip, keyframes=keyframes, feature=feature, key_times_s=loaded.key_times_s,
                              key_rotations_deg=loaded.key_rotations_deg, label=label, source=str(path))
    return motion, loaded.sha256


# -- labels and paths ----------------------------------------------------------------------------

def compile_pattern(pattern: str, flag: str = "--label-pattern") -> re.Pattern:
    """A regular expression with at least one group, or a clear error."""
    try:
        compiled = re.compile(pattern)
    except re.error as exc:
        raise MotionError(f"{flag} {pattern!r} is not a valid regular expression: {exc}") from None
    if compiled.groups < 1:
        raise MotionError(f"{flag} {pattern!r} needs a group in parentheses: the label is the first group's match")
    return compiled


def label_from_name(path: str | os.PathLike, pattern: re.Pattern, flag: str = "--label-pattern") -> str:
    """The first group of ``pattern`` searched in the file's name; no match is an error."""
    name = Path(path).name
    match = pattern.search(name)
    if match is None or match.group(1) is None:
        raise FormatError(f"{name}: the file name does not match {flag} {pattern.pattern!r}")
    return match.group(1)


def expand_paths(arguments: Iterable[str | os.PathLike]) -> list[Path]:
    """Files named by the arguments: a file as it is, a folder as its ``.bvh``, ``.txt`` and
    ``.amc`` files (recursively, sorted), a glob pattern that names no file (quoted, so the shell did
    not expand it) as its matches. Order is kept; repeats are dropped."""
    return [path for path, _ in expand_paths_found(arguments)]


def expand_paths_found(arguments: Iterable[str | os.PathLike]) -> list[tuple[Path, bool]]:
    """:func:`expand_paths` with, for each file, whether it was found in a folder (or by a
    glob pattern) rather than named: such a file that is no motion file is skipped, not failed."""
    import glob

    seen: set[str] = set()
    out: list[tuple[Path, bool]] = []

    def take(path: Path, found: bool = False) -> None:
        key = os.path.abspath(path)
        if key not in seen:
            seen.add(key)
            out.append((path, found))

    for argument in arguments:
        path = Path(argument)
        if path.is_dir():
            for found in sorted(p for p in path.rglob("*") if p.is_file() and p.suffix.lower() in MOTION_SUFFIXES):
                take(found, True)
        elif not path.exists() and glob.has_magic(str(argument)):
            matches = sorted(glob.glob(str(argument), recursive=True))
            if not matches:
                take(path)  # reported as missing
            for match in matches:
                take(Path(match), True)
        else:
            take(path)
    return out


def _is_motion(data: bytes, path: str | os.PathLike) -> bool:
    """Whether the content is one of the motion formats (an ASF skeleton counts: it is named)."""
    try:
        detect_format(data, Path(path).name)
    except FormatError:
        return False
    return True


# -- many files into a database --------------------------------------------------------------------

@dataclass
class IngestReport:
    """What :func:`ingest_files` did: ids added, files skipped as duplicates (with the id
    they duplicate) and files that failed (with the reason, one line each)."""

    added: list[tuple[str, int]] = field(default_factory=list)
    duplicates: list[tuple[str, int]] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    not_motion: list[str] = field(default_factory=list)
    """Files found in a folder (or by a pattern) whose content is no motion format: skipped."""

    @property
    def ids(self) -> list[int]:
        return [motion_id for _, motion_id in self.added]

    def summary(self) -> str:
        return f"added {len(self.added)}, skipped {len(self.duplicates)} duplicates, failed {len(self.failed)}"

    def notes(self) -> list[str]:
        """One line per duplicate (naming the file and the stored motion), and one for the
        files that are no motion files."""
        lines = [f"{file}: same bytes as stored motion {motion_id}; skipped as a duplicate"
                 for file, motion_id in self.duplicates]
        if self.not_motion:
            shown = ", ".join(self.not_motion[:5]) + (", ..." if len(self.not_motion) > 5 else "")
            lines.append(f"skipped {len(self.not_motion)} file(s) that are not motion files ({shown})")
        return lines

    def to_dict(self) -> dict:
        return {"added": len(self.added), "skipped_duplicates": len(self.duplicates),
                "duplicates": [{"file": f, "id": i} for f, i in self.duplicates],
                "skipped_not_motion": list(self.not_motion),
                "failed": [{"file": f, "error": e} for f, e in self.failed], "ids": self.ids}


def failure_line(path: str | os.PathLike, error: BaseException) -> str:
    """``"PATH line N: reason"`` for a reader's message (which names the file by its base
    name), else ``"PATH: reason"``."""
    from engine.store import shown_text

    text = shown_text(str(error))
    name = shown_text(Path(path).name)
    shown = shown_text(str(path))
    if not isinstance(error, MotionError):  # a failure of ours, not of the file: say what it was
        text = f"internal error ({type(error).__name__}: {text or 'no message'})"
    if text.startswith(name + " line ") or text.startswith(name + ":"):
        return f"{shown}{text[len(name):]}"
    return f"{shown}: {text}"


class IngestInterrupted(KeyboardInterrupt):
    """Issue 18: Ctrl-C (SIGINT) stopped an ingest between two files. Every file committed
    before it is stored whole and listed in :attr:`report`; nothing of the others is."""

    def __init__(self, report: IngestReport, not_added: int) -> None:
        super().__init__(f"interrupted after {len(report.added)} motion(s) were added")
        self.report = report
        self.not_added = not_added
        """Files of the run that were neither added nor reported (duplicate, failed, skipped)."""


@dataclass(frozen=True)
class FileWork:
    """What turns one file into a store record, besides the file: the label rule, the
    keyframe rule, the database's settings and layout as they are when the work is handed
    out. A record depends on these and the file's bytes alone (the quantizer's seed is the
    recipe's ``quantizer.seed``), so it is the same whichever process makes it."""

    label: str | None
    pattern: re.Pattern | None
    keyframes: KeyframeSpec
    settings: object
    """The database's :class:`~engine.settings.Settings`."""
    stored: object
    """The database's :class:`~engine.store.Layout` (None while it is empty)."""
    preset: str | None
    amc_fps: float | None


@dataclass(frozen=True)
class FileTask:
    """One file's work: its path as given, the bytes read (and hashed) by the parent, and
    whether it was found in a folder rather than named."""

    path: str | os.PathLike
    data: bytes
    digest: str
    found: bool
    work: FileWork


@dataclass(frozen=True)
class Encoded:
    """What the work on one file gave: a record to store (with its layout and feature), a
    failure line, or "not a motion file" (a file found in a folder)."""

    records: list | None = None
    layout: object = None
    feature: FeatureSpec | None = None
    failure: str | None = None
    not_motion: bool = False


def encode_file(task: FileTask) -> Encoded:
    """Read, keyframe and quantize one file, wherever it runs (this process, a worker, a Ray
    task). Every error is the file's own failure line (:func:`failure_line`)."""
    from engine.database import encoding

    work = task.work
    try:
        if task.found and not _is_motion(task.data, task.path):
            return Encoded(not_motion=True)
        motion_label = label_from_name(task.path, work.pattern) if work.pattern is not None else (work.label or "")
        loaded = read_motion_file(task.path, data=task.data, amc_fps=work.amc_fps)
        motion = motion_from_clip(loaded.clip, keyframes=work.keyframes,
                                  feature=encoding.feature_of(work.settings, work.stored),
                                  key_times_s=loaded.key_times_s, key_rotations_deg=loaded.key_rotations_deg,
                                  label=motion_label, source=str(task.path))
        motion = encoding.joint_mapped(motion, work.settings)
        records, layout, feature = encoding.encode([motion], [task.digest], work.settings, work.stored, work.preset)
        return Encoded(records, layout, feature)
    except Exception as exc:  # noqa: BLE001 - one file's failure must cost no other file
        return Encoded(failure=failure_line(task.path, exc))


READ_AHEAD_BYTES = DEFAULT_MAX_BYTES
"""How many bytes of files handed to workers and not yet committed a parallel ingest holds
before it waits for the oldest rather than read the next: the size limit of one file, so the
read-ahead at most doubles what a serial ingest holds. Files of a few MB make that hundreds of
files, so that while the writer waits for one long file the other workers go on with the
files behind it (the shared BVH files range over 80x in size; one takes half their work)."""


@dataclass
class _Pending:
    """A file between reading and committing: decided already (``decided``), or a ticket of
    the pool doing its work."""

    path: str | os.PathLike
    shown: str
    digest: str | None = None
    decided: Encoded | None = None
    duplicate_of: int | None = None
    pool: object = None
    ticket: int = 0
    pool_layout: object = None
    """The database's layout the file was handed out for (None: empty)."""
    size: int = 0
    """The file's bytes held while a worker has them (0 when the work runs here)."""
    kept: bytes | None = None
    """The file's bytes, held for the database when ``store.keep_files`` is on (issue 17)."""


@contextmanager
def _interrupts_held():
    """SIGINT held back while one file is committed (store and index), so that Ctrl-C stops
    an ingest between two files; a held signal is raised right after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda number, frame: held.append(number))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if held and callable(previous):
            previous(signal.SIGINT, None)


@limited  # issue 15: one BLAS thread by default ($BIPED_THREADS for more)
def ingest_files(db, paths: Sequence[str | os.PathLike], *, label: str | None = None,
                 label_pattern: str | re.Pattern | None = None, keyframes: KeyframeSpec | None = None,
                 progress: Callable[[int], None] | None = None,
                 on_failure: Callable[[str], None] | None = None,
                 amc_fps: float | None = None, found_in_folder: Iterable[str | os.PathLike] = (),
                 workers: int = 1, pool=None) -> IngestReport:
    """Add motion files to ``db`` (a :class:`~engine.database.MotionDatabase`).

    Each file is its own transaction: read the bytes, skip it if a motion with the same
    SHA-256 is stored, detect the format, parse, pick keyframes, quantize, store. Any error
    (bad file, label pattern that does not match, skeleton or feature that differs from the
    database's, even an internal error, named by its type) fails that file only; nothing of it
    is stored. ``on_failure`` gets each failure line as it happens. A database that cannot
    take any file (read-only, damaged) stops the run with its error instead. A file is shown
    (report, lines) with :func:`~engine.store.shown_text`; its source path is stored as given.

    Issue 18: the parsing, keyframes, state vectors and codebooks of the files can run in
    ``workers`` local processes (:class:`~engine.ingest.pools.ProcessPool`) or in a given
    ``pool`` (:class:`~engine.ingest.pools.RayPool`, say; left open for its owner). This
    process still reads and hashes every file, and alone commits, file by file in input
    order, so the database is the one a serial ingest makes: the same ids, bit-identical
    codebooks and state vectors, the same duplicates and failures. Until the database holds a
    motion, files are encoded here, one at a time: the first motion fixes the layout and
    feature every later file is encoded for. Ctrl-C (SIGINT) stops between two commits and
    raises :class:`IngestInterrupted` with the report of what was stored; the pool is
    terminated.

    Parameters
    ----------
    label, label_pattern
        A fixed label for every file, or a regular expression whose first group, searched
        in the file's name, is the label (a name that does not match fails that file).
    keyframes
        Keyframe rule for dense files (default: ``db.settings.keyframes``).
    amc_fps
        Frame rate of AMC motions, which do not carry one (default 120, CMU's).
    found_in_folder
        Paths that were found in a folder or by a pattern, not named: one whose content is no
        motion format (a README) is skipped (:attr:`IngestReport.not_motion`), not failed.
    workers
        Local worker processes (1: everything in this process, the serial path).
    pool
        A pool of :mod:`engine.ingest.pools` to use instead of ``workers``.
    """
    from engine.ingest.pools import InlinePool, ProcessPool, check_workers
    from engine.store import shown_text

    if label is not None and label_pattern is not None:
        raise MotionError("give a label or a label pattern, not both")
    check_workers(workers)
    pattern = compile_pattern(label_pattern) if isinstance(label_pattern, str) else label_pattern
    keyframes = keyframes or db.settings.keyframes
    report = IngestReport()
    found = {os.path.abspath(p) for p in found_in_folder}
    paths = list(paths)
    inline = InlinePool()
    owned = None  # the process pool made here (closed here)
    waiting: deque[_Pending] = deque()
    work: FileWork | None = None
    done = 0

    def file_work() -> FileWork:
        return FileWork(label, pattern, keyframes, db.settings, db.store.layout(), db.store.meta("preset"), amc_fps)

    def fail(item: _Pending, line: str) -> None:
        report.failed.append((item.shown, line))
        if on_failure:
            on_failure(line)

    def commit(item: _Pending) -> None:
        """Settle one file, in input order: a duplicate, a failure, skipped, or stored."""
        nonlocal done
        try:
            outcome = item.decided or item.pool.result(item.ticket)
        except Exception as exc:  # noqa: BLE001 - its worker died (WorkerDiedError), say: this file fails alone
            outcome = Encoded(failure=failure_line(item.path, exc))
        with _interrupts_held():
            try:
                existing = item.duplicate_of
                if existing is None and item.digest is not None:
                    existing = db.find(content_hash=item.digest)  # the same bytes earlier in this run
                if existing is not None:
                    report.duplicates.append((item.shown, existing))
                elif outcome.not_motion:
                    report.not_motion.append(item.shown)
                elif outcome.failure is not None:
                    fail(item, outcome.failure)
                else:
                    records = outcome.records if item.kept is None else \
                        [replace(record, source_bytes=item.kept) for record in outcome.records]
                    try:
                        stored = db.add_encoded(records, outcome.layout, outcome.feature, item.pool_layout)
                        report.added.append((item.shown, stored[0]))
                    except DuplicateMotionError as exc:  # another writer stored the same bytes since the look-up
                        report.duplicates.append((item.shown, exc.motion_id))
            except (DatabaseReadOnlyError, CorruptDatabaseError):
                raise  # no file can be stored: one line for the run, not one per file
            except Exception as exc:  # noqa: BLE001 - one file's failure must cost no other file
                fail(item, failure_line(item.path, exc))
            done += 1
            if progress:
                progress(1)

    def settle(reading: bool) -> None:
        """Commit the files whose results are in, oldest first; when the oldest is still being
        worked on, wait for it, unless ``reading`` (files are left) and a worker wants the next
        file, within :data:`READ_AHEAD_BYTES`."""
        while waiting:
            head = waiting[0]
            if head.decided is not None or head.pool.ready(head.ticket):
                commit(waiting.popleft())
                continue
            if reading and held() < READ_AHEAD_BYTES and head.pool.wants_work():
                return
            head.pool.wait_any()

    def held() -> int:
        return sum(item.size for item in waiting)

    fixed = False  # the database holds a motion: layout and feature are fixed for the run
    try:
        for position, path in enumerate(paths):
            item = _Pending(path, shown_text(str(path)))
            data = b""
            try:
                data = read_limited(path)
                item.digest = hashlib.sha256(data).hexdigest()
                item.duplicate_of = db.find(content_hash=item.digest)
                if db.settings.keep_files and item.duplicate_of is None:
                    item.kept = data  # issue 17: store.keep_files
            except (DatabaseReadOnlyError, CorruptDatabaseError):
                raise
            except Exception as exc:  # noqa: BLE001 - a file that cannot be read fails alone
                item.decided = Encoded(failure=failure_line(path, exc))
            if item.decided is None and item.duplicate_of is not None:
                item.decided = Encoded()
            if item.decided is None:
                fixed = fixed or len(db) > 0
                if not fixed:  # the first motion fixes layout and feature: until then, here, one at a time
                    settle(reading=False)
                    item.pool, item.pool_layout = inline, None
                else:
                    if work is None:
                        work = file_work()
                    if pool is None and owned is None and workers > 1 and len(paths) - position > 1:
                        owned = ProcessPool(min(workers, len(paths) - position))
                    item.pool = pool or owned or inline
                    item.pool_layout = work.stored
                    item.size = 0 if item.pool is inline else len(data)
                item.ticket = item.pool.submit(encode_file, FileTask(path, data, item.digest,
                                                                     os.path.abspath(path) in found,
                                                                     work if fixed else file_work()))
            waiting.append(item)
            settle(reading=position + 1 < len(paths))
    except KeyboardInterrupt:
        for running in (owned, pool):
            if running is not None:
                running.terminate()
        owned = None
        raise IngestInterrupted(report, len(paths) - done) from None
    except BaseException:
        if owned is not None:
            owned.terminate()
        owned = None
        raise
    finally:
        if owned is not None:
            owned.close()
    return report
