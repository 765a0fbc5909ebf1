"""The index layer's own exceptions.

:mod:`indexes` imports nothing from :mod:`engine`; the engine translates these into its
:class:`~engine.errors.MotionError` family where it calls an index. Each also derives from the
closest built-in type, so generic ``except ValueError`` (or ``KeyError``, ``ImportError``)
code keeps working. This module imports nothing of the project.
"""

from __future__ import annotations


class IndexLayerError(Exception):
    """Base of every error raised on purpose by the index layer."""


class IndexOptionError(IndexLayerError, ValueError):
    """A back-end option (or name) that is not valid; the message names it, its value and range."""


class UnknownBackendError(IndexOptionError):
    """A search back-end name that is not registered."""


class BackendUnavailableError(IndexLayerError, ImportError):
    """A registered back-end whose library cannot be imported."""


class ShardUnavailableError(IndexLayerError):
    """A shard of a sharded index that cannot be started, reached or rebuilt (no Ray cluster at
    the address, too few CPUs, a dead shard with no database to rebuild it from)."""


class IndexFileError(IndexLayerError):
    """An index file that is missing, corrupt, stale or from another database."""


class CodebookError(IndexLayerError, ValueError):
    """A codebook, query or search argument an index cannot take: wrong shape, NaN or infinite
    values, a motion id already held or out of range, a bad k, radius or aggregate."""


class UnknownMotionIdError(IndexLayerError, KeyError):
    """A motion id that is not in the index."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else "unknown motion"
