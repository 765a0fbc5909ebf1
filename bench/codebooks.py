"""Synthetic codebooks made directly, for scale benchmarks up to a million motions.

Quantizing a million generated clips would take hours and measure the quantizer, not the
search, so ``bench scale`` draws codebooks that look like real ones instead:

* 5-40 codewords per motion (mean about 22), D = 48 by default;
* correlated dimensions: codewords live near an 8-dimensional latent space mapped into D
  dimensions by a fixed random matrix with decaying singular values (1 to 0.1), plus a little
  isotropic noise (``latent`` and ``smallest`` change the spectrum);
* a motion's codewords lie on a loop (a cyclic movement: cos/sin of a phase plus a second
  harmonic), around a per-motion offset from its class centre;
* 50 classes whose centres are close compared with the spread of their motions, so classes
  overlap.

Magnitudes are in the range of joint angles in degrees (codeword norms around 100-200).
Codebooks are made in chunks as one contiguous float32 array plus per-motion offsets.

How close they are to real codebooks is measured, not assumed: ``python -m bench.codebooks``
quantizes the shared Bandai Namco clips (the paper's enhanced LBG, keyframes every 1/6 s) and
prints, beside the synthetic ones at the same N, the statistics that decide how well summary
bounds prune: the covering radius of a codebook and the 1st and 10th nearest Hausdorff
distances relative to the median one, the spacing of codewords within a codebook, and the
share of variance in the top principal axes (:func:`statistics`; docs/benchmarks.md has the
table).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LATENT = 8          # latent axes...
SMALLEST = 0.1      # ...with singular values from 1 down to this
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
                   chunk: int = 50_000, latent: int = LATENT, smallest: float = SMALLEST) -> CodebookSet:
    """``n_motions`` synthetic codebooks (see the module docstring). ``seed`` fixes the world
    (mixing matrix, classes); ``stream`` draws other motions from the same world, e.g.
    queries that are not in the database. ``latent`` and ``smallest`` shape the spectrum:
    that many latent axes, singular values falling geometrically from 1 to ``smallest``."""
    world = np.random.default_rng([seed, 0])
    singular = np.geomspace(1.0, smallest, latent)
    mixing = (world.standard_normal((latent, dim)) / np.sqrt(dim)) * singular[:, None] * 60.0
    centres = world.standard_normal((CLASSES, latent)) * CLASS_SPREAD
    loops = world.standard_normal((CLASSES, 3, latent)) * np.array([1.0, 1.0, 0.3])[None, :, None]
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
    shift = rng.standard_normal((stop - start, mixing.shape[0])) * MOTION_SHIFT
    scale = rng.uniform(*SCALE_RANGE, size=stop - start)
    phase = rng.uniform(0, 2 * np.pi, size=count)
    local = owner - start
    latent = (centres[cls] + shift[local]
              + scale[local, None] * (np.cos(phase)[:, None] * loops[cls, 0] + np.sin(phase)[:, None] * loops[cls, 1]
                                      + np.sin(2 * phase)[:, None] * loops[cls, 2]))
    noise = rng.standard_normal((count, mixing.shape[1])) * NOISE
    vectors[rows] = (latent @ mixing + noise).astype(np.float32)


# -- how real do they look ---------------------------------------------------------------------
def statistics(books: list[np.ndarray]) -> dict[str, float]:
    """Dimensionless statistics of a set of codebooks (all pairs are measured: a few hundred
    codebooks at most): how far apart motions are by Hausdorff distance compared with how
    spread out each one is, which is what decides how well summary bounds prune."""
    from engine.codebook.distances import hausdorff

    books = [np.asarray(b, dtype=np.float64) for b in books]
    n = len(books)
    pairs = np.full((n, n), np.inf)
    for i in range(n):
        for j in range(i + 1, n):
            pairs[i, j] = pairs[j, i] = hausdorff(books[i], books[j])
    ranked = np.sort(pairs, axis=1)
    median = float(np.median(pairs[np.isfinite(pairs)]))
    radius = np.array([np.sqrt(((b - b.mean(axis=0)) ** 2).sum(axis=1)).max() for b in books])
    spacing = []
    for b in books:
        if len(b) > 1:
            d = np.sqrt(((b[:, None] - b[None]) ** 2).sum(axis=2))
            np.fill_diagonal(d, np.inf)
            spacing.append(np.median(d.min(axis=1)))
    everything = np.concatenate(books)
    variance = np.linalg.svd(everything - everything.mean(axis=0), compute_uv=False) ** 2
    share = np.cumsum(variance / variance.sum())
    counts = np.array([len(b) for b in books])
    return {"motions": n, "dim": int(books[0].shape[1]), "codewords_mean": float(counts.mean()),
            "codewords_min": int(counts.min()), "codewords_max": int(counts.max()),
            "nn1_over_median": float(np.median(ranked[:, 0]) / median),
            "nn10_over_median": float(np.median(ranked[:, min(9, n - 2)]) / median),
            "radius_over_median": float(np.median(radius) / median),
            "radius_over_nn10": float(np.median(radius / ranked[:, min(9, n - 2)])),
            "spacing_over_radius": float(np.median(spacing) / np.median(radius)),
            **{f"variance_top{k}": float(share[min(k, len(share)) - 1]) for k in (1, 4, 8, 16)}}


def real_codebooks(folder: str, kind: str) -> list[np.ndarray]:
    """Codebooks of every BVH file in ``folder``: feature ``kind``, default keyframes and the
    paper's quantizer (enhanced LBG, S = 4, T = 0.2), as ``biped add`` would store them."""
    from pathlib import Path

    from engine.features import state_vectors
    from engine.settings import FeatureSpec, QuantizerParams
    from engine.ingest import load_motion
    from engine.codebook.quantize import quantize

    spec = FeatureSpec(kind)
    books = []
    for path in sorted(Path(folder).glob("*.bvh")):
        motion, _ = load_motion(path, feature=spec)
        books.append(quantize(state_vectors(motion, spec), QuantizerParams()).codewords.astype(np.float32))
    return books


def main(argv: list[str] | None = None) -> int:
    """``python -m bench.codebooks [--real FOLDER]``: the statistics of synthetic codebooks
    (default and a longer spectrum) beside those of real ones, at the same N."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m bench.codebooks", description=main.__doc__)
    parser.add_argument("--real", default="../shared/data/bandai-namco-1/data",
                        help="folder of BVH files (default: the shared Bandai Namco set)")
    parser.add_argument("--kinds", default="positions,angles", help="feature kinds of the real codebooks")
    args = parser.parse_args(argv)
    rows = []
    from pathlib import Path

    real = Path(args.real)
    n = 174
    if real.is_dir():
        for kind in args.kinds.split(","):
            books = real_codebooks(str(real), kind)
            n = len(books)
            rows.append((f"real {kind}", statistics(books)))
    else:
        print(f"no folder {real}: synthetic codebooks only", file=sys.stderr)
    for name, world in (("synthetic (default)", {}), ("synthetic --latent 24", {"latent": 24})):
        data = make_codebooks(n, 48, **world)
        rows.append((name, statistics([data.codebook(i) for i in range(data.n_motions)])))
    keys = list(rows[0][1])
    print("codebooks".ljust(24) + "".join(k.rjust(19) for k in keys))
    for name, values in rows:
        print(name.ljust(24) + "".join(format(values[k], ".2f" if isinstance(values[k], float) else "d").rjust(19)
                                       for k in keys))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
