"""Contours fitted to the points: sub-pixel rings and compact control polygons (issue 14).

The traced contour of a solid mask lies on the pixel lattice (`mask_to_rings`
with no simplification): its vertices sit on pixel edges, half a pixel
outside the boundary points on average, and a sloped surface shows as steps.
`fit_rings` moves it to where the points of its own image are and stores it
as a short control polygon:

1. **resample and smooth.**  Each ring is resampled at ``STEP_PX`` along its
   arc length and smoothed by a circular Gaussian (``SMOOTH_PX``; where the
   solid is thick, ``THICK_SMOOTH_PX`` without shrinking, `_thick_smoothed`),
   which takes the staircase out; tangents and outward normals come from the smoothed
   curve (outer rings run counter-clockwise and holes clockwise, SPEC 2, so
   ``(t_v, -t_u)`` points out of the solid for both).
2. **offset along the normal to the points.**  For every sample, the points
   within ``reach`` (a few times the local point spacing) of it, weighted by a
   Gaussian of their distance along the tangent, give the normal offset of the
   boundary: a weighted least-squares line ``offset = a + b (w - alpha)`` in
   the slab coordinate ``w`` when the image is a slab (so a sloped surface's
   band of points gives its section *at the slice position*, ``a``), the
   weighted mean otherwise.  Two passes, each re-centred on the last estimate.
   Points farther than ``reach`` from the ring (inside the solid, or across a
   narrow gap) never pull it; a sample with no points near it keeps the
   raster's position.  The offsets are smoothed along the ring by normalized
   convolution (weights = the point support).
3. **corners.**  Where the smoothed curve turns by more than ``corner_deg``
   over a window of ``CORNER_WINDOW_PX`` on each side (a local maximum of the
   turning angle), the vertex is a corner: it is put at the intersection of
   the straight lines fitted to the fitted curve on its two sides, so the
   smoothing does not round CAD edges, and it is kept as a control vertex.
4. **control polygon.**  Douglas-Peucker with tolerance ``tol_px`` on each
   chain between corners.  The sheet of SPEC 2 evaluates the polygon itself
   (straight edges, corners rounded over ``delta``), so the tolerance bounds
   the distance between the polygon and the fitted curve; the caller chooses
   it as a fraction of the point spacing.  A chain along a thick part of the
   solid may take a coarser one (``thick_tol_px``, `_chain_tolerances`): at
   most half the solid's local half-thickness there and a tenth of its
   ring's radius, so a thin wall or a small ring keeps the fine one.

Everything is vectorized per ring (FFT smoothing at every scale from one
transform, one k-d tree query of all samples of a ring, every gap bridge and
corner line of a ring at once) and Douglas-Peucker runs on the chains of all
rings of an image together.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .simplify import polygon_keep

STEP_PX = 1.5  # resampling step along each ring, pixels (0.75 until issue 15 round 9: README)
SMOOTH_PX = 2.0  # Gaussian smoothing of the traced ring, pixels (sigma along the arc)
#: ... and where the solid is thick, this much (`_thick_smoothed`; 0: SMOOTH_PX everywhere)
THICK_SMOOTH_PX = 4.0
OFFSET_SMOOTH_PX = 2.0  # smoothing of the fitted offsets along the ring, pixels (at least)
OFFSET_SMOOTH_SPACINGS = 2.0  # ... and at least this many point spacings
CORNER_WINDOW_PX = 2.5  # half-window of the turning angle, pixels
#: a slice's rings are fitted to the points within this many slice spacings of
#: it (the slab itself holds those within gamma = 0.75 spacings)
FIT_SLAB_SPACINGS = 1.5
DELTA_PERCENTILE = 90.0  # auto delta covers the contour displacement of 90% of slice pairs
THIN_PX = 2  # parts thinner than 2 * THIN_PX + 1 px are "thin" (thin_area)
#: thin share of the slices' solid area from which the cap on delta starts to
#: fall, and where it reaches THIN_DELTA_PX (a 3 px band still reaches 1 there)
THIN_SHARE = (0.02, 0.06)
THIN_DELTA_PX = 1.5
TOL_SPACINGS = 1.0  # the control polygon's tolerance, in point spacings (at least)
#: the coarser tolerance of a chain where the solid is thick (``thick_tol_px``,
#: `_chain_tolerances`) is at most this fraction of the ring's equivalent radius
SIZE_FRAC = 0.1
THICK_FRAC = 0.5  # ... and of the local half-thickness of the solid along the chain
THICK_STEPS_PX = 8  # the half-thickness is probed 1 .. this many pixels inward
THICK_QUANTILE = 10.0  # a chain's half-thickness: this percentile over its samples
MIN_HALF_PX = 1.5  # the fit keeps at least this half-thickness of a thin part, px
#: ... and this much where the boundary's fitted line in w moves less than FLAT_SLOPE px
#: per px of w: a part the stack sees edge-on (the same section in the neighbouring
#: slices), whose 3 px band set each face 1.5 px off a wall sampled on one surface,
#: about F@0.5% of a furniture model's diagonal (README, issue 14 round 21)
MIN_HALF_FLAT_PX = 1.25
FLAT_SLOPE = 0.15
THICK_PROBE_PX = 4.0  # how deep along the inward normal the half-thickness is probed, px
NEIGHBOURS = 12  # points per sample considered (k-d tree query)
#: a fitted ring sample with no point within this many pixels has no support; runs
#: of them are bridged (`_bridge_gaps`)
BRIDGE_NEAR_PX = 2.0
BRIDGE_MAX_PX = 32.0  # the longest chord a bridge spans, pixels
LOCAL_PROBES = 16  # spacing probes whose median nearest-neighbour distance is the local spacing
#: the local spacing counts from this many times the image's median spacing on (below
#: it, the median itself: the spacing of an evenly sampled surface varies ~1.5x across
#: a slab with its slope, and the fit there stays what the median made it)
LOCAL_MARGIN = 1.5
#: points whose nearest neighbour gives an image's point spacing (2048 until issue 15 round 9:
#: README "Fewer spacing probes")
SPACING_QUERIES = 512
#: most points a slice's fit reads, per pixel of the raster's side R (an even subsample of
#: its band beyond: 6,144 at the default R = 256).  Denser is worse, not better: the
#: NEIGHBOURS nearest points of a ring sample then all lie on the near edge of the
#: band instead of across it, and the line in w no longer reads the section at the
#: slice (10^6 bunny points: F@0.5% 0.932 with every point, 0.976 with this cap;
#: README design notes, "The fit's point cap").  A cloud of ~10^5 points or fewer
#: is below it in every slice
SLAB_POINTS_PER_R = 24
VIEW_POINTS_PER_R = 240  # ... and a view's (61,440 at R = 256)


def fit_cap(R: int, view: bool = False) -> int:
    """The most points the fit of one image of an ``R x R`` raster reads."""
    return int(R) * (VIEW_POINTS_PER_R if view else SLAB_POINTS_PER_R)


def even_subsample(m: int, cap: int) -> np.ndarray:
    """Indices of an even subsample of ``m`` items, at most ``cap`` (all of them when
    ``m <= cap``): ``floor(i m / cap)``, in order."""
    if m <= cap:
        return np.arange(m)
    return (np.arange(cap) * (m / cap)).astype(np.int64)


def point_spacing(uv: np.ndarray) -> float:
    """Median nearest-neighbour distance of 2-D points (their units); 0 for < 2 points."""
    from scipy.spatial import cKDTree

    if len(uv) < 2:
        return 0.0
    d, _ = cKDTree(uv).query(uv, k=2)
    return float(np.median(d[:, 1]))


def _resample(ring: np.ndarray, step: float) -> np.ndarray:
    """A closed ring resampled at (about) ``step`` along its arc length."""
    closed = np.vstack([ring, ring[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    s = np.concatenate(([0.0], np.cumsum(seg)))
    total = s[-1]
    m = max(8, math.ceil(total / step))
    t = np.arange(m) * (total / m)
    return np.stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])], axis=1)


def _smooth_periodic(x: np.ndarray, sigma: float) -> np.ndarray:
    """Circular Gaussian smoothing along axis 0 (sigma in samples), by FFT."""
    if sigma <= 0:
        return x
    rows = np.ascontiguousarray(np.asarray(x).T)
    return _smooth_rows(rows, np.array([sigma], dtype=np.float64))[0].T


def _smooth_rows(rows: np.ndarray, sigmas: np.ndarray) -> np.ndarray:
    """`_smooth_periodic` along the last axis of ``rows`` (C-contiguous) at every one of
    ``sigmas`` (> 0): (len(sigmas),) + rows.shape.

    One forward transform for all of them, and the kernels and inverse
    transforms in one array each, along contiguous lines (the same operations
    per element as one smoothing at a time along axis 0, in fewer calls).
    """
    m = rows.shape[-1]
    f = np.fft.rfftfreq(m)
    g = np.exp(-2.0 * (math.pi * sigmas[:, None] * f) ** 2)
    spec = np.fft.rfft(rows, axis=-1)
    g = g.reshape((len(sigmas),) + (1,) * (rows.ndim - 1) + (len(f),))
    return np.fft.irfft(spec[None] * g, n=m, axis=-1)


def _circular_pad(x: np.ndarray, k: int) -> np.ndarray:
    """``x`` (a closed ring's samples, axis 0) with ``k`` samples of each end wrapped
    around: entry ``i + k`` is ``x[i]``, for ``-k <= i < len(x) + k`` (``k <= len(x)``)."""
    return np.concatenate((x[len(x) - k :], x, x[:k]))


def _frame(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents (central differences) and normals ``(t_v, -t_u)`` of a closed ring's
    samples: the normals point out of the solid (outer rings run counter-clockwise,
    holes clockwise)."""
    sp = _circular_pad(c, 1)
    tan = sp[2:] - sp[:-2]
    tan /= np.maximum(np.hypot(tan[:, 0], tan[:, 1]), 1e-12)[:, None]
    return tan, np.stack([tan[:, 1], -tan[:, 0]], axis=1)


def _turning(c: np.ndarray, k: int) -> np.ndarray:
    """Turning angle (radians, signed: > 0 turns left) between the chords c[i-k]->c[i]->c[i+k]."""
    p = _circular_pad(c, k)
    a = c - p[: len(c)]
    b = p[2 * k :] - c
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    dot = (a * b).sum(axis=1)
    return np.arctan2(cross, dot)


def _dot2(dx: np.ndarray, dy: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``(d * u[:, None, :]).sum(axis=2)`` for ``d = stack([dx, dy], axis=2)`` ((m, k) each,
    ``u`` (m, 2)), without the slow reduction over an axis of two: the same sum, and
    ``+ 0.0`` makes a zero +0 as that reduction does (-0 + -0 is -0 on its own)."""
    return dx * u[:, 0, None] + dy * u[:, 1, None] + 0.0


def _line_fits(p: np.ndarray):
    """(centroids, unit directions) of the total-least-squares lines through each
    (n, 2) point set of ``p`` (k, n, 2): the same per set as one SVD at a time."""
    c = p.mean(axis=1)
    _, _, vt = np.linalg.svd(p - c[:, None, :], full_matrices=False)
    return c, vt[:, 0]


def _intersect(c0, d0, c1, d1):
    den = d0[0] * d1[1] - d0[1] * d1[0]
    if abs(den) < 1e-3:
        return None
    t = ((c1[0] - c0[0]) * d1[1] - (c1[1] - c0[1]) * d1[0]) / den
    return c0 + t * d0


def fit_ring(
    ring: np.ndarray,
    tree,
    pts: np.ndarray,
    w: np.ndarray | None,
    *,
    reach: float,
    sigma_t: float,
    smooth: float,
    corner_deg: float,
    outer: bool = False,
    depth=None,
    bridge: bool = True,
    gamma: float = 0.0,
) -> tuple[np.ndarray, list[int], list[np.ndarray]]:
    """One dense ring (pixel units) -> its fitted curve (m, 2), the indices of its corners,
    and the chains of curve indices between them that `fit_rings` reduces to the
    control polygon (all rings of an image together).

    ``depth``: callable (k, 2) pixel positions -> distance (px) to the
    outside of the solid, or None; with it, the ring never moves inward by
    more than the solid's local half-thickness minus ``MIN_HALF_PX`` (a thin
    part keeps its width: `fit_rings`; `MIN_HALF_FLAT_PX` in a slice where the
    part does not move across the slices).

    ``tree``: k-d tree of ``pts`` (pixel units) or None (no points: smoothing only);
    ``w``: the points' slab coordinate relative to the slice (pixels), or None.
    ``gamma``: a slice's slab half-width in spacings (`Params.gamma`); above 0.5,
    with ``w`` and ``depth``, a thin part that moves across the slices keeps its
    raster footprint (`_footprint`); 0: off.
    """
    c = _resample(ring, STEP_PX)
    m = len(c)
    s = _smooth_periodic(c, SMOOTH_PX / STEP_PX)
    kw = max(2, round(CORNER_WINDOW_PX / STEP_PX))
    # corners are read on the fine smoothing (the coarse one would round them off)
    turn = np.abs(_turning(s, kw))
    if depth is not None and THICK_SMOOTH_PX > SMOOTH_PX and m > 6 * kw:
        s = _thick_smoothed(c, s, depth, turn > math.radians(corner_deg))
    tan, nrm = _frame(s)
    fitted = s
    bridged = None
    if tree is not None and len(pts):
        k = min(NEIGHBOURS, len(pts))
        if callable(reach):  # the point spacing where each sample is (`fit_rings`)
            reach, sigma_t, smooth = reach(s)
        reach = np.broadcast_to(np.asarray(reach, dtype=np.float64), (m,))
        sigma_t = np.broadcast_to(np.asarray(sigma_t, dtype=np.float64), (m,))
        # one query (reach widened by the largest offset a pass may add), two passes
        dist, idx = tree.query(s, k=k, distance_upper_bound=2.0 * float(reach.max()))
        near = dist < 2.0 * reach[:, None]
        idx = np.where(near, idx, 0)
        dx = pts[:, 0][idx] - s[:, 0, None]
        dy = pts[:, 1][idx] - s[:, 1, None]
        o0 = _dot2(dx, dy, nrm)
        t = _dot2(dx, dy, tan)
        gt = np.where(near, np.exp(-0.5 * (t / sigma_t[:, None]) ** 2), 0.0)
        x = np.where(near, w[idx], 0.0) if w is not None else None
        off = np.zeros(m)
        b = None  # the edge's slope against w (slices), for `_footprint`
        for _ in range(2):
            o = o0 - off[:, None]
            g = np.where(np.abs(o) < reach[:, None], gt, 0.0)
            sw = g.sum(axis=1)
            sy = (g * o).sum(axis=1)
            a = sy / np.maximum(sw, 1e-12)
            if outer:  # a silhouette: where the outermost of the nearby points is
                a = np.where(g > 0.1, o, -np.inf).max(axis=1)
                a = np.where(np.isfinite(a), a, 0.0)
            elif x is not None:
                gx = g * x
                sx = gx.sum(axis=1)
                sxx = (gx * x).sum(axis=1)
                sxy = (gx * o).sum(axis=1)
                var = sw * sxx - sx * sx
                # ridge on the slope: a narrow spread of w falls back to the mean
                lam = sw * sw * 0.25
                b = (sw * sxy - sx * sy) / np.maximum(var + lam, 1e-12)
                a = (sy - b * sx) / np.maximum(sw, 1e-12)
            a = np.clip(a, -reach, reach)
            off = off + _spread_offsets(sw, a, smooth)
        if depth is not None:
            # local half-thickness: the deepest point of the solid along the inward
            # normal, where the ring moves inward (elsewhere the limit, <= 0, is moot)
            inward = np.flatnonzero(~(off > 0.0))
            steps = np.arange(0.5, THICK_PROBE_PX + 1e-9, 0.5)
            half = _deepest(depth, s[inward], nrm[inward], steps)
            raw = off
            # (a pixel centre at EDT d lies d - 0.5 px inside the traced boundary)
            off = off.copy()
            floor = MIN_HALF_PX  # (a slice, with its slopes b: lower where edge-on)
            if b is not None:
                floor = np.where(np.abs(b[inward]) < FLAT_SLOPE, MIN_HALF_FLAT_PX, MIN_HALF_PX)
            off[inward] = np.maximum(off[inward], -np.maximum(half - 0.5 - floor, 0.0))
            if gamma > 0.5 and b is not None and FOOTPRINT_MOVE_PX > 0:
                near = np.zeros(m)
                near[inward] = half  # the depth over the first THICK_PROBE_PX, probed
                off = _footprint(depth, s, nrm, raw, off, b, gamma, smooth, near)
        fitted = s + off[:, None] * nrm
        if bridge:
            near_pt, _ = tree.query(fitted, k=1, distance_upper_bound=BRIDGE_NEAR_PX)
            fitted, bridged = _bridge_gaps(fitted, np.isfinite(near_pt))
    # corners: local maxima of |turning| above the threshold
    thr = math.radians(corner_deg)
    corners = []
    if m > 6 * kw:
        cand = np.flatnonzero(turn > thr)
        if len(cand):
            padded = _circular_pad(turn, kw)
            win = sliding_window_view(padded, 2 * kw + 1).max(axis=1)  # local max over +-kw
            cand = cand[turn[cand] >= win[cand]]
            if bridged is not None:  # a gap's mouth is no corner: the bridge took it out
                cand = cand[~bridged[cand]]
            last = -(10**9)
            for i in cand:  # plateaus: one corner per run
                if i - last > kw:
                    corners.append(int(i))
                    last = i
            if len(corners) > 1 and corners[-1] - corners[0] > m - kw:
                corners.pop()
    fitted = _snap_corners(fitted.copy(), corners, kw)
    # control polygon: Douglas-Peucker on the chains between corners
    if not corners:
        far = int(np.argmax(np.hypot(*(fitted - fitted[0]).T)))
        cuts = [0, far] if far > 0 else [0]
    else:
        cuts = sorted(corners)
    chains = []
    for j, i0 in enumerate(cuts):
        i1 = cuts[(j + 1) % len(cuts)]
        if i1 <= i0:
            i1 += m
        chains.append(np.arange(i0, i1 + 1) % m)
    return fitted, corners, chains


#: `_footprint`: only samples that the fit moves inward by more than this are looked at, px
FOOTPRINT_MOVE_PX = 1.0
#: ... and the part's depth is probed this far along the inward normal, px
FOOTPRINT_PROBE_PX = 16.0
#: ... and both edges of a moving strip have fitted slopes of at least this, px per px of w
FOOTPRINT_SLOPE = 0.2


def _footprint(depth, s, nrm, raw, off, slope, gamma: float, smooth, near) -> np.ndarray:
    """The fitted offsets ``off`` (m,), with a thin part that moves faster than its
    own thickness from one slice to the next left on its raster footprint.

    PSPS blends two sheets into a solid between their slices only where their
    parts overlap.  A panel nearly parallel to the slices (a chair's back, in
    the slices across it) is in each slab a strip whose section at the slice
    is a few px wide and moves by more than that from one slice to the next:
    the strips of neighbouring slices do not meet, and the field dips under
    0.5 between them (stripes across the panel).  The slab's raster is the
    part's footprint over ``+-gamma`` spacings, and the fit moves its edge in
    to the section by ``-raw`` px: the edge moves ``-raw / gamma`` px per
    spacing.  Where the section is thinner than that (twice the part's depth
    from the raster edge, less the move) and the part moves across the
    slices (the fitted slopes ``slope`` of the edge and of the edge across
    the part, against w, have opposite signs and at least `FOOTPRINT_SLOPE`:
    both edges shift the same way), the edge stays where the raster put it:
    the footprints of neighbouring slices overlap by ``2 gamma - 1``
    spacings, so their blend stays above 0.5 between them (the footprint
    over half a spacing would only meet its neighbour's, at 0.5).  A part
    whose two edges move in together (the tip of a thick part, a cylinder
    cut near its top) is lofted as fitted.  The switch is smoothed along the
    ring.  ``near``: the depth probed 0.5 .. `THICK_PROBE_PX` px in (the
    thin-part guard's, for every sample moved in), which the probe here
    continues from.
    """
    move = -raw
    # (the slope test below needs |slope| >= FOOTPRINT_SLOPE here too: checked first)
    cand = np.flatnonzero((move > FOOTPRINT_MOVE_PX) & (np.abs(slope) >= FOOTPRINT_SLOPE))
    if len(cand) == 0:
        return off
    # thinner than the move per spacing: 2 (half - 0.5 - move) < move / gamma, i.e. the
    # depth (the largest over the probes) stays under `top`; a part that reaches it at
    # the probe nearest to it is not (most samples: one probe instead of all of them)
    top = 0.5 + move[cand] * (1.0 + 0.5 / gamma)
    # (the guard's probes already reach it, or the one nearest to it does: not thin)
    under = near[cand] < top
    cand, top = cand[under], top[under]
    if len(cand) == 0:
        return off
    first = np.clip(np.round(2.0 * top) / 2.0, 0.5, FOOTPRINT_PROBE_PX)
    under = depth(s[cand] - first[:, None] * nrm[cand]) < top
    cand, top = cand[under], top[under]
    if len(cand) == 0:
        return off
    # the steps past the guard's (the same 0.5 px grid)
    steps = np.arange(THICK_PROBE_PX + 0.5, FOOTPRINT_PROBE_PX + 1e-9, 0.5)
    half = np.maximum(near[cand], _deepest(depth, s[cand], nrm[cand], steps))
    fast = half < top
    if not fast.any():
        return off
    # a panel's two edges shift the same way: along their opposite normals their
    # offsets change with w in opposite senses (a tip narrows: the same sense)
    cand, half = cand[fast], half[fast]
    from scipy.spatial import cKDTree

    across = s[cand] - (2.0 * half - 0.5)[:, None] * nrm[cand]
    _, j = cKDTree(s).query(across, k=1)
    bi, bj = slope[cand], slope[j]
    fast = (bi * bj < 0.0) & (np.minimum(np.abs(bi), np.abs(bj)) >= FOOTPRINT_SLOPE)
    if not fast.any():
        return off
    cand = cand[fast]
    wgt = np.zeros(len(s))
    wgt[cand] = 1.0
    # smoothed like the offsets (x 1.05: the smoothing's regulariser leaves a long run
    # of ones at 0.96)
    wgt = np.clip(_spread_offsets(np.ones(len(s)), wgt, smooth) * 1.05, 0.0, 1.0)
    return off + wgt * (np.maximum(off, 0.0) - off)


def _deepest(depth, xy: np.ndarray, nrm: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """(m,) the largest ``depth`` (`fit_rings`' distance to the outside of the solid) at
    ``steps`` px along the inward normal (``-nrm``) of each of the ``xy`` (m, 2)."""
    probe = xy[:, None, :] - steps[None, :, None] * nrm[:, None, :]
    return depth(probe.reshape(-1, 2)).reshape(len(xy), len(steps)).max(axis=1)


def _thick_smoothed(c: np.ndarray, s: np.ndarray, depth, sharp: np.ndarray) -> np.ndarray:
    """The traced ring ``c`` (samples every `STEP_PX`) smoothed at `THICK_SMOOTH_PX` where the
    solid behind it is thick, at `SMOOTH_PX` (``s``) elsewhere.

    The fit moves each sample of the smoothed ring along its normal by an
    offset that is itself smoothed along the ring (`_spread_offsets`), so the
    fitted curve keeps the smoothed ring's detail finer than that smoothing:
    what a 2 px smoothing leaves of the raster's pixel steps.  Where the
    solid is thick (its depth, probed along the inward normal, reaches
    ``2 * THICK_SMOOTH_PX``) the ring is smoothed at `THICK_SMOOTH_PX` instead,
    without shrinking: one Gaussian pass ``g`` and the correction ``2 g - g(g)``
    (a circle of radius r then moves by O(sigma^4 / r^3), not sigma^2 / (2 r)).
    The weight ramps from 0 at a depth of `THICK_SMOOTH_PX` to 1 at twice
    that, is set to 0 within ``2 * THICK_SMOOTH_PX`` of a sample whose turning
    passes the corner angle (``sharp``: corners stay sharp) and is then
    smoothed along the ring at the same scale (a corner keeps all but a few
    per cent of its fine smoothing).  Thin parts and small rings keep the fine
    smoothing.
    """
    sg = THICK_SMOOTH_PX / STEP_PX
    _, nrm = _frame(s)
    steps = np.arange(1.0, 2.0 * THICK_SMOOTH_PX + 1.0 + 1e-9)
    # the deepest step first: where it reaches 2 * THICK_SMOOTH_PX the weight is 1
    # whatever the others give, so only the other samples probe every step
    half = _deepest(depth, s, nrm, steps[-1:])
    rest = np.flatnonzero(half < 2.0 * THICK_SMOOTH_PX)
    if len(rest):
        half[rest] = np.maximum(half[rest], _deepest(depth, s[rest], nrm[rest], steps[:-1]))
    wgt = np.clip(half / THICK_SMOOTH_PX - 1.0, 0.0, 1.0)
    if sharp.any():
        g = round(2.0 * sg)
        wgt[sliding_window_view(_circular_pad(sharp, g), 2 * g + 1).any(axis=1)] = 0.0
    if not wgt.any():
        return s
    # the weight and the ring's first pass in one transform (the same values as one by one)
    first = _smooth_rows(np.stack([c[:, 0], c[:, 1], wgt]), np.array([sg]))[0]
    wgt = np.clip(first[2], 0.0, 1.0)
    coarse = first[:2].T
    coarse = 2.0 * coarse - _smooth_periodic(coarse, sg)
    return s + wgt[:, None] * (coarse - s)


def _snap_corners(fitted: np.ndarray, corners: list[int], kw: int) -> np.ndarray:
    """``fitted`` with each corner, in order, put at the intersection of the lines fitted
    to the curve on its two sides (``kw`` to ``4 kw`` samples away), if that is near.

    The line fits of all corners are one batched SVD on the curve as it is; a
    corner whose window holds a corner moved before it refits on the moved
    curve, as one corner after another would.
    """
    if not corners:
        return fitted
    m = len(fitted)
    ci = np.asarray(corners)
    side = np.arange(kw, 4 * kw + 1)
    win = np.concatenate(((ci[:, None] - side[::-1]) % m, (ci[:, None] + side) % m))
    cen, dirs = _line_fits(fitted[win])
    nc = len(ci)
    moved: list[int] = []
    for n, i in enumerate(corners):
        c0, d0, c1, d1 = cen[n], dirs[n], cen[nc + n], dirs[nc + n]
        if any(kw <= (i - j) % m <= 4 * kw or kw <= (j - i) % m <= 4 * kw for j in moved):
            (c0, c1), (d0, d1) = _line_fits(fitted[win[[n, nc + n]]])
        x = _intersect(c0, d0, c1, d1)
        if x is not None and np.hypot(*(x - fitted[i])) < 3.0 * kw * STEP_PX:
            fitted[i] = x
            moved.append(i)
    return fitted


def _local_spacing(probe: np.ndarray, nn: np.ndarray, spacing: float):
    """The point spacing around any position: a callable (m, 2) -> (m,) pixels.

    ``probe``: the points whose nearest-neighbour distance ``nn`` was measured
    (the image's even subsample, `SPACING_QUERIES`); the spacing at a position
    is the median ``nn`` of its `LOCAL_PROBES` nearest probes, and never below
    the image's median ``spacing`` (a denser part keeps the global smoothing:
    the fit where points are dense is what it always was, only a sparse part
    reaches and smooths farther, as its own spacing needs).
    """
    from scipy.spatial import cKDTree

    ptree = cKDTree(probe)

    def at(xy: np.ndarray) -> np.ndarray:
        _, j = ptree.query(xy, k=LOCAL_PROBES)
        return np.maximum(_row_median(nn[j]) / LOCAL_MARGIN, spacing)

    return at


def _row_median(x: np.ndarray) -> np.ndarray:
    """``np.median(x, axis=1)`` of a small (n, k) array, from one sort (the same values: the
    middle one, or the mean of the middle two, as the median's partition gives them)."""
    v = np.sort(x, axis=1)
    h = x.shape[1] // 2
    return v[:, h] if x.shape[1] % 2 else (v[:, h - 1] + v[:, h]) / 2.0


def _bridge_gaps(c: np.ndarray, supported: np.ndarray):
    """The fitted ring ``c`` (m, 2) with its unsupported stretches bridged; and the mask
    of samples the bridges moved (widened by `CORNER_WINDOW_PX`), or None.

    Between two boundary points farther apart than the closing could span,
    the raster's contour dips into the solid (a scallop, up to several px
    deep where the cloud is sparse), and no point pulls it out: the samples
    there have no support (``supported`` False).  Each such run of samples,
    with a chord between its two supported ends of at most `BRIDGE_MAX_PX`,
    is replaced by the cubic Hermite curve between those ends whose tangents
    are the ring's own directions just outside the run, if that curve lies
    outside the dip on average (a scallop; never pulled inward).
    """
    m = len(c)
    if supported.all() or not supported.any():
        return c, None
    # runs of unsupported samples, circularly: start at a supported sample
    first = int(np.flatnonzero(supported)[0])
    order = (np.arange(m) + first) % m
    sup = supported[order]
    edges = np.flatnonzero(np.diff(sup.astype(np.int8)))
    runs = len(edges) // 2
    a, b = edges[0 : 2 * runs : 2], edges[1 : 2 * runs : 2]
    i0, i1 = order[a], order[b + 1]  # the supported ends around each run
    n = b - a + 1  # samples from i0 to i1 inclusive, minus one
    e = c[i1] - c[i0]
    chord = np.hypot(e[:, 0], e[:, 1])
    ok = (n >= 3) & (chord >= 1e-9) & (chord <= BRIDGE_MAX_PX)
    if not ok.any():
        return c, None
    i0, i1, n, e, chord = i0[ok], i1[ok], n[ok], e[ok], chord[ok]
    p0, p1 = c[i0], c[i1]
    # the directions from half a chord back: the last px before a gap already
    # turn into the dip
    kk = max(2, round(3.0 / STEP_PX))  # tangent chords of ~3 px
    k2 = np.maximum(kk, np.rint(0.5 * chord / STEP_PX).astype(np.int64))
    d0 = c[i0] - c[(i0 - k2) % m]
    d1 = c[(i1 + k2) % m] - c[i1]
    d0 = d0 / np.maximum(np.hypot(d0[:, 0], d0[:, 1]), 1e-12)[:, None] * chord[:, None]
    d1 = d1 / np.maximum(np.hypot(d1[:, 0], d1[:, 1]), 1e-12)[:, None] * chord[:, None]
    # every run's interior samples in one array: run r's j-th at t = j / n_r
    run = np.repeat(np.arange(len(n)), n - 1)
    j = _ranges(np.ones_like(n), n - 1)
    t = (j / n[run])[:, None]
    h00, h10 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t
    h01, h11 = -2 * t**3 + 3 * t**2, t**3 - t**2
    curve = h00 * p0[run] + h10 * d0[run] + h01 * p1[run] + h11 * d1[run]
    idx = (i0[run] + j) % m
    # outward = right of the direction of travel (CCW outer rings, CW holes)
    e = e / chord[:, None]
    nout = np.stack([e[:, 1], -e[:, 0]], axis=1)
    dip = _mean_positive(curve - c[idx], nout, n - 1)
    if not dip.any():
        return c, None
    sel = dip[run]
    out = c.copy()
    out[idx[sel]] = curve[sel]
    moved = np.zeros(m, bool)
    kwc = kw_corner()
    moved[_ranges(i0[dip] - kwc, n[dip] + 2 * kwc + 1) % m] = True
    return out, moved


def _ranges(start: np.ndarray, count: np.ndarray) -> np.ndarray:
    """``concatenate([arange(s, s + c) for s, c in zip(start, count)])`` (counts >= 0)."""
    end = np.cumsum(count)
    return np.arange(end[-1] if len(end) else 0) + np.repeat(start - (end - count), count)


def _mean_positive(v: np.ndarray, nrm: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Per run of ``count`` consecutive rows of ``v`` (runs in order, counts > 0): is the
    mean of ``v @ nrm[run]`` over the run > 0, decided exactly as
    ``float((v[run] @ nrm[run]).mean()) > 0.0`` one run at a time decides it.

    The sums are vectorized; a run whose sum is within rounding of 0 (where the
    order of the operations could flip its sign) is decided the slow way.
    """
    run = np.repeat(np.arange(len(count)), count)
    q0, q1 = v[:, 0] * nrm[run, 0], v[:, 1] * nrm[run, 1]
    starts = np.cumsum(count) - count
    total = np.add.reduceat(q0 + q1, starts)
    size = np.add.reduceat(np.abs(q0) + np.abs(q1), starts)
    out = total > 0.0
    for r in np.flatnonzero(np.abs(total) <= 1e-9 * size):
        rows = v[starts[r] : starts[r] + count[r]].copy()
        out[r] = float((rows @ nrm[r]).mean()) > 0.0
    return out


def kw_corner() -> int:
    """The corner window in samples (`CORNER_WINDOW_PX`)."""
    return max(2, round(CORNER_WINDOW_PX / STEP_PX))


def _spread_offsets(sw: np.ndarray, a: np.ndarray, smooth) -> np.ndarray:
    """Offsets ``a`` (weights ``sw``) smoothed along the ring by normalized convolution.

    Two scales, ``smooth`` and 4x (pixels, sigma along the arc): samples with
    few points borrow the offset of their neighbours; none at all (far from
    every point) -> offset 0 (the raster's position).  ``smooth`` may vary
    along the ring (one value per sample, from the local point spacing): the
    result is interpolated, in log sigma, between the smoothings at the
    scales ``smooth.min() * sqrt(2)^j`` that bracket each sample's value.
    """
    smooth = np.asarray(smooth, dtype=np.float64)
    lo, hi = float(smooth.min()), float(smooth.max())
    steps = math.ceil(2.0 * math.log2(hi / lo)) if hi > lo * 1.0001 else 0  # sqrt(2) apart
    sigma = [lo * 2.0 ** (j / 2.0) for j in range(steps + 1)]
    # every level's narrow and wide (4x) smoothing from one transform; a wide one that
    # is another level's narrow one (the same float) is made once
    keys = [q / STEP_PX for sg in sigma for q in (sg, 4.0 * sg)]
    uniq = sorted(set(keys))
    sm = _smooth_rows(np.stack([sw * a, sw]), np.array(uniq))
    pick = np.searchsorted(uniq, keys)
    num, wide = sm[pick[0::2]], sm[pick[1::2]]
    levels = (num[:, 0] + 0.1 * wide[:, 0]) / (num[:, 1] + 0.1 * wide[:, 1] + 0.05)
    if not steps:
        return levels[0]
    pos = np.minimum(2.0 * np.log2(smooth / lo), steps)
    j0 = np.minimum(np.floor(pos).astype(np.int64), steps - 1)
    f = pos - j0
    cols = np.arange(len(sw))
    return (1.0 - f) * levels[j0, cols] + f * levels[j0 + 1, cols]


def _balance_chords(curve: np.ndarray, at: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """Move the control vertices along their bisectors so each edge passes through its arc.

    Douglas-Peucker keeps vertices *on* the curve, so every edge is a chord
    on the inner side of a convex arc (and outer of a concave one): a bias of
    about a third of the tolerance.  Each edge's mean signed offset from the
    dense samples it replaced is split onto its two vertices (averaged over
    the two edges of a vertex); vertices at a corner's position (``fixed``,
    (c, 2)) stay where they are.

    ``at``: the curve samples Douglas-Peucker kept, in ring order; the control
    polygon is ``curve[at]``.
    """
    poly = curve[at]
    k = len(poly)
    # each dense sample belongs to the edge of the vertex before it: the vertex's own
    # sample, the nearest one -- unless the curve repeats a vertex's exact position,
    # where the nearest is the k-d tree's choice
    same = (curve[:, None, 0] == poly[None, :, 0]) & (curve[:, None, 1] == poly[None, :, 1])
    if (same.sum(axis=0) > 1).any():
        from scipy.spatial import cKDTree

        _, at = cKDTree(curve).query(poly)
    order = np.argsort(at, kind="stable")
    poly, at = poly[order], at[order]
    m = len(curve)
    seg = np.searchsorted(at, np.arange(m), side="right") - 1  # -1 -> last edge (wraps)
    seg %= k
    a, b = poly[seg], poly[(seg + 1) % k]
    e = b - a
    ln = np.maximum(np.hypot(e[:, 0], e[:, 1]), 1e-12)
    nrm = np.stack([e[:, 1], -e[:, 0]], axis=1) / ln[:, None]  # outward (CCW rings)
    dev = ((curve - a) * nrm).sum(axis=1)
    cnt = np.bincount(seg, minlength=k)
    mean = np.bincount(seg, weights=dev, minlength=k) / np.maximum(cnt, 1)
    e_all = np.concatenate((poly[1:], poly[:1])) - poly
    ln_all = np.maximum(np.hypot(e_all[:, 0], e_all[:, 1]), 1e-12)
    n_all = np.stack([e_all[:, 1], -e_all[:, 0]], axis=1) / ln_all[:, None]
    # vertex i touches edges i-1 and i; its shift is the mean of their offsets along each normal
    on = mean[:, None] * n_all
    shift = 0.5 * (on + np.concatenate((on[-1:], on[:-1])))
    pin = ((poly[:, None, :] == fixed[None]).all(axis=2)).any(axis=1)
    shift[pin] = 0.0
    return poly + shift


def fit_rings(
    rings: list[np.ndarray],
    uv: np.ndarray | None,
    *,
    pixel: float,
    w: np.ndarray | None = None,
    tol_px: float = 0.5,
    thick_tol_px: float = 0.0,
    corner_deg: float = 75.0,
    reach_px: float | None = None,
    min_area_px: float = 1.0,
    outer: bool = False,
    solid: np.ndarray | None = None,
    solid_offset: tuple[int, int] = (0, 0),
    local: bool = True,
    gamma: float = 0.0,
) -> list[np.ndarray]:
    """Dense traced rings (plane coordinates) -> control polygons fitted to the points ``uv``.

    Parameters
    ----------
    rings : list of (m, 2) float
        Oriented rings from `mask_to_rings` with ``simplify_px=0``.
    uv : (p, 2) float or None
        The image's points in the same plane coordinates (None or empty: the
        rings are only smoothed and simplified).
    pixel : float
        Pixel size ``2 / R`` (the fit works in pixel units).
    w : (p,) float, optional
        For a slab: each point's coordinate along the stacking axis minus the
        slice position (plane units); the fit then reads the boundary at w = 0.
    tol_px : float
        Douglas-Peucker tolerance of the control polygon, pixels (at least one
        point spacing is used).
    thick_tol_px : float
        A coarser tolerance for the chains that describe a thick part of the
        solid (`_chain_tolerances`: at most half the local half-thickness and
        `SIZE_FRAC` of the ring's radius, never below the fine one); 0 or
        anything at most the fine tolerance: the fine one everywhere.
    corner_deg : float
        Turning angle (over +-`CORNER_WINDOW_PX`) above which a vertex is a corner.
    reach_px : float, optional
        Points farther than this from the ring do not pull it (default: 2.5
        point spacings, at least 2 px, at most 8 px).
    outer : bool
        A silhouette (a view): the boundary goes through the outermost nearby
        points instead of their weighted line (most of a view's points lie
        inside it).
    solid : (h, w) bool, optional
        The solid mask the rings were traced from (a crop of the R x R raster
        whose first pixel is ``solid_offset``): thin parts keep their width
        (the ring moves inward by at most the local half-thickness minus
        ``MIN_HALF_PX``, or `MIN_HALF_FLAT_PX` where a slab sees the part
        edge-on), so a panel that observation thickened to 3 px is not
        pulled back onto its single line of points.
    local : bool
        The reach, the tangential weight and the offset smoothing follow the
        point spacing *where each ring sample is* (`_local_spacing`: never
        below the image's median spacing) instead of that median alone
        (`Params.fit_spacing`).
    gamma : float
        For a slab (with ``w`` and ``solid``): its half-width in slice spacings
        (`Params.gamma`). Above 0.5, a thin part that moves across the slices
        faster than its own thickness keeps the raster's footprint instead of
        its section (`_footprint`: the PSPS blend needs neighbouring sheets
        that overlap); 0 (the default): every edge is fitted to the section.

    Returns
    -------
    list of (k, 2) float64, same orientation as the input.
    """
    from scipy.spatial import cKDTree

    from ..rings import signed_area

    tree, pts, wp = None, None, None
    spacing = 1.0
    local_spacing = None
    if uv is not None and len(uv) > (cap := fit_cap(round(2.0 / pixel), outer)):
        # a dense image: an even subsample (every k-th point; `fit_cap`).  The
        # pipeline gathers that subsample itself (`observe_cloud`), so this only
        # acts for a caller that passes every point.
        keep = even_subsample(len(uv), cap)
        uv = uv[keep]
        w = None if w is None else w[keep]
    if uv is not None and len(uv) >= 3:
        pts = np.asarray(uv, dtype=np.float64) / pixel
        # the unbalanced tree builds faster (~2x for a view of 10^5 points, 1.5x for a
        # slab of 6,000) and queries about as fast: the same exact neighbours
        tree = cKDTree(pts, balanced_tree=False, compact_nodes=False)
        # the median nearest-neighbour distance of at most ~SPACING_QUERIES points
        # (every k-th): the median of all of them to well under 1% (a 100k-point view:
        # 0.3 s of queries -> 6 ms)
        probe = pts[:: max(1, len(pts) // SPACING_QUERIES)]
        d, _ = tree.query(probe, k=2)
        spacing = float(np.median(d[:, 1]))
        wp = None if w is None else np.asarray(w, dtype=np.float64) / pixel
        if local and len(probe) > LOCAL_PROBES:
            local_spacing = _local_spacing(probe, d[:, 1], spacing)
    # the control polygon's tolerance: at least tol_px, and at least a fraction
    # of the point spacing (the fitted curve is not known better than that)
    tol = max(tol_px, TOL_SPACINGS * spacing)
    reach = reach_px if reach_px is not None else float(np.clip(2.5 * spacing, 2.0, 8.0))
    sigma_t = float(np.clip(spacing, 1.0, 4.0))
    smooth = max(OFFSET_SMOOTH_PX, OFFSET_SMOOTH_SPACINGS * spacing)
    if local_spacing is not None and reach_px is None:

        def reach(samples):  # (m, 2) ring samples -> their reach, sigma_t, smoothing
            sp = local_spacing(samples)
            return (
                np.clip(2.5 * sp, 2.0, 8.0),
                np.clip(sp, 1.0, 4.0),
                np.maximum(OFFSET_SMOOTH_PX, OFFSET_SMOOTH_SPACINGS * sp),
            )

    depth = None
    if solid is not None:
        from scipy import ndimage

        from .solidify import sq_edt

        # the same distances as ndimage.distance_transform_edt (square roots of the
        # exact squared integers), from the faster transform when installed
        dist = np.sqrt(sq_edt(np.pad(np.asarray(solid, bool), 1)))
        # crop pixel (i, j) has its centre at -1/pixel + offset + i + 0.5 (pixel
        # units); the pad shifts indices by one
        o0 = -1.0 / pixel + np.asarray(solid_offset, dtype=np.float64) + 0.5 - 1.0

        def depth(xy):
            ij = (xy - o0).T
            return ndimage.map_coordinates(dist, ij, order=1, mode="constant", cval=0.0)

    rings = [np.asarray(r, dtype=np.float64) / pixel for r in rings]
    fits = [
        fit_ring(
            r,
            tree,
            pts,
            wp,
            reach=reach,
            sigma_t=sigma_t,
            smooth=smooth,
            corner_deg=corner_deg,
            outer=outer,
            depth=depth,
            gamma=gamma if w is not None else 0.0,
        )
        for r in rings
    ]
    # Douglas-Peucker on every chain of every ring at once (one pass per level)
    chain_tol = tol
    if thick_tol_px > tol:
        chain_tol = _chain_tolerances(fits, thick_tol_px, tol, depth)
    keep = iter(polygon_keep([f[ch] for f, _, chains in fits for ch in chains], chain_tol))
    out = []
    for r, (fitted, corners, chains) in zip(rings, fits, strict=True):
        at = np.concatenate([ch[next(keep)][:-1] for ch in chains])
        if len(at) < 3:
            continue
        fr = _balance_chords(fitted, at, fitted[corners])
        a = signed_area(fr)
        if abs(a) < min_area_px or np.sign(a) != np.sign(signed_area(r)):
            continue
        out.append(np.ascontiguousarray(fr * pixel))
    return out


def _chain_tolerances(fits, tol_px: float, floor: float, depth) -> np.ndarray:
    """One Douglas-Peucker tolerance per chain of ``fits`` (`fit_ring`'s results, in
    order): ``tol_px``, capped by the size of what the chain describes, never
    below ``floor`` (the point spacing's tolerance).

    A coarse tolerance suits a large smooth section but would cut a small ring
    to a triangle and fray a thin wall: each chain's is at most `SIZE_FRAC` of
    its ring's equivalent radius ``sqrt(|area| / pi)`` and, with ``depth``
    (the solid's distance transform), `THICK_FRAC` of the solid's local
    half-thickness along it (the `THICK_QUANTILE` percentile over its samples
    of the deepest distance 1 .. `THICK_STEPS_PX` pixels inward).
    """
    from ..rings import signed_area

    out = []
    steps = np.arange(1.0, THICK_STEPS_PX + 1e-9)
    for fitted, _, chains in fits:
        cap = SIZE_FRAC * math.sqrt(abs(signed_area(fitted)) / math.pi)
        half = None
        if depth is not None:
            _, nrm = _frame(fitted)  # out of the solid
            probe = fitted[:, None, :] - steps[None, :, None] * nrm[:, None, :]
            # (a pixel centre at EDT d lies d - 0.5 px inside the traced boundary)
            deep = depth(probe.reshape(-1, 2)).reshape(len(fitted), len(steps)).max(axis=1)
            half = deep - 0.5
        for ch in chains:
            c = cap
            if half is not None:
                c = min(c, THICK_FRAC * float(np.percentile(half[ch], THICK_QUANTILE)))
            out.append(max(floor, min(tol_px, c)))
    return np.asarray(out, dtype=np.float64)


def _densify(rings, pixel: float, step_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(m, 2) samples every ``step_px`` along the edges of the rings (pixel units), ring
    after ring, and the number of samples of each ring.

    All rings at once (a stack's: one call, not one per ring): each vertex's
    next one is its ring's following vertex (the first after the last), and
    each edge is cut into ``n`` equal steps.
    """
    size = np.array([len(r) for r in rings], dtype=np.int64)
    if not size.sum():
        return np.zeros((0, 2)), np.zeros(len(size), np.int64)
    a = np.concatenate([np.asarray(r, dtype=np.float64).reshape(-1, 2) for r in rings]) / pixel
    end = np.cumsum(size)
    nxt = np.arange(1, len(a) + 1)
    nxt[end[size > 0] - 1] = (end - size)[size > 0]  # a ring's last vertex closes it
    d = a[nxt] - a
    n = np.maximum(1, np.ceil(np.hypot(*d.T) / step_px)).astype(int)
    edges_to = np.concatenate([[0], np.cumsum(n)])  # samples before each vertex's edge
    rep = np.repeat(np.arange(len(a)), n)
    t = (np.arange(edges_to[-1]) - np.repeat(edges_to[:-1], n)) / np.repeat(n, n)
    per_ring = edges_to[end] - edges_to[end - size]
    return a[rep] + t[:, None] * d[rep], per_ring


def contour_displacement_px(stacks, pixel: float, percentile: float = 50.0) -> float:
    """How far (pixels) contours move from one slice to the next: a percentile over all stacks.

    For each pair of neighbouring non-empty slices: the mean of the
    nearest-neighbour distances between their densified rings, both ways;
    the ``percentile`` of those over all pairs.  0 when no stack has two
    neighbouring non-empty slices.
    """
    from concurrent.futures import ThreadPoolExecutor

    # the stacks side by side (the k-d trees release the GIL): the same pairs in order
    with ThreadPoolExecutor(max_workers=max(1, len(stacks))) as ex:
        ds = [d for per in ex.map(lambda st: _stack_displacements(st, pixel), stacks) for d in per]
    return float(np.percentile(ds, percentile)) if ds else 0.0


def _stack_displacements(st, pixel: float) -> list[float]:
    """`contour_displacement_px`'s mean distance of every neighbouring pair of one stack."""
    from scipy.spatial import cKDTree

    # every ring of the stack densified at once, then cut into its slices
    pts, per_ring = _densify([r for s in st.sheets for r in s.rings], pixel)
    ring_end = np.concatenate([[0], np.cumsum(per_ring)])
    cuts = ring_end[np.cumsum([len(s.rings) for s in st.sheets])]
    dense = np.split(pts, cuts[:-1])
    trees = [cKDTree(d) if len(d) else None for d in dense]  # each slice's tree once
    ds = []
    for (a, ta), (b, tb) in itertools.pairwise(zip(dense, trees, strict=True)):
        if ta is None or tb is None:
            continue
        dab, _ = tb.query(a)
        dba, _ = ta.query(b)
        ds.append(0.5 * (dab.mean() + dba.mean()))
    return ds


def thin_area(solid: np.ndarray, width_px: int = THIN_PX) -> tuple[int, int]:
    """(solid area, area of its parts thinner than about ``2 width_px + 1`` px), pixels.

    The thin part is what an opening by the disk of radius ``width_px``
    removes (panels seen edge-on, thin walls; a corner loses well under a
    pixel).
    """
    from .solidify import dilate_disk, erode_disk

    m = np.pad(np.asarray(solid, bool), width_px + 1)  # padded: the border plays no part
    area = int(m.sum())
    if area == 0:
        return 0, 0
    core = erode_disk(m, width_px)
    opened = dilate_disk(core, width_px) if core.any() else core
    return area, int((m & ~opened).sum())


def auto_delta_px(stacks, pixel: float, thin_share: float = 0.0) -> tuple[float, dict]:
    """The data-derived sheet smoothing ``delta`` in pixels, and what decided it.

    The PSPS blend of two neighbouring sheets crosses 0.5 between their two
    contours (a loft) only where both sheets still ramp there, i.e. where
    ``delta`` is at least the distance the contour moves from one slice to
    the next; with a step-like sheet (delta much smaller) the 0.5 level jumps
    at the knot midpoint and each slab is a prism (terraces).  So ``delta``
    covers the contour displacement of most pairs of neighbouring slices
    (its ``DELTA_PERCENTILE``-th percentile), at least
    1 px (the raster's own resolution) and at most the slice spacing (a
    larger delta rounds corners and thins parts more than it smooths: a band
    of width w keeps a 0.5 level only while w >= 0.59 delta for n = 2, and
    the thinnest part observation keeps is 3 px at ``sheet_px = 1``).

    Thin parts: a band of width ``w`` px peaks at ``2 H(w / (2 delta)) - 1``,
    which the consensus's soft minima lower further, so panels and thin
    walls (a few px wide in the slices) fade out of the surface once delta
    is several px.  ``thin_share`` is the share of the slices' solid area
    thinner than ``2 THIN_PX + 1`` px (`thin_area`): solid shapes measure
    under 1% (their slices' tips and corners), shapes made of panels 8-40%.
    Delta is capped by a ramp from the slice spacing (share ``THIN_SHARE[0]``
    or less) down to ``THIN_DELTA_PX`` (``THIN_SHARE[1]`` or more), where a
    3 px band still reaches 1.
    """
    disp = contour_displacement_px(stacks, pixel, DELTA_PERCENTILE)
    spacing = min(st.spacing for st in stacks) / pixel
    delta = float(np.clip(disp, 1.0, max(1.0, spacing)))
    cap = float(np.interp(thin_share, THIN_SHARE, [max(spacing, 1.0), THIN_DELTA_PX]))
    delta = max(1.0, min(delta, cap))
    return delta, {
        "delta_px": delta,
        "contour_displacement_px": disp,
        "slice_spacing_px": spacing,
        "thin_share": thin_share,
    }
