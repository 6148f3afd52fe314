"""Local outlier filter for the raw cloud (issue 6: "a point that lies alone must not grow a blob").

A point is dropped when its distance to its ``k``-th nearest neighbour
``d_k(p)`` is more than ``ratio`` times the median of ``d_k`` over those
``k`` neighbours.  The rule is local, so it compares a point with the
density around it: a stray point hovering near a surface (whose neighbours
lie on the surface and are close to each other) is dropped, while a sparse
but evenly sampled part of the cloud (non-uniform density, a thin leg seen
by a few points) is kept, because its neighbours are just as sparse.

Far-away strays whose neighbours are other strays are not all caught; the
observation copes with those on its own (a dot alone in a slice is dropped
by `solidify`'s ``min_area_px``, and the three axes must agree).

``ratio = 0`` turns the filter off.
"""

from __future__ import annotations

import numpy as np


def outlier_mask(points: np.ndarray, k: int = 8, ratio: float = 2.0) -> np.ndarray:
    """(n,) bool: True for the points the local rule drops (see module docstring); the
    defaults are `Params.outlier_k` and `Params.outlier_ratio`'s.

    Deterministic (exact k-d tree queries); O(n k log n).
    """
    from scipy.spatial import cKDTree

    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    if ratio <= 0 or n <= k + 1:
        return np.zeros(n, bool)
    d, idx = cKDTree(p).query(p, k=k + 1, workers=-1)
    dk = d[:, k]  # column 0 is the point itself
    local = np.median(dk[idx[:, 1:]], axis=1)
    return dk > ratio * local
