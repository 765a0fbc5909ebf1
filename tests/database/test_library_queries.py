"""Queries through the library: k is checked, and the calibrated radius is stored until the
database changes."""

import pytest

from engine import MotionDatabase, synthetic


def test_the_library_refuses_k_zero(paper_db):
    from engine.errors import MotionError

    with MotionDatabase.open(paper_db) as db:
        with pytest.raises(MotionError, match="k must be"):
            db.query_id(1, k=0)


def test_the_calibrated_radius_is_stored_until_the_database_changes(paper_db, monkeypatch):
    from engine.database import calibration

    with MotionDatabase.open(paper_db) as db:
        first = db.query_id(1, radius="auto").radius
    calls = []
    real = calibration.pair_distances
    monkeypatch.setattr(calibration, "pair_distances", lambda *a, **k: calls.append(1) or real(*a, **k))
    with MotionDatabase.open(paper_db) as db:
        assert db.query_id(1, radius="auto").radius == first
        assert calls == []  # read from the file, not measured again
        db.add(synthetic.generate("kick", 5))
        db.query_id(1, radius="auto")
        assert calls == [1]  # the database changed: measured again
        db.query_id(1, radius="auto")
        assert calls == [1]
