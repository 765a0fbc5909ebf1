"""Quantizers: the paper's worked example, termination on degenerate input, properties."""

from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from engine.errors import ConfigError, InvalidMotionError
from engine.codebook.quantize import enhanced_lbg, lbg, lbg_split, quantize
from engine.settings.quantizer import INSERTIONS
from engine.settings import QuantizerParams

ARM = np.array([(10, 20, 20, 30), (10, 20, 20, 35), (10, 20, 25, 35), (10, 20, 25, 35), (15, 25, 25, 30),
                (15, 25, 30, 30), (15, 25, 30, 25), (20, 35, 30, 25), (20, 35, 35, 20), (20, 35, 35, 15)], float)


def test_paper_worked_example_reaches_s_with_three_or_four_codewords_on_most_seeds():
    sizes = Counter()
    for seed in range(100):
        book = enhanced_lbg(ARM, QuantizerParams(seed=seed))
        assert book.distortion <= 4.0
        assert book.codewords.shape[1] == 4
        sizes[book.size] += 1
    assert sizes[3] + sizes[4] >= 70, sizes
    assert max(sizes) <= 6


def test_distortion_is_mean_distance_to_the_stored_codewords():
    book = enhanced_lbg(ARM, QuantizerParams(seed=3))
    nearest = np.linalg.norm(ARM[:, None] - book.codewords[None].astype(float), axis=2).min(axis=1)
    assert book.distortion == pytest.approx(nearest.mean())
    assert np.array_equal(book.assignment, np.linalg.norm(ARM[:, None] - book.codewords[None], axis=2).argmin(1))


def test_mse_distortion_option_measures_squared_distances():
    params = QuantizerParams(seed=3, distortion="mse", target_distortion=16.0)
    book = enhanced_lbg(ARM, params)
    nearest = np.linalg.norm(ARM[:, None] - book.codewords[None].astype(float), axis=2).min(axis=1)
    assert book.distortion == pytest.approx(np.mean(nearest ** 2))
    assert book.distortion <= 16.0


def test_same_seed_same_codebook_and_seeds_differ():
    a = enhanced_lbg(ARM, QuantizerParams(seed=5))
    b = enhanced_lbg(ARM, QuantizerParams(seed=5))
    assert np.array_equal(a.codewords, b.codewords)
    assert len({enhanced_lbg(ARM, QuantizerParams(seed=s)).codewords.tobytes() for s in range(20)}) > 1


@pytest.mark.parametrize("insertion", INSERTIONS)
def test_every_insertion_rule_reaches_the_target(insertion):
    for seed in range(20):
        book = enhanced_lbg(ARM, QuantizerParams(seed=seed, insertion=insertion))
        assert book.distortion <= 4.0


@pytest.mark.parametrize("vectors", [
    np.array([[1.0, 2.0, 3.0]]),                      # one keyframe
    np.tile([[5.0, -5.0]], (12, 1)),                  # all identical
    np.repeat([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]], 4, axis=0),  # duplicates
])
@pytest.mark.parametrize("method", ["enhanced-lbg", "lbg", "lbg-split"])
def test_degenerate_input_terminates_with_no_more_codewords_than_distinct_vectors(vectors, method):
    book = quantize(vectors, QuantizerParams(method=method, size=8, target_distortion=0.0))
    distinct = len(np.unique(vectors, axis=0))
    assert 1 <= book.size <= distinct
    if method == "enhanced-lbg":
        assert book.distortion == 0.0
    assert len(book.assignment) == len(vectors)


def test_lbg_gives_the_asked_size_and_split_doubles():
    data = np.random.default_rng(0).normal(size=(64, 3))
    assert lbg(data, QuantizerParams(method="lbg", size=5)).size == 5
    assert lbg_split(data, QuantizerParams(method="lbg-split", size=8)).size == 8
    assert lbg_split(data, QuantizerParams(method="lbg-split", size=5)).size == 8  # rounded up to a power of two


def test_zero_target_keeps_every_distinct_vector():
    data = np.random.default_rng(1).integers(0, 5, size=(30, 2)).astype(float)
    book = enhanced_lbg(data, QuantizerParams(target_distortion=0.0))
    assert book.distortion == 0.0
    assert book.size == len(np.unique(data, axis=0))


@pytest.mark.parametrize("bad", [np.empty((0, 3)), np.array([1.0, 2.0]), np.array([[1.0, np.nan]]),
                                 np.array([[np.inf, 0.0]])])
def test_unusable_input_is_refused(bad):
    with pytest.raises(InvalidMotionError):
        enhanced_lbg(bad)


@pytest.mark.parametrize("field, value, message", [
    ("method", "kmeans", "unknown method 'kmeans'; valid: enhanced-lbg, lbg, lbg-split"),
    ("insertion", "best", "unknown insertion 'best'"),
    ("distortion", "max", "unknown distortion 'max'"),
    ("target_distortion", -1.0, "target_distortion must be"),
    ("size", 0, "size must be a positive integer"),
])
def test_bad_parameters_name_the_parameter(field, value, message):
    with pytest.raises(ConfigError, match=message):
        QuantizerParams(**{field: value})


# Values exactly representable in float32 (codewords are stored as float32).
_values = arrays(np.float32, st.tuples(st.integers(1, 25), st.integers(1, 5)),
                 elements=st.floats(-200, 200, width=32)).map(lambda a: a.astype(np.float64))


@settings(max_examples=150, deadline=None)
@given(vectors=_values, target=st.floats(0.0, 50.0), seed=st.integers(0, 2**16),
       insertion=st.sampled_from(INSERTIONS), distortion=st.sampled_from(["mean", "mse"]))
def test_enhanced_lbg_reaches_target_and_never_exceeds_distinct_count(vectors, target, seed, insertion, distortion):
    book = enhanced_lbg(vectors, QuantizerParams(target_distortion=target, seed=seed, insertion=insertion,
                                                 distortion=distortion))
    assert book.distortion <= target
    assert book.size <= len(np.unique(vectors, axis=0))
    assert len(np.unique(book.codewords, axis=0)) == book.size
    assert book.assignment.min() >= 0 and book.assignment.max() < book.size
    assert len(np.unique(book.assignment)) == book.size  # no unused codeword


@settings(max_examples=60, deadline=None)
@given(vectors=_values, size=st.integers(1, 12), method=st.sampled_from(["lbg", "lbg-split"]))
def test_fixed_size_methods_never_exceed_distinct_count(vectors, size, method):
    book = quantize(vectors, QuantizerParams(method=method, size=size))
    assert 1 <= book.size <= len(np.unique(vectors, axis=0))


def test_quantizer_params_built_in_code_refuse_a_negative_seed():
    from engine.errors import ConfigError

    with pytest.raises(ConfigError, match="seed must be an integer >= 0, got -1"):
        QuantizerParams(seed=-1)
