"""The vectorized steps of the ring fit (issue 15) compute exactly what they replace.

Each test holds the simple form of one step (one ring, segment, level or corner
at a time: the code the fit ran before) and compares bit for bit
(``assert_array_equal``): the fit's rings and models must not change, so
there is no tolerance to state.
"""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from neusoga_warp.observe import fit
from neusoga_warp.observe.simplify import approximate_polygons, polygon_keep

KW = fit.kw_corner()


def plain_smooth(x, sigma):
    m = len(x)
    f = np.fft.rfftfreq(m)
    g = np.exp(-2.0 * (math.pi * sigma * f) ** 2)
    return np.fft.irfft(np.fft.rfft(x, axis=0) * (g[:, None] if x.ndim == 2 else g), n=m, axis=0)


def plain_spread(sw, a, smooth):
    data = np.stack([sw * a, sw], axis=1)

    def at(sigma_px):
        num = plain_smooth(data, sigma_px / fit.STEP_PX)
        wide = plain_smooth(data, 4.0 * sigma_px / fit.STEP_PX)
        return (num[:, 0] + 0.1 * wide[:, 0]) / (num[:, 1] + 0.1 * wide[:, 1] + 0.05)

    smooth = np.asarray(smooth, dtype=np.float64)
    lo, hi = float(smooth.min()), float(smooth.max())
    if hi <= lo * 1.0001:
        return at(lo)
    steps = math.ceil(2.0 * math.log2(hi / lo))
    stack = np.stack([at(lo * 2.0 ** (j / 2.0)) for j in range(steps + 1)])
    pos = np.minimum(2.0 * np.log2(smooth / lo), steps)
    j0 = np.minimum(np.floor(pos).astype(np.int64), steps - 1)
    f = pos - j0
    cols = np.arange(len(sw))
    return (1.0 - f) * stack[j0, cols] + f * stack[j0 + 1, cols]


def plain_bridge(c, supported):
    m = len(c)
    if supported.all() or not supported.any():
        return c, None
    out = c.copy()
    moved = np.zeros(m, bool)
    first = int(np.flatnonzero(supported)[0])
    order = (np.arange(m) + first) % m
    edges = np.flatnonzero(np.diff(supported[order].astype(np.int8)))
    kk = max(2, round(3.0 / fit.STEP_PX))
    for a, b in zip(edges[::2], edges[1::2], strict=False):
        i0, i1 = order[a], order[b + 1]
        n = b - a + 1
        if n < 3:
            continue
        p0, p1 = c[i0], c[i1]
        chord = float(np.hypot(*(p1 - p0)))
        if chord < 1e-9 or chord > fit.BRIDGE_MAX_PX:
            continue
        k2 = max(kk, round(0.5 * chord / fit.STEP_PX))
        d0 = c[i0] - c[(i0 - k2) % m]
        d1 = c[(i1 + k2) % m] - c[i1]
        d0 = d0 / max(float(np.hypot(*d0)), 1e-12) * chord
        d1 = d1 / max(float(np.hypot(*d1)), 1e-12) * chord
        t = (np.arange(1, n) / n)[:, None]
        h00, h10 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t
        h01, h11 = -2 * t**3 + 3 * t**2, t**3 - t**2
        curve = h00 * p0 + h10 * d0 + h01 * p1 + h11 * d1
        idx = (i0 + np.arange(1, n)) % m
        e = (p1 - p0) / chord
        if float(((curve - c[idx]) @ np.array([e[1], -e[0]])).mean()) <= 0.0:
            continue
        out[idx] = curve
        moved[(i0 + np.arange(-KW, n + KW + 1)) % m] = True
    return out, (moved if moved.any() else None)


def plain_balance(poly, curve, fixed):
    k = len(poly)
    _, at = cKDTree(curve).query(poly)
    order = np.argsort(at, kind="stable")
    poly, at = poly[order], at[order]
    seg = np.searchsorted(at, np.arange(len(curve)), side="right") - 1
    seg %= k
    a, b = poly[seg], poly[(seg + 1) % k]
    e = b - a
    ln = np.maximum(np.hypot(e[:, 0], e[:, 1]), 1e-12)
    nrm = np.stack([e[:, 1], -e[:, 0]], axis=1) / ln[:, None]
    dev = ((curve - a) * nrm).sum(axis=1)
    cnt = np.bincount(seg, minlength=k)
    mean = np.bincount(seg, weights=dev, minlength=k) / np.maximum(cnt, 1)
    e_all = np.roll(poly, -1, axis=0) - poly
    ln_all = np.maximum(np.hypot(e_all[:, 0], e_all[:, 1]), 1e-12)
    n_all = np.stack([e_all[:, 1], -e_all[:, 0]], axis=1) / ln_all[:, None]
    shift = 0.5 * (mean[:, None] * n_all + np.roll(mean[:, None] * n_all, 1, axis=0))
    if fixed:
        shift[np.array([tuple(p) in fixed for p in poly])] = 0.0
    return poly + shift


def plain_line_fit(p):
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    return c, vt[0]


def plain_snap(fitted, corners, kw):
    m = len(fitted)
    for i in corners:
        c0, d0 = plain_line_fit(fitted[np.arange(i - 4 * kw, i - kw + 1) % m])
        c1, d1 = plain_line_fit(fitted[np.arange(i + kw, i + 4 * kw + 1) % m])
        x = fit._intersect(c0, d0, c1, d1)
        if x is not None and np.hypot(*(x - fitted[i])) < 3.0 * kw * fit.STEP_PX:
            fitted[i] = x
    return fitted


def wobbly_ring(rng, m):
    th = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
    r = 30.0 + 3.0 * np.sin(5 * th + rng.uniform(0, 6)) + rng.normal(0, 0.3, m)
    return np.stack([r * np.cos(th), r * np.sin(th)], axis=1)


@pytest.mark.parametrize("m", [8, 97, 256, 601, 1009])
def test_smooth_periodic_is_the_plain_fft(m):
    rng = np.random.default_rng(m)
    x = rng.normal(size=(m, 2))
    sig = rng.uniform(0.5, 12.0, 5)
    np.testing.assert_array_equal(fit._smooth_periodic(x, sig[0]), plain_smooth(x, sig[0]))
    many = fit._smooth_rows(np.ascontiguousarray(x.T), sig)
    for j, s in enumerate(sig):
        np.testing.assert_array_equal(many[j].T, plain_smooth(x, s))


def test_spread_offsets_is_the_plain_one():
    rng = np.random.default_rng(1)
    for k in range(40):
        m = int(rng.integers(20, 900))
        sw = rng.uniform(0, 2, m) * (rng.random(m) < 0.8)
        a = rng.normal(0, 1, m)
        lo = rng.uniform(2.0, 3.0)
        if k % 4 == 0:
            smooth = lo  # the image's median spacing alone
        else:  # a local spacing: up to 8x along the ring, its top levels sharing a sigma
            wave = 0.5 + 0.5 * np.sin(np.arange(m) / 30)
            smooth = lo * 2.0 ** (rng.uniform(0, 3.0 * (k % 4)) * wave)
        np.testing.assert_array_equal(
            fit._spread_offsets(sw, a, smooth), plain_spread(sw, a, smooth)
        )


def test_turning_and_window_max_are_the_rolls():
    rng = np.random.default_rng(2)
    c = wobbly_ring(rng, 300)
    k = 3
    a = c - np.roll(c, k, axis=0)
    b = np.roll(c, -k, axis=0) - c
    ref = np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], (a * b).sum(axis=1))
    np.testing.assert_array_equal(fit._turning(c, k), ref)
    p = fit._circular_pad(c, 1)
    np.testing.assert_array_equal(p[2:] - p[:-2], np.roll(c, -1, axis=0) - np.roll(c, 1, axis=0))
    t = np.abs(ref)
    win = np.lib.stride_tricks.sliding_window_view(fit._circular_pad(t, k), 2 * k + 1).max(axis=1)
    rolled = np.stack([np.roll(t, j) for j in range(-k, k + 1)])
    np.testing.assert_array_equal(win, rolled.max(axis=0))


def test_bridge_gaps_is_the_run_by_run_loop():
    rng = np.random.default_rng(3)
    accepted = 0
    for k in range(60):
        m = int(rng.integers(40, 700))
        c = wobbly_ring(rng, m)
        # runs of unsupported samples of every length, some pushed into the solid (dips)
        sup = np.ones(m, bool)
        for _ in range(int(rng.integers(0, 8))):
            i, n = int(rng.integers(0, m)), int(rng.integers(1, 60))
            idx = np.arange(i, i + n) % m
            sup[idx] = False
            c[idx] *= rng.uniform(0.85, 1.05)
        if k == 0:
            sup[:] = True
        if k == 1:
            sup[:] = False
        out, moved = fit._bridge_gaps(c, sup)
        ref, ref_moved = plain_bridge(c, sup)
        np.testing.assert_array_equal(out, ref)
        assert (moved is None) == (ref_moved is None)
        if moved is not None:
            np.testing.assert_array_equal(moved, ref_moved)
            accepted += 1
    assert accepted > 10


def test_mean_positive_decides_as_the_plain_mean():
    rng = np.random.default_rng(4)
    count = rng.integers(1, 30, 200)
    count[:2] = 2, 3
    v = rng.normal(size=(count.sum(), 2))
    nrm = rng.normal(size=(200, 2))
    # runs that cancel exactly (a zero sum: decided the slow way) or nearly
    v[:2], nrm[0] = [[1.0, 0.5], [-1.0, -0.5]], [0.3, 0.7]
    v[2:5], nrm[1] = [[1e-17, 0.0], [0.1, 0.0], [-0.1, 0.0]], [1.0, 0.0]
    runs = zip(np.cumsum(count) - count, count, strict=True)
    ref = [float((v[s : s + n] @ nrm[r]).mean()) > 0.0 for r, (s, n) in enumerate(runs)]
    np.testing.assert_array_equal(fit._mean_positive(v, nrm, count), ref)


def test_balance_chords_is_the_nearest_sample_form():
    rng = np.random.default_rng(5)
    for k in range(30):
        curve = wobbly_ring(rng, int(rng.integers(30, 600)))
        at = np.sort(rng.choice(len(curve), int(rng.integers(3, 25)), replace=False))
        at = np.roll(at, int(rng.integers(0, len(at))))  # ring order from a chain's start
        corners = list(rng.choice(at, int(rng.integers(0, 3)), replace=False))
        if k % 5 == 4:  # a curve repeating a vertex's exact position: the k-d tree's choice
            curve[(at[1] + 1) % len(curve)] = curve[at[1]]
        fixed = set(map(tuple, curve[corners])) if corners else set()
        np.testing.assert_array_equal(
            fit._balance_chords(curve, at, curve[corners]), plain_balance(curve[at], curve, fixed)
        )


def test_snap_corners_is_one_corner_after_another():
    rng = np.random.default_rng(6)
    for _ in range(30):
        m = int(rng.integers(40, 400))
        th = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
        r = 20.0 + 4.0 * np.sign(np.sin(rng.integers(2, 9) * th)) + rng.normal(0, 0.2, m)
        c = np.stack([r * np.cos(th), r * np.sin(th)], axis=1)
        # corners as close as the fit allows (> kw apart), so windows hold moved corners
        corners = sorted(set(int(i) for i in np.cumsum(rng.integers(KW + 1, 6 * KW, 12)) % m))
        corners = [i for j, i in enumerate(corners) if j == 0 or i - corners[j - 1] > KW]
        np.testing.assert_array_equal(
            fit._snap_corners(c.copy(), corners, KW), plain_snap(c.copy(), corners, KW)
        )


def test_dot2_is_the_sum_over_the_axis_signed_zeros_too():
    rng = np.random.default_rng(8)
    d = rng.choice([-0.0, 0.0, 1.5, -2.0], size=(300, 12, 2))
    u = rng.choice([-0.0, 0.0, 0.6, -0.8], size=(300, 2))
    ref = (d * u[:, None, :]).sum(axis=2)
    out = fit._dot2(d[..., 0], d[..., 1], u)
    np.testing.assert_array_equal(out, ref)
    np.testing.assert_array_equal(np.signbit(out), np.signbit(ref))
    assert (ref == 0).sum() > 1000


@pytest.mark.parametrize("k", [15, 16, 17])
def test_row_median_is_the_median(k):
    x = np.random.default_rng(k).uniform(0, 3, (500, k))
    x[:50] = np.round(x[:50], 1)  # ties
    np.testing.assert_array_equal(fit._row_median(x), np.median(x, axis=1))


def test_polygon_keep_selects_the_simplified_points():
    rng = np.random.default_rng(7)
    chains = [wobbly_ring(rng, int(n)) for n in rng.integers(1, 300, 12)]
    for tol in (0.3, 2.0):
        keep = polygon_keep(chains, tol)
        for c, kp, simp in zip(chains, keep, approximate_polygons(chains, tol), strict=True):
            np.testing.assert_array_equal(c[kp], simp)
