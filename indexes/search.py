"""Exact motion search by codebook distance, written against the motion-level contract.

Both queries follow one pattern: the index names the motions that may be close enough,
each with a lower bound of its distance (:meth:`~indexes.base.CodewordIndex.candidates`);
exact distances are computed only for those, in increasing bound order, stopping when the
next bound exceeds what can still be returned.

* top-k (:func:`top_k`): start from a few seed motions (:meth:`~indexes.base.CodewordIndex.seeds`)
  to get a finite k-th distance, ask the index for the candidates within it, and tighten the
  threshold as better motions are found;
* radius (:func:`within`): every motion within the radius.

:meth:`CodewordIndex.top_k <indexes.base.CodewordIndex.top_k>` and
:meth:`~indexes.base.CodewordIndex.within` run these by default; a back-end that answers
otherwise (a composite of shards) overrides them. Hits are ordered by (distance, motion id):
equal distances rank the lower id first. The answer is exactly that of :func:`brute_force`,
which measures every stored codebook. The distance is any :class:`SetDistance`.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from indexes.errors import CodebookError


REFINE_BATCH = 32
"""Candidates measured together in one vectorized pass."""


class SetDistance(Protocol):
    """A distance between codebooks that the search can refine with and the index can bound:
    ``many`` measures one query against many codebooks exactly; ``aggregate`` (``"max"``:
    Hausdorff, ``"mean"``: modified Hausdorff) says which lower bounds hold for it."""

    @property
    def aggregate(self) -> str: ...

    def many(self, query: np.ndarray, codebooks: list[np.ndarray]) -> np.ndarray: ...


class SearchedIndex(Protocol):
    """What the search calls on an index (:class:`~indexes.base.CodewordIndex` offers it): the
    stored motions, a few seeds, the candidates with their lower bounds, and a motion's codebook."""

    @property
    def n_motions(self) -> int: ...

    def __contains__(self, motion_id: int) -> bool: ...

    def seeds(self, query: np.ndarray, count: int) -> np.ndarray: ...

    def candidates(self, query: np.ndarray, radius: float, aggregate: str) -> tuple[np.ndarray, np.ndarray]: ...

    def codewords(self, motion_id: int) -> np.ndarray: ...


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


def _ranked(matches) -> list[Match]:
    return sorted(matches, key=lambda m: (m.distance, m.motion_id))


def top_k(index: SearchedIndex, query: np.ndarray, k: int, distance: SetDistance,
          exclude: frozenset[int] = frozenset(), stats: SearchStats | None = None) -> list[Match]:
    """The ``k`` motions nearest to the query codebook (fewer if the index holds fewer)."""
    if not isinstance(k, (int, np.integer)) or k < 1:
        raise CodebookError(f"k must be a positive integer, got {k!r}")
    stats = stats if stats is not None else SearchStats()
    query = as_stored(query)
    available = index.n_motions - sum(1 for m in exclude if m in index)
    k = min(int(k), available)
    if k <= 0:
        return []
    # max-heap of the best k so far, keyed by (distance, id), stored negated
    best: list[tuple[float, int]] = []
    measured: set[int] = set(exclude)

    def consider(motion_ids: list[int]) -> None:
        measured.update(motion_ids)
        stats.refined += len(motion_ids)
        values = distance.many(query, [index.codewords(m) for m in motion_ids])
        for motion_id, d in zip(motion_ids, values.tolist()):
            item = (-d, -motion_id)
            if len(best) < k:
                heapq.heappush(best, item)
            elif (d, motion_id) < (-best[0][0], -best[0][1]):
                heapq.heapreplace(best, item)

    def threshold() -> float:
        return -best[0][0] if len(best) == k else np.inf

    seeds = [m for m in dict.fromkeys(index.seeds(query, k + len(exclude)).tolist()) if m not in measured]
    if seeds:
        consider(seeds)
    ids, bounds = index.candidates(query, threshold(), distance.aggregate)
    stats.candidates += len(ids)
    order = np.lexsort((ids, bounds))
    ids, bounds = ids[order].tolist(), bounds[order].tolist()
    position = 0
    while position < len(ids) and bounds[position] <= threshold():
        # measure the next few candidates whose bound can still win, in one pass
        # until k are measured, just enough to fill the best k: with tight bounds those are the answer
        batch, limit = [], threshold()
        size = k - len(best) if len(best) < k else REFINE_BATCH
        while position < len(ids) and bounds[position] <= limit and len(batch) < size:
            if ids[position] not in measured:
                batch.append(ids[position])
            position += 1
        if batch:
            consider(batch)
    return _ranked(Match(-i, -d) for d, i in best)


def within(index: SearchedIndex, query: np.ndarray, radius: float, distance: SetDistance,
           exclude: frozenset[int] = frozenset(), stats: SearchStats | None = None) -> list[Match]:
    """Every motion whose codebook distance to the query is at most ``radius``, nearest first."""
    stats = stats if stats is not None else SearchStats()
    query = as_stored(query)
    ids, bounds = index.candidates(query, radius, distance.aggregate)
    stats.candidates += len(ids)
    chosen = [m for m, bound in zip(ids.tolist(), bounds.tolist()) if bound <= radius and m not in exclude]
    stats.refined += len(chosen)
    found = []
    for start in range(0, len(chosen), REFINE_BATCH):
        batch = chosen[start: start + REFINE_BATCH]
        values = distance.many(query, [index.codewords(m) for m in batch])
        found.extend(Match(m, d) for m, d in zip(batch, values.tolist()) if d <= radius)
    return _ranked(found)


def brute_force(codebooks: dict[int, np.ndarray], query: np.ndarray, distance: SetDistance,
                exclude: frozenset[int] = frozenset()) -> list[Match]:
    """Every stored motion with its exact distance, nearest first: the reference answer."""
    chosen = [m for m in codebooks if m not in exclude]
    values = distance.many(as_stored(query), [codebooks[m] for m in chosen]).tolist()
    return _ranked(Match(m, d) for m, d in zip(chosen, values))
