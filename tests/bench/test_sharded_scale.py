"""``bench scale --backends sharded``: the parts the shards draw are the unsharded
collection split by the back-end's rule, and a small run agrees with brute force."""

import numpy as np
import pytest

from bench.codebooks import make_codebooks
from bench.sharded_scale import BLOCK_STREAM, block_count, make_part, model, run_sharded_scale

pytest.importorskip("ray")


def test_the_shards_parts_are_the_collection_split_by_id_mod_shards():
    n, dim = 1000, 6
    blocks = block_count(n, [1, 2, 4])
    assert blocks % 4 == 0
    ids, vectors, offsets = make_part(0, 1, n=n, blocks=blocks, dim=dim, seed=3)
    assert sorted(ids.tolist()) == list(range(1, n + 1)) and offsets[-1] == len(vectors)
    whole = {m: vectors[a:b] for m, a, b in zip(ids.tolist(), offsets[:-1], offsets[1:])}
    for shards in (2, 4):
        seen = set()
        for shard in range(shards):
            part_ids, part_vectors, part_offsets = make_part(shard, shards, n=n, blocks=blocks, dim=dim, seed=3)
            assert all(m % shards == shard for m in part_ids.tolist())
            for m, a, b in zip(part_ids.tolist(), part_offsets[:-1], part_offsets[1:]):
                np.testing.assert_array_equal(part_vectors[a:b], whole[m])
            seen |= set(part_ids.tolist())
        assert seen == set(whole)
    first = make_codebooks(len(range(1, n + 1, blocks)), dim, 3, stream=BLOCK_STREAM)
    np.testing.assert_array_equal(whole[1], first.codebook(0))  # the blocks are bench scale's codebooks


def test_a_small_run_agrees_with_brute_force_beside_the_unsharded_back_end():
    document = run_sharded_scale((400,), [1, 2], dim=8, queries=2, log=lambda message: None)
    rows = {r["backend"]: r for r in document["rows"]}
    assert set(rows) == {"fastscan", "sharded-1", "sharded-2"}
    assert all(r["agreement"] == 1.0 for r in rows.values())
    assert rows["sharded-2"]["memory_per_shard_mb"] < rows["sharded-1"]["memory_per_shard_mb"]
    assert rows["sharded-2"]["topk_vs_unsharded"] > 0
    base = rows["fastscan"]  # measured before and after the shards; the ratios are to both together
    assert base["topk_ms_p50_before"] > 0 and base["topk_ms_p50_after"] > 0
    assert (min(base["topk_ms_p50_before"], base["topk_ms_p50_after"]) <= base["topk_ms_p50"]
            <= max(base["topk_ms_p50_before"], base["topk_ms_p50_after"]))
    assert rows["sharded-2"]["topk_vs_unsharded"] == rows["sharded-2"]["topk_ms_p50"] / base["topk_ms_p50"]
    assert not any(key.startswith("_") or key.endswith("_this") for row in rows.values() for key in row)
    for row in (rows["sharded-1"], rows["sharded-2"]):  # a query's time: the shards' scan, inside it
        assert 0 < row["topk_shard_scan_ms_p50"] < row["topk_ms_p50"] and row["roundtrip_ms_p50"] > 0


def test_sharded_runs_alone_and_its_flags_are_checked(capsys):
    from bench.cli import main

    assert main(["scale", "--backends", "sharded,kdtree", "--sizes", "100"]) == 2
    assert "bench: error: --backends sharded runs alone" in capsys.readouterr().err
    assert main(["scale", "--backends", "sharded", "--shards", "two", "--sizes", "100"]) == 2
    assert "bench: error: --shards must be comma-separated integers, got 'two'" in capsys.readouterr().err


def test_the_model_adds_up_its_measured_inputs():
    """A made-up run whose inputs are round: scan 2 ms + 10 ms a million; a shard scans 1.5x
    slower while both cores scan; 1 ms fixed; the round trip grows 0.1 ms a shard; a codebook
    is 5,000 bytes of index and 6,000 of resident set, a shard process 200 MB."""
    def row(n, shards, topk, scan=None, trip=None):
        held = n / max(shards, 1)
        return {"n": n, "shards": shards, "topk_ms_p50": topk, "topk_shard_scan_ms_p50": scan,
                "roundtrip_ms_p50": trip, "memory_per_shard_mb": 5000 * held / 2**20,
                "rss_per_shard_mb": (6000 * held + 200e6) / 2**20}
    rows = [row(1e6, 0, 12.0), row(2e6, 0, 22.0)]
    for n in (1e6, 2e6):
        scan = 2 + 10 * n / 1e6
        rows += [row(n, 1, scan + 1, scan, 0.1), row(n, 2, 1.5 * (2 + 5 * n / 1e6) + 1, 1.5 * (2 + 5 * n / 1e6), 0.2),
                 row(n, 4, 40.0, 30.0, 0.4)]
    got = model({"rows": rows}, windows=64e6, machines=32, cores=2)
    assert got["model"] and got["shards"] == 64 and got["windows_per_shard"] == 1e6
    assert got["scan_ms_fit"] == pytest.approx({"intercept_ms": 2.0, "ms_per_million": 10.0})
    assert got["scan_slowdown_all_cores_busy"] == pytest.approx(1.5)
    assert got["fixed_ms_per_query"] == pytest.approx(1.0)
    assert got["driver_ms_per_further_shard"] == pytest.approx(0.1)
    assert got["topk_ms"] == pytest.approx(12 * 1.5 + 1 + 63 * 0.1)
    assert got["index_bytes_per_codebook"] == pytest.approx(5000) and got["shard_process_bytes"] == pytest.approx(200e6)
    assert got["rss_gib_per_machine"] == pytest.approx((6000 * 64e6 / 32 + 2 * 200e6) / 2**30)
