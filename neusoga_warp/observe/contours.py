"""SPEC 6.5: trace a solid mask as oriented control polygons (rings)."""

from __future__ import annotations

import numpy as np

from ..rings import signed_area
from .raster import pixel_centers

# marching squares cases (skimage's _get_contour_segments, fully_connected="low"):
# bit 1 ul, 2 ur, 4 ll, 8 lr above the level; segments (from, to) with
# 0 top, 1 bottom, 2 left, 3 right; cases 6 and 9 give two segments, in this order
_SEGS = {
    1: [(0, 2)],
    2: [(3, 0)],
    3: [(3, 2)],
    4: [(2, 1)],
    5: [(0, 1)],
    6: [(3, 0), (2, 1)],
    7: [(3, 1)],
    8: [(1, 3)],
    9: [(0, 2), (1, 3)],
    10: [(1, 0)],
    11: [(1, 2)],
    12: [(2, 3)],
    13: [(0, 3)],
    14: [(2, 0)],
}


def _case_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(segments per case, from kind, to kind) as (16,) and (16, 2) lookup arrays."""
    nseg = np.zeros(16, np.int64)
    frm, to = np.zeros((16, 2), np.int64), np.zeros((16, 2), np.int64)
    for case, segs in _SEGS.items():
        nseg[case] = len(segs)
        for k, (f, t) in enumerate(segs):
            frm[case, k], to[case, k] = f, t
    return nseg, frm, to


_NSEG, _FROM, _TO = _case_tables()


def find_contours_binary(mask: np.ndarray) -> list[np.ndarray]:
    """``skimage.measure.find_contours(np.pad(mask, 1).astype(float), 0.5)``, bit for bit.

    The same segments (marching squares, ``fully_connected="low"``), in the
    same order, assembled into the same contours: scikit-image joins the
    segments in the order it generates them (cell by cell, row-major), so a
    closed contour is its cycle of segments starting at the end point of the
    cycle's last-generated segment (the one that closed it) and repeating that
    point at the end, and contours come in the order of their first segments.
    Here the cycles are found by pointer doubling and ordered by list ranking
    (array operations, no Python loop per segment): 2-3x faster.  (A binary
    mask at level 0.5 crosses every cell edge at its midpoint.)
    """
    m = np.pad(np.asarray(mask, bool), 1)
    H, W = m.shape
    case = (
        m[:-1, :-1].astype(np.uint8)
        | (m[:-1, 1:].astype(np.uint8) << 1)
        | (m[1:, :-1].astype(np.uint8) << 2)
        | (m[1:, 1:].astype(np.uint8) << 3)
    )
    cells = np.flatnonzero((case != 0) & (case != 15))
    if not len(cells):
        return []
    cs = case.ravel()[cells]
    ns = _NSEG[cs]
    cell = np.repeat(cells, ns)
    k = np.arange(len(cell)) - np.repeat(np.cumsum(ns) - ns, ns)
    cc = cs[np.repeat(np.arange(len(cs)), ns)]
    r0, c0 = cell // (W - 1), cell % (W - 1)
    base = r0 * W + c0
    # point ids: horizontal-edge point (r, c + 0.5) -> 2 (r W + c); vertical (r + 0.5, c) -> +1
    kind_off = np.array([0, 2 * W, 1, 3])  # top, bottom, left, right relative to 2 base
    fr = 2 * base + kind_off[_FROM[cc, k]]
    to = 2 * base + kind_off[_TO[cc, k]]
    S = len(fr)
    pos = np.empty(2 * H * W, np.int64)
    pos[fr] = np.arange(S)
    succ = pos[to]
    # cycles: smallest and largest segment index on each (pointer doubling)
    lo, hi, jump = np.arange(S), np.arange(S), succ.copy()
    steps = 1
    while steps < S:
        lo = np.minimum(lo, lo[jump])
        hi = np.maximum(hi, hi[jump])
        jump = jump[jump]
        steps *= 2
    # each contour starts at the end point of its cycle's last segment L: rank
    # every segment by its steps to L (list ranking)
    nxt = succ.copy()
    last = hi == np.arange(S)
    nxt[last] = np.flatnonzero(last)
    val = (~last).astype(np.int64)
    steps = 1
    while steps < S:
        val = val + val[nxt]
        nxt = nxt[nxt]
        steps *= 2
    length = np.bincount(lo, minlength=S)[lo]
    dist = (length - val) % length  # steps from L
    order = np.lexsort((dist, lo))
    pts = to[order]
    isv = pts & 1
    q = pts >> 1
    coords = np.empty((S, 2))
    coords[:, 0] = q // W + 0.5 * isv
    coords[:, 1] = q % W + 0.5 * (1 - isv)
    starts = np.flatnonzero(np.r_[True, lo[order][1:] != lo[order][:-1]])
    ends = np.r_[starts[1:], S]
    return [np.vstack([coords[a:b], coords[a : a + 1]]) for a, b in zip(starts, ends, strict=True)]


def mask_to_rings(
    mask: np.ndarray,
    *,
    simplify_px: float = 0.5,
    raster: int | None = None,
    offset: tuple[int, int] = (0, 0),
) -> list[np.ndarray]:
    """Oriented rings (outer CCW, holes CW, islands CCW) in plane coordinates.

    ``find_contours`` on the mask padded by one pixel at level 0.5
    (`find_contours_binary`), mapped to pixel-centre coordinates
    ``-1 + (i + 0.5) * 2 / R``, simplified with ``approximate_polygon``
    (tolerance in pixels), rings with fewer than 3 vertices dropped.
    scikit-image traces foreground clockwise in (row, col) = (u, v), so each
    ring is reversed.

    Parameters
    ----------
    mask : (R, R) bool, ``mask[iu, iv]``; or a crop of an R x R raster
    raster, offset : int, (int, int)
        For a crop: the full raster size R and the crop's first pixel (iu, iv).

    Returns
    -------
    list of (m, 2) float64
    """
    from .simplify import approximate_polygons

    mask = np.asarray(mask, dtype=bool)
    R = raster if raster is not None else mask.shape[0]
    if raster is None and mask.shape != (R, R):
        raise ValueError(f"mask must be square, got {mask.shape}")
    off = np.asarray(offset, dtype=np.float64)
    if not mask.any():
        return []
    p = 2.0 / R
    rings = []
    contours = find_contours_binary(mask)
    if simplify_px > 0:
        contours = approximate_polygons(contours, simplify_px)
    for c in contours:
        if len(c) > 1 and np.array_equal(c[0], c[-1]):
            c = c[:-1]
        if len(c) < 3:
            continue
        # padded index -> pixel index -> pixel-centre coordinate
        ring = -1.0 + (c[::-1] - 1.0 + off + 0.5) * p
        if abs(signed_area(ring)) < 1e-15:
            continue
        rings.append(np.ascontiguousarray(ring))
    return rings


def rings_to_sheet_mask(rings, R: int, *, delta: float, n: int = 2) -> np.ndarray:
    """(R, R) bool: F > 0.5 at the pixel centres (the round-trip test of SPEC 6.5)."""
    from ..reference.sheet import sheet_field

    c = pixel_centers(R)
    uu, vv = np.meshgrid(c, c, indexing="ij")
    F = sheet_field(rings, np.stack([uu.ravel(), vv.ravel()], axis=1), delta=delta, n=n)
    return (F > 0.5).reshape(R, R)
