"""Every registered codeword back-end against a plain-numpy oracle.

Exact back-ends must equal brute force: distances to 1e-9 (relative) and, within each group of
equal distances, the same set of ids (the faiss ``check_ref_knn_with_draws`` way; a group cut
by k must be a subset). Approximate back-ends are held to the contract's shape and to a loose
recall. The oracle below uses nothing from ``indexes``: float64 differences of the float32
values an index stores.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from oracles import set_distance
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from indexes.errors import BackendUnavailableError, IndexFileError, IndexOptionError, UnknownBackendError
from indexes import registry
from indexes.base import Capabilities, CodewordIndex
from indexes.registry import available_backends, backend_class, create_index

BACKENDS = available_backends()
DIMS = [1, 2, 3, 8, 16, 48, 70]
BITS = 20  # codeword ids: motion id << BITS | number in the codebook


# -- the oracle ---------------------------------------------------------------------------
def stored(values) -> np.ndarray:
    """What an index holds and measures: float32 values, as float64."""
    return np.atleast_2d(np.asarray(values)).astype(np.float32).astype(np.float64)


class Oracle:
    def __init__(self, codebooks: dict[int, np.ndarray]) -> None:
        self.codebooks = {int(m): stored(c) for m, c in codebooks.items()}

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.codebooks:
            return np.empty((0, 1)), np.empty(0, dtype=np.int64)
        vectors = np.vstack(list(self.codebooks.values()))
        ids = np.concatenate([(m << BITS) + np.arange(len(c)) for m, c in self.codebooks.items()])
        return vectors, ids

    def ranked(self, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All stored codewords by (distance, id)."""
        vectors, ids = self.rows()
        distances = np.sqrt(((stored(query)[0][None, :] - vectors) ** 2).sum(axis=1))
        order = np.lexsort((ids, distances))
        return distances[order], ids[order]

    def distance(self, query: np.ndarray, motion: int, aggregate: str) -> float:
        return set_distance(stored(query), self.codebooks[motion], aggregate)


def tie_groups(distances: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) runs of equal distances (to 1e-9 relative, chained)."""
    if len(distances) == 0:
        return []
    new = np.r_[True, distances[1:] > distances[:-1] * (1 + 1e-9) + 1e-300]
    starts = np.flatnonzero(new)
    return list(zip(starts.tolist(), np.r_[starts[1:], len(distances)].tolist()))


def assert_same_neighbours(got_d, got_i, ref_d, ref_i, k: int) -> None:
    """``got`` (one query's k results) against the oracle's full ranking."""
    real = min(k, len(ref_d))
    assert got_d.shape == (k,) and got_i.shape == (k,)
    assert np.all(got_i[real:] == -1) and np.all(np.isinf(got_d[real:]))
    np.testing.assert_allclose(got_d[:real], ref_d[:real], rtol=1e-9, atol=0)
    for start, stop in tie_groups(ref_d):
        if start >= real:
            break
        got = set(got_i[start: min(stop, real)].tolist())
        expected = set(ref_i[start:stop].tolist())
        assert got == expected if stop <= real else got <= expected


def assert_same_within(got, ref_d, ref_i, radius: float) -> None:
    inside = ref_d <= radius
    ref_d, ref_i = ref_d[inside], ref_i[inside]
    assert got.distances.shape == got.ids.shape == ref_d.shape
    np.testing.assert_allclose(got.distances, ref_d, rtol=1e-9, atol=0)
    for start, stop in tie_groups(ref_d):
        assert set(got.ids[start:stop].tolist()) == set(ref_i[start:stop].tolist())


def assert_contract_shape(index: CodewordIndex, oracle: Oracle, queries, neighbours, k: int) -> None:
    """What even an approximate back-end promises: shapes, order, padding, true distances."""
    vectors, ids = oracle.rows()
    by_id = dict(zip(ids.tolist(), vectors))
    assert neighbours.distances.shape == neighbours.ids.shape == (len(stored(queries)), k)
    assert neighbours.distances.dtype == np.float64 and neighbours.ids.dtype == np.int64
    for query, d, i in zip(stored(queries), neighbours.distances, neighbours.ids):
        real = i >= 0
        assert np.all(real[: real.sum()]), "padding (-1) must come last"
        assert np.all(np.diff(d[real]) >= 0) and np.all(np.isinf(d[~real]))
        assert len(set(i[real].tolist())) == real.sum()
        for distance, found in zip(d[real], i[real]):
            np.testing.assert_allclose(distance, np.sqrt(((query - by_id[found]) ** 2).sum()), rtol=1e-9)


# -- data -----------------------------------------------------------------------------------
def codebooks(rng: np.random.Generator, dim: int, style: str, dtype, motions: int = 36) -> dict[int, np.ndarray]:
    """Random codebooks with forced ties: a codeword shared across motions, one repeated inside
    a motion, and a whole codebook stored twice. ``grid`` data (small integers) also makes
    many distinct points equidistant; ``normal`` data needs rounding to float32."""
    ids = rng.choice(5000, size=motions, replace=False)
    books = {}
    for m in ids.tolist():
        size = int(rng.integers(1, 9))
        if style == "grid":
            books[m] = rng.integers(-3, 4, size=(size, dim)).astype(np.float64)
        else:
            books[m] = rng.normal(scale=2.0, size=(size, dim)) + rng.normal(scale=4.0, size=dim)
    keys = list(books)
    books[keys[0]] = np.vstack([books[keys[0]], books[keys[1]][:1]])   # shared across motions
    books[keys[2]] = np.vstack([books[keys[2]], books[keys[2]][:1]])   # repeated within one
    books[keys[3]] = books[keys[4]].copy()                             # a duplicated codebook
    return {m: c.astype(dtype) for m, c in books.items()}


def query_vectors(rng, books, dim, style, dtype, count=5) -> np.ndarray:
    stored_rows = np.vstack(list(books.values()))
    picks = stored_rows[rng.choice(len(stored_rows), size=2)]
    if style == "grid":
        fresh = rng.integers(-3, 4, size=(count - 2, dim)).astype(np.float64)
    else:
        fresh = stored_rows[rng.choice(len(stored_rows), size=count - 2)] + rng.normal(scale=0.5, size=(count - 2, dim))
    return np.vstack([picks, fresh]).astype(dtype)


def radii_between(distances: np.ndarray, count: int, rng) -> list[float]:
    """Radii strictly between consecutive distinct distances (no boundary ambiguity), plus 0."""
    distinct = np.unique(distances)
    gaps = [(a + b) / 2 for a, b in zip(distinct[:-1], distinct[1:]) if b > a * (1 + 1e-6) + 1e-12]
    chosen = rng.choice(gaps, size=min(count, len(gaps)), replace=False).tolist() if gaps else []
    return [0.0] + sorted(chosen)


def load_class(name: str) -> type[CodewordIndex]:
    try:
        return backend_class(name)
    except BackendUnavailableError as exc:
        pytest.skip(str(exc))


def make(name: str, dim: int, **options) -> CodewordIndex:
    return load_class(name)(dim, **options)


def is_exact(name: str) -> bool:
    return load_class(name).capabilities.exact


# -- codeword level -------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["f32", "f64"])
@pytest.mark.parametrize("style", ["grid", "normal"])
@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize("name", BACKENDS)
def test_knn_and_within_match_brute_force(name, dim, style, dtype):
    rng = np.random.default_rng([dim, len(style), np.dtype(dtype).itemsize])
    books = codebooks(rng, dim, style, dtype)
    index = make(name, dim)
    index.build(books)
    oracle = Oracle(books)
    queries = query_vectors(rng, books, dim, style, dtype)
    total = len(oracle.rows()[1])
    assert len(index) == total and index.n_motions == len(books)
    for k in (1, 7, total + 2):
        batch = index.nearest_codewords(queries, k)
        single = index.nearest_codewords(queries[0], k)
        if not is_exact(name):
            assert_contract_shape(index, oracle, queries, batch, k)
            continue
        np.testing.assert_array_equal(single.ids, batch.ids[:1])
        for q, query in enumerate(queries):
            ref_d, ref_i = oracle.ranked(query)
            assert_same_neighbours(batch.distances[q], batch.ids[q], ref_d, ref_i, k)
    for q, query in enumerate(queries):
        ref_d, ref_i = oracle.ranked(query)
        for radius in radii_between(ref_d, 4, rng) + [float(ref_d[-1]) * 2, np.inf]:
            got = index.codewords_within(query, radius)
            assert len(got) == 1
            if is_exact(name):
                assert_same_within(got[0], ref_d, ref_i, radius)
            else:
                assert np.all(got[0].distances <= radius) and np.all(np.diff(got[0].distances) >= 0)
                assert set(got[0].ids.tolist()) <= set(ref_i[ref_d <= radius].tolist())


@pytest.mark.parametrize("name", BACKENDS)
def test_ties_go_to_the_lower_id(name):
    if not is_exact(name):
        pytest.skip("approximate back-end")
    point = np.array([1.0, -2.0, 0.5])
    books = {9: np.array([point, point + 1]), 3: np.array([point + 2, point]), 7: np.array([point])}
    index = make(name, 3)
    for motion, codewords in books.items():
        index.add(motion, codewords)
    found = index.nearest_codewords(point, 2)
    np.testing.assert_array_equal(found.ids, [[(3 << BITS) + 1, 7 << BITS]])
    np.testing.assert_array_equal(found.distances, [[0.0, 0.0]])
    inside = index.codewords_within(point, 0.0)[0]
    np.testing.assert_array_equal(inside.ids, [(3 << BITS) + 1, 7 << BITS, 9 << BITS])
    # distinct codewords at one distance: (8, 0) and (4, 0) are both 1 from `point - 3`
    index.add(8, [point - 3 + [1, 0, 0]])
    index.add(4, [point - 3 - [0, 1, 0]])
    between = index.nearest_codewords(point - 3, 1)
    np.testing.assert_array_equal(between.ids, [[4 << BITS]])


@pytest.mark.parametrize("name", BACKENDS)
def test_empty_index_answers_nothing(name):
    index = make(name, 4)
    found = index.nearest_codewords(np.zeros((2, 4)), 3)
    assert found.ids.shape == (2, 3) and np.all(found.ids == -1) and np.all(np.isinf(found.distances))
    assert [len(n.ids) for n in index.codewords_within(np.zeros((2, 4)), 5.0)] == [0, 0]
    assert len(index.candidates(np.zeros((3, 4)), 5.0)[0]) == 0
    assert len(index.seeds(np.zeros((3, 4)), 5)) == 0


@pytest.mark.parametrize("name", BACKENDS)
def test_approximate_recall_on_easy_data(name):
    rng = np.random.default_rng(5)
    centres = rng.normal(scale=10.0, size=(20, 16))
    books = {m: centres[m % 20] + rng.normal(size=(int(rng.integers(5, 15)), 16)) for m in range(200)}
    index = make(name, 16)
    index.build(books)
    oracle = Oracle(books)
    queries = centres[rng.integers(0, 20, size=40)] + rng.normal(size=(40, 16))
    found = index.nearest_codewords(queries, 10)
    recall = np.mean([len(set(found.ids[q].tolist()) & set(oracle.ranked(query)[1][:10].tolist())) / 10
                      for q, query in enumerate(queries)])
    print(f"{name}: recall@10 = {recall:.3f}")
    assert recall > 0.5 if not is_exact(name) else recall == 1.0


# -- motion level ---------------------------------------------------------------------------
@pytest.mark.parametrize("aggregate", ["max", "mean"])
@pytest.mark.parametrize("dim", [2, 8, 48, 70])
@pytest.mark.parametrize("name", BACKENDS)
def test_candidates_cover_every_motion_within_radius(name, dim, aggregate):
    rng = np.random.default_rng([dim, len(aggregate), 11])
    centres = rng.normal(scale=6.0, size=(6, dim))
    books = {int(m): centres[m % 6] + rng.normal(size=(int(rng.integers(1, 10)), dim))
             for m in rng.choice(10_000, size=60, replace=False)}
    keys = list(books)
    books[keys[1]] = books[keys[0]].copy()
    index = make(name, dim)
    index.build(books)
    oracle = Oracle(books)
    for trial in range(4):
        base = books[keys[trial % 3]]
        query = stored(base + rng.normal(scale=0.2, size=base.shape))[: max(1, len(base) - trial % 2)]
        if trial == 3:
            query = stored(books[keys[0]])  # distance 0 to two motions
        truth = np.array([oracle.distance(query, m, aggregate) for m in keys])
        for radius in radii_between(truth, 5, rng) + [float(np.sort(truth)[0]), np.inf]:
            ids, bounds = index.candidates(query, radius, aggregate)
            assert ids.dtype == np.int64 and bounds.shape == ids.shape
            assert len(set(ids.tolist())) == len(ids) and set(ids.tolist()) <= set(keys)
            if not is_exact(name):
                continue
            got = dict(zip(ids.tolist(), bounds.tolist()))
            for motion, distance in zip(keys, truth):
                if distance <= radius:
                    assert motion in got, (motion, distance, radius)
                if motion in got:
                    assert got[motion] <= distance + 1e-9, (motion, got[motion], distance)
        seeds = index.seeds(query, 4)
        assert len(seeds) <= 4 and len(set(seeds.tolist())) == len(seeds) and set(seeds.tolist()) <= set(keys)


# -- updates ----------------------------------------------------------------------------------
def check_against(index: CodewordIndex, oracle: Oracle, rng, exact: bool) -> None:
    vectors, ids = oracle.rows()
    assert len(index) == len(ids) and sorted(index.motion_ids().tolist()) == sorted(oracle.codebooks)
    if not len(ids):
        return
    queries = vectors[rng.choice(len(vectors), size=2)] + rng.normal(scale=0.3, size=(2, vectors.shape[1]))
    for k in (2, len(ids) + 1):
        found = index.nearest_codewords(queries, k)
        for q, query in enumerate(queries):
            ref_d, ref_i = oracle.ranked(query)
            if exact:
                assert_same_neighbours(found.distances[q], found.ids[q], ref_d, ref_i, k)
            else:
                assert set(found.ids[q][found.ids[q] >= 0].tolist()) <= set(ids.tolist())
    if exact:
        ref_d, ref_i = oracle.ranked(queries[0])
        for radius in radii_between(ref_d, 2, rng):
            assert_same_within(index.codewords_within(queries[0], radius)[0], ref_d, ref_i, radius)
        query = next(iter(oracle.codebooks.values()))
        truth = {m: oracle.distance(query, m, "max") for m in oracle.codebooks}
        between = radii_between(np.array(list(truth.values())), 1, rng)
        radius = between[-1] if len(between) > 1 else float(max(truth.values())) * 1.5 + 1.0
        got = dict(zip(*(a.tolist() for a in index.candidates(query, radius, "max"))))
        assert all(m in got for m, d in truth.items() if d <= radius)
        assert all(got[m] <= truth[m] + 1e-9 for m in got)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ops=st.lists(st.tuples(st.sampled_from(["add", "add", "remove", "check"]), st.integers(0, 2**31)),
                    min_size=1, max_size=70),
       start=st.integers(0, 12))
@pytest.mark.parametrize("name", BACKENDS)
def test_add_remove_sequences_match_the_oracle(name, ops, start):
    rng = np.random.default_rng(start)
    dim = 5
    index = make(name, dim)
    initial = {m: stored(rng.normal(size=(int(rng.integers(1, 6)), dim))) for m in range(start)}
    index.build(initial)
    live = dict(initial)
    exact = is_exact(name)
    next_id = start
    for op, seed in ops:
        step = np.random.default_rng(seed)
        if op == "add":
            if live and step.random() < 0.3:  # a duplicate of a stored codebook: ties
                codewords = live[list(live)[step.integers(len(live))]].copy()
            else:
                codewords = stored(step.normal(size=(int(step.integers(1, 6)), dim)))
            motion = int(next_id if step.random() < 0.8 or not live else next_id + 1000)
            next_id += 1
            if motion in live:
                continue
            index.add(motion, codewords)
            live[motion] = codewords
        elif op == "remove" and live:
            motion = list(live)[step.integers(len(live))]
            index.remove(motion)
            del live[motion]
        else:
            check_against(index, Oracle(live), step, exact)
    check_against(index, Oracle(live), rng, exact)


@pytest.mark.parametrize("name", BACKENDS)
def test_many_adds_then_removals_stay_exact(name):
    """Long enough to pass every rebuild trigger: pending buffers, refits, compaction."""
    rng = np.random.default_rng(3)
    index = make(name, 12)
    live = {}
    for motion in range(150):
        live[motion] = rng.normal(size=(int(rng.integers(2, 8)), 12))
        index.add(motion, live[motion])
    check_against(index, Oracle(live), rng, is_exact(name))
    for motion in rng.permutation(150)[:110].tolist():
        index.remove(motion)
        del live[motion]
    check_against(index, Oracle(live), rng, is_exact(name))


# -- persistence --------------------------------------------------------------------------------
def answers(index: CodewordIndex, queries: np.ndarray, query_book: np.ndarray):
    """Every exact answer (seeds are a heuristic of the structure: a rebuilt tree may differ)."""
    found = index.nearest_codewords(queries, 4)
    inside = index.codewords_within(queries, 2.5)
    return ([found.distances, found.ids] + [a for n in inside for a in (n.distances, n.ids)]
            + list(index.candidates(query_book, 3.0, "max")) + list(index.candidates(query_book, 2.0, "mean")))


@pytest.mark.parametrize("removed", [0, 5], ids=["clean", "with-removals"])
@pytest.mark.parametrize("name", BACKENDS)
def test_save_load_round_trip(name, removed, tmp_path):
    rng = np.random.default_rng(8)
    books = {m: rng.normal(size=(int(rng.integers(1, 8)), 6)) for m in range(40)}
    index = make(name, 6)
    index.build(books)
    for motion in range(removed):
        index.remove(motion)
    queries = rng.normal(size=(3, 6))
    query_book = books[20] + rng.normal(scale=0.2, size=books[20].shape)
    path = tmp_path / "codewords.idx"
    index.save(path, token="db-1:gen-7")
    loaded = type(index).load(path, token="db-1:gen-7")
    assert type(loaded) is type(index) and loaded.options == index.options
    assert loaded.n_motions == index.n_motions and len(loaded) == len(index)
    for before, after in zip(answers(index, queries, query_book), answers(loaded, queries, query_book)):
        np.testing.assert_array_equal(before, after)
    assert set(loaded.seeds(query_book, 3).tolist()) <= set(loaded.motion_ids().tolist())
    loaded.add(1000, rng.normal(size=(3, 6)))  # still usable incrementally
    assert loaded.n_motions == index.n_motions + 1


@pytest.mark.parametrize("name", BACKENDS)
def test_load_refuses_stale_corrupt_or_foreign_files(name, tmp_path):
    index = make(name, 3)
    index.build({1: np.eye(3), 2: np.ones((2, 3))})
    path = tmp_path / "codewords.idx"
    index.save(path, token="db-1:gen-7")
    with pytest.raises(IndexFileError, match="stale or from another database"):
        type(index).load(path, token="db-1:gen-8")
    other = next(n for n in ("fastscan", "kdtree") if n != name)
    with pytest.raises(IndexFileError, match=f"belongs to back-end '{name}'"):
        backend_class(other).load(path)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(IndexFileError, match="corrupt"):
        type(index).load(path, token="db-1:gen-7")
    path.write_bytes(b"not an index")
    with pytest.raises(IndexFileError, match="corrupt"):
        type(index).load(path)


# -- registry and declarations ------------------------------------------------------------------
def test_unknown_backend_lists_the_valid_names():
    with pytest.raises(UnknownBackendError, match=r"unknown back-end 'kd'; available: .*fastscan.*kdtree"):
        create_index("kd", 3)


def test_backend_with_missing_library_fails_only_when_asked(monkeypatch):
    monkeypatch.setitem(registry._BACKENDS, "broken", ("indexes._no_such_module", "Broken", "no-such-pkg"))
    assert "broken" in available_backends()
    with pytest.raises(BackendUnavailableError, match=r"back-end 'broken' cannot be used.*pip install no-such-pkg"):
        create_index("broken", 3)


@pytest.mark.parametrize("name", BACKENDS)
def test_backends_declare_name_and_capabilities(name):
    cls = load_class(name)
    assert cls.name == name and isinstance(cls.capabilities, Capabilities)
    assert (cls.__module__ and __import__(cls.__module__, fromlist=["_"]).__doc__.strip())
    index = cls(4)
    assert ("exact" if cls.capabilities.exact else "approximate") in index.describe()


def test_faiss_hnsw_mode_is_declared_approximate():
    faiss_class = load_class("faiss")
    assert faiss_class.capabilities.exact
    approximate = faiss_class(8, mode="hnsw", M=8, ef_search=16)
    assert not type(approximate).capabilities.exact and type(approximate).name == "faiss-hnsw"
    assert approximate.options["ef_search"] == 16


@pytest.mark.parametrize("name, options, message", [
    ("kdtree", {"dims": 0}, "kdtree option dims must be a positive integer (at most 32), got 0"),
    ("kdtree", {"pending": 0}, "kdtree option pending must be a positive number (at most 100), got 0"),
    ("rtree", {"query_probes": 0}, "rtree option query_probes must be a positive integer (at most 256), got 0"),
    ("faiss", {"mode": "ivf"}, "faiss option mode must be 'flat' or 'hnsw', got 'ivf'"),
    ("faiss", {"threads": 0}, "faiss option threads must be a positive integer (at most 1024), got 0"),
    ("faiss-hnsw", {"ef_search": 0}, "faiss option ef_search must be a positive integer (at most 65536), got 0"),
])
def test_bad_options_name_the_option_and_value(name, options, message):
    with pytest.raises(IndexOptionError, match=re.escape(message)):
        make(name, 4, **options)


def test_the_index_layer_imports_nothing_from_the_engine():
    import subprocess
    import sys

    code = ("import sys, indexes, indexes.search, indexes.persist, indexes.options\n"
            "from indexes.registry import available_backends, backend_class\n"
            "for name in available_backends():\n"
            "    try:\n        backend_class(name)\n    except ImportError:\n        pass\n"
            "print(sorted(m for m in sys.modules if m == 'engine' or m.startswith('engine.')))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "[]"


@pytest.mark.parametrize("name", BACKENDS)
def test_motion_search_goes_through_the_contract(name):
    """``top_k`` and ``within`` are the contract's own methods (a composite back-end overrides
    them); by default they answer as the exact search over ``seeds`` and ``candidates``."""
    from indexes.search import SearchStats, brute_force

    class Hausdorff:
        aggregate = "max"

        def many(self, query, books):
            return np.array([Oracle({0: b}).distance(query, 0, "max") for b in books])

    rng = np.random.default_rng(4)
    books = {m: rng.normal(size=(int(rng.integers(1, 6)), 5)) for m in range(30)}
    index = make(name, 5)
    index.build(books)
    assert 3 in index and 99 not in index
    query = books[3] + rng.normal(scale=0.1, size=books[3].shape)
    want = brute_force({m: index.codewords(m) for m in books}, query, Hausdorff(), frozenset({3}))
    stats = SearchStats()
    got = index.top_k(query, 5, Hausdorff(), exclude=frozenset({3}), stats=stats)
    if is_exact(name):
        assert [m.motion_id for m in got] == [m.motion_id for m in want[:5]]
        assert stats.refined >= 5
        radius = (want[6].distance + want[7].distance) / 2
        assert [m.motion_id for m in index.within(query, radius, Hausdorff(), exclude=frozenset({3}))] == \
            [m.motion_id for m in want[:7]]
    else:
        assert len(got) == 5
