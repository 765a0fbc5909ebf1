"""Writing benchmark results: a results folder with JSON, CSV and a plot, and a text table."""

from __future__ import annotations

import csv
import json
import math
import numbers
import platform
import sys
from pathlib import Path


def library_versions(*modules: str) -> dict[str, str]:
    """Versions of Python, numpy and ``modules`` ("missing" for one that cannot be imported),
    recorded with every benchmark's results."""
    import numpy as np

    found = {"python": platform.python_version(), "numpy": np.__version__}
    for module in modules:
        try:
            found[module] = __import__(module).__version__
        except (ImportError, AttributeError):
            found[module] = "missing"
    return found


def finite_or_null(value):
    """``value`` with every NaN and infinity (at any depth of dicts, lists and tuples) as
    ``None``: what strict JSON can hold."""
    if isinstance(value, dict):
        return {key: finite_or_null(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_null(item) for item in value]
    if isinstance(value, numbers.Real) and not isinstance(value, bool) and not math.isfinite(value):
        return None
    return value


def strict_json(document, **options) -> str:
    """``document`` as strict JSON (RFC 8259: no ``NaN`` or ``Infinity``, which jq and
    JavaScript reject): a value that is not a finite number is written ``null``. Every
    benchmark writes its JSON, file or ``--json`` output, through this."""
    return json.dumps(finite_or_null(document), allow_nan=False, **options)


def write_results(document: dict, folder: Path, rows_key: str = "rows") -> list[Path]:
    """Write ``results.json`` (strict JSON: NaN as ``null``) and ``results.csv`` (one line
    per row) into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    json_path = folder / "results.json"
    json_path.write_text(strict_json(document, indent=2) + "\n")
    rows = document.get(rows_key, [])
    csv_path = folder / "results.csv"
    with open(csv_path, "w", newline="") as out:
        columns = list(dict.fromkeys(key for row in rows for key in row))
        writer = csv.DictWriter(out, fieldnames=columns, restval="")
        writer.writeheader()
        writer.writerows(rows)
    return [json_path, csv_path]


def format_table(columns: list[tuple[str, str, str]], rows: list[dict]) -> str:
    """A fixed-width table; ``columns`` are (key, header, format spec)."""
    cells = [[_cell(row.get(key), spec) for key, _, spec in columns] for row in rows]
    headers = [header for _, header, _ in columns]
    widths = [max([len(h)] + [len(c[i]) for c in cells]) for i, h in enumerate(headers)]
    lines = ["  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in enumerate(zip(headers, widths)))]
    for row in cells:
        lines.append("  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths))))
    return "\n".join(lines)


def _cell(value, spec: str) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float) and math.isnan(value):
        return "-"
    return format(value, spec) if spec else str(value)


def plot_available() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


PLOT_HINT = "plots need matplotlib: pip install 'biped-retrieval[plot]' (or pip install matplotlib)"


def plot_latency_bars(rows: list[dict], path: Path, title: str) -> Path | None:
    """Bar chart of top-k and threshold latency per back-end: the bar is the median, the
    whisker reaches the 95th percentile; approximate back-ends are marked in their label, and
    the medians are written on the bars, so the picture reads without the JSON."""
    if not plot_available():
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["backend"] + ("" if r.get("exact", True) else "\n(approximate)") for r in rows]
    fig, ax = plt.subplots(figsize=(max(5, 1.4 * len(names) + 2), 4))
    width = 0.38
    top = max([r[f"{kind}_ms_p95"] for r in rows for kind in ("topk", "radius")] or [1.0])
    for offset, (kind, label, colour) in enumerate((("topk", "top-k query", "tab:blue"),
                                                    ("radius", "threshold query", "tab:orange"))):
        xs = [i + (offset - 0.5) * width for i in range(len(names))]
        p50 = [r[f"{kind}_ms_p50"] for r in rows]
        p95 = [r[f"{kind}_ms_p95"] for r in rows]
        ax.bar(xs, p50, width, color=colour, label=f"{label}: median")
        ax.vlines(xs, p50, p95, color="black", linewidth=1, zorder=3)
        ax.scatter(xs, p95, marker="_", s=120, color="black", zorder=3,
                   label="95th percentile" if offset else None)
        for x, value in zip(xs, p50):
            ax.text(x, value + 0.01 * top, f"{value:.2f}", ha="center", va="bottom", fontsize=7, zorder=4,
                    bbox={"facecolor": "white", "edgecolor": "none", "pad": 0.6, "alpha": 0.85})
    ax.set_xticks(range(len(names)), names)
    ax.set_xlabel("search back-end")
    ax.set_ylabel("latency per query (ms)")
    ax.set_ylim(0, top * 1.12)
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_axisbelow(True)
    ax.set_title(title)
    ax.legend(fontsize=8, loc="upper left")
    fig.savefig(path, bbox_inches="tight", dpi=144)
    plt.close(fig)
    return path


def progress_log(as_json: bool):
    """Where a benchmark's progress lines go: stderr, or nowhere when ``--json`` owns stdout."""
    if as_json:
        return lambda message: None
    return lambda message: print(message, file=sys.stderr, flush=True)


def publish(document: dict, folder: Path, *, as_json: bool, header: str, tables: list[tuple[list, list[dict]]],
            plot=None, notes: tuple[str, ...] = (), also: tuple[tuple[dict, Path], ...] = ()) -> list[Path]:
    """Write a benchmark's results into ``folder`` (``document`` and any ``also`` documents in
    their own folders, then the plot ``plot(folder)`` draws, if any), then print either the
    strict JSON document or the header, the tables, the notes and where the files went. The
    one ending every ``bench`` command shares."""
    written = write_results(document, folder)
    for extra, extra_folder in also:
        written += write_results(extra, extra_folder)
    picture = plot(folder) if plot is not None else None
    if picture:
        written.append(picture)
    if as_json:
        print(strict_json(document))
        return written
    print(header)
    for columns, rows in tables:
        print(format_table(columns, rows))
    for note in notes:
        print(note)
    if plot is not None and not picture:
        print(PLOT_HINT)
    print(f"results written to {folder}/ ({', '.join(str(p.relative_to(folder)) for p in written)})")
    return written


def failure_status(failed, what: str) -> int:
    """Exit status 1, with one error line naming ``failed``, when any result is wrong (an exact
    back-end that disagreed, databases that differ); 0 when ``failed`` is empty."""
    names = sorted(set(failed))
    if names:
        print(f"bench: error: {what}: {', '.join(names)}", file=sys.stderr, flush=True)
        return 1
    return 0
