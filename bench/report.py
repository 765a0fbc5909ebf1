"""Writing benchmark results: a results folder with JSON, CSV and a plot, and a text table."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path


def write_results(document: dict, folder: Path, rows_key: str = "rows") -> list[Path]:
    """Write ``results.json`` and ``results.csv`` (one line per row) into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    json_path = folder / "results.json"
    json_path.write_text(json.dumps(document, indent=2, allow_nan=True) + "\n")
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
    """Bar chart of top-k and threshold latency (median, with p95 marks) per back-end."""
    if not plot_available():
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["backend"] for r in rows]
    fig, ax = plt.subplots(figsize=(max(5, 1.4 * len(names) + 2), 4))
    width = 0.38
    for offset, (kind, label) in enumerate((("topk", "top-k"), ("radius", "threshold"))):
        xs = [i + (offset - 0.5) * width for i in range(len(names))]
        p50 = [r[f"{kind}_ms_p50"] for r in rows]
        p95 = [r[f"{kind}_ms_p95"] for r in rows]
        ax.bar(xs, p50, width, label=f"{label} median")
        ax.scatter(xs, p95, marker="_", s=200, color="black" if offset else "dimgray", zorder=3, label=f"{label} p95")
    ax.set_xticks(range(len(names)), names)
    ax.set_ylabel("latency per query (ms)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.savefig(path, bbox_inches="tight", dpi=144)
    plt.close(fig)
    return path
