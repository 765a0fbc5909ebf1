"""Back-end names mapped to their classes, imported on first use.

A back-end whose library is not installed fails only when it is asked for, with
:class:`~indexes.errors.BackendUnavailableError` naming the package to install.
"""

from __future__ import annotations

import importlib

from indexes.base import CodewordIndex
from indexes.errors import BackendUnavailableError, UnknownBackendError

# name -> (module, class, PyPI package whose absence makes the back-end unavailable)
_BACKENDS: dict[str, tuple[str, str, str | None]] = {
    "fastscan": ("indexes.backends.fastscan", "FastScanIndex", None),
    "kdtree": ("indexes.backends.kdtree", "KDTreeIndex", "scipy"),
    "faiss": ("indexes.backends.faiss_index", "FaissIndex", "faiss-cpu"),
    "faiss-hnsw": ("indexes.backends.faiss_index", "FaissHNSWIndex", "faiss-cpu"),
    "rtree": ("indexes.backends.rtree_index", "RTreeIndex", "rtree"),
    "sharded": ("indexes.sharded.driver", "ShardedIndex", "ray"),  # Ray is imported when shards start
}


def available_backends() -> list[str]:
    """Registered back-end names, sorted (whether or not their library imports)."""
    return sorted(_BACKENDS)


def backend_class(name: str) -> type[CodewordIndex]:
    """The class registered as ``name``; imports its module now."""
    try:
        module_name, class_name, package = _BACKENDS[name]
    except KeyError:
        raise UnknownBackendError(
            f"unknown back-end {name!r}; available: {', '.join(available_backends())}") from None
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        hint = f"; install it with: pip install {package}" if package else ""
        raise BackendUnavailableError(f"back-end {name!r} cannot be used: {exc}{hint}") from None
    return getattr(module, class_name)


def create_index(name: str, dim: int, **options) -> CodewordIndex:
    """A new, empty index of back-end ``name`` for ``dim``-dimensional codewords."""
    return backend_class(name)(dim, **options)
