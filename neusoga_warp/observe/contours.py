"""SPEC 6.5: trace a solid mask as oriented control polygons (rings)."""

from __future__ import annotations

import numpy as np

from ..rings import signed_area
from .raster import pixel_centers


def mask_to_rings(
    mask: np.ndarray,
    *,
    simplify_px: float = 0.5,
    raster: int | None = None,
    offset: tuple[int, int] = (0, 0),
) -> list[np.ndarray]:
    """Oriented rings (outer CCW, holes CW, islands CCW) in plane coordinates.

    ``find_contours`` on the mask padded by one pixel at level 0.5, mapped to
    pixel-centre coordinates ``-1 + (i + 0.5) * 2 / R``, simplified with
    ``approximate_polygon`` (tolerance in pixels), rings with fewer than 3
    vertices dropped.  scikit-image traces foreground clockwise in (row, col)
    = (u, v), so each ring is reversed.

    Parameters
    ----------
    mask : (R, R) bool, ``mask[iu, iv]``; or a crop of an R x R raster
    raster, offset : int, (int, int)
        For a crop: the full raster size R and the crop's first pixel (iu, iv).

    Returns
    -------
    list of (m, 2) float64
    """
    from skimage.measure import find_contours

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
    contours = find_contours(np.pad(mask, 1).astype(np.float64), 0.5)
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
