"""Synthetic codebooks made directly, for scale benchmarks up to a million motions.

Quantizing a million generated clips would take hours and measure the quantizer, not the
search, so ``bench scale`` draws codebooks that look like real ones instead:

* 5-40 codewords per motion (mean about 22), D = 48 by default;
* correlated dimensions: codewords live near an 8-dimensional latent space mapped into D
  dimensions by a fixed random matrix with decaying singular values, plus a little
  isotropic noise;
* a motion's codewords lie on a loop (a cyclic movement: cos/sin of a phase plus a second
  harmonic), around a per-motion offset from its class centre;
* 50 classes whose centres are close compared with the spread of their motions, so classes
  overlap.

Magnitudes are in the range of joint angles in degrees (codeword norms around 100-200).
Codebooks are made in chunks as one contiguous float32 array plus per-motion offsets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LATENT = 8
CLASSES = 50
CLASS_SPREAD = 1.0   # spread of class centres (latent units)
MOTION_SHIFT = 0.45  # spread of a motion's offset from its class centre
SCALE_RANGE = (0.6, 1.4)  # a motion's loop amplitude relative to its class's
NOISE = 2.0          # isotropic noise per dimension (output units)


@dataclass(frozen=True)
class CodebookSet:
    """``vectors[offsets[i]:offsets[i+1]]`` is motion ``i``'s codebook; ``labels[i]`` its class."""

    vectors: np.ndarray
    offsets: np.ndarray
    labels: np.ndarray

    @property
    def n_motions(self) -> int:
        return len(self.offsets) - 1

    def codebook(self, i: int) -> np.ndarray:
        return self.vectors[self.offsets[i]: self.offsets[i + 1]]

    def items(self):
        """``(motion_id, codewords)`` pairs; motion ids start at 1 like the database's."""
        for i in range(self.n_motions):
            yield i + 1, self.codebook(i)


def make_codebooks(n_motions: int, dim: int = 48, seed: int = 0, *, stream: int = 0,
                   chunk: int = 50_000) -> CodebookSet:
    """``n_motions`` synthetic codebooks (see the module docstring). ``seed`` fixes the world
    (mixing matrix, classes); ``stream`` draws other motions from the same world, e.g.
    queries that are not in the database."""
    world = np.random.default_rng([seed, 0])
    singular = np.geomspace(1.0, 0.1, LATENT)
    mixing = (world.standard_normal((LATENT, dim)) / np.sqrt(dim)) * singular[:, None] * 60.0
    centres = world.standard_normal((CLASSES, LATENT)) * CLASS_SPREAD
    loops = world.standard_normal((CLASSES, 3, LATENT)) * np.array([1.0, 1.0, 0.3])[None, :, None]
    rng = np.random.default_rng([seed, 1, stream])
    sizes = rng.integers(5, 41, size=n_motions)
    offsets = np.zeros(n_motions + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    vectors = np.empty((offsets[-1], dim), dtype=np.float32)
    labels = rng.integers(0, CLASSES, size=n_motions)
    for start in range(0, n_motions, chunk):
        stop = min(start + chunk, n_motions)
        _fill(rng, vectors, offsets, labels, sizes, start, stop, mixing, centres, loops)
    return CodebookSet(vectors, offsets, labels)


def _fill(rng, vectors, offsets, labels, sizes, start, stop, mixing, centres, loops) -> None:
    rows = slice(offsets[start], offsets[stop])
    count = offsets[stop] - offsets[start]
    owner = np.repeat(np.arange(start, stop), sizes[start:stop])
    cls = labels[owner]
    shift = rng.standard_normal((stop - start, LATENT)) * MOTION_SHIFT
    scale = rng.uniform(*SCALE_RANGE, size=stop - start)
    phase = rng.uniform(0, 2 * np.pi, size=count)
    local = owner - start
    latent = (centres[cls] + shift[local]
              + scale[local, None] * (np.cos(phase)[:, None] * loops[cls, 0] + np.sin(phase)[:, None] * loops[cls, 1]
                                      + np.sin(2 * phase)[:, None] * loops[cls, 2]))
    noise = rng.standard_normal((count, mixing.shape[1])) * NOISE
    vectors[rows] = (latent @ mixing + noise).astype(np.float32)


def brute_force_hausdorff(query: np.ndarray, vectors: np.ndarray, offsets: np.ndarray,
                          vectors_sq: np.ndarray, dtype=np.float32) -> np.ndarray:
    """Symmetric Hausdorff distance of the query codebook to every motion at once: one matrix
    product against all codewords, then per-motion minima and maxima by ``reduceat``. This is
    the numpy brute force the back-ends are measured against."""
    q = np.asarray(query, dtype=dtype)
    x = vectors if vectors.dtype == dtype else vectors.astype(dtype)
    squared = (q * q).sum(axis=1)[:, None] + vectors_sq.astype(dtype)[None, :] - 2 * (q @ x.T)
    np.maximum(squared, 0, out=squared)
    starts = offsets[:-1]
    forward = np.minimum.reduceat(squared, starts, axis=1).max(axis=0)   # h(Q, M)^2 per motion
    backward = np.maximum.reduceat(squared.min(axis=0), starts)          # h(M, Q)^2 per motion
    return np.sqrt(np.maximum(forward, backward).astype(np.float64))
