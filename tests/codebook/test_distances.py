"""Codebook distances against scipy, and the metric properties of symmetric Hausdorff."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.distance import directed_hausdorff as scipy_directed

from engine.codebook.distances import (DISTANCES, directed_hausdorff, get_distance, hausdorff, modified_hausdorff, occupancy,
                              weighted_modified_hausdorff)
from engine.errors import ConfigError, InvalidMotionError


def _sets(rng, dim):
    return rng.normal(size=(rng.integers(1, 30), dim)) * 10, rng.normal(size=(rng.integers(1, 30), dim)) * 10


@pytest.mark.parametrize("dim", [1, 2, 4, 36, 70])
def test_directed_and_symmetric_match_scipy(dim):
    rng = np.random.default_rng(dim)
    for _ in range(20):
        a, b = _sets(rng, dim)
        assert directed_hausdorff(a, b) == pytest.approx(scipy_directed(a, b)[0], rel=1e-12)
        assert hausdorff(a, b) == pytest.approx(max(scipy_directed(a, b)[0], scipy_directed(b, a)[0]), rel=1e-12)


def test_modified_hausdorff_is_max_of_directed_means():
    rng = np.random.default_rng(7)
    a, b = _sets(rng, 5)
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    assert modified_hausdorff(a, b) == pytest.approx(max(d.min(1).mean(), d.min(0).mean()))
    assert modified_hausdorff(a, b) <= hausdorff(a, b)


finite = st.floats(-1e3, 1e3, allow_nan=False)
point_sets = st.integers(1, 6).flatmap(
    lambda dim: st.tuples(*[arrays(np.float64, st.tuples(st.integers(1, 8), st.just(dim)), elements=finite)
                            for _ in range(3)]))


@settings(max_examples=200, deadline=None)
@given(point_sets)
def test_symmetric_hausdorff_is_a_metric_on_finite_sets(sets):
    a, b, c = sets
    assert hausdorff(a, b) == hausdorff(b, a)
    assert hausdorff(a, a) == 0.0
    assert hausdorff(a, b) >= 0
    assert hausdorff(a, c) <= hausdorff(a, b) + hausdorff(b, c) + 1e-9 * (1 + hausdorff(a, c))
    assert modified_hausdorff(a, b) == modified_hausdorff(b, a)


def test_registry_and_errors():
    assert set(DISTANCES) == {"hausdorff", "modified_hausdorff"}
    assert get_distance("hausdorff").aggregate == "max"
    with pytest.raises(ConfigError, match="unknown distance 'emd'; valid: hausdorff, modified_hausdorff"):
        get_distance("emd")
    with pytest.raises(InvalidMotionError, match="equal width"):
        hausdorff(np.zeros((2, 3)), np.zeros((2, 4)))
    with pytest.raises(InvalidMotionError):
        hausdorff(np.zeros((0, 3)), np.zeros((2, 3)))


def test_batched_distances_equal_single_pairs_bit_for_bit():
    rng = np.random.default_rng(5)
    query = rng.normal(size=(17, 36)).astype(np.float32)
    books = [rng.normal(size=(int(rng.integers(1, 30)), 36)).astype(np.float32) for _ in range(40)]
    for name in DISTANCES:
        distance = get_distance(name)
        single = [distance(query, b) for b in books]
        assert distance.many(query, books).tolist() == single
        assert distance.many(query, books[7:9]).tolist() == single[7:9]
        assert distance.many(query, []).shape == (0,)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["hausdorff", "modified_hausdorff"]))
def test_a_batch_gives_each_pair_its_own_value_bit_for_bit(seed, name):
    rng = np.random.default_rng(seed)
    dim = int(rng.integers(1, 40))
    query = rng.normal(size=(int(rng.integers(1, 20)), dim)).astype(np.float32)
    books = [rng.normal(size=(int(rng.integers(1, 20)), dim)).astype(np.float32) for _ in range(int(rng.integers(1, 12)))]
    books.append(books[0].copy())          # a duplicate codebook
    distance = get_distance(name)
    together = distance.many(query, books)
    alone = np.array([distance(query, b) for b in books])
    assert np.array_equal(together, alone)
    assert together[0] == together[-1]
    # and both agree with the textbook formula to rounding
    for book, value in zip(books, together):
        d = np.sqrt(((query[:, None, :].astype(np.float64) - book[None].astype(np.float64)) ** 2).sum(-1))
        forward, backward = (d.min(1).max(), d.min(0).max()) if name == "hausdorff" else (d.min(1).mean(), d.min(0).mean())
        assert value == pytest.approx(max(forward, backward), rel=1e-12)


def test_weighted_modified_hausdorff_weights_codewords_by_their_keyframes():
    a = np.array([[0.0, 0.0], [10.0, 0.0]])
    b = np.array([[0.0, 0.0]])
    # a's far codeword stands for one keyframe of ten: it counts a tenth
    wa = occupancy(np.array([0] * 9 + [1]), 2)
    assert np.allclose(wa, [0.9, 0.1])
    assert weighted_modified_hausdorff(a, b, wa, np.ones(1)) == pytest.approx(1.0)
    assert weighted_modified_hausdorff(a, b, np.full(2, 0.5), np.ones(1)) == pytest.approx(modified_hausdorff(a, b))
    with pytest.raises(InvalidMotionError, match="weights"):
        weighted_modified_hausdorff(a, b, np.ones(3), np.ones(1))
