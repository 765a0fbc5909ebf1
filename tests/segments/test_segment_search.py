"""Segment search is exact on every exact back-end: the same windows in the same order as a
brute force over every window codebook (tests/oracles.py), before and after the suppression
of overlapping hits, on random window codebooks and on windows of stored takes."""

import numpy as np
import pytest

from engine import MotionDatabase
from engine.codebook.distances import get_distance
from engine.settings import SegmentSettings, Settings
from engine.segments import search
from indexes import available_backends, backend_class
from indexes.registry import create_index
from oracles import assert_same, ranked, suppressed
from support import long_take

EXACT = [name for name in available_backends() if backend_class(name).capabilities.exact]


class _Row:
    def __init__(self, motion_id, start_s, end_s):
        self.motion_id, self.start_s, self.end_s = motion_id, start_s, end_s


def random_windows(rng, takes=60, dim=12):
    """Windows of random takes: each take a random walk of codewords, a window a stretch of 3-8
    of them every 2; some windows duplicated in another take, so distances tie."""
    books, rows, window_id = {}, {}, 1
    for take in range(1, takes + 1):
        stream = np.cumsum(rng.normal(0, 4, size=(60, dim)), axis=0) + rng.normal(0, 30, size=dim)
        for start in range(0, 50, 2):
            books[window_id] = stream[start: start + int(rng.integers(3, 9))].astype(np.float32)
            rows[window_id] = (take, start * 0.25, start * 0.25 + 2.0)
            window_id += 1
    for copy in rng.choice(list(books), size=20, replace=False):
        books[window_id] = books[int(copy)].copy()
        rows[window_id] = (int(rng.integers(1, takes + 1)), 50.0, 52.0)
        window_id += 1
    return books, rows


@pytest.mark.parametrize("name", EXACT)
@pytest.mark.parametrize("kind", ["hausdorff", "modified_hausdorff"])
def test_window_search_equals_brute_force_on_random_windows(name, kind):
    rng = np.random.default_rng(16)
    books, rows = random_windows(rng)
    index = create_index(name, 12)
    index.build(books)
    distance = get_distance(kind)
    windows = {w: _Row(*r) for w, r in rows.items()}
    for trial in range(4):
        query = (books[int(rng.choice(list(books)))] + rng.normal(0, 2, size=(4, 12)).mean(axis=0)).astype(np.float32)
        want = ranked(books, query, kind)
        for per_motion in (None, 1, 2):
            kept = suppressed(want, rows, per_motion)
            for k in (1, 7, 40):
                assert_same(search.top_k(index, query, k, distance, windows, per_motion), kept[:k])
            radius = want[min(60, len(want) - 1)][0]
            assert_same(search.within(index, query, radius, distance, windows, per_motion),
                        [hit for hit in kept if hit[0] <= radius])


@pytest.fixture(scope="module")
def takes():
    kinds = ["walk", "run", "jump", "kick"]
    return [long_take([kinds[(i + j) % 4] for j in range(5)], seed=i) for i in range(6)]


@pytest.mark.parametrize("name", EXACT)
def test_segment_queries_on_stored_takes_equal_brute_force(name, takes, tmp_path):
    settings = Settings(backend=name, segments=SegmentSettings(windows=True, window_s=1.5, hop_s=0.5))
    with MotionDatabase.open(tmp_path / "takes.db", settings, create=True) as db:
        ids = db.add_many(takes)
        books = dict(db.store.window_codebooks())
        rows = {w.id: (w.motion_id, w.start_s, w.end_s) for w in db.store.window_rows()}
        assert len(books) == len(rows) > 5 * len(takes)
        for query_id, start, end in ((ids[0], 1.0, 2.5), (ids[3], None, 1.2), (ids[5], 3.0, None)):
            record = db.get(query_id).record
            part = (record.times_s >= (start or 0) - 1e-9) & (record.times_s <= (end or 1e9) + 1e-9)
            from engine.codebook.quantize import quantize

            query = quantize(record.state_vectors[part], db.settings.quantizer).codewords.astype(np.float32)
            own = {w for w, (m, _, _) in rows.items() if m == query_id}
            want = ranked(books, query, exclude=own)
            for per_motion in (1, 3):
                result = db.query_segments_id(query_id, k=4, start_s=start, end_s=end, per_motion=per_motion)
                kept = suppressed(want, rows, per_motion)[:4]
                assert_same([_as_match(h) for h in result.hits], kept)
                for hit in result.hits:
                    assert (hit.id, hit.start_s, hit.end_s) == rows[hit.window_id]
            radius = want[8][0]
            result = db.query_segments_id(query_id, radius=radius, start_s=start, end_s=end, per_motion=1)
            assert_same([_as_match(h) for h in result.hits], [h for h in suppressed(want, rows, 1) if h[0] <= radius])
            with_self = db.query_segments_id(query_id, k=1, start_s=start, end_s=end, include_self=True)
            assert_same([_as_match(h) for h in with_self.hits], suppressed(ranked(books, query), rows, 1)[:1])


def _as_match(hit):
    from indexes.search import Match

    return Match(hit.window_id, hit.distance)


def test_a_file_query_and_a_motion_query_agree(takes, tmp_path):
    from engine.formats.bvh import write_bvh
    from engine.formats.clip import Clip

    settings = Settings(segments=SegmentSettings(windows=True, window_s=1.5, hop_s=0.5))
    with MotionDatabase.open(tmp_path / "takes.db", settings, create=True) as db:
        db.add_many(takes[:4])
        path = tmp_path / "q.bvh"
        write_bvh(Clip(takes[4].skeleton, 1 / 30, takes[4].angles_deg, name="q"), path)
        motion, _ = db.load_file(path)
        by_file = db.query_segments_file(path, k=3, start_s=0.5, end_s=2.0)
        by_motion = db.query_segments(motion, k=3, start_s=0.5, end_s=2.0)
        assert [(h.window_id, h.distance) for h in by_file.hits] == [(h.window_id, h.distance) for h in by_motion.hits]
        assert by_file.query_start_s >= 0.5 and by_file.query_end_s <= 2.0
