"""The codewords of every motion in one growable float32 table, and the ids that name them.

A codeword id packs the motion id and the codeword's number in that motion's codebook
(:func:`codeword_ids`); :class:`CodewordTable` keeps the codewords grouped by motion, so any
back-end can hand out a motion's codebook for exact refinement and be rebuilt from it.
"""

from __future__ import annotations

import numpy as np

CODEWORD_BITS = 20
"""Low bits of a codeword id that hold the codeword's number within its motion."""
MAX_CODEWORDS_PER_MOTION = 1 << CODEWORD_BITS
MAX_MOTION_ID = (1 << (63 - CODEWORD_BITS)) - 1


def codeword_ids(motion_id: int, count: int) -> np.ndarray:
    """Ids of the ``count`` codewords of motion ``motion_id``, in codebook order."""
    return (np.int64(motion_id) << CODEWORD_BITS) + np.arange(count, dtype=np.int64)


def split_codeword_ids(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(motion_ids, codeword_numbers)`` of codeword ids; -1 stays -1 in both."""
    ids = np.asarray(ids, dtype=np.int64)
    missing = ids < 0
    motions = np.where(missing, -1, ids >> CODEWORD_BITS)
    numbers = np.where(missing, -1, ids & (MAX_CODEWORDS_PER_MOTION - 1))
    return motions, numbers


class CodewordTable:
    """All codewords, contiguous (float32), grouped by motion; cheap append and remove.

    Removal marks rows dead and compacts once half the rows are dead, so row positions change
    only in :meth:`compact`; back-ends that cache row positions rebuild after it.
    """

    def __init__(self, dim: int) -> None:
        self.dim = dim
        self._vectors = np.empty((0, dim), dtype=np.float32)
        self._ids = np.empty(0, dtype=np.int64)
        self._alive = np.empty(0, dtype=bool)
        self._used = 0
        self._dead = 0
        self._rows: dict[int, tuple[int, int]] = {}  # motion id -> (first row, count)

    def __len__(self) -> int:
        return self._used - self._dead

    def __contains__(self, motion_id: int) -> bool:
        return motion_id in self._rows

    @property
    def n_motions(self) -> int:
        return len(self._rows)

    def motion_ids(self) -> np.ndarray:
        return np.fromiter(self._rows, dtype=np.int64, count=len(self._rows))

    def rows_of(self, motion_id: int) -> slice:
        start, count = self._rows[motion_id]
        return slice(start, start + count)

    def codewords(self, motion_id: int) -> np.ndarray:
        return self._vectors[self.rows_of(motion_id)]

    def reserve(self, rows: int) -> None:
        """Make room for ``rows`` more codewords at once (a bulk build allocates once)."""
        needed = self._used + rows
        if needed > len(self._vectors):
            self._vectors = _grown(self._vectors, needed)
            self._ids = _grown(self._ids, needed)
            self._alive = _grown(self._alive, needed)

    @property
    def nbytes(self) -> int:
        return self._vectors.nbytes + self._ids.nbytes + self._alive.nbytes

    def append_many(self, motion_ids: list[int], codebooks: list[np.ndarray]) -> slice:
        """Append many codebooks at once (one copy into place); returns the rows they took."""
        counts = np.array([len(c) for c in codebooks], dtype=np.int64)
        total = int(counts.sum())
        self.reserve(total)
        first = self._used
        rows = slice(first, first + total)
        if total:
            with np.errstate(over="ignore", invalid="ignore"):  # the caller checks finiteness after
                np.concatenate(codebooks, axis=0, out=self._vectors[rows], casting="unsafe")
        starts = first + np.cumsum(counts) - counts
        motions = np.asarray(motion_ids, dtype=np.int64)
        self._ids[rows] = np.repeat(motions << CODEWORD_BITS, counts) + np.arange(total) - np.repeat(starts - first, counts)
        self._alive[rows] = True
        self._rows.update(zip(motions.tolist(), zip(starts.tolist(), counts.tolist())))
        self._used = first + total
        return rows

    def adopt(self, motion_ids: np.ndarray, vectors: np.ndarray, offsets: np.ndarray) -> None:
        """Take ``vectors`` (C-contiguous float32, motion ``motion_ids[i]``'s codewords at rows
        ``offsets[i]:offsets[i + 1]``) as the table of an empty one, without copying it."""
        assert self._used == 0 and vectors.dtype == np.float32 and vectors.flags.c_contiguous
        counts = np.diff(offsets)
        motions = np.asarray(motion_ids, dtype=np.int64)
        self._vectors = vectors
        self._ids = np.repeat(motions << CODEWORD_BITS, counts) + np.arange(len(vectors)) - np.repeat(offsets[:-1], counts)
        self._alive = np.ones(len(vectors), dtype=bool)
        self._rows = dict(zip(motions.tolist(), zip(offsets[:-1].tolist(), counts.tolist())))
        self._used, self._dead = len(vectors), 0

    def truncate(self, rows: slice) -> None:
        """Undo the :meth:`append_many` that returned ``rows`` (the last one)."""
        motions, _ = split_codeword_ids(self._ids[rows][self._ids[rows] & (MAX_CODEWORDS_PER_MOTION - 1) == 0])
        for motion in motions.tolist():
            self._rows.pop(motion, None)
        self._alive[rows] = False
        self._used = rows.start

    def append(self, motion_id: int, codewords: np.ndarray) -> slice:
        count = len(codewords)
        needed = self._used + count
        if needed > len(self._vectors):
            self.reserve(max(needed, 2 * len(self._vectors), 64) - self._used)
        rows = slice(self._used, needed)
        self._vectors[rows] = codewords
        self._ids[rows] = codeword_ids(motion_id, count)
        self._alive[rows] = True
        self._rows[motion_id] = (self._used, count)
        self._used = needed
        return rows

    def discard(self, motion_id: int) -> slice:
        rows = self.rows_of(motion_id)
        self._alive[rows] = False
        self._dead += rows.stop - rows.start
        del self._rows[motion_id]
        return rows

    @property
    def needs_compaction(self) -> bool:
        return self._dead > 0 and self._dead * 2 >= self._used

    def compact(self) -> None:
        keep = self._alive[: self._used]
        self._vectors = np.ascontiguousarray(self._vectors[: self._used][keep])
        self._ids = self._ids[: self._used][keep]
        self._alive = np.ones(len(self._ids), dtype=bool)
        self._used, self._dead = len(self._ids), 0
        motions, _ = split_codeword_ids(self._ids)
        starts = np.flatnonzero(np.r_[True, motions[1:] != motions[:-1]]) if len(motions) else np.empty(0, int)
        counts = np.diff(np.r_[starts, len(motions)])
        self._rows = {int(motions[s]): (int(s), int(c)) for s, c in zip(starts, counts)}

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(vectors, ids, alive)`` of the used rows (views; dead rows included)."""
        return self._vectors[: self._used], self._ids[: self._used], self._alive[: self._used]

    def live(self) -> tuple[np.ndarray, np.ndarray]:
        """``(vectors, ids)`` of live rows only, in row order (a copy when rows are dead)."""
        vectors, ids, alive = self.arrays()
        if self._dead:
            return vectors[alive], ids[alive]
        return vectors, ids


def _grown(array: np.ndarray, capacity: int) -> np.ndarray:
    grown = np.zeros((capacity,) + array.shape[1:], dtype=array.dtype)
    grown[: len(array)] = array
    return grown
