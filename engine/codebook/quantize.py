"""Vector quantizers that turn a motion's state vectors into a codebook.

* :func:`lbg` — Lloyd/LBG iterations for a given codebook size.
* :func:`lbg_split` — the classic LBG that grows the codebook by splitting every codeword
  (sizes 1, 2, 4, ...).
* :func:`enhanced_lbg` — the paper's enhanced LBG, which finds the size itself: start with one
  codeword drawn from the input, run LBG until the relative improvement of the distortion
  falls below ``T``, stop when the distortion is at most ``S``, otherwise insert one more
  codeword and run LBG again. docs/quantizer.md states the exact rules and how they read the
  paper where it is silent.

All three are seeded and deterministic. Their result, :class:`Codebook`, carries the codewords,
the index sequence (the codeword of every input vector, in input order), the final distortion
and the parameters that made it, so a stored codebook can always say how it was built.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.distance import cdist

from engine.errors import InvalidMotionError
from engine.settings.quantizer import QuantizerParams

@dataclass(frozen=True)
class Codebook:
    """Codewords (M x DOF), the codeword number of every input vector, the distortion of the
    input with respect to the codewords, and the parameters used."""

    codewords: np.ndarray
    assignment: np.ndarray
    distortion: float
    params: QuantizerParams = field(default_factory=QuantizerParams)
    iterations: int = 0

    @property
    def size(self) -> int:
        return int(self.codewords.shape[0])


def quantize(vectors: np.ndarray, params: QuantizerParams) -> Codebook:
    """Build a codebook with the method named in ``params``."""
    if params.method == "enhanced-lbg":
        return enhanced_lbg(vectors, params)
    if params.method == "lbg-split":
        return lbg_split(vectors, params)
    return lbg(vectors, params)


def enhanced_lbg(vectors: np.ndarray, params: QuantizerParams | None = None) -> Codebook:
    """The paper's enhanced LBG: grow the codebook one codeword at a time until D <= S.

    Examples
    --------
    >>> arm = [[10, 20, 20, 30], [10, 20, 20, 35], [10, 20, 25, 35], [10, 20, 25, 35],
    ...        [15, 25, 25, 30], [15, 25, 30, 30], [15, 25, 30, 25], [20, 35, 30, 25],
    ...        [20, 35, 35, 20], [20, 35, 35, 15]]
    >>> book = enhanced_lbg(arm, QuantizerParams(seed=1))
    >>> book.distortion <= 4.0
    True
    """
    params = params or QuantizerParams()
    data = _check_input(vectors)
    rng = np.random.default_rng(params.seed)
    distinct = distinct_rows(data)
    target = target_distortion(data, params)
    codewords = data[[rng.integers(len(data))]]
    total_iterations = 0
    while True:
        codewords, assignment, _, iterations = _lloyd(data, codewords, params, rng)
        total_iterations += iterations
        # D is judged against the codewords as they will be stored (float32)
        _, distortion = _assign(data, _as_stored(codewords), params.distortion)
        if distortion <= target or len(codewords) >= len(distinct):
            break
        codewords = np.vstack([codewords, _new_codeword(data, codewords, assignment, params, rng)])
    if distortion > target:
        # as many codewords as distinct vectors: the distinct vectors themselves are best
        codewords = distinct
    return _finish(data, codewords, params, total_iterations)


def target_distortion(vectors: np.ndarray, params: QuantizerParams) -> float:
    """S in the vectors' units: ``params.target_distortion`` itself, or times the spread of
    ``vectors`` (their distortion about their mean) when ``params.target_unit`` is "spread"."""
    if params.target_unit == "absolute":
        return params.target_distortion
    data = np.asarray(vectors, dtype=np.float64)
    _, spread = _assign(data, data.mean(axis=0, keepdims=True), params.distortion)
    return params.target_distortion * spread


def lbg(vectors: np.ndarray, params: QuantizerParams | None = None) -> Codebook:
    """Lloyd/LBG with ``params.size`` codewords (fewer if there are fewer distinct vectors),
    started from distinct input vectors drawn at random."""
    params = params or QuantizerParams(method="lbg")
    data = _check_input(vectors)
    rng = np.random.default_rng(params.seed)
    distinct = distinct_rows(data)
    size = min(params.size, len(distinct))
    start = distinct[np.sort(rng.choice(len(distinct), size=size, replace=False))]
    codewords, _, _, iterations = _lloyd(data, start, params, rng)
    return _finish(data, codewords, params, iterations)


def lbg_split(vectors: np.ndarray, params: QuantizerParams | None = None) -> Codebook:
    """Classic LBG by splitting: start from the centroid, split every codeword into two
    (c ± a small step), run Lloyd, until the size reaches ``params.size`` (rounded up to a
    power of two, capped by the number of distinct vectors)."""
    params = params or QuantizerParams(method="lbg-split")
    data = _check_input(vectors)
    rng = np.random.default_rng(params.seed)
    distinct_count = len(distinct_rows(data))
    codewords, _, _, iterations = _lloyd(data, data.mean(axis=0, keepdims=True), params, rng)
    spread = max(float(data.std(axis=0).mean()), 1e-6)
    while len(codewords) < min(params.size, distinct_count):
        step = 1e-2 * spread * rng.standard_normal(codewords.shape)
        codewords = np.vstack([codewords + step, codewords - step])
        codewords, _, _, more = _lloyd(data, codewords, params, rng)
        iterations += more
    return _finish(data, codewords, params, iterations)


# -- internals -------------------------------------------------------------------------------
def _check_input(vectors: np.ndarray) -> np.ndarray:
    data = np.asarray(vectors, dtype=np.float64)
    if data.ndim != 2 or data.shape[0] == 0 or data.shape[1] == 0:
        raise InvalidMotionError(f"a codebook needs a non-empty 2-D array of state vectors, got shape {data.shape}")
    if not np.all(np.isfinite(data)):
        raise InvalidMotionError("state vectors hold NaN or infinite values")
    return data


def _distances(data: np.ndarray, codewords: np.ndarray) -> np.ndarray:
    return cdist(data, codewords)


def _assign(data: np.ndarray, codewords: np.ndarray, kind: str) -> tuple[np.ndarray, float]:
    """Nearest codeword of every vector (lowest number on ties) and the distortion."""
    distances = _distances(data, codewords)
    assignment = distances.argmin(axis=1)
    nearest = distances[np.arange(len(data)), assignment]
    distortion = float(np.mean(nearest ** 2) if kind == "mse" else np.mean(nearest))
    return assignment, distortion


def _lloyd(data: np.ndarray, codewords: np.ndarray, params: QuantizerParams, rng: np.random.Generator):
    """LBG iterations from ``codewords``: assign, measure D, stop when (D_prev - D) / D < T
    (or D = 0), else move every codeword to its cell's centroid. An empty cell takes the
    vector farthest from its codeword, so the codebook keeps its size."""
    codewords = codewords.copy()
    previous = np.inf
    for iteration in range(1, params.max_iterations + 1):
        assignment, distortion = _assign(data, codewords, params.distortion)
        if distortion == 0 or (np.isfinite(previous) and (previous - distortion) / distortion < params.improvement_threshold):
            break
        previous = distortion
        counts = np.bincount(assignment, minlength=len(codewords))
        members = (assignment[None, :] == np.arange(len(codewords))[:, None]).astype(np.float64)
        sums = members @ data
        filled = counts > 0
        codewords[filled] = sums[filled] / counts[filled, None]
        for empty in np.flatnonzero(~filled):
            gaps = _distances(data, codewords).min(axis=1)
            codewords[empty] = data[int(np.argmax(gaps))]
    else:
        assignment, distortion = _assign(data, codewords, params.distortion)
    return codewords, assignment, distortion, iteration


def _new_codeword(data: np.ndarray, codewords: np.ndarray, assignment: np.ndarray,
                  params: QuantizerParams, rng: np.random.Generator) -> np.ndarray:
    """One more codeword by the chosen insertion rule; never a copy of an existing one."""
    gaps = _distances(data, codewords).min(axis=1)
    if params.insertion == "random":
        # the paper's rule: a random input vector (one that is not already a codeword)
        choices = np.flatnonzero(gaps > 0)
        return data[int(rng.choice(choices))]
    if params.insertion == "farthest":
        return data[int(np.argmax(gaps))]
    # split-worst: the cell with the largest total distortion gives up its farthest member
    cost = gaps ** 2 if params.distortion == "mse" else gaps
    worst = int(np.argmax(np.bincount(assignment, weights=cost, minlength=len(codewords))))
    members = np.flatnonzero(assignment == worst)
    return data[members[int(np.argmax(gaps[members]))]]


def _finish(data: np.ndarray, codewords: np.ndarray, params: QuantizerParams, iterations: int) -> Codebook:
    """Round codewords to the storage type (float32), drop unused and duplicate ones, and
    measure the final assignment and distortion against exactly what is stored."""
    stored = _as_stored(codewords)
    assignment, distortion = _assign(data, stored, params.distortion)
    used = np.unique(assignment)
    kept = used[np.sort(distinct_rows(stored[used], first_index=True))]
    if len(kept) < len(stored):  # unused or duplicate codewords dropped: assign again
        stored = stored[kept]
        assignment, distortion = _assign(data, stored, params.distortion)
    final = stored.astype(np.float32)
    final.setflags(write=False)
    assignment = assignment.astype(np.int32)
    assignment.setflags(write=False)
    return Codebook(final, assignment, distortion, params, iterations)


def distinct_rows(data: np.ndarray, first_index: bool = False) -> np.ndarray:
    """The distinct rows of ``data`` in order of first occurrence, or with ``first_index``
    their indices. (Rows compared as raw bytes, -0.0 made 0.0 first: ``np.unique(axis=0)``
    sorts structured rows, which costs more than hashing on the small arrays of one motion.)"""
    normal = np.ascontiguousarray(data, dtype=np.float64) + 0.0  # -0.0 becomes 0.0
    rows = normal.view(np.dtype((np.void, normal.dtype.itemsize * max(normal.shape[1], 1))))
    _, first = np.unique(rows.ravel(), return_index=True)
    index = np.sort(first)
    return index if first_index else np.asarray(data)[index]


def _as_stored(codewords: np.ndarray) -> np.ndarray:
    return codewords.astype(np.float32).astype(np.float64)
