"""Occupancy-weighted EMD and the centroid distance (engine/codebook/transport.py): the solvers agree, the centroid bound holds,
and the exact search through the centroid index equals brute force on every back-end."""

from dataclasses import replace

import numpy as np
import pytest

from engine import MotionDatabase, synthetic
from engine.settings import load_settings
from engine.codebook.transport import emd
from indexes.transport_search import centroid


def test_pot_and_linprog_agree_and_the_centroid_is_a_lower_bound():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b = rng.normal(size=(rng.integers(1, 9), 5)), rng.normal(size=(rng.integers(1, 9), 5))
        wa, wb = rng.random(len(a)) + 0.01, rng.random(len(b)) + 0.01
        pot, lp = emd(a, wa, b, wb, solver="pot"), emd(a, wa, b, wb, solver="linprog")
        assert pot == pytest.approx(lp, rel=1e-6, abs=1e-9)
        bound = np.linalg.norm(centroid(a, wa / wa.sum()) - centroid(b, wb / wb.sum()))
        assert bound <= pot + 1e-9
    assert emd(a, wa, a, wa) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("distance", ["emd", "centroid"])
@pytest.mark.parametrize("backend", ["fastscan", "kdtree", "rtree", "faiss"])
def test_emd_and_centroid_search_are_exact_on_every_exact_backend(backend, distance):
    settings = load_settings(env={}, preset="capture")
    settings = replace(settings, backend=backend, distance=distance, cascade=replace(settings.cascade, candidates=0))
    motions = synthetic.generate_many(36, 21, kinds=synthetic.TRAVEL_SET_KINDS)
    with MotionDatabase.open(":memory:", settings) as db:
        ids = db.add_many(motions)
        state = db.cascade.state()
        radius = db.calibrated_radius()
        for query in ids[::5]:
            codewords, weights = np.array(db.index.codewords(query)), state.weights[query]
            want = db.cascade.brute_force(None, codewords, weights, frozenset({query}))
            got = db.query_id(query, k=8).hits
            assert [h.id for h in got] == [m.motion_id for m in want[:8]]
            assert np.allclose([h.distance for h in got], [m.distance for m in want[:8]])
            near = db.query_id(query, radius="auto").hits
            assert [h.id for h in near] == [m.motion_id for m in want if m.distance <= radius]

