"""How many threads the BLAS libraries (numpy's, scipy's, faiss') may use for our work.

One by default. The engine's numpy work is many small matrix products (a query measures a
few dozen codewords against a few thousand), where a second BLAS thread costs more in
hand-offs than it computes: on 2 cores, library queries on a 300-motion database ran at p50
1.3-8 ms and p95 about 17 ms with the libraries' default threading, against p50 0.97 ms and
p95 1.46 ms on one thread, and ingesting 22 long files took 10.7-14 s against 3.6 s.

``BIPED_THREADS`` asks for more: a positive integer, or ``all`` for the libraries' own
default (one thread per core, or what ``OMP_NUM_THREADS``/``OPENBLAS_NUM_THREADS`` say). An
explicit count given to :func:`blas_threads` (a configuration key) wins over the variable.

>>> with blas_threads(1):
...     pass
"""

from __future__ import annotations

import functools
import os
import sys
from contextlib import contextmanager, nullcontext
from typing import Callable, Iterator, TypeVar

from engine.errors import ConfigError

ENV_VAR = "BIPED_THREADS"
DEFAULT_THREADS = 1
ALL = "all"
WORKER_THREADS = 1
"""Issue 18: BLAS threads of one worker of a parallel ingest (:mod:`engine.ingest.pools`),
whatever ``$BIPED_THREADS`` says. The workers already take one core each; a worker's own
BLAS threads could only oversubscribe the cores."""

_T = TypeVar("_T")
_controller = None
_controller_key: int | None = None


def configured_threads(threads: int | str | None = None) -> int | None:
    """The BLAS thread count to use: ``threads`` when given, else ``$BIPED_THREADS``, else
    :data:`DEFAULT_THREADS`. ``None`` means no limit (``"all"``: the libraries' own default).
    Anything but a positive integer or ``"all"`` is a :class:`~engine.errors.ConfigError`."""
    where = "threads"
    if threads is None:
        threads = os.environ.get(ENV_VAR)
        where = f"${ENV_VAR}"
        if threads is None:
            return DEFAULT_THREADS
    if isinstance(threads, str):
        text = threads.strip().lower()
        if text == ALL:
            return None
        if text.isascii() and text.isdigit() and int(text) >= 1:
            return int(text)
    elif isinstance(threads, int) and not isinstance(threads, bool) and threads >= 1:
        return threads
    raise ConfigError(f"{where.lstrip('$')} must be a positive integer or {ALL!r}, got {threads!r}")


def _blas_controller():
    """A threadpoolctl controller of the loaded libraries, made again only when modules were
    imported since (a new library may have come with them): making one scans the process's
    shared libraries, which costs far more than limiting through a kept one."""
    global _controller, _controller_key
    key = len(sys.modules)
    if _controller is None or _controller_key != key:
        from threadpoolctl import ThreadpoolController

        _controller, _controller_key = ThreadpoolController(), key
    return _controller


@contextmanager
def blas_threads(threads: int | str | None = None) -> Iterator[int | None]:
    """Run the block with the BLAS libraries limited to :func:`configured_threads` threads
    (one by default); their counts are restored after. Yields the count (None: no limit).
    Nested blocks are fine: the innermost count holds inside it."""
    count = configured_threads(threads)
    limit = nullcontext() if count is None else _blas_controller().limit(limits=count, user_api="blas")
    with limit:
        yield count


def limited(function: Callable[..., _T]) -> Callable[..., _T]:
    """``function`` run inside :func:`blas_threads` (the configured count)."""

    @functools.wraps(function)
    def run(*args, **kwargs):
        with blas_threads():
            return function(*args, **kwargs)

    return run
