"""``bench memory``: peak memory of reading a motion file against the file's size.

The goal: reading a file takes at most about 3x its size plus a fixed 200 MB (the interpreter,
numpy and the engine are about 100 MB of it). For each size of ``--sizes`` (MB) and each format
of ``--formats`` a valid file of about that size is written (the same block of frames repeated:
what is measured is the reader, not the numbers), then read by :func:`engine.formats.read_clip`
in a fresh interpreter, whose peak resident memory (``VmHWM``) is the row's measure.

``bvh``        20 joints, 63 channels, values with 4 decimals, as exporters write them;
``amc``        a CMU-like ASF of 20 bones (some with a rotated axis frame) and its AMC;
``milkshape``  20 bones with position and rotation keys at fractional frame times, sampled at
               the pose limit (:data:`~engine.formats.milkshape.MAX_SAMPLED_POSES`).

A row: format, file MB, peak MB, the interpreter's MB before reading, the goal (3 x file + 200)
and the ratio of the peak to it; a ratio above 1 fails the run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from bench.report import failure_status, library_versions, plot_available, progress_log, publish
from engine.errors import ConfigError

FORMATS = ("bvh", "amc", "milkshape")
DEFAULT_SIZES = "50,100,200"
#: The goal's parts: peak memory at most this many times the file's size, plus this many MB.
GOAL_FACTOR, GOAL_FIXED_MB = 3.0, 200.0
_MB = 2**20
_JOINTS = 20
_SEED = 3

COLUMNS = [("format", "format", ""), ("file_mb", "file MB", ".1f"), ("peak_mb", "peak MB", ".0f"),
           ("baseline_mb", "before MB", ".0f"), ("goal_mb", "goal MB", ".0f"), ("ratio", "peak/goal", ".2f"),
           ("seconds", "s", ".1f")]

# The peak is /proc's VmHWM, this program's own high-water mark: ru_maxrss keeps the parent's
# size across fork and exec, so a big parent (a test run) would set every row's peak.
_CHILD = """
import json, resource, sys, time
from pathlib import Path
from engine.formats import read_clip
def high_water_kb():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
before = high_water_kb()
start = time.perf_counter()
clip = read_clip(sys.argv[1])
seconds = time.perf_counter() - start
peak = high_water_kb()
print(json.dumps({"before_kb": before, "peak_kb": peak, "frames": clip.n_frames, "seconds": seconds}))
"""


def _repeat_to(path: Path, head: str, block: str, size_bytes: int, numbered=None) -> None:
    """Write ``head`` then ``block`` repeated until the file has about ``size_bytes``;
    ``numbered(k)`` gives the k-th block instead when the blocks differ (AMC frame numbers)."""
    with open(path, "w", newline="\n") as out:
        out.write(head)
        written, k = len(head), 0
        while written < size_bytes:
            text = numbered(k) if numbered else block
            out.write(text)
            written += len(text)
            k += 1


def write_bvh_file(path: Path, size_bytes: int) -> None:
    """A valid BVH file of about ``size_bytes``: a chain of joints, 4-decimal values."""
    lines = ["HIERARCHY", "ROOT hips", "{", "OFFSET 0 0 0", "CHANNELS 6 Xposition Yposition Zposition"
             " Zrotation Xrotation Yrotation"]
    for j in range(1, _JOINTS):
        lines += [f"JOINT j{j}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * _JOINTS
    rows = np.random.default_rng(_SEED).uniform(-180, 180, (1000, 6 + 3 * (_JOINTS - 1)))
    block = "".join(" ".join(f"{v:.4f}" for v in row) + "\n" for row in rows)
    frames = max(1, round((size_bytes - 200) / len(block) * len(rows)))
    blocks, extra = divmod(frames, len(rows))
    head = "\n".join(lines) + f"\nMOTION\nFrames: {frames}\nFrame Time: 0.008333\n"
    with open(path, "w", newline="\n") as out:
        out.write(head)
        for _ in range(blocks):
            out.write(block)
        out.write("".join(block.splitlines(keepends=True)[:extra]))


def write_amc_files(folder: Path, size_bytes: int) -> Path:
    """An ASF skeleton and a valid AMC motion of about ``size_bytes``; the AMC's path."""
    bones = [f"b{j}" for j in range(1, _JOINTS)]
    asf = [":version 1.10", ":name bench", ":units", "  mass 1.0", "  length 0.45", "  angle deg", ":root",
           "  order TX TY TZ RX RY RZ", "  axis XYZ", "  position 0 0 0", "  orientation 0 0 0", ":bonedata"]
    for j, bone in enumerate(bones):
        axis = "0 0 20" if j % 3 == 0 else "0 0 0"
        asf += ["  begin", f"    id {j + 1}", f"    name {bone}", "    direction 0 1 0", "    length 2",
                f"    axis {axis} XYZ", "    dof rx ry rz", "  end"]
    asf += [":hierarchy", "  begin", "    root b1"] + [f"    {a} {b}" for a, b in zip(bones, bones[1:])] + ["  end"]
    (folder / "bench.asf").write_text("\n".join(asf) + "\n")
    values = np.random.default_rng(_SEED).uniform(-90, 90, (_JOINTS, 6))
    body = f"root {' '.join(f'{v:.6f}' for v in values[0])}\n" + "".join(
        f"{bone} {' '.join(f'{v:.6f}' for v in values[j + 1][:3])}\n" for j, bone in enumerate(bones))
    path = folder / "bench.amc"
    _repeat_to(path, ":FULLY-SPECIFIED\n:DEGREES\n", body, size_bytes, numbered=lambda k: f"{k + 1}\n{body}")
    return path


def write_milkshape_file(path: Path, size_bytes: int, frames: int | None = None) -> None:
    """A valid Milkshape 3D ASCII file of about ``size_bytes``: every bone keyed at fractional
    times over ``frames`` frames (default: as many as the pose limit lets a clip be sampled at)."""
    from engine.formats.milkshape import MAX_SAMPLED_POSES

    frames = MAX_SAMPLED_POSES // _JOINTS if frames is None else frames
    line_bytes = 44  # one key line: a time and three values
    keys = max(2, size_bytes // (2 * _JOINTS * line_bytes))
    times = np.linspace(1, frames, keys)
    values = np.random.default_rng(_SEED).uniform(-1, 1, (keys, 3))
    key_text = "".join(f"{t:.4f} {x:.6f} {y:.6f} {z:.6f}\n" for t, (x, y, z) in zip(times, values))
    with open(path, "w", newline="\n") as out:
        out.write(f"// MilkShape 3D ASCII\n\nFrames: {frames}\nFrame: 1\n\nMeshes: 0\n\nMaterials: 0\n\n"
                  f"Bones: {_JOINTS}\n")
        for j in range(_JOINTS):
            out.write(f'"b{j}"\n"{f"b{j - 1}" if j else ""}"\n8 0 1 0 0 0 0\n')
            for _ in range(2):
                out.write(f"{keys}\n")
                out.write(key_text)


def measure(path: Path) -> dict:
    """Peak and starting resident memory (MB) and seconds of reading ``path`` in a fresh
    interpreter."""
    done = subprocess.run([sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"reading {path.name} failed: {done.stderr.strip().splitlines()[-1:]}")
    report = json.loads(done.stdout)
    return {"peak_mb": report["peak_kb"] / 1024, "baseline_mb": report["before_kb"] / 1024,
            "frames": report["frames"], "seconds": report["seconds"]}


def run_memory(sizes_mb: list[float], formats: list[str], log) -> dict:
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-memory-") as scratch:
        for size_mb in sizes_mb:
            for kind in formats:
                folder = Path(scratch) / f"{kind}-{size_mb:g}"
                folder.mkdir()
                size = int(size_mb * _MB)
                if kind == "bvh":
                    path = folder / "bench.bvh"
                    write_bvh_file(path, size)
                elif kind == "amc":
                    path = write_amc_files(folder, size)
                else:
                    path = folder / "bench.txt"
                    write_milkshape_file(path, size)
                file_mb = path.stat().st_size / _MB
                log(f"memory: reading {kind} of {file_mb:.1f} MB")
                row = {"format": kind, "file_mb": file_mb, **measure(path)}
                row["goal_mb"] = GOAL_FACTOR * file_mb + GOAL_FIXED_MB
                row["ratio"] = row["peak_mb"] / row["goal_mb"]
                rows.append(row)
                path.unlink()
    return {"benchmark": "memory", "goal": f"peak <= {GOAL_FACTOR:g} x file + {GOAL_FIXED_MB:g} MB",
            "versions": library_versions(), "rows": rows}


def plot_memory(rows: list[dict], path: Path) -> Path | None:
    """Peak memory against file size, one line per format, with the goal's line."""
    if not plot_available():
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for kind in dict.fromkeys(r["format"] for r in rows):
        mine = sorted((r["file_mb"], r["peak_mb"]) for r in rows if r["format"] == kind)
        ax.plot(*zip(*mine), marker="o", label=kind)
    top = max(r["file_mb"] for r in rows)
    ax.plot([0, top], [GOAL_FIXED_MB, GOAL_FACTOR * top + GOAL_FIXED_MB], "k--", label="goal: 3 x file + 200 MB")
    ax.set_xlabel("file size (MB)")
    ax.set_ylabel("peak resident memory (MB)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("reading one motion file")
    fig.savefig(path, bbox_inches="tight", dpi=144)
    plt.close(fig)
    return path


def _sizes(text: str) -> list[float]:
    try:
        sizes = [float(item) for item in text.split(",") if item.strip()]
    except ValueError:
        raise ConfigError(f"--sizes {text!r}: expected comma-separated sizes in MB, e.g. {DEFAULT_SIZES}") from None
    if not sizes or not all(0 < s <= 512 for s in sizes):
        raise ConfigError(f"--sizes {text!r}: every size must be positive and at most 512 MB (the file limit)")
    return sizes


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``bench memory``."""
    parser.add_argument("--sizes", default=DEFAULT_SIZES, help=f"file sizes in MB, comma-separated (default {DEFAULT_SIZES})")
    parser.add_argument("--formats", default=",".join(FORMATS), help=f"comma-separated: {', '.join(FORMATS)}")
    parser.add_argument("--out", type=Path, default=Path("results") / "memory", help="results folder")
    parser.add_argument("--json", action="store_true", help="print only the JSON document")


def command(args: argparse.Namespace) -> int:
    """Run ``bench memory`` from parsed flags; returns the exit code."""
    sizes = _sizes(args.sizes)
    formats = [f for f in args.formats.split(",") if f]
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        raise ConfigError(f"--formats {args.formats!r}: expected some of {', '.join(FORMATS)}")
    document = run_memory(sizes, formats, progress_log(args.json))
    publish(document, args.out, as_json=args.json, tables=[(COLUMNS, document["rows"])],
            header=f"bench memory: {document['goal']}; " + ", ".join(f"{k} {v}" for k, v in document["versions"].items()),
            plot=lambda folder: plot_memory(document["rows"], folder / "memory.png"))
    over = [f"{r['format']} {r['file_mb']:.0f} MB" for r in document["rows"] if r["ratio"] > 1]
    return failure_status(over, "peak memory above the goal")
