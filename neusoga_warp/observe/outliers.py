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

Speed (issue 15: the filter was 86% of an 86 s run at 10^7 points): the
points are put in Morton (Z-curve) order of a 1024^3 grid first, so that
consecutive queries walk the same branches of the k-d tree and the
neighbours' ``d_k`` sit close in memory: on 10^6 points the one k-d tree
query pass (every core) takes 1.4 s CPU instead of 5.3 s.  The queries run
in blocks of `QUERY_BLOCK` points (bounded temporaries), and the median of
the ``k = 8`` values is the mean of the 4th and 5th after a sort, which is
what ``np.median`` computes.  The result is the same as the plain rule
(`outlier_mask_reference`, the tests compare them) but where a point has two
neighbours at exactly the same distance at rank ``k``: which one the tree
returns is arbitrary in either.
"""

from __future__ import annotations

import numpy as np

#: points queried per k-d tree call
QUERY_BLOCK = 1 << 20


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
    order = morton_order(p)
    ps = p[order]
    tree = cKDTree(ps, balanced_tree=False, compact_nodes=False)  # ~3x faster to build
    dk = np.empty(n)
    nb = np.empty((n, k), np.int32 if n < 2**31 else np.int64)
    for i0 in range(0, n, QUERY_BLOCK):
        d, idx = tree.query(ps[i0 : i0 + QUERY_BLOCK], k=k + 1, workers=-1)
        dk[i0 : i0 + len(d)] = d[:, k]  # column 0 is the point itself
        nb[i0 : i0 + len(d)] = idx[:, 1:]
    del tree, ps
    drop = np.empty(n, bool)
    for i0 in range(0, n, QUERY_BLOCK):
        s = np.sort(dk[nb[i0 : i0 + QUERY_BLOCK]], axis=1)
        h = k // 2
        local = s[:, h] if k % 2 else (s[:, h - 1] + s[:, h]) / 2  # np.median's arithmetic
        drop[order[i0 : i0 + len(s)]] = dk[i0 : i0 + len(s)] > ratio * local
    return drop


def outlier_mask_reference(points: np.ndarray, k: int = 8, ratio: float = 2.0) -> np.ndarray:
    """The rule written plainly (one tree, one query, ``np.median``): what `outlier_mask`
    computes faster."""
    from scipy.spatial import cKDTree

    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    if ratio <= 0 or n <= k + 1:
        return np.zeros(n, bool)
    d, idx = cKDTree(p).query(p, k=k + 1, workers=-1)
    dk = d[:, k]  # column 0 is the point itself
    local = np.median(dk[idx[:, 1:]], axis=1)
    return dk > ratio * local


def _spread_bits(x: np.ndarray) -> np.ndarray:
    """The 10 low bits of ``x`` spread to every third bit (Morton code of one axis)."""
    x = x.astype(np.uint64) & np.uint64(0x3FF)
    for shift, mask in ((16, 0x030000FF), (8, 0x0300F00F), (4, 0x030C30C3), (2, 0x09249249)):
        x = (x | (x << np.uint64(shift))) & np.uint64(mask)
    return x


def morton_order(p: np.ndarray, bits: int = 10) -> np.ndarray:
    """A permutation putting the points in Z-curve order of a ``2^bits``-cell cube grid
    over their bounding box (stable: ties keep the input order)."""
    lo = np.array([p[:, k].min() for k in range(3)])  # columns: faster than axis=0
    span = float(max(p[:, k].max() - lo[k] for k in range(3))) or 1.0
    cells = 1 << bits
    c = np.clip(((p - lo) * (cells / span)).astype(np.int64), 0, cells - 1)
    key = (
        (_spread_bits(c[:, 0]) << np.uint64(2))
        | (_spread_bits(c[:, 1]) << np.uint64(1))
        | _spread_bits(c[:, 2])
    )
    return np.argsort(key, kind="stable")
