"""How commands print: aligned tables and CSV to stdout, one JSON document, and library
warnings as one ``PROG: note: ...`` line each on stderr.
"""

from __future__ import annotations

import json
import logging
import sys


def print_json(document) -> None:
    """``--json``: the whole result as one JSON document on one line."""
    print(json.dumps(document))


def print_csv(header: list[str], rows: list[list]) -> None:
    """``--csv``: a header row, then the rows, ``\\n``-terminated."""
    import csv

    writer = csv.writer(sys.stdout, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)


def print_table(header: list[str], rows: list[list[str]]) -> None:
    """Columns padded to their widest cell, two spaces apart, no trailing blanks."""
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)).rstrip())
    for row in rows:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())


def show_warnings(prog: str) -> None:
    """Print library warnings (e.g. an index rebuilt) as one line each on stderr."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"{prog}: note: %(message)s"))
    for name in ("engine", "indexes", "bench"):
        logger = logging.getLogger(name)
        if not logger.handlers:
            logger.addHandler(handler)
            logger.setLevel(logging.WARNING)
