"""Shared fixtures: small synthetic motion sets and database files in a temporary folder."""

import pytest

from indexes.sharded.pool import release_idle_shards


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


@pytest.fixture(scope="module", params=["sqlite", "postgres"])
def module_location(request, tmp_path_factory):
    """Where a module's shared motion database goes, on each store (a SQLite file path, or a
    new PostgreSQL database, dropped after the module); the store's files go to the module's
    folder (also for server processes the module starts: they inherit the environment)."""
    folder = tmp_path_factory.mktemp(f"store-{request.param}")
    if request.param == "sqlite":
        yield str(folder / "motions.db")
        return
    cluster = request.getfixturevalue("postgres_cluster")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("BIPED_CACHE_DIR", str(folder / "cache"))
        url = cluster.create_database()
        yield url
        cluster.drop_database(url)


@pytest.fixture(params=["sqlite", "postgres"])
def location(request, tmp_path):
    """Where a new motion database goes, on each store: a SQLite file path, or a PostgreSQL URL."""
    if request.param == "sqlite":
        return str(tmp_path / "motions.db")
    return request.getfixturevalue("postgres_url")
@pytest.fixture(scope="session", autouse=True)
def local_ray(request):
    """Issue 18: one local Ray of 2 CPUs for the whole session, started only when a collected
    test names the sharded back-end or asks for ``ray_cluster`` (parallel ingest), and before
    any test's memory cap (Ray's own processes start from this one and would inherit it)."""
    if not any("sharded" in item.nodeid or "ray_cluster" in getattr(item, "fixturenames", ())
               for item in request.session.items):
        yield None
        return
    import logging
    import os
    import sys

    from indexes.sharded.cluster import start_ray

    # the shards unpickle what tests send them (a distance class of a test module): same sys.path
    paths = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}
    ray = start_ray(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING,
                    runtime_env=paths)
    yield ray
    ray.shutdown()


@pytest.fixture
def ray_cluster(local_ray):
    """The session's local Ray, for tests that run Ray tasks themselves, with the CPUs that
    shards of earlier tests' dropped indexes held given back (else the tasks wait for them)."""
    import gc

    assert local_ray is not None, "local_ray starts Ray whenever a collected test asks for ray_cluster"
    gc.collect()  # indexes of earlier tests' databases retire their shards when collected
    release_idle_shards()
    return local_ray


@pytest.fixture
def paper_db(tmp_path, capsys):
    """A paper-preset database file made by the CLI: three walks and two runs."""
    from support import run_cli as run

    path = tmp_path / "p.db"
    assert run(capsys, "init", path)[0] == 0
    assert run(capsys, "add", path, "--synthetic", "walk", "--count", "3", "--quiet")[0] == 0
    assert run(capsys, "add", path, "--synthetic", "run", "--count", "2", "--quiet")[0] == 0
    return path
