"""Codeword search back-ends behind one interface (:class:`indexes.base.CodewordIndex`).

The package imports nothing from :mod:`engine`; its errors are :mod:`indexes.errors`.
Back-ends are looked up by name in :mod:`indexes.registry`, which imports a back-end's module
(and its third-party library) only when that back-end is asked for.
"""

from indexes.base import Capabilities, CodewordIndex, CodewordQueries, Neighbours
from indexes.registry import available_backends, backend_class, create_index
from indexes.search import Match, SearchStats
from indexes.table import codeword_ids, split_codeword_ids

__all__ = ["Capabilities", "CodewordIndex", "CodewordQueries", "Match", "Neighbours", "SearchStats",
           "available_backends", "backend_class", "codeword_ids", "create_index", "split_codeword_ids"]
