"""``bench ingest``: clips per second of the file ingest, serial, in local processes and on Ray.

The target: a parallel ingest at least 1.8x the serial one on 2 cores, with identical
databases. Each data set is ingested into a new, empty database (:meth:`MotionDatabase.add_files
<engine.database.MotionDatabase.add_files>`, what ``biped add`` runs) in three ways, side by side
in one run, ``--repeats`` times, the ways interleaved within each repeat so that other load on
the machine falls on all of them alike:

``serial``     ``workers=1``: everything in this process (the default path);
``processes``  ``workers=--workers`` (default: every core) forked worker processes; the time
               includes starting them;
``ray``        the per-file work as Ray tasks on a local Ray of ``--workers`` CPUs, started
               once for the run (its start-up, and one untimed warm-up ingest in which its
               workers import the engine, are reported apart: ``ray_start_s``,
               ``ray_warmup_s``).

A row is one data set and one way: the median seconds over the repeats, clips (files) per
second from it, the ratio to the serial median of the same run, and whether every database of
that way held exactly the rows of the serial one (:func:`stored_content`; a difference makes
the run fail). Data sets: ``bandai`` (../shared/data/bandai-namco-1/data, 174 BVH),
``cmu`` (../shared/data/cmu-asfamc-02, 10 AMC with their ASF), ``synthetic:N`` (N clips of
:mod:`engine.synthetic` written as dense BVH files, :func:`bench.accuracy.render_synthetic`),
or a folder. The time is the ingest's own, in this process: interpreter start-up (about a
second for ``biped``) is the same for every way and left out.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from bench.report import failure_status, library_versions, plot_available, progress_log, publish
from engine.database import MotionDatabase
from engine.errors import ConfigError
from engine.ingest import expand_paths
from engine.ingest.pools import RayPool, check_workers, default_workers

SHARED_DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data"
NAMED = {"bandai": SHARED_DATA / "bandai-namco-1" / "data", "cmu": SHARED_DATA / "cmu-asfamc-02"}
SYNTHETIC = "synthetic:"
SYNTHETIC_SEED = 18  # the number: any fixed seed gives the same files every run
DEFAULT_DATA = "bandai,cmu,synthetic:200"  # 200 synthetic clips: as many as the real BVH set
WAYS = ("serial", "processes", "ray")

COLUMNS = [("dataset", "data", ""), ("files", "files", ""), ("way", "way", ""), ("workers", "workers", ""),
           ("median_s", "median s", ".2f"), ("min_s", "min s", ".2f"), ("max_s", "max s", ".2f"),
           ("clips_per_s", "clips/s", ".1f"), ("speedup", "x serial", ".2f"), ("identical", "identical", "")]


def stored_content(path: Path) -> dict[str, list[tuple]]:
    """What two ingests of the same files must agree on byte for byte: every stored row but
    the time each motion was added and the database's identity (:meth:`SQLiteStore.content
    <engine.store.sqlite.SQLiteStore.content>`)."""
    from engine.store.sqlite import SQLiteStore

    store = SQLiteStore.open(path)
    try:
        return store.content()
    finally:
        store.close()


def data_files(name: str, scratch: Path) -> list[Path]:
    """The files of a data set by name (``bandai``, ``cmu``, ``synthetic:N``) or folder."""
    if name.startswith(SYNTHETIC):
        count = name[len(SYNTHETIC):]
        if not count.isdigit() or int(count) < 2:
            raise ConfigError(f"--data {name!r}: expected synthetic:N with N >= 2 (e.g. synthetic:200)")
        from bench.accuracy import render_synthetic

        return render_synthetic(scratch / name.replace(":", "-"), int(count), seed=SYNTHETIC_SEED)
    folder = NAMED.get(name, Path(name))
    if not folder.is_dir():
        raise ConfigError(f"--data {name!r}: not a folder" + (" (the shared data is missing)" if name in NAMED else ""))
    files = expand_paths([folder])
    if not files:
        raise ConfigError(f"--data {name!r}: no motion files in {folder}")
    return files


def ingest_once(files: list[Path], path: Path, way: str, workers: int, ray_pool) -> tuple[float, dict]:
    """Seconds to ingest ``files`` into a new database at ``path`` one way; its report."""
    with MotionDatabase.open(path, create=True) as db:
        started = time.perf_counter()
        if way == "ray":
            report = db.add_files(files, executor=ray_pool)
        else:
            report = db.add_files(files, workers=1 if way == "serial" else workers)
        seconds = time.perf_counter() - started
    return seconds, report.to_dict()


def run_ingest(datasets: list[str], repeats: int, workers: int, ways: tuple[str, ...], log=print) -> dict:
    """Every data set, every way, ``repeats`` times; the document ``bench ingest`` writes."""
    rows, ray_start_s, ray_warmup_s = [], None, None
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-ingest-") as scratch_name:
        scratch = Path(scratch_name)
        ray_pool = None
        try:
            if "ray" in ways:
                started = time.perf_counter()
                ray_pool = RayPool(cpus=workers)
                ray_start_s = time.perf_counter() - started
            for name in datasets:
                files = data_files(name, scratch)
                log(f"{name}: {len(files)} files, {repeats} repeat(s) of {', '.join(ways)}")
                if ray_pool is not None and ray_warmup_s is None:
                    ray_warmup_s = ingest_once(files[:2 * workers], scratch / "warmup.db", "ray", workers, ray_pool)[0]
                times = {way: [] for way in ways}
                identical = {way: True for way in ways}
                reports = {}
                for repeat in range(repeats):
                    reference = None
                    for way in ways:
                        path = scratch / f"{name.replace(':', '-')}-{way}-{repeat}.db"
                        seconds, report = ingest_once(files, path, way, workers, ray_pool)
                        content = stored_content(path)
                        for suffix in ("", "-wal", "-shm"):
                            Path(f"{path}{suffix}").unlink(missing_ok=True)
                        for index_file in scratch.glob(f"{path.name}.*"):
                            index_file.unlink()
                        if reference is None:
                            reference = (report, content)
                        else:
                            identical[way] = identical[way] and (report, content) == reference
                        times[way].append(seconds)
                        reports[way] = report
                        log(f"  repeat {repeat + 1}: {way} {seconds:.2f} s")
                serial = statistics.median(times[ways[0]])
                for way in ways:
                    median = statistics.median(times[way])
                    rows.append({"dataset": name, "files": len(files), "way": way,
                                 "workers": 1 if way == "serial" else workers, "repeats": repeats,
                                 "median_s": median, "min_s": min(times[way]), "max_s": max(times[way]),
                                 "clips_per_s": len(files) / median, "speedup": serial / median,
                                 "identical": identical[way], "added": reports[way]["added"],
                                 "failed": len(reports[way]["failed"]), "seconds": times[way]})
        finally:
            if ray_pool is not None:
                ray_pool.close()
    return {"benchmark": "ingest", "cpus": default_workers(), "workers": workers, "repeats": repeats,
            "ways": list(ways), "load_average_before": load_before, "ray_start_s": ray_start_s,
            "ray_warmup_s": ray_warmup_s, "versions": library_versions("scipy", "ray"), "rows": rows}


def plot_ingest(document: dict, path: Path) -> Path | None:
    """Clips per second, one group of bars a data set, one bar a way, its ratio to serial on it."""
    if not plot_available():
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["dataset"] for r in document["rows"]))
    ways = document["ways"]
    width = 0.8 / len(ways)
    fig, ax = plt.subplots(figsize=(max(5.5, 2.2 * len(names) + 1.5), 4.2))
    colours = {"serial": "tab:gray", "processes": "tab:blue", "ray": "tab:orange"}
    for offset, way in enumerate(ways):
        found = {r["dataset"]: r for r in document["rows"] if r["way"] == way}
        xs = [i + (offset - (len(ways) - 1) / 2) * width for i in range(len(names))]
        heights = [found[n]["clips_per_s"] for n in names]
        label = way if way == "serial" else f"{way} ({document['workers']} workers)"
        ax.bar(xs, heights, width, color=colours.get(way), label=label)
        for x, name, height in zip(xs, names, heights):
            ax.text(x, height, f"{found[name]['speedup']:.2f}x", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(range(len(names)), [f"{n}\n({next(r['files'] for r in document['rows'] if r['dataset'] == n)} files)"
                                      for n in names])
    ax.set_ylabel("clips ingested per second (median)")
    ax.set_title(f"ingest: median of {document['repeats']} runs, {document['cpus']} cores; ratio to serial on the bars")
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_axisbelow(True)
    ax.legend(fontsize=8, loc="upper left")
    fig.savefig(path, bbox_inches="tight", dpi=144)
    plt.close(fig)
    return path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``bench ingest``."""
    parser.add_argument("--data", default=DEFAULT_DATA,
                        help=f"comma-separated data sets: bandai, cmu, synthetic:N or a folder (default {DEFAULT_DATA})")
    parser.add_argument("--repeats", type=int, default=5, help="runs of each way per data set (default 5)")
    parser.add_argument("--workers", type=int, help="worker processes and Ray CPUs (default: every core)")
    parser.add_argument("--no-ray", action="store_true", help="leave Ray out (serial and processes only)")
    parser.add_argument("--out", type=Path, default=Path("results") / "ingest", help="results folder")
    parser.add_argument("--json", action="store_true", help="print only the JSON document")


def command(args: argparse.Namespace) -> int:
    """Run ``bench ingest`` from parsed flags; returns the exit code."""
    if args.repeats < 1:
        raise ConfigError(f"--repeats must be at least 1, got {args.repeats}")
    workers = default_workers() if args.workers is None else check_workers(args.workers, "--workers")
    datasets = [name for name in args.data.split(",") if name]
    if not datasets:
        raise ConfigError("--data names no data set")
    ways = WAYS[:2] if args.no_ray else WAYS
    document = run_ingest(datasets, args.repeats, workers, ways, progress_log(args.json))
    ray = (f"; Ray started in {document['ray_start_s']:.1f} s, warmed up in {document['ray_warmup_s']:.1f} s"
           if document["ray_start_s"] is not None else "")
    publish(document, args.out, as_json=args.json, tables=[(COLUMNS, document["rows"])],
            header=f"bench ingest: {document['cpus']} cores, {workers} workers, median of {args.repeats}{ray}; "
            + ", ".join(f"{k} {v}" for k, v in document["versions"].items()),
            plot=lambda folder: plot_ingest(document, folder / "ingest.png"))
    return failure_status((f"{r['dataset']} {r['way']}" for r in document["rows"] if not r["identical"]),
                          "databases differ from the serial ingest's")
