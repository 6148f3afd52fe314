"""SPEC 6.2-6.3: rasterize points in a plane; lay out the slabs along an axis."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def pixel_index(u: np.ndarray, R: int) -> np.ndarray:
    """Pixel of coordinate u in an R-pixel raster over [-1, 1]: floor((u + 1) / p), clipped.

    int32 (``R * R`` flat indices fit it for every raster `Params` allows).
    Clipped to [0, R - 1] before the cast, where truncation is the floor: the
    same pixels as flooring first and clipping after.
    """
    p = 2.0 / R
    i = np.asarray((np.asarray(u, dtype=np.float64) + 1.0) / p)
    np.clip(i, 0.0, float(R - 1), out=i)
    return i.astype(np.int32)


def pixel_centers(R: int) -> np.ndarray:
    """(R,) coordinates of the pixel centres: -1 + (i + 0.5) p."""
    return -1.0 + (np.arange(R) + 0.5) * (2.0 / R)


def rasterize(uv: np.ndarray, R: int, *, min_count: int = 1) -> np.ndarray:
    """(R, R) bool mask, ``mask[iu, iv]`` True where at least ``min_count`` points fall.

    Parameters
    ----------
    uv : (m, 2) float, plane coordinates in [-1, 1]
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    pix = pixel_index(uv[:, 0], R) * R + pixel_index(uv[:, 1], R)
    return raster_counts(pix, R) >= min_count


def raster_counts(pix: np.ndarray, R: int) -> np.ndarray:
    """(R, R) int64 points per pixel, from flat pixel indices ``iu * R + iv``.

    The pipeline computes the flat indices of the whole cloud once per plane
    and counts each slab's contiguous range of them: one ``bincount`` per
    image, no gathering or flooring per slice.
    """
    return np.bincount(pix, minlength=R * R).reshape(R, R)


@dataclass
class SlabLayout:
    """Slices along one axis (SPEC 6.3)."""

    axis: int
    positions: np.ndarray  # (K_a,) alpha_k
    spacing: float  # Delta_a
    half_width: float  # gamma * Delta_a
    bounds: np.ndarray  # (K_a, 2) [start, stop) into the points sorted along the axis
    order: np.ndarray  # (n,) argsort of the points along the axis (stable)
    sorted_w: np.ndarray | None = None  # (n,) the axis coordinate in that order


def slab_layout(q: np.ndarray, axis: int, *, slices: int, gamma: float, R: int) -> SlabLayout:
    """Slice positions and, for each slice, the points with |q[a] - alpha_k| <= gamma Delta_a.

    The cloud is sorted along the axis once (`stable_argsort`); each slab is a
    contiguous range of that order found by binary search (cost O(n log n +
    K log n), no per-slice scan).
    """
    w = q[:, axis]
    lo, hi = float(w.min()), float(w.max())
    K = max(1, math.ceil((hi - lo) * slices / 2.0))
    delta = max((hi - lo) / K, 2.0 / R)
    pos = lo + (np.arange(1, K + 1) - 0.5) * delta
    order, ws = _stable_argsort_values(w)
    hw = gamma * delta
    start = np.searchsorted(ws, pos - hw, side="left")
    stop = np.searchsorted(ws, pos + hw, side="right")
    return SlabLayout(axis, pos, delta, hw, np.stack([start, stop], axis=1), order, ws)


def slab_layouts(
    q: np.ndarray, *, slices: int, gamma: float, R: int, threads: int = 1
) -> list[SlabLayout]:
    """`slab_layout` of the three axes; ``threads`` > 1 computes them side by side
    (NumPy's sorts, gathers and arithmetic release the GIL; the same layouts)."""

    def one(a: int) -> SlabLayout:
        return slab_layout(q, a, slices=slices, gamma=gamma, R=R)

    if threads <= 1 or len(q) < RADIX_MIN:
        return [one(a) for a in range(3)]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(min(int(threads), 3)) as ex:
        return list(ex.map(one, range(3)))


#: below this many values `stable_argsort` is NumPy's own sort
RADIX_MIN = 1 << 16


def stable_argsort(w: np.ndarray) -> np.ndarray:
    """``np.argsort(w, kind="stable")`` of finite floats, the same permutation, ~4x faster
    at 10^7 values (issue 15: three of these were a third of the rasterization).

    The values are mapped to a 32-bit fixed-point key ``(w - min) * c``, which
    never decreases where ``w`` increases (each step of the arithmetic is
    monotone), sorted stably (`neusoga_warp.observe.outliers.sort_u32`, one
    SIMD sort of 64-bit words); then the runs of equal keys
    (values closer than 1/2^32 of the range, ~3 * 10^4 of 10^7 bunny points)
    are put in the order of their values, stably (``np.lexsort``).  The
    result orders by (value, index), which is what a stable sort is.
    """
    return _stable_argsort_values(w)[0]


def _stable_argsort_values(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(`stable_argsort` of ``w``, ``w`` in that order)."""
    from .outliers import sort_u32

    w = np.asarray(w)
    n = len(w)
    lo, hi = (float(w.min()), float(w.max())) if n >= RADIX_MIN else (0.0, 0.0)
    # 2^32 - 256: (hi - lo) * c rounds to below 2^32 however the product rounds
    c = 4294967040.0 / (hi - lo) if hi > lo else 0.0
    if n < RADIX_MIN or not (hi > lo and np.isfinite(hi - lo) and np.isfinite(c)):
        order = np.argsort(w, kind="stable")
        return order, w[order]
    order, ks = sort_u32(((w - lo) * c).astype(np.uint32))
    ws = w[order]
    eq = ks[1:] == ks[:-1]  # eq[i]: sorted i and i + 1 share a key
    del ks
    if eq.any():
        tied = np.zeros(n, bool)
        tied[1:] = eq
        tied[:-1] |= eq
        at = np.flatnonzero(tied)  # the runs of equal keys, each contiguous
        starts = np.ones(len(at), bool)
        starts[1:] = ~eq[at[1:] - 1]
        run = np.cumsum(starts)
        o = order[at]  # in index order within a run (the key sort is stable)
        order[at] = o = o[np.lexsort((w[o], run))]  # lexsort is stable: equal values keep it
        ws[at] = w[o]
    return order, ws
