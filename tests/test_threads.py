"""One BLAS thread by default for ingest and the command entry points, more on request with
``BIPED_THREADS``: on a small machine, BLAS's default of a thread per core oversubscribes the
cores that the processes and pools of the engine already use (the measured cost is in
docs/configuration.md)."""

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from engine.database import MotionDatabase


def blas_threads_now() -> set[int]:
    return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}


@pytest.fixture
def two_threads(monkeypatch):
    """BLAS at 2 threads around the test (what a 2-core machine runs by default)."""
    monkeypatch.delenv("BIPED_THREADS", raising=False)
    if not blas_threads_now():
        pytest.skip("no BLAS library threadpoolctl can see")
    with threadpool_limits(limits=2, user_api="blas"):
        yield


def test_blas_threads_defaults_to_one_and_restores(two_threads):
    from engine.threads import blas_threads

    with blas_threads():
        assert blas_threads_now() == {1}
    assert blas_threads_now() == {2}


def test_the_environment_asks_for_more_and_all_means_the_libraries_own(two_threads, monkeypatch):
    from engine.threads import blas_threads, configured_threads

    monkeypatch.setenv("BIPED_THREADS", "2")
    assert configured_threads() == 2
    with blas_threads():
        assert blas_threads_now() == {2}
    with blas_threads(1):  # an explicit value (a config key) wins over the environment
        assert blas_threads_now() == {1}
    monkeypatch.setenv("BIPED_THREADS", "all")
    assert configured_threads() is None
    with blas_threads():
        assert blas_threads_now() == {2}


@pytest.mark.parametrize("value", ["0x", "-1", "0", "1.5", "", "many"])
def test_a_bad_thread_count_is_a_config_error_naming_the_variable(value, monkeypatch):
    from engine.errors import ConfigError
    from engine.threads import configured_threads

    monkeypatch.setenv("BIPED_THREADS", value)
    with pytest.raises(ConfigError, match="BIPED_THREADS"):
        configured_threads()


def test_ingest_runs_on_one_blas_thread(two_threads, tmp_path, monkeypatch):
    from bench.accuracy import render_synthetic
    from engine import ingest
    from engine.database.writes import ingest_files

    seen = []
    original = ingest.motion_from_clip

    def recording(*args, **kwargs):
        seen.append(blas_threads_now())
        return original(*args, **kwargs)

    monkeypatch.setattr(ingest, "motion_from_clip", recording)
    paths = render_synthetic(tmp_path / "clips", 1)
    with MotionDatabase.open(tmp_path / "m.db", create=True) as db:
        report = ingest_files(db, paths)
    assert len(report.added) == 1 and seen == [{1}]
    assert blas_threads_now() == {2}


def test_a_bench_command_runs_on_one_blas_thread(two_threads, monkeypatch):
    import bench.compare
    from bench.cli import main

    seen = []
    monkeypatch.setattr(bench.compare, "command", lambda args: seen.append(blas_threads_now()) or 0)
    assert main(["compare", "--quiet"]) == 0
    assert seen == [{1}]
    monkeypatch.setenv("BIPED_THREADS", "2")
    assert main(["compare", "--quiet"]) == 0
    assert seen[-1] == {2}


def test_a_bad_thread_count_at_a_bench_command_is_one_line(monkeypatch, capsys):
    from bench.cli import main

    monkeypatch.setenv("BIPED_THREADS", "lots")
    assert main(["compare", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bench: error: BIPED_THREADS")
