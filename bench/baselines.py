"""Baselines the codebook method is measured against: DTW and the mean pose.

Both work on the same state vectors as the codebooks (one per keyframe, the chosen feature
kind), so a difference in the table is a difference of method, not of input.

* **DTW** — dynamic time warping between the two keyframe sequences, with dtaidistance's
  compiled C kernel (``dtw_ndim.distance_fast``: square root of the summed squared Euclidean
  distances along the best warping path, no window). It keeps temporal order, which a
  codebook throws away. Without the C extension DTW would run in pure Python, far too slowly
  for a leave-one-out table, so it is reported as unavailable instead.
* **Mean pose** — each motion becomes one vector, the mean and the standard deviation of its
  state vectors side by side; motions are compared by the Euclidean distance of those.
  Cheapest possible; no order, no shape of the distribution beyond two moments.
"""

from __future__ import annotations

import numpy as np

from engine.database.cascade import mean_pose


def dtw_unavailable() -> str | None:
    """Why the DTW baseline cannot run here (None when it can)."""
    try:
        from dtaidistance import dtw
    except ImportError:
        return "dtaidistance is not installed (pip install dtaidistance)"
    if not dtw.try_import_c(verbose=False):
        return "dtaidistance's compiled C library is missing (reinstall dtaidistance from a wheel)"
    return None


class DTWBaseline:
    """Distances from one sequence to all the others by DTW (C kernel)."""

    name = "dtw"
    description = "DTW on keyframe sequences (dtaidistance, C)"

    def __init__(self, sequences: list[np.ndarray]) -> None:
        reason = dtw_unavailable()
        if reason:
            raise RuntimeError(reason)
        from dtaidistance import dtw_ndim

        self._distance = dtw_ndim.distance_fast
        self.sequences = [np.ascontiguousarray(s, dtype=np.float64) for s in sequences]

    def distances(self, query: np.ndarray) -> np.ndarray:
        """DTW distance of ``query`` (keyframes x D) to every stored sequence."""
        query = np.ascontiguousarray(query, dtype=np.float64)
        return np.array([self._distance(query, other) for other in self.sequences])


class MeanPoseBaseline:
    """Euclidean distance between mean-and-std descriptors (the cascade's ``mean_pose``)."""

    name = "mean-pose"
    description = "mean + std of the state vectors, Euclidean"

    def __init__(self, sequences: list[np.ndarray]) -> None:
        self.descriptors = np.stack([mean_pose(s) for s in sequences])

    def distances(self, query: np.ndarray) -> np.ndarray:
        """Distance of ``query``'s descriptor to every stored one (the descriptor is computed
        here, so a timing of this call is the full per-query cost)."""
        diff = self.descriptors - mean_pose(query)
        return np.sqrt(np.einsum("ij,ij->i", diff, diff))


BASELINES = {"dtw": DTWBaseline, "mean-pose": MeanPoseBaseline}
