"""Douglas-Peucker polygon simplification, vectorized over the segments of each level.

`approximate_polygon` returns exactly what ``skimage.measure.approximate_polygon``
returns (the same vertices, bit for bit: the same floating-point operations
per point), but splits every pending segment of a recursion level in one set
of array operations instead of one Python iteration per segment.  On the
contours of a 256-pixel raster it is 10-30x faster, which matters because
simplification was the largest single cost of the observation stage
(~40% of ``build_model`` for 10^5 points).

The result of Douglas-Peucker does not depend on the order in which pending
segments are split (each split looks only at the points inside its own
segment), so splitting all of them at once gives the same chain.
"""

from __future__ import annotations

import numpy as np


def approximate_polygon(coords: np.ndarray, tolerance: float) -> np.ndarray:
    """Approximate a polygonal chain within ``tolerance`` (Douglas-Peucker).

    Parameters
    ----------
    coords : (K, 2) float
    tolerance : float
        Largest distance of a dropped point from the simplified chain; 0 (or
        less) returns ``coords`` unchanged.

    Returns
    -------
    (L, 2) float, L <= K: a subset of ``coords`` keeping the first and last point.
    """
    if tolerance <= 0:
        return coords
    return approximate_polygons([coords], tolerance)[0]


def approximate_polygons(chains: list[np.ndarray], tolerance: float) -> list[np.ndarray]:
    """`approximate_polygon` of every chain, all chains split together level by level.

    Parameters
    ----------
    chains : list of (K_i, 2) float

    Returns
    -------
    list of (L_i, 2) float
    """
    if tolerance <= 0:
        return list(chains)
    chains = [np.asarray(c) for c in chains]
    if not chains:
        return []
    dtype = np.result_type(*chains)
    keep = polygon_keep(chains, tolerance)
    return [
        c.reshape(-1, 2).astype(dtype, copy=False)[k] for c, k in zip(chains, keep, strict=True)
    ]


def polygon_keep(chains: list[np.ndarray], tolerance) -> list[np.ndarray]:
    """Which points of every chain `approximate_polygons` keeps: (K_i,) bool each
    (``tolerance > 0``; a caller that needs the kept points' indices, not only them).

    ``tolerance``: one value for every chain, or one per chain (each chain is
    simplified within its own, as if alone).
    """
    if not chains:
        return []
    tol = np.broadcast_to(np.asarray(tolerance, dtype=np.float64), (len(chains),))
    lens = np.array([len(c) for c in chains], np.int64)
    offs = np.concatenate(([0], np.cumsum(lens)))
    coords = np.concatenate([c.reshape(-1, 2) for c in chains]).astype(
        np.result_type(*chains), copy=False
    )
    keep = lens > 0
    chain = np.zeros(len(coords), bool)
    chain[offs[:-1][keep]] = True
    chain[offs[1:][keep] - 1] = True
    starts = offs[:-1][keep]
    ends = offs[1:][keep] - 1
    tols = tol[keep]  # each pending segment's tolerance (its chain's)
    rows, cols = coords[:, 0].copy(), coords[:, 1].copy()
    while len(starts):
        inner = ends - starts - 1
        has = inner > 0
        if not has.all():
            starts, ends, inner, tols = starts[has], ends[has], inner[has], tols[has]
            if not len(starts):
                break
        # every interior point of every pending segment, grouped by segment
        csum = np.cumsum(inner)
        first = csum - inner
        seg = np.repeat(np.arange(len(starts)), inner)
        pts = np.arange(csum[-1]) + (starts + 1 - first)[seg]
        r0, c0 = rows[starts], cols[starts]
        r1, c1 = rows[ends], cols[ends]
        dr, dc = r1 - r0, c1 - c0
        angle = -np.arctan2(dr, dc)
        sin, cos = np.sin(angle), np.cos(angle)
        seg_dist = c0 * sin + r0 * cos
        # the operations of scikit-image, per point
        pr, pc = rows[pts], cols[pts]
        dr0, dc0 = pr - r0[seg], pc - c0[seg]
        dr1, dc1 = pr - r1[seg], pc - c1[seg]
        drs, dcs = dr[seg], dc[seg]
        perp = (dr0 * drs + dc0 * dcs > 0) & (-dr1 * drs - dc1 * dcs > 0)
        d = np.minimum(np.sqrt(dc0**2 + dr0**2), np.sqrt(dc1**2 + dr1**2))
        sp = seg[perp]
        d[perp] = np.abs(pr[perp] * cos[sp] + pc[perp] * sin[sp] - seg_dist[sp])
        dmax = np.maximum.reduceat(d, first)
        split = dmax > tols
        if not split.any():
            break
        # first point of the maximum distance in each segment (np.argmax's choice)
        pos = np.where(d == dmax[seg], np.arange(len(d)), len(d))
        at = np.minimum.reduceat(pos, first)[split]
        new = pts[at]
        chain[new] = True
        starts = np.concatenate((starts[split], new))
        ends = np.concatenate((new, ends[split]))
        tols = np.concatenate((tols[split], tols[split]))
    return [chain[offs[i] : offs[i + 1]] for i in range(len(chains))]
