"""Implicit spline of oriented polygons, a "sheet" (SPEC section 2)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .transition import H

VERTICAL_EPS = 1e-12


def sheet_edges(rings: Sequence[np.ndarray]) -> np.ndarray:
    """Directed edges ``(x0, y0, x1, y1)`` of closed rings, vertical ones dropped.

    Parameters
    ----------
    rings : sequence of (m, 2) float
        Closed implicitly (the last vertex connects to the first).

    Returns
    -------
    (E, 4) float64
    """
    parts = []
    for ring in rings:
        p = np.asarray(ring, dtype=np.float64).reshape(-1, 2)
        if len(p) < 2:
            continue
        q = np.roll(p, -1, axis=0)
        e = np.concatenate([p, q], axis=1)
        parts.append(e[np.abs(e[:, 2] - e[:, 0]) >= VERTICAL_EPS])
    if not parts:
        return np.zeros((0, 4))
    return np.concatenate(parts, axis=0)


def edge_term(edge: np.ndarray, u: np.ndarray, v: np.ndarray, delta: float, n: int) -> np.ndarray:
    """W_k(u) * H(d_k(u, v) / delta, n) for one directed edge, exactly as SPEC 2 writes it."""
    x0, y0, x1, y1 = edge
    w = H((u - x1) / delta, n) - H((u - x0) / delta, n)
    m = (y1 - y0) / (x1 - x0)
    d = ((y0 + m * (u - x0)) - v) / np.sqrt(1.0 + m * m)
    return w * H(d / delta, n)


def sheet_field(rings_or_edges, uv, *, delta: float, n: int = 2) -> np.ndarray:
    """F(u, v) = sum_k W_k(u) H(d_k / delta, n): ~1 inside the rings, ~0 outside.

    Parameters
    ----------
    rings_or_edges : sequence of (m, 2) rings, or (E, 4) edges from `sheet_edges`
    uv : (p, 2) float
        Points in the sheet's plane.
    delta : float
        Smoothing width (> 0), in the units of ``uv``.
    n : int
        Smoothness order of H.

    Returns
    -------
    (p,) float64
    """
    if delta <= 0:
        raise ValueError(f"delta must be > 0, got {delta}")
    if (
        isinstance(rings_or_edges, np.ndarray)
        and rings_or_edges.ndim == 2
        and (rings_or_edges.shape[1] == 4)
    ):
        edges = rings_or_edges.astype(np.float64)
    else:
        edges = sheet_edges(rings_or_edges)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    out = np.zeros(len(uv))
    if len(edges) == 0 or len(uv) == 0:
        return out
    # Exact pruning: W_k(u) is exactly 0 for u outside the edge's u-span widened
    # by delta, so each edge only visits the points in that span (found on the
    # points sorted by u once).
    order = np.argsort(uv[:, 0], kind="stable")
    us = uv[order, 0]
    lo = np.searchsorted(us, np.minimum(edges[:, 0], edges[:, 2]) - delta, side="left")
    hi = np.searchsorted(us, np.maximum(edges[:, 0], edges[:, 2]) + delta, side="right")
    for edge, a, b in zip(edges, lo, hi, strict=False):
        if b <= a:
            continue
        idx = order[a:b]
        out[idx] += edge_term(edge, uv[idx, 0], uv[idx, 1], delta, n)
    return out
