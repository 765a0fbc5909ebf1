"""Codeword search back-ends behind one interface (:class:`indexes.base.CodewordIndex`).

Back-ends are looked up by name in :mod:`indexes.registry`, which imports a back-end's module
(and its third-party library) only when that back-end is asked for.
"""

from indexes.base import Capabilities, CodewordIndex, Neighbours, codeword_ids, split_codeword_ids
from indexes.registry import available_backends, backend_class, create_index

__all__ = ["Capabilities", "CodewordIndex", "Neighbours", "available_backends", "backend_class",
           "codeword_ids", "create_index", "split_codeword_ids"]
