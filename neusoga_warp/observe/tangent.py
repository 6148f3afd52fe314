"""Dots a slice borrows from its neighbours' points, moved along the surface (issue 14).

A slice's raster (SPEC 6.3) holds the points of its slab, ``|w - alpha| <=
gamma Delta``.  On a sparse cloud a wall seen edge-on is a dotted line
whose gaps are wider than the closing can bridge: its slices break where
the dots do, and where two of the three stacks break at once the solid has
a pore (the rectangular pits of thin-walled furniture).  The points just
outside the slab lie on the same wall.  Each of them, moved *along its own
tangent plane* to the slice plane ``w = alpha``, lands where the surface
crosses that plane to first order: on an edge-on wall (normal across the
stacking axis) it does not move in the plane at all; on a sloped surface it
moves by ``|w - alpha| tan(theta)``, the contour's own displacement.  So a
slice's raster gets the dots of a band ``Params.borrow_spacings`` slice spacings
on either side (default 2; the slab itself is gamma = 0.75), each
where the surface would cross the slice, wherever that move is small
(`TANGENT_SHIFT_PX`: that also bounds what a wrong normal can do to a dot).
The fit (`fit.fit_rings`) still reads the points themselves.

Normals are the smallest principal axis of each point's `NORMAL_K`
nearest neighbours (no orientation is needed: the move depends on ``n``
only through ``n_a n_uv / |n_uv|^2``).  No planarity test: on a thin wall
sampled on both faces every neighbourhood holds both, its smallest principal
variance is 10-20% of the total (as much as an isotropic scatter of 16
points), and its smallest axis is still the wall's normal.  What lends
nothing: a point off its neighbours' plane (`OFF_PLANE_RMS`), one whose
neighbours are far (`LEND_REACH`), and every point of a cloud of more than
`TANGENT_MAX_POINTS`.
"""

from __future__ import annotations

import numpy as np

#: a lent point joins a slice only where its move along its tangent plane onto the
#: slice plane is at most this, px
TANGENT_SHIFT_PX = 1.5
#: neighbours of a point's local plane
NORMAL_K = 16
#: a point lends only if its NORMAL_K-th neighbour is at most this many times
#: the cloud's median distance to it (a stray in empty space has no plane; the
#: sparse end of a 1:10 density ramp is ~3x the median)
LEND_REACH = 4.0
#: a point lends only if its offset from its neighbours' plane is at most this
#: many times their rms offset (or OFF_PLANE_FLOOR, normalized units, ~0.13 px
#: at R = 256: a clean plane's rms is ~0)
OFF_PLANE_RMS = 2.5
OFF_PLANE_FLOOR = 1e-3
#: a cloud of more points than this lends nothing: its slabs have few gaps left,
#: and lending still cost quality there (thin-walled shapes at 3 x 10^4 and 10^5
#: points: README design notes, "A slice borrows its neighbours' points")
TANGENT_MAX_POINTS = 20_000


def smallest_eigenvectors(c: np.ndarray, values: bool = False):
    """(n, 3) unit eigenvectors of the smallest eigenvalue of symmetric (n, 3, 3) ``c``
    (with ``values``, also the (n,) eigenvalues).

    Closed form (the trigonometric solution of the characteristic cubic, then
    the largest cross product of two rows of ``c - lambda I``): 0.05 s
    against batched `numpy.linalg.eigh`'s 0.19 s on 10^5 matrices (this
    2-core VM); `tests/test_tangent.py` checks it against eigh.
    """
    a, b, d = c[:, 0, 0], c[:, 1, 1], c[:, 2, 2]
    e, f, g = c[:, 0, 1], c[:, 0, 2], c[:, 1, 2]
    m = (a + b + d) / 3.0
    p1 = e * e + f * f + g * g
    aa, bb, dd = a - m, b - m, d - m
    p2 = aa * aa + bb * bb + dd * dd + 2.0 * p1
    p = np.sqrt(np.maximum(p2 / 6.0, 0.0))
    safe = np.where(p > 0, p, 1.0)
    # det((c - m I) / p) / 2, clipped to [-1, 1] against rounding
    ba, bb_, bd = aa / safe, bb / safe, dd / safe
    be, bf, bg = e / safe, f / safe, g / safe
    r = (ba * (bb_ * bd - bg * bg) - be * (be * bd - bg * bf) + bf * (be * bg - bb_ * bf)) / 2.0
    phi = np.arccos(np.clip(r, -1.0, 1.0)) / 3.0
    lam = m + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)  # the smallest root
    r0 = np.stack([a - lam, e, f], axis=1)
    r1 = np.stack([e, b - lam, g], axis=1)
    r2 = np.stack([f, g, d - lam], axis=1)
    cands = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)], axis=1)
    norms = np.einsum("nki,nki->nk", cands, cands)
    best = np.argmax(norms, axis=1)
    v = cands[np.arange(len(c)), best]
    n = np.sqrt(norms[np.arange(len(c)), best])
    out = np.zeros_like(v)
    ok = n > 0
    out[ok] = v[ok] / n[ok, None]
    return (out, np.maximum(lam, 0.0)) if values else out


def local_normals(q: np.ndarray, k: int = NORMAL_K, threads: int = 1):
    """(n, 3) unit normals of the points' local planes and (n,) bool: defined (the
    neighbours are not all at one spot)."""
    from scipy.spatial import cKDTree

    n = len(q)
    k = min(k, n)
    if k < 4:
        return np.zeros((n, 3)), np.zeros(n, bool)
    tree = cKDTree(q)
    dist, idx = tree.query(q, k=k, workers=max(1, int(threads)))
    nb = q.astype(np.float32)[idx]  # (n, k, 3)
    mean = nb.mean(axis=1)
    nb -= mean[:, None, :]
    cov = np.einsum("nki,nkj->nij", nb, nb).astype(np.float64)
    normals, lam = smallest_eigenvectors(cov, values=True)
    ok = (np.einsum("nii->n", cov) > 0) & (np.abs(normals).sum(axis=1) > 0)
    # a point off its neighbours' plane (a stray beside a surface, which the
    # outlier filter cannot tell from it) lends nothing: its offset along the
    # normal against the neighbourhood's rms offset
    off = np.abs(np.einsum("ni,ni->n", q - mean, normals))
    rms = np.sqrt(lam / k)
    ok &= off <= np.maximum(OFF_PLANE_RMS * rms, OFF_PLANE_FLOOR)
    # a stray the outlier filter kept lends nothing: its neighbours are far
    reach = dist[:, -1]
    ok &= reach <= LEND_REACH * np.median(reach)
    return normals, ok


def borrowed_pixels(
    lay,
    q: np.ndarray,
    normals: np.ndarray,
    ok: np.ndarray,
    R: int,
    band_spacings: float,
    shift_px: float | None = None,
) -> list[np.ndarray]:
    """For each slice of the layout ``lay``: the flat pixel indices of the points
    of its band outside its own slab, moved along their tangent planes onto the
    slice plane (only those that move at most ``shift_px``)."""
    from ..reference.psps import PLANE_AXES
    from .raster import pixel_index

    shift_px = TANGENT_SHIFT_PX if shift_px is None else shift_px
    a = lay.axis
    u, v = PLANE_AXES[a]
    ws = lay.sorted_w
    order = lay.order
    hw = band_spacings * lay.spacing
    p = 2.0 / R
    out = []
    # the lenders only (in the axis order): the in-plane move per unit of w
    lend = np.flatnonzero(ok[order])
    rows = order[lend]
    nrm = normals[rows]
    na, nu, nv = nrm[:, a], nrm[:, u], nrm[:, v]
    nuv2 = nu * nu + nv * nv
    good = nuv2 > 1e-6
    inv = np.where(good, -na / np.maximum(nuv2, 1e-12), 0.0)
    du_dw, dv_dw = inv * nu, inv * nv  # the move is (alpha - w) * (du_dw, dv_dw)
    slope = np.where(good, np.hypot(du_dw, dv_dw), np.inf)
    wl, qu, qv = ws[lend], q[rows, u], q[rows, v]
    # each slice's band and slab as ranges of the lenders (sorted by w as well)
    b0 = np.searchsorted(wl, lay.positions - hw, side="left")
    b1 = np.searchsorted(wl, lay.positions + hw, side="right")
    s0 = np.searchsorted(wl, lay.positions - lay.half_width, side="left")
    s1 = np.searchsorted(wl, lay.positions + lay.half_width, side="right")
    limit = shift_px * p
    for k, alpha in enumerate(lay.positions):
        parts = []
        for r0, r1 in ((b0[k], s0[k]), (s1[k], b1[k])):  # the band outside the slab
            if r1 <= r0:
                continue
            dw = alpha - wl[r0:r1]
            keep = np.abs(dw) * slope[r0:r1] <= limit
            if not keep.any():
                continue
            sel = np.flatnonzero(keep) + r0
            d = dw[keep]
            iu = pixel_index(qu[sel] + d * du_dw[sel], R)
            iv = pixel_index(qv[sel] + d * dv_dw[sel], R)
            parts.append(iu * R + iv)
        out.append(np.concatenate(parts) if parts else np.empty(0, np.int32))
    return out
