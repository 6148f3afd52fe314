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
where the surface would cross the slice, wherever that move is small.
How far a dot may move: `TANGENT_SHIFT_PX` anywhere, and farther where the
surface is flat enough for its tangent plane to stay on it: a plane is off a
surface of curvature ``kappa`` by ``s^2 kappa / 2`` after a move ``s``, so
a point moves up to ``sqrt(2 TANGENT_CURVE_TOL_PX / kappa)`` (at most
`TANGENT_SHIFT_MAX_PX`), ``kappa`` being how fast the normals turn among
its neighbours (`normal_turn`).  A wall at an angle to every stack (a bowl, a
lampshade, a tilted plate) is then dotted densely along its section in the
slices that see it nearly face-on, where its own slab holds a sparse scatter
(README design notes, "Dots moved as far as the surface is flat").
The fit (`fit.fit_rings`) still reads the points themselves.

Normals are the smallest principal axis of each point's `NORMAL_K`
nearest neighbours (no orientation is needed: the move depends on ``n``
only through ``n_a n_uv / |n_uv|^2``), or of more of them where that axis
is ill-defined.  On a thin wall sampled on both faces every neighbourhood
holds both; where the wall is as thick as 16 neighbours are wide (8 px at
10^4 points on a bin of 1.2 x 0.8 x 1), the spread across the wall is as
large as along it, the smallest axis lies in the wall at half its points,
and those points' dots were lent to the wrong slices or not at all.  Where
the smallest principal variance is more than `AMBIGUOUS` of the middle one,
the normal comes from whichever of `NORMAL_SCALES` neighbours defines it
best (the smallest such share): the furniture's walls then get the right
normal at 84-89% of their points instead of 45-52%.  What lends nothing: a
point off its neighbours' plane (`OFF_PLANE_RMS`), one whose neighbours are
far (`LEND_REACH`), and every point of a cloud of more than
`TANGENT_MAX_POINTS`.
"""

from __future__ import annotations

import numpy as np

#: a lent point joins a slice only where its move along its tangent plane onto the
#: slice plane is at most this, px, or, where its neighbours' normals turn
#: slowly, as far as TANGENT_CURVE_TOL_PX allows (`borrowed_pixels`)
TANGENT_SHIFT_PX = 1.5
#: ... the farthest a lent point moves where the surface is flat, px
TANGENT_SHIFT_MAX_PX = 16.0
#: ... the most a moved point may be off the surface to second order, px (0.5
#: and 1 px: chair_0001's F@0.5% 0.927 -> 0.85, at 1 px its precision at 0.5%
#: 0.89 -> 0.75; 0.25 px: the desk's F@1% 0.850 -> 0.841; README "Issue 14,
#: round 17")
TANGENT_CURVE_TOL_PX = 0.15
#: neighbours of a point's local plane (and the stray tests' scale)
NORMAL_K = 16
#: where that plane's normal is ill-defined, the neighbourhoods tried (`local_normals`;
#: the bin's walls, right at 16 / 32 / 64 neighbours alone: 45% / 89% / 91%
#: of their points; a chair's 6 px legs and seat: 84% / 67% / 75%)
NORMAL_SCALES = (16, 32, 64)
#: a normal is ill-defined (`local_normals` tries the wider scales) where the smallest
#: principal variance of its neighbourhood is more than this share of the middle one
AMBIGUOUS = 0.15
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


def smallest_eigenvectors(c: np.ndarray, values: bool = False, middle: bool = False):
    """(n, 3) unit eigenvectors of the smallest eigenvalue of symmetric (n, 3, 3) ``c``
    (with ``values``, also the (n,) eigenvalues; with ``middle`` as well, the
    (n,) middle eigenvalues after them).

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
    if middle:  # the three roots sum to the trace; the largest is at phi
        mid = np.maximum(3.0 * m - lam - (m + 2.0 * p * np.cos(phi)), 0.0)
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
    if middle:
        return out, np.maximum(lam, 0.0), mid
    return (out, np.maximum(lam, 0.0)) if values else out


def _plane_sums(q32: np.ndarray, rows: np.ndarray, idx: np.ndarray) -> tuple:
    """Per row: the sum of its neighbours' offsets from it (3 columns) and of their
    six products (xx, yy, zz, xy, xz, yz), float64; ``idx``: (len(rows), k)."""
    x, y, z = (q32[:, a].take(idx) - q32[rows, a, None] for a in range(3))
    s1 = [c.sum(axis=1, dtype=np.float64) for c in (x, y, z)]
    pairs = ((x, x), (y, y), (z, z), (x, y), (x, z), (y, z))
    s2 = [(c * d).sum(axis=1, dtype=np.float64) for c, d in pairs]
    return s1, s2


def _plane(s1: list, s2: list, k: int) -> tuple:
    """(normal, smallest variance, middle variance, mean offset, covariance) of the
    principal plane of ``k`` neighbours from their `_plane_sums`."""
    mean = np.stack(s1, axis=1) / k
    xx, yy, zz, xy, xz, yz = s2
    cov = np.empty((len(mean), 3, 3))
    cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = xx, yy, zz
    cov[:, 0, 1] = cov[:, 1, 0] = xy
    cov[:, 0, 2] = cov[:, 2, 0] = xz
    cov[:, 1, 2] = cov[:, 2, 1] = yz
    cov -= k * np.einsum("ni,nj->nij", mean, mean)
    nrm, lam, mid = smallest_eigenvectors(cov, values=True, middle=True)
    return nrm, lam, mid, mean, cov


def _lends(normals, lam, mean, cov, dist, k: int) -> np.ndarray:
    """(n,) bool: the point may lend, by its ``k`` nearest neighbours' plane."""
    ok = (np.einsum("nii->n", cov) > 0) & (np.abs(normals).sum(axis=1) > 0)
    # a point off its neighbours' plane (a stray beside a surface, which the
    # outlier filter cannot tell from it) lends nothing: its offset along the
    # normal against the neighbourhood's rms offset (``mean``: the neighbours'
    # mean offset from the point)
    off = np.abs(np.einsum("ni,ni->n", mean, normals))
    rms = np.sqrt(lam / k)
    ok &= off <= np.maximum(OFF_PLANE_RMS * rms, OFF_PLANE_FLOOR)
    # a stray the outlier filter kept lends nothing: its neighbours are far
    reach = dist[:, -1]
    ok &= reach <= LEND_REACH * np.median(reach)
    return ok


def local_normals(
    q: np.ndarray,
    k: int = NORMAL_K,
    threads: int = 1,
    scales: tuple = NORMAL_SCALES,
    turn: bool = False,
):
    """(n, 3) unit normals of the points' local planes and (n,) bool: defined (the
    neighbours are not all at one spot); with ``turn``, also the (n,)
    `normal_turn` of each point over its ``k`` nearest neighbours.

    A point's plane is the principal plane of its ``k`` nearest neighbours,
    unless that plane's normal is ill-defined (its smallest principal variance
    more than `AMBIGUOUS` of the middle one: on a thin wall sampled on both
    faces, both faces are in the neighbourhood); then of the ``s`` nearest
    for the ``s`` in ``scales`` (and ``k``) whose normal is best defined
    (the smallest such share).  ``k`` is also the scale of the stray tests.
    """
    from scipy.spatial import cKDTree

    n = len(q)
    k = min(k, n)
    if k < 4:
        return np.zeros((n, 3)), np.zeros(n, bool)
    tree = cKDTree(q)
    workers = max(1, int(threads))
    dist, idx = tree.query(q, k=k, workers=workers)
    q32 = q.astype(np.float32)  # offsets from the point itself: float32 loses nothing
    s1, s2 = _plane_sums(q32, np.arange(n), idx)
    normals, lam, mid, mean, cov = _plane(s1, s2, k)
    ok = _lends(normals, lam, mean, cov, dist, k)
    score = lam / np.maximum(mid, 1e-300)
    wider = tuple(sorted({min(int(s), n) for s in scales if s > k}))
    redo = np.flatnonzero(score > AMBIGUOUS)
    if wider and len(redo):
        _, far = tree.query(q[redo], k=wider[-1], workers=workers)
        t1, t2 = [c[redo] for c in s1], [c[redo] for c in s2]
        best = [score[redo], normals[redo]]
        done = k
        for s in wider:  # running sums: the neighbours k..s added to those before
            d1, d2 = _plane_sums(q32, redo, far[:, done:s])
            t1 = [a + b for a, b in zip(t1, d1, strict=True)]
            t2 = [a + b for a, b in zip(t2, d2, strict=True)]
            done = s
            nrm, la, mi, _, _ = _plane(t1, t2, s)
            sc = la / np.maximum(mi, 1e-300)
            take = sc < best[0]
            best[0][take], best[1][take] = sc[take], nrm[take]
        normals[redo] = best[1]
    if turn:
        return normals, ok, normal_turn(normals, idx, dist)
    return normals, ok


def normal_turn(normals: np.ndarray, idx: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(n,) how fast each point's normal turns among its neighbours: the angles
    to their (unoriented) normals over their distances, ``sum theta_j / sum d_j``
    for the neighbours ``idx`` (n, k) at ``dist`` (the first column, the point
    itself, is skipped).  A curvature estimate in 1 / (units of ``dist``): about
    ``1 / r`` on a sphere of radius ``r``, about 0 on a plane sampled on one
    face.  It reads the normals' scatter as curvature too: on a wall sampled on
    both faces every neighbourhood mixes the two, and a 3 px wall reads like a
    sphere of radius 0.75 (`tests/test_tangent.py`)."""
    c = np.abs(np.einsum("ni,nki->nk", normals, normals[idx[:, 1:]]))
    theta = np.arccos(np.minimum(c, 1.0))
    return theta.sum(axis=1) / np.maximum(dist[:, 1:].sum(axis=1), 1e-300)


def borrowed_pixels(
    lay,
    q: np.ndarray,
    normals: np.ndarray,
    ok: np.ndarray,
    R: int,
    band_spacings: float,
    shift_px: float | None = None,
    turn: np.ndarray | None = None,
) -> list[np.ndarray]:
    """For each slice of the layout ``lay``: the flat pixel indices of the points
    of its band outside its own slab, moved along their tangent planes onto the
    slice plane (only those that move at most ``shift_px``, or, given the
    points' `normal_turn` ``turn``, at most ``sqrt(2 TANGENT_CURVE_TOL_PX /
    turn)`` within ``[shift_px, TANGENT_SHIFT_MAX_PX]``)."""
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
    limit = np.full(len(rows), shift_px * p)
    if turn is not None:
        # a move s along the tangent plane lands s^2 kappa / 2 off the surface
        kappa = turn[rows] * p  # per pixel
        far = np.sqrt(2.0 * TANGENT_CURVE_TOL_PX / np.maximum(kappa, 1e-300))
        limit = np.clip(far, shift_px, max(shift_px, TANGENT_SHIFT_MAX_PX)) * p
    for k, alpha in enumerate(lay.positions):
        parts = []
        for r0, r1 in ((b0[k], s0[k]), (s1[k], b1[k])):  # the band outside the slab
            if r1 <= r0:
                continue
            dw = alpha - wl[r0:r1]
            keep = np.abs(dw) * slope[r0:r1] <= limit[r0:r1]
            if not keep.any():
                continue
            sel = np.flatnonzero(keep) + r0
            d = dw[keep]
            iu = pixel_index(qu[sel] + d * du_dw[sel], R)
            iv = pixel_index(qv[sel] + d * dv_dw[sel], R)
            parts.append(iu * R + iv)
        out.append(np.concatenate(parts) if parts else np.empty(0, np.int32))
    return out
