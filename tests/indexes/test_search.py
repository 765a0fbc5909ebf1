"""Motion-level exact search: every exact back-end equals a float64 numpy brute force.

The oracle (tests/oracles.py) is written independently of engine/ and indexes/: plain numpy loops over all
stored codebooks. Results are compared the scikit-learn / faiss way: distances to a tolerance,
and within each run of equal distances the same set of motion ids.
"""

import numpy as np
import pytest
from oracles import assert_same
from oracles import ranked as oracle

from engine.codebook.distances import get_distance
from indexes import available_backends, backend_class
from indexes.registry import create_index

EXACT = [name for name in available_backends() if backend_class(name).capabilities.exact]


@pytest.fixture(autouse=True, scope="module", params=["measured whole", "staged bounds"])
def small_collections(request):
    """Run every test twice: with small collections measured whole (the default up to
    MotionSummaries.DIRECT_MOTIONS motions) and through the staged bounds of large ones."""
    from indexes.summaries import MotionSummaries

    with pytest.MonkeyPatch.context() as patch:
        if request.param == "staged bounds":
            patch.setattr(MotionSummaries, "DIRECT_MOTIONS", 0)
        yield request.param


def random_codebooks(rng, n_motions, dim, classes=6, ties=True):
    """Clustered codebooks of 1-40 codewords; with ``ties``, some motions duplicate others
    and some codewords repeat inside a codebook."""
    centres = rng.normal(scale=30, size=(classes, dim))
    books = {}
    for i in range(n_motions):
        m = int(rng.integers(1, 41))
        book = centres[i % classes] + rng.normal(scale=rng.uniform(2, 12), size=(m, dim))
        if ties and m > 2 and rng.random() < 0.3:
            book[-1] = book[0]
        books[i * 3 + 1] = book.astype(np.float32)
    if ties:
        keys = list(books)
        for j in range(0, len(keys), 7):
            books[keys[j] + 1] = books[keys[j]].copy()  # an exact duplicate motion: tied distances
    return books


@pytest.fixture(scope="module", params=EXACT)
def backend(request, small_collections):
    if request.param == "sharded" and small_collections == "staged bounds":
        pytest.skip("the shards run in processes of their own, which the patch does not reach")
    return request.param


@pytest.mark.parametrize("dim", [2, 3, 8, 16, 36, 48, 70])
@pytest.mark.parametrize("kind", ["hausdorff", "modified_hausdorff"])
def test_top_k_and_radius_equal_brute_force(backend, dim, kind):
    rng = np.random.default_rng(dim * 7 + len(kind))
    books = random_codebooks(rng, 120, dim)
    index = create_index(backend, dim)
    index.build(list(books.items()))
    distance = get_distance(kind)
    ids = list(books)
    for trial in range(8):
        if trial % 2:
            query = books[ids[int(rng.integers(len(ids)))]]
            exclude = frozenset()
        else:
            query_id = ids[int(rng.integers(len(ids)))]
            query = (books[query_id] + rng.normal(scale=1.0, size=books[query_id].shape)).astype(np.float32)
            exclude = frozenset({query_id})
        want = oracle(books, query, kind, exclude)
        for k in (1, 5, len(want)):
            assert_same(index.top_k(query, k, distance, exclude), want[:k])
        # radii between two distinct distances: a radius equal to a distance would make the
        # answer depend on the last bit of two different (both correct) float computations
        values = np.unique([d for d, _ in want])
        between = (values[:-1] + values[1:]) / 2
        for radius in (0.0, np.inf, *between[[0, len(between) // 10, len(between) // 2, -1]]):
            assert_same(index.within(query, radius, distance, exclude),
                        [w for w in want if w[0] <= radius])
        # inclusive at the boundary, by the engine's own distance
        nearest = index.top_k(query, 1, distance, exclude)[0]
        assert nearest in index.within(query, nearest.distance, distance, exclude)


def test_k_larger_than_database_and_empty_results(backend):
    rng = np.random.default_rng(3)
    books = random_codebooks(rng, 5, 4, ties=False)
    index = create_index(backend, 4)
    index.build(list(books.items()))
    distance = get_distance("hausdorff")
    query = books[next(iter(books))]
    assert len(index.top_k(query, 50, distance)) == len(books)
    far = np.full((1, 4), 1e6, dtype=np.float32)
    assert index.within(far, 1.0, distance) == []
    assert index.top_k(query, 3, distance, exclude=frozenset(books)) == []


def test_search_after_adds_and_removes(backend):
    rng = np.random.default_rng(11)
    books = random_codebooks(rng, 60, 12)
    index = create_index(backend, 12)
    live = {}
    distance = get_distance("hausdorff")
    for step, (motion_id, book) in enumerate(books.items()):
        index.add(motion_id, book)
        live[motion_id] = book
        if step % 3 == 2:
            victim = list(live)[int(rng.integers(len(live)))]
            index.remove(victim)
            del live[victim]
    query = books[next(iter(books))]
    want = oracle(live, query, "hausdorff")
    assert_same(index.top_k(query, 10, distance), want[:10])
    assert_same(index.within(query, want[5][0], distance), [w for w in want if w[0] <= want[5][0]])
