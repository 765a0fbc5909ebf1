"""Shared fixtures: small synthetic motion sets and database files in a temporary folder."""

import pytest


@pytest.fixture(scope="session")
def thirty():
    from engine.synthetic import named_set

    return named_set("30motions")


@pytest.fixture
def db_path(tmp_path):
    return tmp_path / "motions.db"
