"""Exact motion search by codebook distance, written against any codeword index.

Both queries follow one pattern: the index names the motions that may be close enough,
each with a lower bound of its distance; exact distances are computed only for those, in
increasing bound order, stopping when the next bound exceeds what can still be returned.

* top-k: start from a few seed motions to get a finite k-th distance, ask the index for the
  candidates within it, and tighten the threshold as better motions are found;
* radius: every motion within the radius.

Hits are ordered by (distance, motion id): equal distances rank the lower id first. The
answer is exactly that of :func:`brute_force`, which measures every stored codebook.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from engine.distances import CodebookDistance
from engine.errors import InvalidMotionError
from indexes.base import CodewordIndex


@dataclass(frozen=True)
class Match:
    """One motion found by a search: its id and its codebook distance to the query."""

    motion_id: int
    distance: float


@dataclass
class SearchStats:
    """How much work a search did (exact distances computed, candidates considered)."""

    candidates: int = 0
    refined: int = 0


def as_stored(query: np.ndarray) -> np.ndarray:
    """The query codebook rounded to the storage type (float32), once, so that the bounds of
    the index and the exact distances measured here see the same numbers."""
    return np.asarray(query, dtype=np.float32)


def top_k(index: CodewordIndex, query: np.ndarray, k: int, distance: CodebookDistance,
          exclude: frozenset[int] = frozenset(), stats: SearchStats | None = None) -> list[Match]:
    """The ``k`` motions nearest to the query codebook (fewer if the index holds fewer)."""
    if not isinstance(k, (int, np.integer)) or k < 1:
        raise InvalidMotionError(f"k must be a positive integer, got {k!r}")
    stats = stats if stats is not None else SearchStats()
    query = as_stored(query)
    available = index.n_motions - sum(1 for m in exclude if m in index.table)
    k = min(int(k), available)
    if k <= 0:
        return []
    # max-heap of the best k so far, keyed by (distance, id), stored negated
    best: list[tuple[float, int]] = []
    measured: set[int] = set(exclude)

    def consider(motion_id: int) -> None:
        measured.add(motion_id)
        stats.refined += 1
        d = distance(query, index.codewords(motion_id))
        item = (-d, -motion_id)
        if len(best) < k:
            heapq.heappush(best, item)
        elif (d, motion_id) < (-best[0][0], -best[0][1]):
            heapq.heapreplace(best, item)

    def threshold() -> float:
        return -best[0][0] if len(best) == k else np.inf

    for motion_id in index.seeds(query, k + len(exclude)).tolist():
        if motion_id not in measured:
            consider(motion_id)
    ids, bounds = index.candidates(query, threshold(), distance.aggregate)
    stats.candidates += len(ids)
    for position in np.lexsort((ids, bounds)).tolist():
        if bounds[position] > threshold():
            break
        motion_id = int(ids[position])
        if motion_id not in measured:
            consider(motion_id)
    return sorted((Match(-i, -d) for d, i in best), key=lambda m: (m.distance, m.motion_id))


def within_radius(index: CodewordIndex, query: np.ndarray, radius: float, distance: CodebookDistance,
                  exclude: frozenset[int] = frozenset(), stats: SearchStats | None = None) -> list[Match]:
    """Every motion whose codebook distance to the query is at most ``radius``, nearest first."""
    stats = stats if stats is not None else SearchStats()
    query = as_stored(query)
    ids, bounds = index.candidates(query, radius, distance.aggregate)
    stats.candidates += len(ids)
    found = []
    for motion_id, bound in zip(ids.tolist(), bounds.tolist()):
        if bound > radius or motion_id in exclude:
            continue
        stats.refined += 1
        d = distance(query, index.codewords(motion_id))
        if d <= radius:
            found.append(Match(motion_id, d))
    return sorted(found, key=lambda m: (m.distance, m.motion_id))


def brute_force(codebooks: dict[int, np.ndarray], query: np.ndarray, distance: CodebookDistance,
                exclude: frozenset[int] = frozenset()) -> list[Match]:
    """Every stored motion with its exact distance, nearest first: the reference answer."""
    matches = [Match(m, distance(query, c)) for m, c in codebooks.items() if m not in exclude]
    return sorted(matches, key=lambda m: (m.distance, m.motion_id))
