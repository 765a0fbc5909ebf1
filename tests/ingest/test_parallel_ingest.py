"""A parallel ingest (local processes, Ray) stores what a serial one stores, byte for
byte: the same ids in input order, codebooks and state vectors, duplicates and failures; the
pools it runs on keep one contract, pin BLAS to one thread and survive a worker that dies."""

import json
import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from support import BANDAI, ROOT, SHARED_DATA, stored_content
from support import run_cli as run

from engine import MotionDatabase, Settings
from engine.errors import ConfigError, WorkerDiedError
from engine.settings import FeatureSpec
from engine.ingest.pools import InlinePool, ProcessPool, RayPool, check_ray_address

CMU = SHARED_DATA / "cmu-asfamc-02"


@pytest.fixture(scope="module")
def synthetic_files(tmp_path_factory):
    from bench.accuracy import render_synthetic

    return render_synthetic(tmp_path_factory.mktemp("synthetic"), 10, seed=18)


def ingest(path: Path, files, how: str, ray=None, settings: Settings | None = None, **options):
    """Ingest ``files`` into a new database at ``path``: ``serial``, ``processes`` (2) or ``ray``."""
    with MotionDatabase.open(path, settings, create=True) as db:
        if how == "ray":
            with RayPool() as pool:  # the module's Ray: connected already, left running
                return db.add_files(files, executor=pool, **options).to_dict()
        return db.add_files(files, workers=2 if how == "processes" else 1, **options).to_dict()


def identical_everywhere(tmp_path, files, ray, settings=None, **options) -> dict:
    """Serial, processes and Ray ingests of ``files``: the same report and the same rows."""
    reports, contents = {}, {}
    for how in ("serial", "processes", "ray"):
        path = tmp_path / f"{how}.db"
        reports[how] = ingest(path, files, how, ray, settings, **options)
        contents[how] = stored_content(path)
    assert reports["processes"] == reports["serial"] and reports["ray"] == reports["serial"]
    assert contents["processes"] == contents["serial"] and contents["ray"] == contents["serial"]
    return reports["serial"]


def test_synthetic_files_are_stored_alike_by_every_pool(tmp_path, synthetic_files, ray_cluster):
    report = identical_everywhere(tmp_path, synthetic_files, ray_cluster)
    assert report["ids"] == list(range(1, len(synthetic_files) + 1)) and not report["failed"]


@pytest.mark.skipif(not BANDAI.is_dir(), reason="needs ../shared/data/bandai-namco-1")
def test_shared_bvh_files_are_stored_alike_by_every_pool(tmp_path, ray_cluster):
    files = sorted(BANDAI.glob("*.bvh"))[::15]  # 12 of the 174, every style
    report = identical_everywhere(tmp_path, files, ray_cluster, label_pattern=r"dataset-1_([^_]+)_")
    assert report["added"] == len(files)


@pytest.mark.skipif(not CMU.is_dir(), reason="needs ../shared/data/cmu-asfamc-02")
def test_shared_amc_files_are_stored_alike_by_every_pool(tmp_path, ray_cluster):
    report = identical_everywhere(tmp_path, sorted(CMU.glob("*.amc"))[:4], ray_cluster)
    assert report["added"] == 4


def test_duplicates_and_failures_are_the_serial_ones(tmp_path, synthetic_files, ray_cluster):
    """A duplicate inside the batch, bytes already stored, a broken file, a name the label
    pattern misses, a missing file and a README in a folder: each reported as serially."""
    folder = tmp_path / "clips"
    folder.mkdir()
    first, second, third = synthetic_files[:3]
    shutil.copy(first, folder / "a_walk.bvh")
    shutil.copy(first, folder / "b_walk.bvh")  # the same bytes, later in the same run
    (folder / "c_walk.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")  # broken
    shutil.copy(second, folder / "d_nolabel.bvh")  # fails the label pattern
    (folder / "README.txt").write_text("clips of a studio\n")
    shutil.copy(third, folder / "e_run.bvh")
    files = [folder, tmp_path / "missing.bvh", folder / "a_walk.bvh"]
    report = identical_everywhere(tmp_path, files, ray_cluster, label_pattern=r"_(walk|run)\.bvh$")
    assert report["added"] == 2 and report["ids"] == [1, 2]
    assert [d["file"] for d in report["duplicates"]] == [str(folder / "b_walk.bvh")]
    assert [f["file"] for f in report["failed"]] == [str(folder / n) for n in ("c_walk.bvh", "d_nolabel.bvh")] + \
        [str(tmp_path / "missing.bvh")]
    assert report["skipped_not_motion"] == [str(folder / "README.txt")]


def test_a_feature_fitted_on_the_first_motion_is_fitted_alike(tmp_path, synthetic_files, ray_cluster):
    """expmap's reference 'first-motion' is fitted when the first motion is stored: the files
    before it (here a broken one) and it are encoded in this process, the rest in workers."""
    broken = tmp_path / "broken.bvh"
    broken.write_text("not a motion file\n")
    settings = replace(Settings(), feature=FeatureSpec("expmap", {"reference": "first-motion"}))
    report = identical_everywhere(tmp_path, [broken, *synthetic_files[:6]], ray_cluster, settings=settings)
    assert report["ids"] == list(range(1, 7)) and len(report["failed"]) == 1


def test_more_files_into_a_filled_database_keep_serial_ids(tmp_path, synthetic_files):
    paths = {}
    for how in ("serial", "processes"):
        path = paths[how] = tmp_path / f"{how}.db"
        ingest(path, synthetic_files[:3], how)
        with MotionDatabase.open(path) as db:
            db.remove(2)
            assert db.add_files(synthetic_files, workers=2 if how == "processes" else 1).ids == list(range(4, 12))
    assert stored_content(paths["processes"]) == stored_content(paths["serial"])


# -- the pools ------------------------------------------------------------------------------------

def square(value):
    return value * value


def die_on_three(value):
    if value == 3:
        os._exit(7)
    return value


def refuse(value):
    raise ValueError(f"no {value}")


def blas_threads_here(_):
    from threadpoolctl import threadpool_info

    return sorted({entry["num_threads"] for entry in threadpool_info() if entry["user_api"] == "blas"})


@pytest.mark.parametrize("make", [InlinePool, lambda: ProcessPool(2)], ids=["inline", "processes"])
def test_a_pool_answers_every_ticket_with_its_own_value_or_exception(make):
    with make() as pool:
        tickets = [pool.submit(square, value) for value in range(6)]
        failing = pool.submit(refuse, 4)
        assert [pool.result(t) for t in reversed(tickets)] == [25, 16, 9, 4, 1, 0]
        with pytest.raises(ValueError, match="no 4"):
            pool.result(failing)


def test_ray_pool_answers_like_the_others(ray_cluster):
    with RayPool() as pool:
        tickets = [pool.submit(square, value) for value in range(4)]
        failing = pool.submit(refuse, 2)
        assert [pool.result(t) for t in tickets] == [0, 1, 4, 9]
        with pytest.raises(ValueError, match="no 2"):
            pool.result(failing)
        assert pool.result(pool.submit(blas_threads_here, None)) in ([], [1])
    assert ray_cluster.is_initialized()  # a Ray the pool did not start is left running
    with pytest.raises(ConfigError, match="connected to a Ray already"):
        RayPool("auto")


def nap(seconds):
    import time

    time.sleep(seconds)
    return seconds


def test_a_long_item_holds_up_at_most_one_item_behind_it():
    """The rest of the work goes to the free worker while one runs a long item."""
    with ProcessPool(2) as pool:
        slow = pool.submit(nap, 3.0)
        quick = [pool.submit(square, value) for value in range(6)]
        assert pool.wants_work() is False  # more is queued than keeps 2 workers busy
        while not pool.ready(slow):
            pool.wait_any()
        assert sum(pool.ready(ticket) for ticket in quick) >= len(quick) - 1
        assert [pool.result(ticket) for ticket in quick] == [v * v for v in range(6)]
        assert pool.wants_work()


def niceness(_):
    return os.getpriority(os.PRIO_PROCESS, 0)


@pytest.mark.skipif(os.geteuid() != 0, reason="raising a worker's priority back to nice 0 needs CAP_SYS_NICE")
def test_ray_tasks_run_at_normal_priority(ray_cluster):
    """Ray starts its workers at nice 15: an ingest task would wait for any other program."""
    with RayPool() as pool:
        assert pool.result(pool.submit(niceness, None)) == 0


def test_idle_shards_holding_every_cpu_do_not_starve_a_ray_ingest(tmp_path, synthetic_files, ray_cluster):
    """A dropped sharded index's actors stay, idle, for the next one, holding the Ray's 2 CPUs:
    a Ray ingest gives them back first, so its tasks get CPUs (else they would wait forever)."""
    import threading
    import time

    from indexes.sharded.driver import ShardedIndex

    ShardedIndex(4, shards=2, shard_cpus=1.0).close()
    deadline = time.monotonic() + 10
    while ray_cluster.available_resources().get("CPU", 0.0) >= 1 and time.monotonic() < deadline:
        time.sleep(0.05)  # Ray's view of the CPUs the shards hold catches up
    assert ray_cluster.available_resources().get("CPU", 0.0) < 1
    reports = []

    def ingest_on_ray():
        with MotionDatabase.open(tmp_path / "m.db", create=True) as db, RayPool() as pool:
            reports.append(db.add_files(synthetic_files[:4], executor=pool))

    worker = threading.Thread(target=ingest_on_ray, daemon=True)
    worker.start()
    worker.join(120)  # a starved ingest never ends: fail, do not hang
    assert not worker.is_alive(), "the Ray ingest waited for CPUs that idle shards held"
    assert reports and reports[0].ids == [1, 2, 3, 4]


def test_a_worker_that_dies_costs_only_its_own_work():
    with ProcessPool(2) as pool:
        tickets = {value: pool.submit(die_on_three, value) for value in range(8)}
        for value, ticket in tickets.items():
            if value == 3:
                with pytest.raises(WorkerDiedError, match="exit code 7"):
                    pool.result(ticket)
            else:
                assert pool.result(ticket) == value
        assert len(pool.pids) == 2  # the dead one was replaced


def test_a_file_whose_worker_dies_fails_alone(tmp_path, synthetic_files, monkeypatch):
    import engine.ingest as ingest

    real = ingest.read_motion_file

    def reading(path, **options):
        if Path(path) == synthetic_files[3]:
            os._exit(9)  # as a worker killed while on this file (forked workers see the patch)
        return real(path, **options)

    with MotionDatabase.open(tmp_path / "m.db", create=True) as db:
        db.add_files(synthetic_files[:1])  # stored first, so that the rest goes to the workers
        monkeypatch.setattr(ingest, "read_motion_file", reading)
        report = db.add_files(synthetic_files[1:6], workers=2)
    assert report.ids == [2, 3, 4, 5]
    assert report.failed == [(str(synthetic_files[3]), f"{synthetic_files[3]}: the worker process died (exit code 9)"
                                                       " before it answered")]


def test_workers_run_on_one_blas_thread_whatever_the_parent_allows(monkeypatch):
    monkeypatch.setenv("BIPED_THREADS", "all")
    from engine.threads import blas_threads

    with blas_threads(), ProcessPool(2) as pool:
        assert pool.result(pool.submit(blas_threads_here, None)) == [1]


def child_pids() -> set[int]:
    """The processes whose parent is this one."""
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == os.getpid():
            found.add(int(stat.parent.name))
    return found


def test_a_parallel_ingest_leaves_no_worker_behind(tmp_path, synthetic_files):
    before = child_pids()
    with MotionDatabase.open(tmp_path / "m.db", create=True) as db:
        db.add_files(synthetic_files[:4], workers=2)
    assert child_pids() <= before


# -- the command line -----------------------------------------------------------------------------

@pytest.mark.parametrize("flags, message", [
    (["--workers", "0"], "--workers: must be an integer >= 1"),
    (["--workers", "2", "--ray"], "not allowed with argument"),
    (["--ray", "clips"], "'clips' is not a Ray address"),
])
def test_bad_parallel_flags_are_refused_in_one_line(tmp_path, capsys, synthetic_files, flags, message):
    path = tmp_path / "m.db"
    assert run(capsys, "init", path)[0] == 0
    before = path.read_bytes()
    code, _, err = run(capsys, "add", path, synthetic_files[0], *flags, "--quiet")
    assert code == 2 and err.count("\n") == 1 and message in err
    assert path.read_bytes() == before


def test_generated_clips_refuse_workers(tmp_path, capsys):
    path = tmp_path / "m.db"
    assert run(capsys, "init", path)[0] == 0
    code, _, err = run(capsys, "add", path, "--synthetic", "walk", "--workers", "2")
    assert code == 2 and "--workers is for motion files" in err


def test_the_command_line_with_workers_stores_what_the_serial_one_does(tmp_path, capsys, synthetic_files):
    outputs = {}
    for workers in ("1", "2"):
        path = tmp_path / f"w{workers}.db"
        assert run(capsys, "init", path)[0] == 0
        code, out, _ = run(capsys, "add", path, *synthetic_files, "--workers", workers, "--json")
        assert code == 0
        outputs[workers] = (json.loads(out), stored_content(path))
    assert outputs["1"] == outputs["2"]


def test_biped_add_without_ray_never_imports_ray(tmp_path, synthetic_files):
    script = ("import sys; from engine.cli import main; code = main(sys.argv[1:]);"
              " assert 'ray' not in sys.modules, 'ray was imported'; sys.exit(code)")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    path = tmp_path / "m.db"
    for argv in (["init", path], ["add", path, *synthetic_files[:3], "--workers", "2", "--quiet"]):
        done = subprocess.run([sys.executable, "-c", script, *map(str, argv)], env=env, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("address, expected", [(None, None), ("local", None), ("auto", "auto"),
                                               ("10.0.0.5:6379", "10.0.0.5:6379"),
                                               ("ray://head:10001", "ray://head:10001")])
def test_ray_addresses(address, expected):
    assert check_ray_address(address) == expected


def test_a_folder_is_no_ray_address():
    with pytest.raises(ConfigError, match="write --ray after the files"):
        check_ray_address("clips/")
