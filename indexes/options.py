"""The bounds on every back-end option, and the one check that applies them.

A value beyond its bound is refused when the back-end is made, before any memory or time is
spent on it, with :class:`~indexes.errors.IndexOptionError` naming the back-end, the option,
the value and the valid range (``"rtree option leaf_capacity must be an integer from 2 to
65536, got 1"``). Each bound states why it is where it is; docs/configuration.md lists them.
"""

from __future__ import annotations

import math
import numbers

from indexes.errors import IndexOptionError

#: Probe codewords kept per motion summary (every back-end but faiss): a codebook holds tens;
#: each summary stores this many rows per motion.
PROBES = (1, 256)
#: Motions per fastscan group: a box over more than a few thousand bounds nothing.
GROUP_SIZE = (1, 65_536)
#: PCA axes of a codeword tree (kdtree, rtree): trees stop pruning well before 32 axes, and
#: libspatialindex's cost grows as 2^dims per node.
TREE_DIMS = (1, 32)
#: Query codewords whose balls are intersected (kdtree, rtree, faiss): each one is a full
#: range search.
QUERY_PROBES = (1, 256)
#: kdtree ``pending``: the share of new codewords that triggers a rebuild, above 0 (1 = once
#: doubled) and at most 100: a scanned tail 100 times the tree is no tree at all.
PENDING = (0.0, 100.0)
#: rtree ``leaf_capacity``: libspatialindex needs at least 2 entries a node, and allocates
#: every node at full capacity (huge values crash it).
LEAF_CAPACITY = (2, 65_536)
#: faiss threads: FAISS (OpenMP) threads per search; more than 1024 is no machine.
THREADS = (1, 1024)
#: faiss-hnsw ``M``: graph links per node (FAISS suggests 4 to 64); each node stores 2 M ids
#: on its first level, so the graph is M x 8 bytes a codeword.
HNSW_M = (2, 512)
#: faiss-hnsw ``ef_search`` / ``ef_construction``: candidates kept while searching / building;
#: each query or insertion visits about this many nodes.
HNSW_EF = (1, 65_536)

#: sharded ``shards``: one Ray actor (a process) each; 4096 is 128 machines of 32 cores, past
#: which the driver's merge of every shard's k hits and one message per shard a query dominate.
SHARDS = (1, 4096)
#: sharded ``shard_cpus``: CPUs Ray reserves for each shard actor (a share above 0: shards may share
#: a core); 256 is the largest machine a shard could be given. A shard's search is one thread.
SHARD_CPUS = (0.0, 256.0)

#: Every integer back-end option and its range (``kdtree``'s ``pending`` is a number: :data:`PENDING`).
BACKEND_OPTIONS = {"probes": PROBES, "group_size": GROUP_SIZE, "dims": TREE_DIMS, "query_probes": QUERY_PROBES,
                   "leaf_capacity": LEAF_CAPACITY, "threads": THREADS, "M": HNSW_M, "ef_search": HNSW_EF,
                   "ef_construction": HNSW_EF, "shards": SHARDS}


def check_options(backend: str, **options) -> dict[str, int]:
    """Integer back-end options checked against :data:`BACKEND_OPTIONS`, as ints;
    IndexOptionError naming the back-end, the option, the value and its range for the first bad one."""
    checked = {}
    for option, value in options.items():
        low, high = BACKEND_OPTIONS[option]
        valid = f"a positive integer (at most {high})" if low == 1 else f"an integer from {low} to {high}"
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not low <= int(value) <= high:
            raise IndexOptionError(f"{backend} option {option} must be {valid}, got {value!r}")
        checked[option] = int(value)
    return checked


def check_share(backend: str, option: str, value, limits: tuple[float, float]) -> float:
    """A number above ``limits[0]`` (which is 0) and at most ``limits[1]``, as a float
    (:data:`PENDING`, :data:`SHARD_CPUS`); IndexOptionError naming the option, the value and the range otherwise."""
    low, high = limits
    number = float(value) if isinstance(value, numbers.Real) and not isinstance(value, bool) else math.nan
    if not (math.isfinite(number) and low < number <= high):
        raise IndexOptionError(f"{backend} option {option} must be a positive number (at most {high:g}), got {value!r}")
    return number
