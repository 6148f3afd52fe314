"""Local outlier filter for the raw cloud (issue 6: "a point that lies alone must not grow a blob").

A point is dropped when its distance to its ``k``-th nearest neighbour
``d_k(p)`` is more than ``ratio`` times the median of ``d_k`` over those
``k`` neighbours.  The rule is local, so it compares a point with the
density around it: a stray point hovering near a surface (whose neighbours
lie on the surface and are close to each other) is dropped, while a sparse
but evenly sampled part of the cloud (non-uniform density, a thin leg seen
by a few points) is kept, because its neighbours are just as sparse.

Far-away strays whose neighbours are other strays pass that rule: their
``d_k`` is as large as their neighbours'.  Uniform strays in the box (the
bench's 5% outliers) are most of them: on the wallhole at 10k points the
rule dropped 124 of 464 and kept 104 outside the object's bounding box,
which the normalization then took as the object's extent (every slice
moved, the first and last slices held only strays, and the wall's slot came
out 0.6 of its 2 units too narrow: F@1% 0.872 against 0.989 clean).  So a
second rule drops the points *detached* from the cloud: with ``s`` the median
``d_k`` over all points, a point is *core* when its ``k`` neighbours lie
within ``DETACH_FACTOR * s``; the neighbour pairs closer than that are the
edges of a graph, and a point whose connected component holds no core point
is dropped.  An evenly or smoothly sampled surface is one component with
core points all over (the 1:10 density ramp included); strays in empty
space form small components of their own.  Both rules share one k-d tree
query.

``ratio = 0`` turns the filter off (both rules).

Exact up to `EXACT_MAX_POINTS` points; thinned above (issue 15: the exact
rule took 14.9 s of a 31 s run at 10^7 points).  A larger cloud is thinned
to one representative per cell of a cube grid over its bounding box (the
first point of the cell in the input order), the rule runs on the
representatives, and a point is dropped when its cell's representative is.
The grid is the finest of ``2^10, 2^9, ...`` cells across the box's largest
side (the Morton cells of `morton_order`, so one sort serves every level,
never coarser than `THIN_MIN_BITS`) that leaves at most `EXACT_MAX_POINTS`
representatives: 2^10 (3 * 10^6 bunny points, 1.7 * 10^6 representatives)
or 2^9 (10^7 points, 8.0 * 10^5), a cell of 1/4 to 1/2 of a default
256-pixel raster's pixel.  A stray alone in its cell stays its own representative and
is judged as before, against representatives that are as dense as the cells;
what changes is the scale: a dense surface seen through its cells looks as
sparse as the cells are, so a stray within ``~ratio`` cell spacings of it
(about a pixel) is kept where the exact rule, at the surface's own spacing,
would drop it; and a stray that shares a cell with surface points shares
their fate (kept).  Thin parts sparser than a cell are unchanged (every
point its own representative).  On 3 * 10^6 bunny points plus 6,000 strays
(half uniform in the box, half 1-5% of the box off the surface) the two
rules agree on 99.995% of the points (strays dropped: 60.0% against the
exact rule's 62.2%); on `tests/test_outliers_scale.py`'s sphere (3 * 10^6
points, 1,600 strays) on 99.9994%, each catching 97.4% of the strays.

Speed: the points are put in Morton (Z-curve) order of a 1024^3 grid first
(a 30-bit key from a lookup table, sorted stably in one SIMD sort of 64-bit
words, `sort_u32`), so that consecutive queries walk
the same branches of the k-d tree and the neighbours' ``d_k`` sit close in
memory: on 10^6 points the one k-d tree query pass (every core) takes 1.4 s
CPU instead of 5.3 s.  The queries run in blocks of `QUERY_BLOCK` points
(bounded temporaries), and the median of the ``k = 8`` values is the mean of
the 4th and 5th after a sort, which is what ``np.median`` computes.  Up to
`EXACT_MAX_POINTS` the result is the same as the plain rule
(`outlier_mask_reference`, the tests compare them) but where a point has two
neighbours at exactly the same distance at rank ``k``: which one the tree
returns is arbitrary in either.
"""

from __future__ import annotations

import numpy as np

#: points queried per k-d tree call
QUERY_BLOCK = 1 << 20
#: the largest cloud the exact rule runs on; a larger one is thinned (module docstring)
EXACT_MAX_POINTS = 2_000_000
#: the coarsest thinning grid: 2^THIN_MIN_BITS cells across the bounding box
THIN_MIN_BITS = 8
#: bits per axis of the Morton grid (`morton_order`'s default)
MORTON_BITS = 10
#: a point is core, and a neighbour pair an edge, within this many times the median
#: distance to the k-th neighbour (the detached-strays rule, module docstring)
DETACH_FACTOR = 2.5


def outlier_mask(points: np.ndarray, k: int = 8, ratio: float = 2.0) -> np.ndarray:
    """(n,) bool: True for the points the local rule drops (see module docstring); the
    defaults are `Params.outlier_k` and `Params.outlier_ratio`'s.

    Deterministic (exact k-d tree queries); O(n k log n).  Clouds of more than
    `EXACT_MAX_POINTS` points are judged through one representative per grid
    cell (module docstring).
    """
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    if ratio <= 0 or n <= k + 1:
        return np.zeros(n, bool)
    order, ks = sort_u32(morton_keys(p, MORTON_BITS))
    drop = np.empty(n, bool)
    if n <= EXACT_MAX_POINTS:
        drop[order] = _rule_in_order(p[order], k, ratio)
        return drop
    for bits in range(MORTON_BITS, THIN_MIN_BITS - 1, -1):
        kk = ks >> np.uint32(3 * (MORTON_BITS - bits)) if bits < MORTON_BITS else ks
        first = np.flatnonzero(kk[1:] != kk[:-1]) + 1
        if len(first) + 1 <= EXACT_MAX_POINTS:
            break
    del ks, kk
    first = np.concatenate([[0], first])  # each cell's first point in Morton order
    if len(first) <= k + 1:
        return np.zeros(n, bool)
    rep_drop = _rule_in_order(p[order[first]], k, ratio)
    drop[order] = np.repeat(rep_drop, np.diff(np.append(first, n)))
    return drop


def _rule_in_order(ps: np.ndarray, k: int, ratio: float) -> np.ndarray:
    """The rule's mask of points ``ps`` given in Morton order (their order in the
    k-d tree: consecutive queries walk the same branches)."""
    from scipy.spatial import cKDTree

    n = len(ps)
    tree = cKDTree(ps, balanced_tree=False, compact_nodes=False)  # ~3x faster to build
    dist = np.empty((n, k))
    nb = np.empty((n, k), np.int32 if n < 2**31 else np.int64)
    for i0 in range(0, n, QUERY_BLOCK):
        d, idx = tree.query(ps[i0 : i0 + QUERY_BLOCK], k=k + 1, workers=-1)
        dist[i0 : i0 + len(d)] = d[:, 1:]  # column 0 is the point itself
        nb[i0 : i0 + len(d)] = idx[:, 1:]
    del tree
    dk = dist[:, k - 1]
    drop = np.empty(n, bool)
    for i0 in range(0, n, QUERY_BLOCK):
        s = np.sort(dk[nb[i0 : i0 + QUERY_BLOCK]], axis=1)
        h = k // 2
        local = s[:, h] if k % 2 else (s[:, h - 1] + s[:, h]) / 2  # np.median's arithmetic
        drop[i0 : i0 + len(s)] = dk[i0 : i0 + len(s)] > ratio * local
    drop |= _detached(dist, nb)
    return drop


def _detached(dist: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """(n,) bool: the points whose component of the neighbour graph holds no core point
    (module docstring); ``dist``, ``nb``: each point's k neighbours, nearest first.

    Every core point is one node, so only the edges that touch a non-core
    point are looked at: on a clean cloud there are few or none.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    thr = DETACH_FACTOR * float(np.median(dist[:, -1]))
    core = dist[:, -1] <= thr
    loose = np.flatnonzero(~core)
    if len(loose) == 0:
        return np.zeros(len(dist), bool)
    node = np.zeros(len(dist), np.int64)  # core points: node 0
    node[loose] = np.arange(1, len(loose) + 1)
    # edges from a loose point, and from a core point to a loose one
    ei, ej = np.nonzero(dist[loose] <= thr)
    a, b = node[loose[ei]], node[nb[loose[ei], ej]]
    rows = np.flatnonzero(~core[nb].all(axis=1) & core)
    ci, cj = np.nonzero((dist[rows] <= thr) & ~core[nb[rows]])
    a = np.concatenate([a, np.zeros(len(ci), np.int64)])
    b = np.concatenate([b, node[nb[rows[ci], cj]]])
    m = len(loose) + 1
    _, comp = connected_components(
        coo_matrix((np.ones(len(a), bool), (a, b)), shape=(m, m)), directed=False
    )
    out = np.zeros(len(dist), bool)
    out[loose] = comp[1:] != comp[0]
    return out


def outlier_mask_reference(points: np.ndarray, k: int = 8, ratio: float = 2.0) -> np.ndarray:
    """The rule written plainly (one tree, one query, ``np.median``): what `outlier_mask`
    computes faster."""
    from scipy.spatial import cKDTree

    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    if ratio <= 0 or n <= k + 1:
        return np.zeros(n, bool)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    d, idx = cKDTree(p).query(p, k=k + 1, workers=-1)
    dk = d[:, k]  # column 0 is the point itself
    local = np.median(dk[idx[:, 1:]], axis=1)
    # detached: components of the graph of neighbour pairs within DETACH_FACTOR * s
    # that hold no core point (all k neighbours within it)
    thr = DETACH_FACTOR * np.median(dk)
    edge = d[:, 1:] <= thr
    i = np.repeat(np.arange(n), k)[edge.ravel()]
    j = idx[:, 1:].ravel()[edge.ravel()]
    _, comp = connected_components(coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)))
    has_core = np.zeros(comp.max() + 1, bool)
    has_core[comp[dk <= thr]] = True
    return (dk > ratio * local) | ~has_core[comp]


def _spread_table(bits: int) -> np.ndarray:
    """(2^bits,) uint32: each index's bits spread to every third bit (one axis's
    share of a Morton code)."""
    x = np.arange(1 << bits, dtype=np.uint32)
    out = np.zeros_like(x)
    for b in range(bits):
        out |= ((x >> np.uint32(b)) & np.uint32(1)) << np.uint32(3 * b)
    return out


def morton_keys(p: np.ndarray, bits: int = MORTON_BITS) -> np.ndarray:
    """(n,) uint32 Morton (Z-curve) codes of the points' cells in a ``2^bits``-cell cube
    grid over their bounding box (x the most significant axis); ``bits`` in 1..10."""
    if not 1 <= bits <= 10:
        raise ValueError(f"Morton bits must be in 1..10 (a 32-bit key), got {bits}")
    lo = [float(p[:, a].min()) for a in range(3)]  # columns: faster than axis=0
    span = max(float(p[:, a].max()) - lo[a] for a in range(3)) or 1.0
    cells = 1 << bits
    table = _spread_table(bits)
    key = np.zeros(len(p), np.uint32)
    t = np.empty(len(p))
    c = np.empty(len(p), np.int32)
    for a in range(3):
        np.subtract(p[:, a], lo[a], out=t)
        t *= cells / span
        np.clip(t, 0, cells - 1, out=t)  # before the cast: the same cells as after it
        c[:] = t  # truncation
        key |= table[c] << np.uint32(2 - a)
    return key


def sort_u32(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(``np.argsort(key, kind="stable")``, ``key`` in that order) of a uint32 key.

    One sort of the 64-bit words ``key << 32 | index``: they are distinct, so
    any sort puts them in the order of (key, index), which is the stable
    order, and NumPy sorts 64-bit integers with SIMD (x86-simd-sort): at 10^7
    keys half the time of two stable 16-bit radix passes and their random
    gathers (issue 15), and the sorted keys come with it.
    """
    key = np.ascontiguousarray(key, np.uint32)
    if len(key) >= 1 << 32:  # the index does not fit the low word
        order = np.argsort(key, kind="stable")
        return order, key[order]
    packed = key.astype(np.uint64) << np.uint64(32)
    packed |= np.arange(len(key), dtype=np.uint64)
    packed.sort()
    ks = (packed >> np.uint64(32)).astype(np.uint32)
    packed &= np.uint64(0xFFFFFFFF)  # the indices, in place: no second 64-bit array
    return packed.view(np.int64), ks


def morton_order(p: np.ndarray, bits: int = MORTON_BITS) -> np.ndarray:
    """A permutation putting the points in Z-curve order of a ``2^bits``-cell cube grid
    over their bounding box (stable: ties keep the input order)."""
    return sort_u32(morton_keys(np.asarray(p, dtype=np.float64), bits))[0]
