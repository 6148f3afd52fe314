"""SPEC 6.1: centre and scale the cloud into [-1/1.1, 1/1.1]^3 inside the domain [-1, 1]^3."""

from __future__ import annotations

import numpy as np

MARGIN = 1.1


def normalize(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Return ``(q, c, s)`` with ``q = (p - c) / s``.

    ``c = (min + max) / 2``, ``s = 1.1 * max((max - min) / 2)``.

    Parameters
    ----------
    points : (n, 3) float, validated (finite, non-degenerate)

    Returns
    -------
    q : (n, 3) float64, c : (3,) float64, s : float
    """
    p = np.asarray(points, dtype=np.float64)
    lo, hi = p.min(axis=0), p.max(axis=0)
    c = (lo + hi) / 2.0
    s = MARGIN * float(np.max((hi - lo) / 2.0))
    return (p - c) / s, c, s
