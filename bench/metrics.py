"""Retrieval quality and latency summaries used by every benchmark."""

from __future__ import annotations

from typing import Sequence

import numpy as np


def average_precision(ranked_relevant: Sequence[bool], total_relevant: int) -> float:
    """Average precision of one ranking (1.0 when every relevant item comes first); NaN when
    nothing is relevant."""
    if total_relevant == 0:
        return float("nan")
    hits = np.asarray(ranked_relevant, dtype=bool)
    if not hits.any():
        return 0.0
    ranks = np.flatnonzero(hits) + 1
    return float(np.sum(np.arange(1, len(ranks) + 1) / ranks) / total_relevant)


def precision_at(ranked_relevant: Sequence[bool], k: int) -> float:
    """Share of relevant items among the first ``k`` (a short ranking counts its misses)."""
    hits = np.asarray(ranked_relevant, dtype=bool)[:k]
    return float(hits.sum() / k)


def percentile_ms(samples_s: Sequence[float], q: float) -> float:
    """The q-th percentile of durations given in seconds, in milliseconds."""
    return float(np.percentile(np.asarray(samples_s) * 1e3, q)) if len(samples_s) else float("nan")


def same_ranking(distances_a: Sequence[float], ids_a: Sequence[int], distances_b: Sequence[float],
                 ids_b: Sequence[int], rtol: float = 1e-9, tied_after: Sequence[int] = ()) -> bool:
    """Whether two rankings agree: equal lengths, distances equal to ``rtol``, and within each
    run of equal distances the same set of ids (equal distances make the order ambiguous).
    ``tied_after``: ids ranked after ``ids_b`` at the distance of its last one (a run that a
    top-k cut in two): any of them may stand in the last run."""
    da, db = np.asarray(distances_a, dtype=np.float64), np.asarray(distances_b, dtype=np.float64)
    if da.shape != db.shape:
        return False
    if not np.allclose(da, db, rtol=rtol, atol=1e-12):
        return False
    ia, ib = list(ids_a), list(ids_b)
    start = 0
    while start < len(da):
        stop = start + 1
        while stop < len(da) and np.isclose(da[stop], da[start], rtol=rtol, atol=1e-12):
            stop += 1
        pool = set(ib[start:stop]) | (set(tied_after) if stop == len(da) else set())
        if len(set(ia[start:stop])) != stop - start or not set(ia[start:stop]) <= pool:
            return False
        start = stop
    return True
