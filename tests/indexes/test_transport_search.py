"""The exact search by a transport distance through a centroid index (indexes/transport_search.py):
on every exact back-end its top-k and radius answers equal a brute force over every stored
motion, for the EMD handed in and for the centroid distance itself."""

import numpy as np
import pytest

from engine.codebook.distances import get_distance
from engine.codebook.transport import emd
from indexes import available_backends, backend_class
from indexes.registry import create_index
from indexes.transport_search import TransportSearch, centroid

EXACT = [name for name in available_backends() if backend_class(name).capabilities.exact and name != "sharded"]


def weighted_books(rng, count=40, dim=4):
    """Codebooks of 1-6 codewords with occupancy weights summing to one, one of them twice."""
    books = {}
    for m in range(count):
        size = int(rng.integers(1, 7))
        weights = rng.random(size) + 0.05
        books[m] = (rng.normal(scale=3, size=(size, dim)).astype(np.float32), weights / weights.sum())
    books[count] = books[0]  # a tie: the same codebook twice
    return books


def brute(measure, books, exclude=frozenset()):
    return sorted(((measure(m), m) for m in books if m not in exclude))


@pytest.mark.parametrize("backend", EXACT)
def test_top_k_and_radius_equal_brute_force(backend):
    rng = np.random.default_rng(11)
    books = weighted_books(rng)
    search = TransportSearch(books, lambda dim: create_index(backend, dim), emd, get_distance("hausdorff"))
    for query in (0, 7, 23):
        codewords, weights = books[query]
        stored = np.asarray(codewords, dtype=np.float64)
        exclude = frozenset({query})
        want = brute(lambda m: emd(stored, weights, *search.books[m]), books, exclude)
        for k in (1, 5, len(books)):
            got = search.top_k(codewords, weights, k, exclude)
            assert [m.motion_id for m in got] == [m for _, m in want[:k]]
            assert np.allclose([m.distance for m in got], [d for d, _ in want[:k]])
        radius = want[len(want) // 3][0]
        near = search.within(codewords, weights, radius, exclude)
        assert [m.motion_id for m in near] == [m for d, m in want if d <= radius]

        by_centroid = brute(lambda m: search.centroid_distance(codewords, weights, m), books, exclude)
        got = search.centroid_top_k(codewords, weights, 6, exclude)
        assert [m.motion_id for m in got] == [m for _, m in by_centroid[:6]]
        assert np.allclose([m.distance for m in got], [d for d, _ in by_centroid[:6]])


def test_the_centroid_bounds_the_transport_distance_and_an_empty_search_answers_nothing():
    rng = np.random.default_rng(5)
    books = weighted_books(rng, count=12)
    a, wa = books[1]
    b, wb = books[2]
    assert np.linalg.norm(centroid(a, wa) - centroid(b, wb)) <= emd(a, wa, b, wb) + 1e-9
    empty = TransportSearch({}, lambda dim: create_index("fastscan", dim), emd, get_distance("hausdorff"))
    assert empty.top_k(a, wa, 3) == [] and empty.within(a, wa, 10.0) == []
    assert empty.centroid_top_k(a, wa, 3) == [] and empty.centroid_within(a, wa, 10.0) == []
