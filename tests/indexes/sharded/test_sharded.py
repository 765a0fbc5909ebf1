"""The sharded back-end's own promises: its partition, its options, building parts
inside the shards, and a dead shard. Its exactness against brute force is in the common suites
(test_indexes.py, test_search.py), where it runs like every other back-end."""

import re
import socket
import threading

import numpy as np
import pytest
from oracles import assert_same
from oracles import ranked as oracle
from support import kill_shard

from engine.codebook.distances import get_distance
from indexes.errors import CodebookError, IndexFileError, IndexOptionError, ShardUnavailableError
from indexes.sharded import driver
from indexes.registry import create_index
from indexes.search import Match, SearchStats
from indexes.sharded.driver import part_path
from indexes.sharded.line import Line, LineBroken
from indexes.sharded.wire import decode_answer, decode_request, encode_answer, encode_request
from indexes.sharded.worker import shard_of

ray = pytest.importorskip("ray")


def books_of(count: int, dim: int = 5, seed: int = 1) -> dict[int, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {m: rng.normal(size=(int(rng.integers(1, 7)), dim)).astype(np.float32) for m in range(count)}


def some_part(shard: int, shards: int):
    """A part made inside a shard's actor: the motions of ``books_of(40)`` this shard owns."""
    books = books_of(40)
    mine = [m for m in books if shard_of(m, shards) == shard]
    offsets = np.r_[0, np.cumsum([len(books[m]) for m in mine])]
    return np.array(mine), np.concatenate([books[m] for m in mine]), offsets


def test_motions_live_on_shard_id_mod_n_and_the_driver_keeps_no_codewords():
    books = books_of(30)
    index = create_index("sharded", 5, shards=3)
    index.build(books)
    held = [set(ray.get(actor.held.remote())[0].tolist()) for actor in index.actors]
    assert held == [{m for m in books if m % 3 == s} for s in range(3)]
    assert len(index.table) == 0 and index.n_motions == 30 and len(index) == sum(len(b) for b in books.values())
    per_shard = index.shard_memory()
    assert len(per_shard) == 3 and index.memory_bytes() == sum(m["index_bytes"] for m in per_shard)
    assert len({m["pid"] for m in per_shard}) == 3  # one process a shard


def test_build_parts_makes_each_part_inside_its_shard():
    index = create_index("sharded", 5, shards=2)
    reports = index.build_parts(some_part)
    books = books_of(40)
    assert [r["motions"] for r in reports] == [20, 20] and index.n_motions == 40
    distance = get_distance("hausdorff")
    query = books[7] + 0.05
    assert_same(index.top_k(query, 6, distance), oracle(books, query)[:6])
    with pytest.raises(CodebookError, match="builds an empty sharded index"):
        index.build_parts(some_part)


def test_a_failed_build_leaves_the_index_as_it_was():
    index = create_index("sharded", 5)
    index.build(books_of(6))
    bad = {10: np.ones((2, 5)), 11: np.full((2, 5), np.nan)}
    with pytest.raises(CodebookError, match="NaN"):
        index.build(bad)
    with pytest.raises(CodebookError, match="motion 3 is already in the index"):
        index.build({12: np.ones((1, 5)), 3: np.ones((1, 5))})
    assert index.n_motions == 6 and 10 not in index and 12 not in index
    index.add(10, np.ones((2, 5)))  # what was staged and dropped does not linger in the shard
    assert sorted(index.motion_ids().tolist()) == [0, 1, 2, 3, 4, 5, 10]


@pytest.mark.parametrize("exclude", [frozenset(), frozenset({3, 2**40})])
def test_a_search_travels_as_bytes_and_back_exactly(exclude):
    query = np.random.default_rng(3).normal(size=(5, 7)).astype(np.float32)
    key, got, value, excluded = decode_request(encode_request(2, query, 0.1 + 0.2, exclude))
    assert key == 2 and got.dtype == np.float32 and np.array_equal(got, query)
    assert value == 0.1 + 0.2 and excluded == exclude
    for found in ([], [Match(5, 0.1 + 0.2), Match(2**40, 5e-324)]):
        assert decode_answer(encode_answer(found, SearchStats(3, 4), 0.25)) == (found, SearchStats(3, 4), 0.25)


def test_a_dead_shard_is_rebuilt_from_the_source_and_the_query_stays_exact(caplog):
    books = books_of(50)
    index = create_index("sharded", 5)
    index.build(books)
    index.set_codebook_source(lambda: iter(sorted(books.items())))
    distance = get_distance("hausdorff")
    query = books[11] + 0.1
    assert_same(index.top_k(query, 8, distance), oracle(books, query)[:8])  # the shards now know the distance
    dead = index.actors[1]
    kill_shard(dead)
    assert_same(index.top_k(query, 8, distance), oracle(books, query)[:8])  # retried on a shard told it again
    assert index.actors[1] is not dead
    assert re.search(r"shard 1 of 2 of the sharded index died; rebuilding its 25 motions from the database",
                     caplog.text)
    assert index.n_motions == 50


def test_searches_go_over_the_lines_and_by_ray_when_a_line_breaks():
    books = books_of(40)
    index = create_index("sharded", 5)
    index.build(books)
    distance = get_distance("hausdorff")
    query = books[5] + 0.1
    assert_same(index.top_k(query, 6, distance), oracle(books, query)[:6])
    assert all(line is not None for line in index._lines)  # the first search opened them
    index._lines[1]._connection.shutdown(socket.SHUT_RDWR)  # broken under the index
    assert_same(index.within(query, 1.5, distance), [(d, m) for d, m in oracle(books, query) if d <= 1.5])
    assert index._lines == [None, None]  # closed, so that none holds an answer nobody read
    assert_same(index.top_k(query, 6, distance), oracle(books, query)[:6])
    assert all(line is not None for line in index._lines)  # and opened again


def test_a_line_that_cannot_be_opened_is_not_tried_again_and_searches_go_by_ray(monkeypatch, caplog):
    books = books_of(30)
    index = create_index("sharded", 5)
    index.build(books)
    tried = []

    def refused(address, secret, timeout):
        tried.append(address)
        raise LineBroken(f"cannot open a line to the shard at {address[0]}:{address[1]}: refused")

    monkeypatch.setattr(driver, "Line", refused)
    distance = get_distance("hausdorff")
    for query in (books[1], books[2] + 0.1, books[3]):
        assert_same(index.top_k(query, 4, distance), oracle(books, query)[:4])
    assert len(tried) == 1  # once: a refused line is not asked for at every search
    assert re.search(r"cannot open a line to the shard at .*: refused; searches of this sharded index go by Ray",
                     caplog.text)


def test_an_interrupted_search_leaves_no_answer_on_a_line(monkeypatch):
    books = books_of(30)
    index = create_index("sharded", 5)
    index.build(books)
    distance = get_distance("hausdorff")
    index.top_k(books[1], 3, distance)

    def interrupted(line):
        raise KeyboardInterrupt

    with monkeypatch.context() as patched:
        patched.setattr(Line, "answer", interrupted)
        with pytest.raises(KeyboardInterrupt):
            index.top_k(books[2], 3, distance)
    assert index._lines == [None, None]
    for query in (books[3], books[4] + 0.2):  # a stale answer would be read as this one's
        assert_same(index.top_k(query, 3, distance), oracle(books, query)[:3])


def test_searches_from_two_threads_at_once_stay_exact():
    """One thread's searches hold the lines, the other's go by Ray meanwhile: both reach the
    same shards, which answer one call at a time."""
    books = books_of(60)
    index = create_index("sharded", 5)
    index.build(books)
    distance = get_distance("hausdorff")
    queries = [books[m] + 0.05 * (m % 3) for m in range(0, 60, 3)]
    wrong, errors = [], []

    def search_all() -> None:
        try:
            for query in queries:
                try:
                    assert_same(index.top_k(query, 5, distance), oracle(books, query)[:5])
                except AssertionError:
                    wrong.append(query)
        except Exception as exc:  # reported below: a thread's exception would be lost
            errors.append(exc)

    threads = [threading.Thread(target=search_all) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors and not wrong


def test_a_dead_shard_without_a_source_is_a_clear_error():
    index = create_index("sharded", 5)
    index.build(books_of(10))
    kill_shard(index.actors[0])
    with pytest.raises(ShardUnavailableError, match="shard 0 of 2 of the sharded index died, and the index has no"
                                                   " database to rebuild it from"):
        index.top_k(books_of(10)[0], 3, get_distance("hausdorff"))


@pytest.mark.parametrize("options, message", [
    ({"shards": 0}, "sharded option shards must be a positive integer (at most 4096), got 0"),
    ({"shard_cpus": 0}, "sharded option shard_cpus must be a positive number (at most 256), got 0"),
    ({"inner": "faiss-hnsw"}, "sharded option inner must be an exact back-end (faiss, fastscan, kdtree, rtree),"
                              " got 'faiss-hnsw'"),
    ({"inner": "sharded"}, "sharded option inner must be an exact back-end"),
    ({"inner_options": {"probes": 0}}, "fastscan option probes must be a positive integer (at most 256), got 0"),
    ({"inner_options": {"nope": 1}}, "sharded option inner_options: "),
    ({"shards": 8, "shard_cpus": 1}, "8 shards of 1 CPU(s) need 8 CPUs; the Ray cluster has 2"),
])
def test_bad_options_name_the_option_and_value(options, message):
    with pytest.raises((IndexOptionError, ShardUnavailableError), match=re.escape(message)):
        create_index("sharded", 4, **options)


def test_parts_are_saved_beside_the_manifest_and_checked(tmp_path):
    index = create_index("sharded", 5)
    index.build(books_of(20))
    path = tmp_path / "db.sharded.index"
    index.save(path, token="db:3", content="c")
    parts = [part_path(path, s, 2) for s in range(2)]
    assert all(p.exists() for p in parts)
    loaded = type(index).load(path, token="db:3", content="c")
    assert sorted(loaded.motion_ids().tolist()) == list(range(20))
    loaded.close()  # its shards go back for the next loads (the test's Ray has 2 CPUs)
    good = parts[1].read_bytes()
    parts[1].write_bytes(good[:-1] + bytes([good[-1] ^ 1]))
    with pytest.raises(IndexFileError, match=re.escape(f"index file {parts[1]} is corrupt (checksum mismatch)")):
        type(index).load(path, token="db:3", content="c")
    index.save(tmp_path / "other.index", token="db:4", content="c")
    parts[1].write_bytes(part_path(tmp_path / "other.index", 1, 2).read_bytes())  # a part of another save
    with pytest.raises(IndexFileError, match="stale or from another database"):
        type(index).load(path, token="db:3", content="c")
    create_index("sharded", 5, shards=1).save(path, token="db:5")  # another shard count: old parts go
    assert not any(p.exists() for p in parts) and part_path(path, 0, 1).exists()


def test_shards_start_only_on_free_cpus_with_a_clear_message():
    held = create_index("sharded", 4, shards=2, shard_cpus=0.75)
    with pytest.raises(ShardUnavailableError, match=r"2 more shard\(s\) of 0.75 CPU\(s\) need 1.5 CPUs; the Ray"
                                                    r" cluster has 0.5 of 2 free"):
        create_index("sharded", 4, shards=2, shard_cpus=0.75)
    held.close()
    with pytest.raises(ShardUnavailableError, match="this sharded index is closed"):
        held.add(1, np.ones((1, 4)))


def test_an_address_is_checked_before_ray_is_asked():
    from indexes.sharded.cluster import check_reachable

    with pytest.raises(ShardUnavailableError, match=r"cannot reach the Ray cluster at 127.0.0.1:1 \(.*\); start one"
                                                    r" with `ray start --head`"):
        check_reachable("127.0.0.1:1")  # port 1: nothing listens there
    with pytest.raises(IndexOptionError, match="sharded option address is '127.0.0.1:1', but this process is"
                                               " already connected to the Ray cluster at"):
        create_index("sharded", 4, address="127.0.0.1:1")


def test_freeing_idle_shards_imports_no_ray_in_a_process_that_started_none():
    import subprocess
    import sys

    code = ("import sys\nfrom indexes.sharded.pool import release_idle_shards\nrelease_idle_shards()\n"
            "print('ray' in sys.modules)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "False"
