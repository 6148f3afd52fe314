"""SPEC 6.2-6.3: rasterize points in a plane; lay out the slabs along an axis."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def pixel_index(u: np.ndarray, R: int) -> np.ndarray:
    """Pixel of coordinate u in an R-pixel raster over [-1, 1]: floor((u + 1) / p), clipped."""
    p = 2.0 / R
    return np.clip(np.floor((u + 1.0) / p).astype(np.int64), 0, R - 1)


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
    order: np.ndarray  # (n,) argsort of the points along the axis


def slab_layout(q: np.ndarray, axis: int, *, slices: int, gamma: float, R: int) -> SlabLayout:
    """Slice positions and, for each slice, the points with |q[a] - alpha_k| <= gamma Delta_a.

    The cloud is sorted along the axis once; each slab is a contiguous range of
    that order found by binary search (cost O(n log n + K log n), no per-slice scan).
    """
    w = q[:, axis]
    lo, hi = float(w.min()), float(w.max())
    K = max(1, math.ceil((hi - lo) * slices / 2.0))
    delta = max((hi - lo) / K, 2.0 / R)
    pos = lo + (np.arange(1, K + 1) - 0.5) * delta
    order = np.argsort(w, kind="stable")
    ws = w[order]
    hw = gamma * delta
    start = np.searchsorted(ws, pos - hw, side="left")
    stop = np.searchsorted(ws, pos + hw, side="right")
    return SlabLayout(axis, pos, delta, hw, np.stack([start, stop], axis=1), order)
