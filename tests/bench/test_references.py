"""The benchmarks' references: the chunked numpy brute force equals the engine's Hausdorff
distance, whatever the chunks, and the memory probe reads this process."""

import numpy as np

from bench.codebooks import make_codebooks
from bench.references import hausdorff_to_every_motion, ranking, rss_bytes, squared_norms
from engine.codebook.distances import hausdorff


def test_the_chunked_brute_force_equals_the_engines_hausdorff_in_either_precision():
    data = make_codebooks(40, 6, seed=2)
    query = make_codebooks(1, 6, seed=2, stream=1).codebook(0)
    want = np.array([hausdorff(query.astype(np.float64), data.codebook(i).astype(np.float64))
                     for i in range(data.n_motions)])
    norms = squared_norms(data.vectors, chunk_rows=7)
    np.testing.assert_allclose(norms, (data.vectors.astype(np.float64) ** 2).sum(axis=1))
    for chunk_rows in (1, 50, 10_000):
        exact = hausdorff_to_every_motion(query, data.vectors, data.offsets, norms, np.float64, chunk_rows)
        np.testing.assert_allclose(exact, want, rtol=1e-9)
    fast = hausdorff_to_every_motion(query, data.vectors, data.offsets, norms, np.float32)
    np.testing.assert_allclose(fast, want, rtol=1e-3)


def test_the_ranking_breaks_ties_by_lower_id():
    distances = np.array([2.0, 1.0, 2.0, 1.0])
    assert ranking(distances, np.array([9, 8, 7, 6])).tolist() == [3, 1, 2, 0]
    assert ranking(distances, np.arange(4)).tolist() == [1, 3, 0, 2]


def test_the_memory_probe_sees_an_allocation():
    before = rss_bytes()
    block = np.ones(64 << 20, dtype=np.uint8)
    assert before > 0 and rss_bytes() - before >= 32 << 20
    del block
