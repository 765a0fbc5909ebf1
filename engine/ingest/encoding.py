"""From a motion to what the store keeps: state vectors, codebook, layout, content hash.

The layout (:class:`~engine.store.protocol.Layout`) is what every motion of a database
shares: the skeleton layout, its DOF and the feature the state vectors are computed with.
A motion that does not fit the stored layout is refused here, before anything is written.
The rig-free feature ``canonical`` (docs/rigs.md) takes every skeleton the canonical body maps
onto (:mod:`engine.body.canonical`): its layout check is the feature's alone.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np

from engine.body.canonical import map_rig, with_joint_map
from engine.settings import FeatureSpec, Settings
from engine.errors import InvalidMotionError, SkeletonMismatchError
from engine.features import resolve_feature, state_dimension, state_vectors
from engine.motion import Motion
from engine.codebook.quantize import Codebook, quantize
from engine.store import Layout, MotionRecord

#: Largest magnitude a state-vector value may have: far beyond any angle or position, and small
#: enough that float32 codewords and the squared distances of every back-end stay finite.
MAX_ABS_STATE = 1e9


def feature_of(settings: Settings, stored: Layout | None, motion: Motion | None = None) -> FeatureSpec:
    """The feature spec state vectors are computed with: the configured one, except that an
    expmap reference still to be fitted (``"first-motion"``) is the database's fitted one
    (``stored``), or, in an empty database, fitted on ``motion``."""
    spec = settings.feature
    if spec.resolved:
        return spec
    if stored is not None and spec.accepts(stored.feature):
        return FeatureSpec.from_dict(stored.feature)
    if motion is None:
        return spec
    return resolve_feature(spec, motion)


def layout_of(motion: Motion, feature: FeatureSpec) -> Layout:
    """The layout a motion's state vectors under ``feature`` have."""
    return Layout(skeleton=motion.skeleton.name, layout_hash=motion.skeleton.layout_hash,
                  dof=motion.skeleton.dof, feature=feature.to_dict(), dimension=state_dimension(feature, motion.skeleton))


def check_layout(motion: Motion, what: str, settings: Settings, stored: Layout | None,
                 preset: Callable[[], str | None] = lambda: None) -> None:
    """Refuse what is no motion, and a motion that does not fit the stored layout.
    ``preset`` gives the database's preset, read only for the message of a rig mismatch."""
    if not isinstance(motion, Motion):
        raise InvalidMotionError(f"{what} must be an engine.motion.Motion, got {type(motion).__name__}")
    if stored is None:
        if settings.feature.kind == "canonical":
            map_rig(motion.skeleton, motion.meta.get("joint_map"))  # a rig that cannot map fails here
        return
    mine = layout_of(motion, feature_of(settings, stored, motion))
    if mine.feature.get("kind") == "canonical" and rig_free(motion, mine.feature, stored.feature):
        return

    def one_rig() -> str:
        return (f"; feature {describe_feature(stored.feature)} (preset {preset() or 'paper'!r}) compares one rig"
                " only: a database of several rigs needs the rig-free feature 'canonical' (docs/rigs.md)")
    if mine.dof != stored.dof:
        raise SkeletonMismatchError(
            f"{what} has {mine.dof} DOF but the database skeleton {stored.skeleton!r} has {stored.dof}" + one_rig())
    if mine.layout_hash != stored.layout_hash:
        raise SkeletonMismatchError(
            f"{what} uses skeleton {motion.skeleton.name!r}, whose joints or axes differ from the"
            f" database skeleton {stored.skeleton!r}" + one_rig())
    if not FeatureSpec.from_dict(mine.feature).accepts(stored.feature):
        raise SkeletonMismatchError(
            f"{what} would use feature {describe_feature(mine.feature)} but the database holds"
            f" {describe_feature(stored.feature)} motions; use the database's feature kind"
            " (or another database)")


def rig_free(motion: Motion, mine: dict, stored: dict) -> bool:
    """For the rig-free feature ``mine`` (``canonical``): map the motion's rig now (a rig that
    cannot be mapped is its clear error) and say whether motions stored with feature
    ``stored`` take it whatever its skeleton; ``canonical`` with other parameters is an error."""
    map_rig(motion.skeleton, motion.meta.get("joint_map"))
    accepted = FeatureSpec.from_dict(mine).accepts(stored)
    if stored.get("kind") == "canonical" and not accepted:
        raise SkeletonMismatchError(f"the motion would use feature {describe_feature(mine)} but the database"
                                    f" holds {describe_feature(stored)} motions")
    return accepted


def rig_record(motion: Motion, feature: FeatureSpec) -> dict | None:
    """The clip's rig and mapping, stored with it when the feature is rig-free."""
    if feature.kind != "canonical":
        return None
    return map_rig(motion.skeleton, motion.meta.get("joint_map")).to_dict()


def codebook_of(motion: Motion, settings: Settings, feature: FeatureSpec) -> Codebook:
    """The codebook of a motion under the quantizer settings."""
    return quantize(state_vectors(motion, feature), settings.quantizer)


def record_of(motion: Motion, content_hash: str | None, feature: FeatureSpec, settings: Settings) -> MotionRecord:
    """Everything the store keeps for one motion: state vectors, codebook, content hash."""
    vectors = state_vectors(motion, feature)
    if not np.all(np.abs(vectors) <= MAX_ABS_STATE):  # also false for NaN
        raise InvalidMotionError(
            f"motion {motion.name!r}: its {feature.kind} state vectors hold values beyond ±{MAX_ABS_STATE:g}"
            " (or not finite); nothing was stored")
    book = quantize(vectors, settings.quantizer)
    return MotionRecord(
        name=motion.name or "unnamed", label=motion.label, file=motion.source, skeleton=motion.skeleton,
        feature=feature.to_dict(), times_s=motion.times_s, state_vectors=vectors,
        content_hash=content_hash or motion_content_hash(motion), codewords=book.codewords,
        index_sequence=book.assignment, distortion=book.distortion, quantizer=book.params.to_dict(),
        rig=rig_record(motion, feature))


def joint_mapped(motion: Motion, settings: Settings) -> Motion:
    """``motion`` carrying the configured joint map (``settings.joint_map``, a TOML file:
    docs/rigs.md) in its meta, when one is set and the motion has none."""
    if not settings.joint_map:
        return motion
    return with_joint_map(motion, settings.joint_map)


def described(motion: object) -> str:
    """How a motion is named in a message."""
    return f"motion {motion.name!r}" if isinstance(motion, Motion) else "motion"


def encode(motions: list[Motion], content_hashes: list[str | None], settings: Settings, stored: Layout | None,
           preset: str | None = None, progress: Callable[[int], None] | None = None
           ) -> tuple[list[MotionRecord], Layout, FeatureSpec]:
    """The store records of a batch of motions (already :func:`joint_mapped`) for a database
    whose layout is ``stored`` (None: empty), with the layout and feature they are stored
    under; every motion is checked first (a motion that does not fit raises, nothing is
    returned). Needs no store, so the workers of a parallel ingest encode exactly as
    :meth:`MotionDatabase.add_many <engine.database.MotionDatabase.add_many>` does.
    ``preset``: the database's, named in a rig mismatch message."""
    first = motions[0]
    feature = feature_of(settings, stored, first)
    layout = stored or layout_of(first, feature)
    records = []
    for motion, content_hash in zip(motions, content_hashes):
        check_layout(motion, described(motion), settings, stored, lambda: preset)
        if feature.kind != "canonical" and \
                layout_of(motion, feature_of(settings, stored, motion)).layout_hash != layout.layout_hash:
            raise SkeletonMismatchError(f"motion {motion.name!r} uses a skeleton layout that differs from the"
                                        " others in this batch")
        records.append(record_of(motion, content_hash, feature, settings))
        if progress:
            progress(1)
    return records, layout, feature


@dataclass(frozen=True)
class Batch:
    """Store records encoded for one state of a database, with the layout and feature they
    are stored under; ``encoded_for`` is the database's layout they were encoded for (None:
    empty). A database in another state refuses them."""

    records: list[MotionRecord]
    layout: Layout
    feature: FeatureSpec
    encoded_for: Layout | None

    def keeping(self, files: Sequence[bytes | None]) -> Batch:
        """The batch with each record's source file bytes (None: none kept), one per record."""
        return replace(self, records=[record if data is None else replace(record, source_bytes=bytes(data))
                                      for record, data in zip(self.records, files)])


@dataclass(frozen=True)
class EncodingTarget:
    """The state of a database motions are encoded for: its settings, its layout (None while
    it is empty) and its preset (named in a rig mismatch message). A record depends on these
    and the motion alone, so it is the same in whichever process or thread it is made."""

    settings: Settings
    layout: Layout | None
    preset: str | None = None

    def feature(self, motion: Motion | None = None) -> FeatureSpec:
        """The feature state vectors are computed with (:func:`feature_of`)."""
        return feature_of(self.settings, self.layout, motion)

    def encode(self, motions: list[Motion], content_hashes: list[str | None],
               progress: Callable[[int], None] | None = None) -> Batch:
        """The batch of ``motions`` (already :func:`joint_mapped`) for this state (:func:`encode`)."""
        records, layout, feature = encode(motions, content_hashes, self.settings, self.layout, self.preset, progress)
        return Batch(records, layout, feature, self.layout)


def describe_feature(feature: dict) -> str:
    params = feature.get("params") or {}
    shown = ", ".join(f"{k}=" + (f"fitted ({len(v)} joints)" if isinstance(v, dict) else f"{v}")
                      for k, v in sorted(params.items()) if v or k not in ("velocity_horizon_s", "column_weights"))
    return f"{feature.get('kind')!r}" + (f" ({shown})" if shown else "")


def motion_content_hash(motion: Motion) -> str:
    """Digest of what makes a motion: skeleton layout, keyframe times and angles (the default
    content hash; a file ingest stores the SHA-256 of the file's bytes instead)."""
    digest = hashlib.sha256(motion.skeleton.layout_hash.encode())
    digest.update(np.ascontiguousarray(motion.times_s, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(motion.angles_deg, dtype=np.float64).tobytes())
    return digest.hexdigest()
