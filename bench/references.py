"""What the benchmarks measure back-ends against: a numpy brute force, and the process's memory.

The brute force is the symmetric Hausdorff distance of a query codebook to every stored
codebook at once (one matrix product against all codewords, then per-motion minima and maxima
by ``reduceat``), over a table of codewords in motion-aligned chunks so that a table of tens of
millions of codewords needs no float64 copy of itself. In float64 it is the ground truth every
answer is checked against; in float32 it is the plain numpy search the speed-ups are ratios to.
"""

from __future__ import annotations

import os

import numpy as np

NORM_ROWS = 1 << 20
"""Codewords converted to float64 at once for their squared norms."""
BRUTE_ROWS = 2_000_000
"""Codewords of one chunk of the brute force (a motion is never split between chunks)."""


def brute_force_hausdorff(query: np.ndarray, vectors: np.ndarray, offsets: np.ndarray,
                          vectors_sq: np.ndarray, dtype=np.float32) -> np.ndarray:
    """Symmetric Hausdorff distance of the query codebook to every motion of one table:
    ``vectors[offsets[i]:offsets[i+1]]`` is motion ``i``, ``vectors_sq`` the squared norms of
    ``vectors``; the arithmetic is in ``dtype``, the result float64."""
    q = np.asarray(query, dtype=dtype)
    x = vectors if vectors.dtype == dtype else vectors.astype(dtype)
    squared = (q * q).sum(axis=1)[:, None] + vectors_sq.astype(dtype)[None, :] - 2 * (q @ x.T)
    np.maximum(squared, 0, out=squared)
    starts = offsets[:-1]
    forward = np.minimum.reduceat(squared, starts, axis=1).max(axis=0)   # h(Q, M)^2 per motion
    backward = np.maximum.reduceat(squared.min(axis=0), starts)          # h(M, Q)^2 per motion
    return np.sqrt(np.maximum(forward, backward).astype(np.float64))


def squared_norms(vectors: np.ndarray, chunk_rows: int = NORM_ROWS) -> np.ndarray:
    """Squared norms of ``vectors`` in float64, ``chunk_rows`` rows at a time (a float64 copy of
    the whole table would double its memory)."""
    out = np.empty(len(vectors))
    for start in range(0, len(vectors), chunk_rows):
        block = vectors[start:start + chunk_rows].astype(np.float64)
        out[start:start + chunk_rows] = np.einsum("ij,ij->i", block, block)
    return out


def hausdorff_to_every_motion(query: np.ndarray, vectors: np.ndarray, offsets: np.ndarray, norms: np.ndarray,
                              dtype=np.float64, chunk_rows: int = BRUTE_ROWS) -> np.ndarray:
    """:func:`brute_force_hausdorff` over a whole table, about ``chunk_rows`` codewords at a
    time, whole motions in each chunk (``norms`` from :func:`squared_norms`)."""
    n_motions = len(offsets) - 1
    out = np.empty(n_motions)
    motion = 0
    while motion < n_motions:
        stop = max(int(np.searchsorted(offsets, offsets[motion] + chunk_rows, side="right")) - 1, motion + 1)
        rows = slice(offsets[motion], offsets[stop])
        out[motion:stop] = brute_force_hausdorff(query, vectors[rows], offsets[motion: stop + 1] - offsets[motion],
                                                 norms[rows], dtype=dtype)
        motion = stop
    return out


def ranking(distances: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Positions of ``distances`` in the order answers are given: by distance, ties by lower id."""
    return np.lexsort((ids, distances))


def rss_bytes() -> int:
    """This process's resident set size in bytes (Linux ``/proc/self/statm``)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
