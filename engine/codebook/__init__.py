"""A motion's codebook: the quantizers that make it (:mod:`engine.codebook.quantize`) and the
distances between codebooks that the search ranks by (:mod:`engine.codebook.distances`)."""

from engine.codebook.distances import (DISTANCES, CodebookDistance, directed_hausdorff, get_distance, hausdorff,
                                       modified_hausdorff, occupancy, weighted_modified_hausdorff)
from engine.codebook.quantize import Codebook, enhanced_lbg, lbg, lbg_split, quantize
from engine.settings import QuantizerParams

__all__ = ["DISTANCES", "Codebook", "CodebookDistance", "QuantizerParams", "directed_hausdorff", "enhanced_lbg",
           "get_distance", "hausdorff", "lbg", "lbg_split", "modified_hausdorff", "occupancy", "quantize",
           "weighted_modified_hausdorff"]
