"""Shared fixtures: small synthetic motion sets and database files in a temporary folder."""

import pytest


@pytest.fixture(scope="session")
def thirty():
    from engine.synthetic import named_set

    return named_set("30motions")


@pytest.fixture
def db_path(tmp_path):
    return tmp_path / "motions.db"


@pytest.fixture(scope="session")
def postgres_cluster():
    """A throwaway PostgreSQL cluster for the session (tests/support.py: PostgresCluster),
    stopped and removed afterwards, also when tests fail. Missing binaries skip the tests that
    need it, or fail them when $BIPED_REQUIRE_POSTGRES is 1 (CI)."""
    import os

    from support import REQUIRE_POSTGRES, PostgresCluster, postgres_binaries

    binaries = postgres_binaries()
    if binaries is None:
        message = "PostgreSQL binaries (initdb, pg_ctl) are not on PATH nor in /usr/lib/postgresql/*/bin"
        if os.environ.get(REQUIRE_POSTGRES) == "1":
            pytest.fail(f"{message}, and {REQUIRE_POSTGRES}=1 requires them", pytrace=False)
        pytest.skip(f"{message} (install postgresql to run the PostgreSQL store tests)")
    cluster = PostgresCluster(binaries)
    try:
        cluster.start()
        yield cluster
    finally:
        cluster.stop()


@pytest.fixture
def postgres_url(postgres_cluster, tmp_path, monkeypatch):
    """The URL of a new empty database on the session's cluster, dropped after the test; the
    store's files (index files, backups) go to this test's folder."""
    monkeypatch.setenv("BIPED_CACHE_DIR", str(tmp_path / "cache"))
    url = postgres_cluster.create_database()
    yield url
    postgres_cluster.drop_database(url)


@pytest.fixture(params=["sqlite", "postgres"])
def location(request, tmp_path):
    """Where a new motion database goes, on each store: a SQLite file path, or a PostgreSQL URL."""
    if request.param == "sqlite":
        return str(tmp_path / "motions.db")
    return request.getfixturevalue("postgres_url")
