"""Segment search: the exact window search of the index, then non-maximum suppression.

The window index answers exactly (:mod:`indexes.search`): the windows nearest to a query
codebook in (distance, window id) order, the same as a brute force over every window
codebook. Hits of one motion overlap (a window every ``hop_s``), so the ranked windows go
through a greedy non-maximum suppression (:func:`suppress`): walking the ranking, a window is
kept unless its motion already gave ``per_motion`` hits or it overlaps a kept hit of its
motion. A window's fate depends only on the windows before it, so the first ``k`` kept ones
of a long enough prefix of the ranking are the first ``k`` of the whole ranking:
:func:`top_k` asks for a prefix, and a longer one only when the prefix kept fewer than ``k``.
"""

from __future__ import annotations

from typing import Mapping

from indexes import CodewordIndex
from indexes.search import Match, SearchStats, SetDistance

PREFIX_GROWTH = 4
"""How much longer the next prefix of the ranking is when one kept fewer than k hits."""


def overlaps(a, b) -> bool:
    """Whether two windows (anything with ``start_s`` and ``end_s``) share more than an instant."""
    return a.start_s < b.end_s and b.start_s < a.end_s


def suppress(matches: list[Match], windows: Mapping[int, object], per_motion: int | None) -> list[Match]:
    """Greedy non-maximum suppression of ranked window matches: at most ``per_motion`` hits a
    motion, none overlapping another kept hit of its motion (``per_motion=None``: every window,
    unsuppressed). ``windows`` maps window ids to rows with ``motion_id``, ``start_s``, ``end_s``."""
    if per_motion is None:
        return list(matches)
    kept: dict[int, list] = {}
    found = []
    for match in matches:
        window = windows[match.motion_id]
        mine = kept.setdefault(window.motion_id, [])
        if len(mine) >= per_motion or any(overlaps(window, other) for other in mine):
            continue
        mine.append(window)
        found.append(match)
    return found


def top_k(index: CodewordIndex, query, k: int, distance: SetDistance, windows: Mapping[int, object],
          per_motion: int | None, exclude: frozenset[int] = frozenset(),
          stats: SearchStats | None = None) -> list[Match]:
    """The first ``k`` hits of the suppressed ranking of every window (window ids in ``exclude``
    left out), exactly."""
    available = index.n_motions - len(exclude)
    asked = k if per_motion is None else k * per_motion
    while True:
        asked = min(asked, available)
        if asked <= 0:
            return []
        ranked = index.top_k(query, asked, distance, exclude, stats)
        kept = suppress(ranked, windows, per_motion)
        if len(kept) >= k or asked >= available:
            return kept[:k]
        asked *= PREFIX_GROWTH


def within(index: CodewordIndex, query, radius: float, distance: SetDistance, windows: Mapping[int, object],
           per_motion: int | None, exclude: frozenset[int] = frozenset(),
           stats: SearchStats | None = None) -> list[Match]:
    """Every kept hit within ``radius`` (the suppression of every window within it)."""
    return suppress(index.within(query, radius, distance, exclude, stats), windows, per_motion)
