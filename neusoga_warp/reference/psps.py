"""PSPS basis and stack evaluation along one axis (SPEC section 4)."""

from __future__ import annotations

import numpy as np

from .sheet import sheet_field
from .transition import H

PLANE_AXES = {0: (1, 2), 1: (0, 2), 2: (0, 1)}


def psps_knots(positions, spacing: float) -> np.ndarray:
    """Knots m_i = (alpha_i + alpha_{i+1}) / 2, i = 0..K, with the two cap slices added."""
    a = np.asarray(positions, dtype=np.float64)
    ext = np.concatenate([[a[0] - spacing], a, [a[-1] + spacing]])
    return 0.5 * (ext[:-1] + ext[1:])


def check_tau(tau: float) -> float:
    if not (0.0 < tau <= 1.0):
        raise ValueError(f"tau (PSPS transition fraction) must be in (0, 1], got {tau}")
    return float(tau)


def psps_weights(w, positions, spacing: float, *, tau: float = 1.0, n: int = 2) -> np.ndarray:
    """All basis functions B_0..B_{K+1} at w.

    Parameters
    ----------
    w : (p,) float
        Coordinate along the stack axis.
    positions : (K,) float
        Uniformly spaced slice positions alpha_1..alpha_K.

    Returns
    -------
    (p, K + 2) float64; column 0 and K+1 are the empty caps.
    """
    check_tau(tau)
    w = np.asarray(w, dtype=np.float64).reshape(-1)
    m = psps_knots(positions, spacing)
    h = tau * spacing / 2.0
    G = H((w[:, None] - m[None, :]) / h, n)  # (p, K+1)
    B = np.empty((len(w), len(m) + 1))
    B[:, 0] = 1.0 - G[:, 0]
    B[:, 1:-1] = G[:, :-1] - G[:, 1:]
    B[:, -1] = G[:, -1]
    return B


def psps_support(w, positions, spacing: float, *, tau: float = 1.0, n: int = 2) -> np.ndarray:
    """Indices (0..K+1) of the non-zero B_i at each w, ascending, padded with -1.

    Returns
    -------
    (p, 2) int32
    """
    B = psps_weights(w, positions, spacing, tau=tau, n=n)
    out = np.full((len(B), 2), -1, dtype=np.int32)
    for r, row in enumerate(B):
        nz = np.flatnonzero(row > 0.0)
        if len(nz) > 2:
            raise AssertionError("more than two non-zero PSPS basis functions")
        out[r, : len(nz)] = nz
    return out


def stack_field(
    stack, points, *, delta: float, n: int = 2, tau: float = 1.0, psps_n: int | None = None
) -> np.ndarray:
    """F_a(p) = sum_{i=1..K} B_i(w) F_i(u, v) for a `neusoga_warp.model.Stack`.

    Parameters
    ----------
    stack : Stack
        ``axis``, ``positions`` (K,), ``spacing``, ``sheets`` (K).
    points : (p, 3) float
        Normalized coordinates.
    n, psps_n : int
        The order of H in the sheets, and in the basis B_i (``None``: ``n``,
        SPEC 4 as written; `neusoga_warp.model.Params.psps_n`).

    Returns
    -------
    (p,) float64
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    ua, va = PLANE_AXES[stack.axis]
    pn = n if psps_n is None else psps_n
    B = psps_weights(points[:, stack.axis], stack.positions, stack.spacing, tau=tau, n=pn)
    out = np.zeros(len(points))
    for i, sheet in enumerate(stack.sheets, start=1):
        sel = np.flatnonzero(B[:, i] > 0.0)
        if len(sel) == 0:
            continue
        uv = points[sel][:, [ua, va]]
        out[sel] += B[sel, i] * sheet_field(sheet.rings, uv, delta=delta, n=n)
    return out
