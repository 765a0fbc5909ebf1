"""``bench serve``: ``biped serve`` under load and through crashes, measured from outside.

Three phases against one real server process on loopback (:class:`engine.serve.process.ServerProcess`):

``read``        ``--clients`` concurrent clients (threads of this process, each with its own
                keep-alive connection) query by stored id (``GET /api/query?id=N&k=10``, N
                drawn at random) for ``--seconds``: throughput, p50/p95/p99 latency, errors
                (any status but 200, or a hit list that is not 10 long).
``read+write``  the same, with one writer adding new motion files (``POST /api/motions``,
                BVH bytes of generated clips) throughout; afterwards every acknowledged write
                (a 201 with its id) must be listed with its name.
``kill``        a writer adds files while the server is killed with SIGKILL mid-stream, ``--kills``
                times; after each kill ``biped check`` must find the database healthy, and
                after the restart every acknowledged write must be there, and the write in
                flight either whole (listed, and its own nearest hit at distance 0) or absent.

The phases run on each store ``--stores`` names, one after the other in one run:
``sqlite``, a file filled with ``--motions`` generated clips the first time and reused after (a
cache: every motion the benchmark wrote is removed again at the end), and ``postgres``, a
database on a throwaway cluster (:mod:`bench.postgres_cluster`: loopback, ``fsync`` on, stopped
afterwards) holding the same stored records, copied from the first store (no second
quantization). ``--db`` names one database instead (any location ``MotionDatabase.open``
takes). Everything listens on 127.0.0.1 only, every phase ends by its clock (and by a cap on
requests and files), every request has a timeout. Exit code 1 when any check fails on any
store: a reader error, a lost or half-stored write, an unhealthy database.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bench.report import format_table, library_versions, plot_available, strict_json, write_results
from engine import progress
from engine.errors import ConfigError

K = 10
#: Seconds one request may take before it counts as an error: far above any query's latency.
REQUEST_TIMEOUT_S = 30.0
#: Motions added per transaction while building the database (one progress step each).
BUILD_BATCH = 500
#: Most writes a second the writer may make (an add takes ten milliseconds or more, so the
#: clock ends a phase first): bounds the files made and the motions added.
WRITES_PER_SECOND_CAP = 200
#: Requests one client may make in a phase: far above what a loopback server answers (the
#: clock ends a phase first), so the count is bounded even if the clock were wrong.
MAX_REQUESTS_PER_CLIENT_S = 5000
#: Seeds of the writer's clips start here, far from the stored clips' (generate_many seeds).
WRITE_SEED_BASE = 50_000_000
TOKEN = "bench-serve-token-" + "0123456789abcdef"
STORES = ("sqlite", "postgres")
COLUMNS = [("store", "store", ""), ("phase", "phase", ""), ("clients", "clients", "d"), ("seconds", "s", ".1f"), ("requests", "queries", "d"),
           ("errors", "errors", "d"), ("throughput_qps", "queries/s", ".1f"), ("p50_ms", "p50 ms", ".2f"),
           ("p95_ms", "p95 ms", ".2f"), ("p99_ms", "p99 ms", ".2f"), ("writes_acknowledged", "writes", "d"),
           ("writes_missing", "lost", "d"), ("write_p50_ms", "write p50 ms", ".1f")]
KILL_COLUMNS = [("store", "store", ""), ("round", "kill", "d"), ("acknowledged", "acknowledged", "d"), ("lost", "lost", "d"),
                ("in_flight", "in flight", ""), ("check_healthy", "check healthy", ""), ("restart_s", "restart s", ".1f")]


# -- the database ---------------------------------------------------------------------------------
def prepared_database(location: str, motions: int, copy_of: str | None = None) -> int:
    """The database at ``location`` holding at least ``motions`` motions, filled when empty:
    with generated clips, or (``copy_of``, a filled database) with that one's stored records,
    so two stores hold the same motions, codebooks and ids; returns how many it holds."""
    from engine.database import MotionDatabase
    from engine.synthetic import generate_many

    if "://" not in location:
        Path(location).parent.mkdir(parents=True, exist_ok=True)
    with MotionDatabase.open(location, create=True) as db:
        held = len(db)
        if held == 0 and copy_of is not None:
            _copy_records(copy_of, db, motions)
            held = len(db)
        elif held == 0:
            clips = generate_many(motions, seed=12345)
            with progress.progress(motions, f"building a database of {motions} motions") as bar:
                for start in range(0, motions, BUILD_BATCH):
                    db.add_many(clips[start:start + BUILD_BATCH])
                    bar.update(len(clips[start:start + BUILD_BATCH]))
            held = len(db)
        elif held < motions:
            raise ConfigError(f"{location} holds {held} motions, fewer than --motions {motions}: give a new or empty"
                              " location, or a smaller --motions")
    return held


def _copy_records(source: str, db, motions: int) -> None:
    """Store the first ``motions`` records of the database at ``source`` in the empty ``db``,
    :data:`BUILD_BATCH` a transaction (``add_encoded``: the records as stored, quantized once)."""
    from engine.database import MotionDatabase
    from engine.settings import FeatureSpec

    with MotionDatabase.open(source) as origin:
        layout = origin.layout
        feature = FeatureSpec.from_dict(layout.feature)
        ids = [row.id for row in origin.list()][:motions]
        with progress.progress(len(ids), f"copying {len(ids)} stored motions") as bar:
            for start in range(0, len(ids), BUILD_BATCH):
                batch = [origin.store.get(i).record for i in ids[start:start + BUILD_BATCH]]
                db.add_encoded(batch, layout, feature, None if start == 0 else layout)
                bar.update(len(batch))


class FreshFiles:
    """BVH files (name, bytes) of generated clips no stored motion has, made one at a time as
    the writer asks, at most ``limit`` in all (the bound on what the benchmark adds)."""

    def __init__(self, folder: Path, limit: int) -> None:
        self.folder, self.limit, self.made = folder, limit, 0
        self.lock = threading.Lock()

    def next(self) -> tuple[str, bytes] | None:
        from engine.formats import Clip, write_bvh
        from engine.synthetic import KINDS, generate

        with self.lock:
            if self.made >= self.limit:
                return None
            i, self.made = self.made, self.made + 1
        motion = generate(KINDS[i % len(KINDS)], WRITE_SEED_BASE + i)
        path = self.folder / f"written-{i:06d}.bvh"
        write_bvh(Clip(motion.skeleton, 1 / 30, motion.angles_deg, name=path.stem), path)
        data = path.read_bytes()
        path.unlink()
        return path.name, data


# -- clients ----------------------------------------------------------------------------------------
@dataclass
class Tally:
    """What one client saw: latencies of answered requests (seconds), and errors."""

    latencies_s: list[float] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


class Client:
    """One keep-alive HTTP connection to the server, opened again after a failure."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.connection = http.client.HTTPConnection("127.0.0.1", port, timeout=REQUEST_TIMEOUT_S)

    def call(self, method: str, path: str, body: bytes | None = None, token: bool = False) -> tuple[int, bytes]:
        headers = {"Authorization": f"Bearer {TOKEN}"} if token else {}
        try:
            self.connection.request(method, path, body=body, headers=headers)
            response = self.connection.getresponse()
            return response.status, response.read()
        except (OSError, http.client.HTTPException):
            self.connection.close()
            self.connection = http.client.HTTPConnection("127.0.0.1", self.port, timeout=REQUEST_TIMEOUT_S)
            raise

    def close(self) -> None:
        self.connection.close()


def reader(port: int, ids: np.ndarray, seed: int, start: threading.Barrier, seconds: float, tally: Tally) -> None:
    rng = np.random.default_rng(seed)
    client = Client(port)
    cap = int(MAX_REQUESTS_PER_CLIENT_S * seconds) + 1
    start.wait()
    deadline = time.monotonic() + seconds
    try:
        while time.monotonic() < deadline and len(tally.latencies_s) + len(tally.errors) < cap:
            motion_id = int(ids[rng.integers(len(ids))])
            began = time.perf_counter()
            try:
                status, body = client.call("GET", f"/api/query?id={motion_id}&k={K}")
            except (OSError, http.client.HTTPException) as exc:
                tally.errors.append(f"{type(exc).__name__}: {exc}")
                continue
            if status != 200:
                tally.errors.append(f"{status}: {body[:200]!r}")
            elif len(json.loads(body)["hits"]) != K:
                tally.errors.append(f"200 with {len(json.loads(body)['hits'])} hits, not {K}")
            else:
                tally.latencies_s.append(time.perf_counter() - began)
    finally:
        client.close()


@dataclass
class Written:
    """What the writer sent: acknowledged (id, name) pairs, latencies, failures, and the file
    in flight when the server went away (None when none was)."""

    acknowledged: list[tuple[int, str]] = field(default_factory=list)
    latencies_s: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    in_flight: tuple[str, bytes] | None = None


def writer(port: int, files: FreshFiles, start: threading.Barrier | None, seconds: float,
           written: Written, stop_on_failure: bool = False) -> None:
    client = Client(port)
    if start is not None:
        start.wait()
    deadline = time.monotonic() + seconds
    try:
        while time.monotonic() < deadline:
            file = files.next()
            if file is None:
                break
            name, data = file
            written.in_flight = (name, data)
            began = time.perf_counter()
            try:
                status, body = client.call("POST", f"/api/motions?name={name}&label=bench-write", data, token=True)
            except (OSError, http.client.HTTPException) as exc:
                written.failures.append(f"{name}: {type(exc).__name__}: {exc}")
                if stop_on_failure:
                    return
                continue
            if status == 201:
                written.acknowledged.append((int(json.loads(body)["id"]), name))
                written.latencies_s.append(time.perf_counter() - began)
                written.in_flight = None
            else:
                written.failures.append(f"{name}: {status}: {body[:200]!r}")
                written.in_flight = None
    finally:
        client.close()


# -- phases -------------------------------------------------------------------------------------------
def listed(port: int) -> dict[int, str]:
    """Every stored motion's id and name, through the listing's pages."""
    client, found, offset = Client(port), {}, 0
    try:
        while True:
            status, body = client.call("GET", f"/api/motions?offset={offset}&limit=1000")
            if status != 200:
                raise RuntimeError(f"listing failed: {status} {body[:200]!r}")
            page = json.loads(body)
            found.update({m["id"]: m["name"] for m in page["motions"]})
            offset += len(page["motions"])
            if offset >= page["total"] or not page["motions"]:
                return found
    finally:
        client.close()


def percentile_ms(latencies_s: list[float], q: float) -> float | None:
    return float(np.percentile(latencies_s, q) * 1e3) if latencies_s else None


def load_phase(server, ids: np.ndarray, clients: int, seconds: float,
               files: FreshFiles | None) -> tuple[dict, Written | None]:
    """``clients`` readers for ``seconds`` (and a writer of ``files`` when given): one row."""
    tallies = [Tally() for _ in range(clients)]
    start = threading.Barrier(clients + (1 if files else 0) + 1)
    threads = [threading.Thread(target=reader, args=(server.port, ids, seed, start, seconds, tally))
               for seed, tally in enumerate(tallies)]
    written = Written() if files else None
    if files:
        threads.append(threading.Thread(target=writer, args=(server.port, files, start, seconds, written)))
    for thread in threads:
        thread.start()
    start.wait()
    began = time.monotonic()
    for thread in threads:
        thread.join(seconds + 2 * REQUEST_TIMEOUT_S)
    elapsed = time.monotonic() - began
    latencies = [x for t in tallies for x in t.latencies_s]
    errors = [e for t in tallies for e in t.errors]
    row = {"phase": "read+write" if files else "read", "clients": clients, "seconds": elapsed,
           "requests": len(latencies) + len(errors), "errors": len(errors), "throughput_qps": len(latencies) / elapsed,
           "p50_ms": percentile_ms(latencies, 50), "p95_ms": percentile_ms(latencies, 95),
           "p99_ms": percentile_ms(latencies, 99), "first_errors": errors[:5]}
    if written is not None:
        present = listed(server.port)
        missing = [(i, n) for i, n in written.acknowledged if present.get(i) != Path(n).stem]
        row.update(writes_acknowledged=len(written.acknowledged), writes_missing=len(missing),
                   write_failures=len(written.failures), write_p50_ms=percentile_ms(written.latencies_s, 50),
                   write_p95_ms=percentile_ms(written.latencies_s, 95), first_write_failures=written.failures[:5])
    return row, written


def check_healthy(location: str) -> tuple[bool, str]:
    """``biped check LOCATION --json``: whether the database is healthy, and the report."""
    done = subprocess.run([sys.executable, "-m", "engine.cli", "check", location, "--json", "--quiet"],
                          capture_output=True, text=True, timeout=1800, env=_child_env())
    return done.returncode == 0, (done.stdout or done.stderr)[-2000:]


def _child_env() -> dict:
    root = str(Path(__file__).resolve().parents[1])
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}


def kill_phase(location: str, files: FreshFiles, kills: int, write_s: float) -> tuple[list[dict], list[int]]:
    """SIGKILL the server while a writer adds files, ``kills`` times: one row per kill, and
    the ids written (to remove afterwards)."""
    from engine.serve.process import ServerProcess

    rows, written_ids = [], []
    for round_number in range(1, kills + 1):
        server = ServerProcess(location, env={"BIPED_TOKEN": TOKEN})
        written = Written()
        thread = threading.Thread(target=writer, args=(server.port, files, None, 10 * write_s + 60, written, True))
        thread.start()
        time.sleep(write_s)
        server.kill()
        thread.join(2 * REQUEST_TIMEOUT_S)
        healthy, report = check_healthy(location)
        began = time.monotonic()
        restarted = ServerProcess(location, env={"BIPED_TOKEN": TOKEN})
        restart_s = time.monotonic() - began
        try:
            present = listed(restarted.port)
            lost = [(i, n) for i, n in written.acknowledged if present.get(i) != Path(n).stem]
            in_flight = "none"
            if written.in_flight is not None:
                name, data = written.in_flight
                ids = [i for i, n in present.items() if n == Path(name).stem]
                in_flight = "absent"
                if ids:
                    in_flight = "whole" if _answers_itself(restarted.port, ids[0], data) else "HALF-STORED"
                    written_ids.extend(ids)
        finally:
            restarted.stop()
        written_ids.extend(i for i, _ in written.acknowledged)
        rows.append({"round": round_number, "acknowledged": len(written.acknowledged), "lost": len(lost),
                     "in_flight": in_flight, "check_healthy": healthy, "restart_s": restart_s,
                     "writer_stopped_by": written.failures[-1] if written.failures else None,
                     "check_report": None if healthy else report})
    return rows, written_ids


def _answers_itself(port: int, motion_id: int, data: bytes) -> bool:
    """Whether a stored motion is whole: readable, and its own file's nearest hit at distance 0."""
    client = Client(port)
    try:
        status, _ = client.call("GET", f"/api/motions/{motion_id}")
        if status != 200:
            return False
        status, body = client.call("POST", "/api/query?k=1", data)
        hits = json.loads(body)["hits"] if status == 200 else []
        return bool(hits) and hits[0]["id"] == motion_id and hits[0]["distance"] < 1e-9
    finally:
        client.close()


def remove_written(port: int, ids: list[int]) -> int:
    """Remove the motions the benchmark wrote; returns how many removals failed."""
    client, failed = Client(port), 0
    try:
        with progress.progress(len(ids), "removing the written motions") as bar:
            for motion_id in ids:
                status, _ = client.call("DELETE", f"/api/motions/{motion_id}", token=True)
                failed += status not in (200, 404)
                bar.update(1)
    finally:
        client.close()
    return failed


# -- the command ------------------------------------------------------------------------------------
def run_store(store: str, location: str, motions: int, clients: int, seconds: float, kills: int,
              kill_after_s: float, copy_of: str | None = None) -> dict:
    """Every phase on one database: its rows (marked with ``store``) and what was checked."""
    from engine.serve.process import ServerProcess
    from engine.store import shown_location

    held = prepared_database(location, motions, copy_of)
    written_ids: list[int] = []
    with tempfile.TemporaryDirectory() as folder:
        load_files = FreshFiles(Path(folder), int(WRITES_PER_SECOND_CAP * seconds) + 1)
        with ServerProcess(location, env={"BIPED_TOKEN": TOKEN}) as server:
            ids = np.array(sorted(listed(server.port)))
            read_row, _ = load_phase(server, ids, clients, seconds, None)
            write_row, written = load_phase(server, ids, clients, seconds, load_files)
            written_ids += [i for i, _ in written.acknowledged]
        kill_files = FreshFiles(Path(folder), int(WRITES_PER_SECOND_CAP * kills * kill_after_s) + kills)
        kill_files.made = load_files.limit  # other clips than the load phase's
        kill_files.limit += load_files.limit
        kill_rows, killed_ids = kill_phase(location, kill_files, kills, kill_after_s)
        written_ids += killed_ids
    with ServerProcess(location, env={"BIPED_TOKEN": TOKEN}) as server:
        removal_failures = remove_written(server.port, sorted(set(written_ids)))
        after = len(listed(server.port))
    passed = (read_row["errors"] == 0 and write_row["errors"] == 0 and write_row["writes_missing"] == 0
              and all(r["lost"] == 0 and r["check_healthy"] and r["in_flight"] != "HALF-STORED" for r in kill_rows))
    for row in [read_row, write_row, *kill_rows]:
        row["store"] = store
    return {"store": store, "location": shown_location(location), "motions": held, "passed": passed,
            "rows": [read_row, write_row], "kill_rows": kill_rows, "removed_written": len(set(written_ids)),
            "removal_failures": removal_failures, "motions_after": after}


def run_serve(stores: list[tuple[str, str | None]], motions: int, clients: int, seconds: float, kills: int,
              kill_after_s: float) -> dict:
    """The phases on each ``(store, location)`` in turn; a ``postgres`` store without a location
    gets a database on a throwaway cluster, filled with the records of the store before it."""
    from bench.postgres_cluster import PostgresCluster, postgres_binaries

    cluster, runs, previous = None, [], None
    folder = tempfile.mkdtemp(prefix="bench-serve-")
    saved_cache = os.environ.get("BIPED_CACHE_DIR")
    try:
        for store, location in stores:
            if location is None:  # postgres: a throwaway cluster's database
                binaries = postgres_binaries()
                if binaries is None:
                    raise ConfigError("bench serve --stores postgres needs PostgreSQL's initdb and pg_ctl (on PATH or"
                                      " in /usr/lib/postgresql/*/bin), or --db postgresql://... of a database")
                os.environ["BIPED_CACHE_DIR"] = str(Path(folder) / "cache")  # its index files: the servers inherit it
                cluster = PostgresCluster(binaries, durable=True)
                cluster.start()
                location = cluster.create_database()
            runs.append(run_store(store, location, motions, clients, seconds, kills, kill_after_s, copy_of=previous))
            previous = location
    finally:
        if cluster is not None:
            cluster.stop()
        if saved_cache is None:
            os.environ.pop("BIPED_CACHE_DIR", None)
        else:
            os.environ["BIPED_CACHE_DIR"] = saved_cache
        import shutil

        shutil.rmtree(folder, ignore_errors=True)
    return {"benchmark": "serve", "stores": [run["store"] for run in runs], "motions": runs[0]["motions"],
            "clients": clients, "seconds": seconds, "k": K, "query": f"GET /api/query?id=N&k={K} (N random)",
            "kills": kills, "kill_after_s": kill_after_s, "rows": [r for run in runs for r in run["rows"]],
            "kill_rows": [r for run in runs for r in run["kill_rows"]], "passed": all(run["passed"] for run in runs),
            "runs": [{k: v for k, v in run.items() if k not in ("rows", "kill_rows")} for run in runs],
            "cpu_count": os.cpu_count(), "versions": library_versions("starlette", "uvicorn", "psycopg")}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--stores", default=None, metavar="LIST",
                        help="stores measured one after the other, comma-separated: sqlite (results/cache/"
                             "serve-synthetic-MOTIONS.db), postgres (a throwaway cluster) (default sqlite)")
    parser.add_argument("--db", default=None, metavar="LOCATION",
                        help="one database instead of --stores: a file or a postgresql:// URL; filled with --motions"
                             " generated clips when empty, reused after")
    parser.add_argument("--motions", type=int, default=10_000, help="generated clips stored (default 10000)")
    parser.add_argument("--clients", type=int, default=32, help="concurrent querying clients (default 32)")
    parser.add_argument("--seconds", type=float, default=60.0, help="length of each load phase (default 60)")
    parser.add_argument("--kills", type=int, default=2, help="times the server is killed during writes (default 2)")
    parser.add_argument("--kill-after", type=float, default=5.0, metavar="SECONDS",
                        help="seconds of writes before each kill (default 5)")
    parser.add_argument("--out", type=Path, default=Path("results") / "serve", help="results folder")
    parser.add_argument("--json", action="store_true", help="print only the JSON document")


def command(args: argparse.Namespace) -> int:
    if args.motions < K + 1 or args.clients < 1 or not 0 < args.seconds <= 3600 or args.kills < 0 \
            or not 0 < args.kill_after <= 600:
        raise ConfigError(f"--motions must be more than {K}, --clients at least 1, --seconds in (0, 3600],"
                          " --kills at least 0, --kill-after in (0, 600]")
    names = [name.strip() for name in (args.stores or "sqlite").split(",") if name.strip()]
    unknown = [name for name in names if name not in STORES]
    if unknown or not names or len(set(names)) != len(names):
        raise ConfigError(f"--stores {args.stores!r}: give each of {', '.join(STORES)} at most once, comma-separated")
    if args.db is not None and args.stores is not None:
        raise ConfigError("--db names the one database measured; it does not go with --stores")
    if args.db is not None:
        from engine.store import is_server_location

        stores = [("postgres" if is_server_location(args.db) else "sqlite", args.db)]
    else:
        cache = str(Path("results") / "cache" / f"serve-synthetic-{args.motions}.db")
        stores = [(name, cache if name == "sqlite" else None) for name in names]
    document = run_serve(stores, args.motions, args.clients, args.seconds, args.kills, args.kill_after)
    paths = write_results(document, args.out)
    kill_csv = args.out / "kills.csv"
    kill_csv.write_text(",".join(k for k, _, _ in KILL_COLUMNS) + "\n" + "".join(
        ",".join(str(r[k]) for k, _, _ in KILL_COLUMNS) + "\n" for r in document["kill_rows"]))
    picture = plot_serve(document, args.out / "serve.png")
    if args.json:
        print(strict_json(document))
        return 0 if document["passed"] else 1
    where = "; ".join(f"{run['store']} {run['location']}" for run in document["runs"])
    print(f"bench serve: {document['motions']} motions ({where}), {args.clients} clients, {args.seconds:g} s a"
          f" phase, top {K} by stored id, {document['cpu_count']} cores (clients and server share them)")
    print(format_table(COLUMNS, document["rows"]))
    print(format_table(KILL_COLUMNS, document["kill_rows"]))
    for run in document["runs"]:
        print(f"{run['store']}: {'passed' if run['passed'] else 'FAILED'}: removed the {run['removed_written']}"
              f" written motions again ({run['motions_after']} left)")
    print(f"results written to {paths[0].parent}/ (results.json, results.csv, kills.csv"
          f"{', ' + picture.name if picture else ''})")
    return 0 if document["passed"] else 1


def plot_serve(document: dict, path: Path) -> Path | None:
    """Latency percentiles of the two load phases side by side, with their throughput."""
    if not plot_available():
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = document["rows"]
    fig, ax = plt.subplots(figsize=(6 + 1.5 * (len(rows) > 2), 4))
    width = 0.8 / len(rows)
    for offset, row in enumerate(rows):
        values = [row[f"p{q}_ms"] or 0.0 for q in (50, 95, 99)]
        xs = [i + (offset - (len(rows) - 1) / 2) * width for i in range(3)]
        writes = f", {row['writes_acknowledged']} writes, {row['writes_missing']} lost" if "writes_missing" in row else ""
        bars = ax.bar(xs, values, width, label=f"{row['store']} {row['phase']}: {row['throughput_qps']:.0f} queries/s,"
                                               f" {row['errors']} errors{writes}")
        ax.bar_label(bars, fmt="%.1f", fontsize=7)
    ax.set_xticks(range(3), ["p50", "p95", "p99"])
    ax.set_ylabel("query latency (ms)")
    ax.set_title(f"biped serve: {document['clients']} clients, {document['motions']} motions,"
                 f" {document['seconds']:g} s a phase", fontsize=10)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=1 if len(rows) <= 2 else 2)  # below the bars
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_axisbelow(True)
    fig.savefig(path, bbox_inches="tight", dpi=144)
    plt.close(fig)
    return path
