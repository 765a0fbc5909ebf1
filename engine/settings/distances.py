"""The names of the set distances a ``[search] distance`` may take.

The distances themselves live in engine/codebook: :data:`SET_DISTANCES` are the set
distances between codebooks' codewords (:data:`engine.codebook.distances.DISTANCES`), and
:data:`TRANSPORT_DISTANCES` weigh each codeword by its share of the keyframes
(engine/codebook/transport.py).
"""

SET_DISTANCES = ("hausdorff", "modified_hausdorff")
"""The registry :data:`engine.codebook.distances.DISTANCES` holds one distance per name."""
TRANSPORT_DISTANCES = ("emd", "centroid")
"""Codebook distances over occupancy-weighted codebooks, searched through the centroid index:
``emd``, and ``centroid`` (the distance of the weighted centroids: EMD's lower bound itself,
the first moment of the distribution; exact through the same index, no transport solved)."""
