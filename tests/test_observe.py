"""Observation (SPEC 6): rasterization, solid-area recovery, ring tracing round trip."""

import numpy as np
import pytest

from neusoga_warp.observe import (
    mask_to_rings,
    normalize,
    rasterize,
    rings_to_sheet_mask,
    slab_layout,
    solidify,
)
from neusoga_warp.observe.raster import pixel_centers
from neusoga_warp.rings import signed_area

R = 256  # the default raster: SPEC 6.5 states the IoU bound for it


def disk(R, cx, cy, r):
    c = pixel_centers(R)
    uu, vv = np.meshgrid(c, c, indexing="ij")
    return (uu - cx) ** 2 + (vv - cy) ** 2 <= r * r


def iou(a, b):
    return (a & b).sum() / (a | b).sum()


def nested_mask():
    """Outer disk, a hole, an island in the hole, and a separate square."""
    m = disk(R, -0.2, 0.0, 0.7) & ~disk(R, -0.2, 0.0, 0.45)
    m |= disk(R, -0.2, 0.0, 0.2)
    c = pixel_centers(R)
    uu, vv = np.meshgrid(c, c, indexing="ij")
    m |= (np.abs(uu - 0.75) < 0.12) & (np.abs(vv - 0.6) < 0.2)
    return m


def test_rings_round_trip_nested():
    m = nested_mask()
    rings = mask_to_rings(m, simplify_px=0.5)
    areas = sorted(signed_area(r) for r in rings)
    assert len(rings) == 4
    assert sum(a < 0 for a in areas) == 1  # one hole, clockwise
    # SPEC 6.5: F > 0.5 at pixel centres reproduces the mask, IoU > 0.99
    back = rings_to_sheet_mask(rings, R, delta=2.0 / R, n=2)
    assert iou(back, m) > 0.99


def test_rings_exact_without_simplification():
    m = nested_mask()
    back = rings_to_sheet_mask(mask_to_rings(m, simplify_px=0.0), R, delta=2.0 / R, n=2)
    assert iou(back, m) > 0.995


def test_raster_pixel_convention():
    uv = np.array([[-1.0, -1.0], [0.0, 0.0], [1.0, 1.0], [-1.0 + 2.0 / R - 1e-12, 0.0]])
    m = rasterize(uv, R)
    assert m[0, 0] and m[R // 2, R // 2] and m[R - 1, R - 1] and m[0, R // 2]
    assert m.sum() == 4


def dotted_circle(R, r, n_pts, rng, jitter=0.0):
    t = rng.uniform(0, 2 * np.pi, n_pts)
    p = np.stack([r * np.cos(t), r * np.sin(t)], axis=1) + rng.normal(0, jitter, (n_pts, 2))
    return rasterize(p, R)


def test_solidify_closes_dotted_ring():
    rng = np.random.default_rng(1234)
    m = dotted_circle(R, 0.6, 120, rng)  # gaps of several pixels
    res = solidify(m)
    truth = disk(R, 0, 0, 0.6)
    assert iou(res.mask, truth) > 0.95, res.tried
    # its last gap closes only well past r0 + patience: growth went on because the
    # result was still an open, thin band
    assert res.radius >= res.tried[0][0] + 4, res.tried


def test_solidify_thin_solid_stays_itself():
    c = pixel_centers(R)
    uu, vv = np.meshgrid(c, c, indexing="ij")
    bar = (np.abs(uu) < 0.5) & (np.abs(vv) < 2.5 * 2.0 / R)  # 5 pixels thick
    res = solidify(bar)
    assert iou(res.mask, bar) > 0.99


def test_solidify_keeps_solid_concavity():
    # an L-shaped dense region: nothing to close, radius stays small, corner kept
    c = pixel_centers(R)
    uu, vv = np.meshgrid(c, c, indexing="ij")
    L = ((np.abs(uu) < 0.6) & (vv > -0.6) & (vv < 0.0)) | (
        (uu > -0.6) & (uu < 0.0) & (vv > -0.6) & (vv < 0.6)
    )
    res = solidify(L)
    assert res.radius <= 2
    assert iou(res.mask, L) > 0.99


def test_solidify_drops_isolated_point():
    m = disk(R, 0, 0, 0.5)
    m[5, 5] = True  # a stray point far away
    res = solidify(m)
    assert not res.mask[0:12, 0:12].any()
    assert iou(res.mask, disk(R, 0, 0, 0.5)) > 0.99


def test_solidify_fixed_radius_override():
    rng = np.random.default_rng(1234)
    m = dotted_circle(R, 0.6, 120, rng)
    assert solidify(m, radius=1).radius == 1


def test_normalize_and_slabs():
    rng = np.random.default_rng(1234)
    p = rng.uniform([0, 10, -5], [4, 11, -4], (5000, 3))
    q, c, s = normalize(p)
    np.testing.assert_allclose(c, (p.min(0) + p.max(0)) / 2)
    assert s == pytest.approx(1.1 * (p[:, 0].max() - p[:, 0].min()) / 2, rel=1e-12)
    assert np.abs(q).max() == pytest.approx(1 / 1.1)
    lay = slab_layout(q, 1, slices=64, gamma=0.75, R=256)
    lo, hi = q[:, 1].min(), q[:, 1].max()
    K = int(np.ceil((hi - lo) * 64 / 2))
    assert len(lay.positions) == K
    np.testing.assert_allclose(np.diff(lay.positions), lay.spacing)
    for k in (0, K // 2, K - 1):
        i0, i1 = lay.bounds[k]
        sel = np.sort(lay.order[i0:i1])
        brute = np.flatnonzero(np.abs(q[:, 1] - lay.positions[k]) <= 0.75 * lay.spacing)
        np.testing.assert_array_equal(sel, brute)
