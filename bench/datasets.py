"""Benchmark data sets by name: ``30motions`` and ``synthetic-N`` (N generated clips); or,
for ``bench compare``, the path of a motion database file."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Callable

from engine.errors import ConfigError
from engine.motion import Motion


def _thirty() -> list[Motion]:
    from engine.synthetic import named_set

    return named_set("30motions")


DATASETS: dict[str, Callable[[], list[Motion]]] = {"30motions": _thirty}
_SYNTHETIC = re.compile(r"synthetic-(\d+)")


def database_file(name: str) -> Path | None:
    """``name`` as a motion database file, when a file of that path exists (None: a data set
    name)."""
    path = Path(name)
    return path if path.is_file() else None


def load_motions(name: str) -> list[Motion]:
    """The motions of data set ``name``."""
    if name in DATASETS:
        return DATASETS[name]()
    match = _SYNTHETIC.fullmatch(name)
    if match:
        from engine.synthetic import generate_many

        return generate_many(int(match.group(1)), seed=12345)
    raise ConfigError(f"unknown data set {name!r} (and no database file of that path); valid: {', '.join(DATASETS)},"
                      " synthetic-N (e.g. synthetic-1000), or the path of a motion database file")
