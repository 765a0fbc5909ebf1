"""Motion summaries and groups (indexes/summaries.py) against plain numpy.

Every bound must be at most the true distance (it may be loose, never above), and a search
through groups must return exactly what brute force returns: same motions, same order (ties
by lower id), same distances. Small groups (``group_size`` 2-8) make a few hundred motions
fill many groups and levels, so the group paths run here without a large collection.
"""

from __future__ import annotations

import numpy as np
import pytest

from engine.codebook.distances import get_distance
from indexes.registry import create_index
from indexes.summaries import (GroupBoxes, MotionSummaries, extent_directions, extents, fold, kd_groups, ranges,
                                rows_within)
from oracles import assert_same, ranked, set_distance


def brute(books: dict[int, np.ndarray], query: np.ndarray) -> list[tuple[float, int]]:
    return ranked(books, query, "hausdorff")


def clustered(rng, n: int, dim: int, offset: float = 0.0) -> dict[int, np.ndarray]:
    """Codebooks of 1-12 codewords around a few centres, with ties: duplicated codebooks,
    a codeword repeated inside a codebook, a codeword shared by two motions."""
    centres = rng.normal(scale=20.0, size=(5, dim)) + offset
    books = {}
    for i in range(n):
        size = int(rng.integers(1, 13))
        books[3 * i + 2] = (centres[i % 5] + rng.normal(scale=rng.uniform(1, 6), size=(size, dim))).astype(np.float32)
    keys = list(books)
    for j in range(0, len(keys) - 1, 9):
        books[keys[j] + 1] = books[keys[j]].copy()                       # a duplicated motion
    books[keys[1]] = np.vstack([books[keys[1]], books[keys[1]][:1]])     # repeated inside one
    books[keys[2]] = np.vstack([books[keys[2]], books[keys[3]][:1]])     # shared by two
    return books


# -- pieces ---------------------------------------------------------------------------------
@pytest.mark.parametrize("width", [1, 7, 8, 40, 44])
def test_rows_within_is_the_row_maximum_against_the_reach(width):
    rng = np.random.default_rng(width)
    gaps = np.abs(rng.normal(size=(300, width))).astype(np.float32)
    for reach in (0.0, 0.5, 1.7, float(gaps.max())):
        assert np.array_equal(rows_within(gaps, reach), gaps.max(axis=1) <= reach)


def test_rows_within_never_drops_a_row_at_a_reach_between_float32_numbers():
    gaps = np.full((3, 8), np.float32(0.1))
    reach = float(np.float32(0.1)) * (1 - 1e-12)  # just below the float32 gap: rounding up keeps it
    assert rows_within(gaps, reach).all()
    assert not rows_within(gaps, float(np.nextafter(np.float32(0.1), np.float32(0)))).any()


@pytest.mark.parametrize("shape, axis", [((50, 40), 1), ((20, 8, 5), 1), ((20, 8, 5), 2), ((0, 3), 1), ((6, 1), 1)])
def test_fold_is_the_ufunc_reduction(shape, axis):
    values = np.random.default_rng(1).normal(size=shape).astype(np.float32)
    for ufunc in (np.minimum, np.maximum):
        assert np.array_equal(fold(values, ufunc, axis), ufunc.reduce(values, axis=axis))


def test_ranges_and_kd_groups_partition_the_rows():
    np.testing.assert_array_equal(ranges(np.array([5, 0, 9]), np.array([2, 0, 3])), [5, 6, 9, 10, 11])
    assert len(ranges(np.empty(0, int), np.empty(0, int))) == 0
    points = np.random.default_rng(0).normal(size=(1000, 6)).astype(np.float32)
    order, starts = kd_groups(points, 16)
    assert sorted(order.tolist()) == list(range(1000))
    sizes = np.diff(np.r_[starts, 1000])
    assert len(starts) == 64 and sizes.max() <= 16 and sizes.min() >= 15  # a complete tree
    boxes = GroupBoxes(points[order], starts)
    assert [len(low) for low, _ in boxes.levels] == [64, 8]  # 64 groups, then 8 boxes of 8


@pytest.mark.parametrize("reach", [0.0, 0.5, 2.0, np.inf])
def test_group_boxes_keep_every_group_with_a_member_within_reach(reach):
    rng = np.random.default_rng(1)
    points = rng.normal(size=(700, 5)).astype(np.float32)
    order, starts = kd_groups(points, 8)
    placed = points[order]
    boxes = GroupBoxes(placed, starts)
    for point in rng.normal(size=(10, 5)).astype(np.float32):
        kept = set(boxes.within(point, reach).tolist())
        for g, (start, count) in enumerate(zip(boxes.start, boxes.count)):
            if np.abs(placed[start: start + count] - point).max(axis=1).min() <= reach:
                assert g in kept
        near = boxes.nearest(point, 3)
        assert 1 <= len(near) <= 3 * GroupBoxes.FANOUT and len(set(near.tolist())) == len(near)


@pytest.mark.parametrize("dim", [1, 2, 3, 8, 48, 70])
def test_extents_bound_is_a_lower_bound(dim):
    rng = np.random.default_rng(dim)
    books = list(clustered(rng, 40, dim, offset=1e4 if dim == 3 else 0.0).values())  # far from 0: rounding
    offsets = np.r_[0, np.cumsum([len(b) for b in books])]
    vectors = np.concatenate(books)
    directions = extent_directions(vectors.astype(np.float64))
    assert np.allclose(np.linalg.norm(directions, axis=1), 1.0)
    summaries = MotionSummaries(dim)
    summaries.rebuild(np.arange(len(books)), vectors, offsets)
    for query in books[:8] + [books[0] + np.float32(0.5)]:
        q_ext, slack = summaries.query_extents(query)
        bounds = summaries._extent_bounds(np.arange(len(books)), q_ext, slack)
        truth = np.array([set_distance(query, book) for book in books])
        assert np.all(bounds <= truth + 1e-12), (bounds - truth).max()
    np.testing.assert_array_equal(extents(vectors, offsets, directions)[0], summaries.extents[: len(books)])


@pytest.mark.parametrize("aggregate", ["max", "mean"])
@pytest.mark.parametrize("dim", [2, 16, 48])
def test_summary_bounds_never_exceed_the_distance(dim, aggregate):
    rng = np.random.default_rng([dim, len(aggregate)])
    books = clustered(rng, 150, dim)
    ids = np.array(list(books))
    vectors = np.concatenate(list(books.values()))
    offsets = np.r_[0, np.cumsum([len(b) for b in books.values()])]
    summaries = MotionSummaries(dim, probes=3, group_size=4)
    summaries.rebuild(ids, vectors, offsets)
    assert len(summaries.groups) > 8
    distance = get_distance("hausdorff" if aggregate == "max" else "modified_hausdorff")
    for query in [books[int(m)] for m in ids[:5]]:
        truth = dict(zip(ids.tolist(), distance.many(query, list(books.values())).tolist()))
        radius = float(np.sort(list(truth.values()))[20])
        slots, bounds = summaries.bounded_slots(query, radius, aggregate, vectors)
        got = dict(zip(summaries.motion_ids[slots].tolist(), bounds.tolist()))
        assert all(m in got for m, d in truth.items() if d <= radius)
        assert all(got[m] <= truth[m] + 1e-9 for m in got)
        slots, bounds = summaries.nearest_slots(query, 5, aggregate, vectors)
        assert len(slots) == 5 and np.all(np.diff(bounds) >= 0)
        assert all(b <= truth[m] + 1e-9 for m, b in zip(summaries.motion_ids[slots].tolist(), bounds))


# -- search through groups --------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3, 8, 48, 70])
def test_grouped_search_equals_brute_force(dim):
    rng = np.random.default_rng(dim + 100)
    books = clustered(rng, 260, dim)
    index = create_index("fastscan", dim, group_size=4)
    index.build(list(books.items()))
    assert len(index.summaries.groups) >= 32
    distance = get_distance("hausdorff")
    keys = list(books)
    for trial in range(5):
        if trial == 4:
            query = np.full((1, dim), 1e3, dtype=np.float32)  # far from everything
        else:
            base = books[keys[int(rng.integers(len(keys)))]]
            query = base if trial % 2 else (base + rng.normal(scale=0.5, size=base.shape)).astype(np.float32)
        want = brute(books, query)
        for k in (1, 10, len(want)):
            assert_same(index.top_k(query, k, distance), want[:k])
        values = np.unique([d for d, _ in want])
        for radius in (values[:2].mean(), values[5:7].mean(), values[40:42].mean()):
            assert_same(index.within(query, radius, distance), [w for w in want if w[0] <= radius])


@pytest.mark.parametrize("name", ["fastscan", "kdtree", "rtree"])
def test_grouped_search_after_adds_and_removes(name):
    """Adds fill the tail (fastscan: regrouped; kdtree: a pending buffer, then a new motion
    tree; rtree: inserted) and removes mask motions; the extent directions are refitted when
    the collection has doubled."""
    rng = np.random.default_rng(7)
    dim = 12
    books = clustered(rng, 420, dim)
    items = list(books.items())
    index = create_index(name, dim, **({"group_size": 4} if name == "fastscan" else {}))
    index.build(items[:60])
    live = dict(items[:60])
    distance = get_distance("hausdorff")
    regroups = 0
    for step, (motion, book) in enumerate(items[60:]):
        grouped = index.summaries.grouped if name == "fastscan" else 0
        index.add(motion, book)
        live[motion] = book
        regroups += name == "fastscan" and index.summaries.grouped != grouped
        if step % 3 == 0:
            victim = list(live)[int(rng.integers(len(live)))]
            index.remove(victim)
            del live[victim]
        if step % 90 == 0:
            query = book + np.float32(0.25)
            want = brute(live, query)
            assert_same(index.top_k(query, 10, distance), want[:10])
    if name == "fastscan":
        assert regroups >= 2 and index.summaries.used > index.summaries.grouped  # a tail is pending
        summaries = index.summaries  # the compact screening columns follow every add, regroup and refit
        np.testing.assert_array_equal(summaries.screen[: summaries.used],
                                      summaries.extents[: summaries.used][:, summaries.screen_columns])
    for motion in list(live)[: len(live) // 2]:
        index.remove(motion)
        del live[motion]
    for query in list(live.values())[:4]:
        want = brute(live, query)
        assert_same(index.top_k(query, 7, distance), want[:7])
        assert_same(index.top_k(query, len(live), distance), want)
        radius = float(np.mean([want[15][0], want[16][0]]))
        assert_same(index.within(query, radius, distance), [w for w in want if w[0] <= radius])


@pytest.mark.parametrize("removed", [0, 3])
def test_grouped_index_round_trips_through_save_and_load(tmp_path, removed):
    """Summaries are rebuilt from the saved codewords (never read from the file), so a loaded
    index answers exactly as the saved one did."""
    rng = np.random.default_rng(9)
    books = clustered(rng, 200, 6)
    index = create_index("fastscan", 6, group_size=8)
    index.build(list(books.items()))
    for motion in list(books)[:removed]:
        index.remove(motion)
        del books[motion]
    path = tmp_path / "codewords.idx"
    index.save(path, token="t")
    loaded = type(index).load(path, token="t")
    assert len(loaded.summaries.groups) == len(index.summaries.groups)
    distance = get_distance("hausdorff")
    for query in list(books.values())[5:8]:
        assert index.top_k(query, 12, distance) == loaded.top_k(query, 12, distance)
        assert_same(loaded.top_k(query, 12, distance), brute(books, query)[:12])
    loaded.add(10_000, books[list(books)[9]])
    books[10_000] = books[list(books)[9]]
    assert_same(loaded.top_k(books[10_000], 5, distance), brute(books, books[10_000])[:5])


# -- kernels and bulk building ------------------------------------------------------------------
@pytest.mark.parametrize("offset", [0.0, 3e3])
def test_float32_kernels_are_lower_bounds_close_to_the_distances(offset):
    from indexes.bounds import lower_distances32_fast, measured_bounds, product_error, squared_norms

    rng = np.random.default_rng(int(offset))
    a = (rng.normal(scale=30, size=(300, 48)) + offset).astype(np.float32)
    b = (a[rng.integers(0, 300, size=20)] + rng.normal(scale=0.01, size=(20, 48))).astype(np.float32)
    b[:3] = a[:3]  # distance 0 exactly
    exact = np.sqrt(((a.astype(np.float64)[:, None] - b.astype(np.float64)[None]) ** 2).sum(axis=2))
    a_sq, b_sq = squared_norms(a), squared_norms(b)
    lowered = a_sq - (product_error(48) + 16 * 2.0 ** -24) * (a_sq + b_sq.max())
    fast = lower_distances32_fast(a, b, lowered, b_sq)
    # the rounding allowance is absolute in squared distance: about 1e-5 of the squared norms
    assert np.all(fast <= exact)
    allowance = 1e-5 * (a_sq[:, None] + b_sq.max()) + 1e-6 * exact ** 2
    assert np.all(exact ** 2 - fast.astype(np.float64) ** 2 <= allowance)
    books = [a[i: i + 6] for i in range(0, 300, 6)]
    truth = get_distance("hausdorff").many(b, books)
    first, count = np.arange(0, 300, 6), np.full(50, 6)
    for precision in ("float32", "float64"):
        kept, bounds = measured_bounds(b, np.inf, "max", first, count, a, precision=precision)
        assert len(kept) == 50 and np.all(bounds <= truth)
        assert np.all(truth ** 2 - bounds ** 2 <= 1e-5 * 2 * (a_sq.max() + b_sq.max()))


@pytest.mark.parametrize("name", ["fastscan", "kdtree", "faiss"])
def test_bulk_build_validates_like_add_and_leaves_the_index_unchanged_on_error(name):
    from indexes.errors import CodebookError

    pytest.importorskip("faiss") if name == "faiss" else None
    index = create_index(name, 3)
    index.build({1: np.ones((2, 3)), 2: np.eye(3, dtype=np.float64)})
    bad = np.ones((2, 3))
    bad[1, 2] = np.nan
    with pytest.raises(CodebookError, match="codewords holds NaN or infinite values"):
        index.build({5: np.zeros((1, 3)), 6: bad})
    with pytest.raises(CodebookError, match="codewords holds NaN or infinite values"):
        index.build({7: np.full((1, 3), 1e39)})  # beyond float32
    with pytest.raises(CodebookError, match="motion 8 is already in the index"):
        index.build([(8, np.zeros((1, 3))), (8, np.ones((1, 3)))])
    with pytest.raises(CodebookError, match="motion 2 is already in the index"):
        index.build({2: np.zeros((1, 3))})
    with pytest.raises(CodebookError, match=r"codewords must have shape \(n, 3\)"):
        index.build({9: np.zeros((2, 4))})
    assert sorted(index.motion_ids().tolist()) == [1, 2] and len(index) == 5
    index.build({3: [[1, 2, 3]], 4: np.arange(6).reshape(2, 3)})  # lists and integers are converted
    np.testing.assert_array_equal(index.codewords(4), np.arange(6, dtype=np.float32).reshape(2, 3))
    distance = get_distance("hausdorff")
    assert [m.motion_id for m in index.top_k(np.eye(3), 4, distance)][0] == 2
