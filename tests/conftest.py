"""Shared fixtures: small synthetic motion sets and database files in a temporary folder."""

import sys

import pytest


@pytest.fixture(scope="session")
def thirty():
    from engine.synthetic import named_set

    return named_set("30motions")


@pytest.fixture
def db_path(tmp_path):
    return tmp_path / "motions.db"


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

    import ray

    # the shards unpickle what tests send them (a distance class of a test module): same sys.path
    paths = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING,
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
    if "indexes.sharded" in sys.modules:
        sys.modules["indexes.sharded"].release_idle_shards()
    return local_ray
