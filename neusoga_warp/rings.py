"""Geometry of rings (closed control polygons, (m, 2) float64, last vertex not repeated).

Used by observation (dropping degenerate rings) and by the model tools
(outer / hole counts, explanations, edits, drawings).
"""

from __future__ import annotations

import numpy as np

__all__ = ["area_centroid", "signed_area"]


def signed_area(ring: np.ndarray) -> float:
    """Signed area (shoelace): > 0 counter-clockwise (outer), < 0 clockwise (hole)."""
    r = np.asarray(ring, dtype=np.float64)
    x, y = r[:, 0], r[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def area_centroid(rings: list[np.ndarray]) -> np.ndarray:
    """Area centroid of oriented rings (holes subtract); vertex mean if the area is ~0."""
    A = 0.0
    C = np.zeros(2)
    for r in rings:
        x, y = r[:, 0], r[:, 1]
        xn, yn = np.roll(x, -1), np.roll(y, -1)
        cross = x * yn - xn * y
        A += 0.5 * cross.sum()
        C += np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / 6.0
    if abs(A) < 1e-15:
        return np.concatenate(rings).mean(axis=0)
    return C / A
