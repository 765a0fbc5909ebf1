"""Progress bars for long work: shown on a terminal, silent when stderr is piped or quiet."""

from __future__ import annotations

import sys
from contextlib import contextmanager
from typing import Iterator

_quiet = False


def set_quiet(quiet: bool) -> None:
    """Silence every progress bar of this process (the ``--quiet`` flag)."""
    global _quiet
    _quiet = bool(quiet)


def enabled() -> bool:
    return not _quiet and sys.stderr.isatty()


class _Silent:
    def update(self, n: int = 1) -> None:
        pass


@contextmanager
def progress(total: int | None, description: str) -> Iterator:
    """A bar with ``update(n)``; a no-op object when progress is not shown."""
    if not enabled():
        yield _Silent()
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=description, unit="", leave=False, file=sys.stderr, dynamic_ncols=True) as bar:
        yield bar
