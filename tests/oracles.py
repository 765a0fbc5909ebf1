"""The references every exactness test compares against, written in plain numpy (never the
engine's own kernels), and the one definition of "the same answer"."""

from __future__ import annotations

import numpy as np


def set_distance(a: np.ndarray, b: np.ndarray, kind: str = "hausdorff") -> float:
    """Symmetric Hausdorff (``"hausdorff"``, the max of the directed maxima) or modified
    Hausdorff (any other kind: the max of the directed means) between two point sets, in
    float64 over the values given."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    pair = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2))
    forward, backward = pair.min(axis=1), pair.min(axis=0)
    if kind in ("hausdorff", "max"):
        return float(max(forward.max(), backward.max()))
    return float(max(forward.mean(), backward.mean()))


def ranked(codebooks: dict[int, np.ndarray], query: np.ndarray, kind: str = "hausdorff",
           exclude=()) -> list[tuple[float, int]]:
    """[(distance, id)] of every motion not in ``exclude``, ascending by (distance, id): what an
    exact search must return."""
    return sorted((set_distance(query, book, kind), int(motion_id))
                  for motion_id, book in codebooks.items() if motion_id not in exclude)


def assert_same(got, want) -> None:
    """Same distances (1e-9), within each run of equal distances the same motions, and the
    hits in (distance, id) order."""
    got_d = np.array([m.distance for m in got])
    want_d = np.array([d for d, _ in want])
    assert got_d.shape == want_d.shape, (len(got), len(want))
    np.testing.assert_allclose(got_d, want_d, rtol=1e-9, atol=1e-9)
    start = 0
    while start < len(want):
        stop = start + 1
        while stop < len(want) and np.isclose(want_d[stop], want_d[start], rtol=1e-9, atol=1e-9):
            stop += 1
        assert {m.motion_id for m in got[start:stop]} == {i for _, i in want[start:stop]}
        start = stop
    ids = [m.motion_id for m in got]
    assert all((a.distance, a.motion_id) <= (b.distance, b.motion_id) for a, b in zip(got, got[1:])), ids


def suppressed(ranked: list[tuple[float, int]], windows: dict, per_motion: int | None) -> list[tuple[float, int]]:
    """Issue 16: greedy non-maximum suppression of a ranking of windows, written out plainly:
    walking the ranking, keep a window unless its motion (``windows[id] = (motion, start_s,
    end_s)``) already gave ``per_motion`` kept windows or one of them shares more than an
    instant with it. ``per_motion=None`` keeps everything."""
    if per_motion is None:
        return list(ranked)
    kept, found = {}, []
    for distance, window in ranked:
        motion, start, end = windows[window]
        mine = kept.setdefault(motion, [])
        if len(mine) == per_motion or any(start < e and s < end for s, e in mine):
            continue
        mine.append((start, end))
        found.append((distance, window))
    return found
