"""Rings fitted to the points (observe.fit), compact control polygons, model format 2."""

import json

import numpy as np
import pytest
from conftest import FIXTURES

from neusoga_warp import NeusogaError, load_model, save_model
from neusoga_warp.backends import get_backend
from neusoga_warp.model import FORMAT_VERSION, MIGRATIONS, Params, ring_unit
from neusoga_warp.observe import mask_to_rings, rasterize, solidify
from neusoga_warp.observe.fit import fit_rings

R = 256
P = 2.0 / R


def _fit(uv, w=None, tol_px=0.5):
    sol = solidify(rasterize(uv, R), radius_cap=6, open_radius_cap=24, chord_factor=2.0, sheet_px=1)
    dense = mask_to_rings(sol.mask, simplify_px=0.0, raster=R)
    return fit_rings(dense, uv, pixel=P, w=w, tol_px=tol_px)


def _on_polygon(ring, per_edge=25):
    """Dense samples of the closed polygon's edges."""
    t = np.linspace(0, 1, per_edge, endpoint=False)[:, None]
    a, b = ring, np.roll(ring, -1, axis=0)
    return (a[:, None, :] + t[None] * (b - a)[:, None, :]).reshape(-1, 2)


def test_circle_fit_is_subpixel():
    rng = np.random.default_rng(3)
    th = rng.uniform(0, 2 * np.pi, 3000)
    r0 = 0.4  # 51 px
    uv = r0 * np.stack([np.cos(th), np.sin(th)], axis=1)
    fine = _fit(uv, tol_px=0.05)  # (nearly) the fitted curve itself
    assert len(fine) == 1
    err = (np.hypot(*_on_polygon(fine[0]).T) - r0) / P
    # the raster contour is ~0.6 px outside with 1 px steps; the fit: < 0.2 px everywhere
    assert np.abs(err).max() < 0.2
    assert abs(err.mean()) < 0.05  # no bias
    # the control polygon at 0.5 px tolerance: its chords balanced about the curve
    rings = _fit(uv, tol_px=0.5)
    err = (np.hypot(*_on_polygon(rings[0]).T) - r0) / P
    assert np.abs(err).max() < 0.35
    assert abs(err.mean()) < 0.05
    # compact: far fewer vertices than the ~330 px perimeter's raster contour
    assert len(rings[0]) < 40


def test_square_corners_stay_sharp():
    rng = np.random.default_rng(4)
    s, a = 0.3, np.radians(10.0)
    C = np.array([[-s, -s], [s, -s], [s, s], [-s, s]])
    t = rng.uniform(0, 4, 3000)
    side = np.floor(t).astype(int)
    pts = C[side] + (t - side)[:, None] * (C[(side + 1) % 4] - C[side])
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    pts, C = pts @ rot.T, C @ rot.T
    rings = _fit(pts)
    assert len(rings) == 1
    ring = rings[0]
    # each true corner has a control vertex within 0.5 px (rounded by no smoothing)
    d = np.hypot(*(ring[None, :, :] - C[:, None, :]).transpose(2, 0, 1)).min(axis=1) / P
    assert d.max() < 0.5, d
    # the edges between them are straight: few extra vertices
    assert len(ring) <= 12


def _sphere_slab(z0=0.3):
    """1,500 points of a 0.6-radius sphere in the slab |z - z0| <= 0.75 * 4 px."""
    rng = np.random.default_rng(5)
    v = rng.normal(size=(300000, 3))
    v = 0.6 * v / np.linalg.norm(v, axis=1, keepdims=True)
    return v[np.abs(v[:, 2] - z0) <= 0.75 * 4 * P][:1500]


def test_slab_fit_reads_the_section_at_the_slice():
    # a sphere's points in a slab: the band spans the sections at z0 -+ half-width;
    # the regression on w recovers the section at z0 (the raster takes the outer one)
    z0 = 0.3
    sl = _sphere_slab(z0)
    rt = np.sqrt(0.6**2 - z0**2)
    with_w = _fit(sl[:, :2], w=sl[:, 2] - z0)
    without = _fit(sl[:, :2])
    e_w = (np.hypot(*_on_polygon(with_w[0]).T) - rt) / P
    e_0 = (np.hypot(*_on_polygon(without[0]).T) - rt) / P
    assert abs(e_w.mean()) < 0.15  # unbiased to a fraction of a pixel
    assert abs(e_w.mean()) < abs(e_0.mean())  # and better than ignoring w


def test_far_inside_points_do_not_pull():
    # a filled disk's interior points (as a view sees them) must not shrink the ring
    rng = np.random.default_rng(6)
    th = rng.uniform(0, 2 * np.pi, 3000)
    ring_pts = 0.4 * np.stack([np.cos(th), np.sin(th)], axis=1)
    inner = rng.uniform(-0.25, 0.25, (3000, 2))
    rings = _fit(np.concatenate([ring_pts, inner]))
    err = (np.hypot(*_on_polygon(rings[0]).T) - 0.4) / P
    assert np.abs(err).max() < 0.3


def test_sphere_model_is_compact_and_smaller_than_its_cloud(tmp_path):
    from synthetic import sphere

    from neusoga_warp.pipeline import build_model

    pts, _ = sphere(10000, np.random.default_rng(7))
    model = build_model(pts, Params(consensus="vote"), workers=1)
    cp = sum(s.n_vertices for *_, s in model.all_sheets())
    # 3 views + 3 x 52 slices of circles: a few thousand control points
    # (the raster contours held ~24,000)
    assert cp < 12000, cp
    path = save_model(model, tmp_path / "s.json")
    assert path.stat().st_size < 12 * len(pts)  # smaller than the float32 cloud
    # observation already quantized: load + evaluate reproduces the field exactly
    again = load_model(path)
    probe = np.random.default_rng(8).uniform(-1, 1, (3000, 3))
    be = get_backend("numpy")
    np.testing.assert_array_equal(
        be.evaluate_points(again, probe), be.evaluate_points(model, probe)
    )
    # delta chosen from the data: within [1 px, slice spacing], and what decided it is kept
    why = model.metadata["delta_auto"]
    assert why["delta_px"] == pytest.approx(model.params.delta_px, abs=1e-3)
    assert 1.0 <= model.params.delta_px <= why["slice_spacing_px"] + 5e-4  # stored to 1e-3 px
    assert why["thin_share"] < 0.02  # a sphere has no thin parts: no cap
    unit = ring_unit(model.params.raster)
    for *_, s in model.all_sheets():
        for r in s.rings:
            k = (r + 1.0) / unit
            np.testing.assert_array_equal(k, np.round(k))  # every vertex on the grid


def _panel(slope=0.0):
    """A panel across a slice: one line of points, thickened to 3 px by observation
    (its points, solid mask and dense traced rings); with ``slope`` it moves that many
    px per px of w across the slab (+-3 px), else it is seen edge-on (w = 0)."""
    rng = np.random.default_rng(10)
    t = rng.uniform(-0.4, 0.4, 300)
    w = rng.uniform(-3.0, 3.0, 300) * P if slope else np.zeros(300)
    uv = np.stack([t, 0.1 + slope * w], axis=1)
    sol = solidify(rasterize(uv, R), radius_cap=6, chord_factor=2.0, sheet_px=1)
    return uv, sol, mask_to_rings(sol.mask, simplify_px=0.0, raster=R), w


def test_thin_panel_keeps_its_width(monkeypatch):
    # the fit must not pull both sides of a 3 px panel onto its line of points at the
    # slice (the panel would vanish): it keeps a half-thickness of 1.5 px (MIN_HALF_PX),
    # 1.25 px where the panel does not move across the slices (MIN_HALF_FLAT_PX)
    import neusoga_warp.observe.fit as fit

    uv, sol, dense, w = _panel()
    kept = fit_rings(dense, uv, pixel=P, w=w, solid=sol.mask)
    width = np.ptp(kept[0][:, 1]) / P
    assert 2.45 < width < 2.85, width  # 2.5 px, and the rounding of the band's ends
    free = fit_rings(dense, uv, pixel=P, w=w)  # without the solid
    assert not free or np.ptp(free[0][:, 1]) / P < 1.0  # what the guard prevents
    monkeypatch.setattr(fit, "MIN_HALF_FLAT_PX", fit.MIN_HALF_PX)
    wide = fit_rings(dense, uv, pixel=P, w=w, solid=sol.mask)
    np.testing.assert_allclose(np.ptp(wide[0][:, 1]) / P, 3.0, atol=0.25)  # sheet_px = 1


def test_a_panel_that_moves_across_the_slices_keeps_the_wider_floor(monkeypatch):
    # its boundary's line in w is steeper than FLAT_SLOPE: the 1.5 px floor, as before
    import neusoga_warp.observe.fit as fit

    uv, sol, dense, w = _panel(slope=0.5)
    kept = fit_rings(dense, uv, pixel=P, w=w, solid=sol.mask)
    monkeypatch.setattr(fit, "MIN_HALF_FLAT_PX", fit.MIN_HALF_PX)
    same = fit_rings(dense, uv, pixel=P, w=w, solid=sol.mask)
    assert len(kept) == len(same) == 1
    # the same ring, but at the band's two rounded ends (where the boundary turns
    # across w and its slope is small): within 0.05 px
    np.testing.assert_allclose(kept[0], same[0], rtol=0, atol=0.05 * P)
    mid = np.abs(kept[0][:, 0]) < 0.3
    np.testing.assert_array_equal(kept[0][mid], same[0][mid])


def test_v1_file_migrates(tmp_path):
    path = FIXTURES / "format1_synthetic.json"
    d1 = json.loads(path.read_text())
    assert d1["version"] == 1 and "fit" not in d1["params"]
    m = load_model(path)
    assert m.params.fit == "raster"  # format 1 was always traced from the raster
    # the rings are the file's lists, unchanged
    np.testing.assert_array_equal(m.views[0].rings[0], np.asarray(d1["views"][0]["rings"][0]))
    again = load_model(save_model(m, tmp_path / "v2.json"))
    d2 = json.loads((tmp_path / "v2.json").read_text())
    assert d2["version"] == FORMAT_VERSION == 2
    assert again.params == m.params and again.to_dict() == m.to_dict()
    probe = np.random.default_rng(9).uniform(-1, 1, (2000, 3))
    be = get_backend("numpy")
    np.testing.assert_array_equal(be.evaluate_points(again, probe), be.evaluate_points(m, probe))


def test_migrations_cover_every_old_version():
    assert sorted(MIGRATIONS) == list(range(1, FORMAT_VERSION))


def test_future_version_is_one_line_error(tmp_path):
    d = load_model(FIXTURES / "format1_synthetic.json").to_dict()
    d["version"] = FORMAT_VERSION + 1
    p = tmp_path / "f.json"
    p.write_text(json.dumps(d))
    with pytest.raises(NeusogaError, match="upgrade the package") as exc:
        load_model(p)
    assert "\n" not in str(exc.value)


def test_off_grid_rings_stay_float_lists(tmp_path):
    # an edited ring that is not on the integer grid is written as floats, losslessly
    m = load_model(FIXTURES / "format1_synthetic.json")
    d = m.to_dict()
    assert all(isinstance(r, list) for r in d["views"][0]["rings"])
    back = load_model(save_model(m, tmp_path / "m.json"))
    for r1, r2 in zip(m.views[0].rings, back.views[0].rings, strict=True):
        np.testing.assert_array_equal(r1, r2)


def test_thin_area_equals_distance_thresholds():
    """`thin_area`'s disk erosion/dilation equal the EDT thresholds d > w, d <= w."""
    from scipy import ndimage

    from neusoga_warp.observe.fit import thin_area

    def by_edt(solid, w):
        m = np.pad(solid, w + 1)
        core = ndimage.distance_transform_edt(m) > w
        opened = ndimage.distance_transform_edt(~core) <= w if core.any() else core
        return int(m.sum()), int((m & ~opened).sum())

    rng = np.random.default_rng(7)
    for _ in range(60):
        img = ndimage.binary_dilation(
            rng.uniform(size=(90, 70)) < 0.02, iterations=int(rng.integers(1, 5))
        )
        img &= rng.uniform(size=img.shape) < 0.97
        for w in (1, 2, 3):
            assert thin_area(img, w) == by_edt(img, w)


def _ramp_circle(n, seed, r0=0.5):
    """n points on a circle whose density falls 1:10 from +u to -u (bench's ramp), noisy."""
    rng = np.random.default_rng(seed)
    th = rng.uniform(0, 2 * np.pi, 20000)
    keep = rng.uniform(size=len(th)) < 0.1 + 0.9 * (np.cos(th) + 1) / 2
    th = th[keep][:n]
    return r0 * np.stack([np.cos(th), np.sin(th)], axis=1) + rng.normal(0, 0.3 * P, (n, 2))


def test_local_spacing_follows_the_ramp():
    from neusoga_warp.observe.fit import LOCAL_MARGIN, _local_spacing

    uv = _ramp_circle(400, 0) / P  # pixel units
    from scipy.spatial import cKDTree

    d, _ = cKDTree(uv).query(uv, k=2)
    g = float(np.median(d[:, 1]))
    at = _local_spacing(uv, d[:, 1], g)
    sp = at(np.array([[-64.0, 0.0], [64.0, 0.0]]))  # the sparse end, the dense end
    # the dense end keeps the median; the sparse end (density 0.1 of the dense one's,
    # spacing ~3x the median's) is well above it, but the margin divides it
    assert sp[1] == g
    assert sp[0] > 1.4 * g
    # uniform random points (their nearest-neighbour distances scatter ~exponentially):
    # most places keep the median, none gets near the ramp's sparse end
    rng = np.random.default_rng(1)
    th = rng.uniform(0, 2 * np.pi, 800)
    uni = 64.0 * np.stack([np.cos(th), np.sin(th)], axis=1)
    du, _ = cKDTree(uni).query(uni, k=2)
    gu = float(np.median(du[:, 1]))
    probe = 64.0 * np.stack([np.cos(th[:50]), np.sin(th[:50])], axis=1)
    ratio = _local_spacing(uni, du[:, 1], gu)(probe) / gu
    assert np.median(ratio) == 1.0
    assert ratio.max() < LOCAL_MARGIN * 1.1


def test_spread_offsets_constant_smoothing_is_the_plain_one():
    from neusoga_warp.observe.fit import STEP_PX, _smooth_periodic, _spread_offsets

    rng = np.random.default_rng(5)
    sw, a = rng.uniform(0, 2, 200), rng.normal(0, 1, 200)
    data = np.stack([sw * a, sw], axis=1)
    num = _smooth_periodic(data, 2.0 / STEP_PX)
    wide = _smooth_periodic(data, 8.0 / STEP_PX)
    plain = (num[:, 0] + 0.1 * wide[:, 0]) / (num[:, 1] + 0.1 * wide[:, 1] + 0.05)
    # the same operations in the same order: equal to the last bit
    np.testing.assert_array_equal(_spread_offsets(sw, a, 2.0), plain)
    # varying smoothing: at a sample whose smoothing is a level's, that level's value
    sm = np.full(200, 2.0)
    sm[100:] = 4.0  # two levels sqrt(2) apart: 2, 2.83, 4
    out = _spread_offsets(sw, a, sm)
    num4 = _smooth_periodic(data, 4.0 / STEP_PX)
    wide4 = _smooth_periodic(data, 16.0 / STEP_PX)
    at4 = (num4[:, 0] + 0.1 * wide4[:, 0]) / (num4[:, 1] + 0.1 * wide4[:, 1] + 0.05)
    # (interpolation weights 0/1 up to rounding of log2: 1e-12)
    np.testing.assert_allclose(out[:100], plain[:100], atol=1e-12)
    np.testing.assert_allclose(out[100:], at4[100:], atol=1e-12)


def test_sparse_gap_is_bridged_not_dented():
    # 400 points on a 64 px circle, density 1:10: on the sparse side the closing
    # leaves scallops between far-apart points; the fit bridges them
    uv = _ramp_circle(400, 0)
    sol = solidify(rasterize(uv, R), radius_cap=6, open_radius_cap=24, chord_factor=2.0, sheet_px=1)
    dense = mask_to_rings(sol.mask, simplify_px=0.0, raster=R)
    errs = {}
    for bridge in (False, True):
        import neusoga_warp.observe.fit as fit_mod

        orig = fit_mod.fit_ring

        def patched(*a, _o=orig, _b=bridge, **k):
            return _o(*a, bridge=_b, **k)

        fit_mod.fit_ring = patched
        try:
            rings = fit_rings(dense, uv, pixel=P, tol_px=0.05)
        finally:
            fit_mod.fit_ring = orig
        assert len(rings) == 1
        s = _on_polygon(rings[0])
        err = (np.hypot(*s.T) - 0.5) / P
        errs[bridge] = err[s[:, 0] < -0.25]  # the sparse side
    # without the bridge a scallop dents the ring by > 5 px; with it < 4.5 px, and
    # the sparse side's rms error drops by a third
    assert errs[False].min() < -5.0
    assert errs[True].min() > -4.5
    assert np.sqrt(np.mean(errs[True] ** 2)) < 0.7 * np.sqrt(np.mean(errs[False] ** 2))


def _cone_fit(n, seed=0):
    """A 45-degree cone band around the slice at w = 0 (radius 0.5 there, R = 128), ``n``
    points over the fit's band (+-1.5 slice spacings of 64 slices), the slab +-0.75 of
    them rasterized: the mean signed radial error of the fitted ring (px) and the ring."""
    from neusoga_warp.observe.fit import fit_rings

    r_, p_ = 128, 2.0 / 128
    hw = 1.5 * 2.0 / 64
    rng = np.random.default_rng(seed)
    th, w = rng.uniform(0, 2 * np.pi, n), rng.uniform(-hw, hw, n)
    uv = (0.5 + w)[:, None] * np.stack([np.cos(th), np.sin(th)], axis=1)
    slab = np.abs(w) <= 0.75 * 2.0 / 64
    sol = solidify(
        rasterize(uv[slab], r_), radius_cap=6, open_radius_cap=24, chord_factor=2.0, sheet_px=1
    )
    dense = mask_to_rings(sol.mask, simplify_px=0.0, raster=r_)
    (ring,) = fit_rings(dense, uv, pixel=p_, w=w)
    return float(((np.hypot(*_on_polygon(ring).T) - 0.5) / p_).mean()), ring, (dense, uv, w)


def test_dense_band_is_read_through_the_cap():
    """20x the fit's cap of points on a sloped band: the fit reads an even subsample
    (`fit_cap`), the same ring as that subsample passed alone, and its error is what the
    cap's own density gives.  With every point it was 1.9 px outward (the nearest points
    of each ring sample all on the band's outer edge), against 0.7 px at the cap."""
    from neusoga_warp.observe.fit import even_subsample, fit_cap, fit_rings

    cap = fit_cap(128)
    err_dense, ring, (dense, uv, w) = _cone_fit(20 * cap)
    keep = even_subsample(len(uv), cap)
    (same,) = fit_rings(dense, uv[keep], pixel=2.0 / 128, w=w[keep])
    np.testing.assert_array_equal(ring, same)
    err_cap, _, _ = _cone_fit(cap)
    assert abs(err_dense) < 1.0, err_dense
    assert abs(err_dense - err_cap) < 0.3, (err_dense, err_cap)


# -- the coarser tolerance on thick parts (Params.thick_tol_px) ------------------------


def test_polygon_keep_takes_one_tolerance_per_chain():
    from neusoga_warp.observe.simplify import polygon_keep

    rng = np.random.default_rng(21)
    chains = [np.cumsum(rng.normal(0, 1.0, (int(n), 2)), axis=0) for n in (2, 40, 120, 300, 7)]
    tols = np.array([0.5, 3.0, 0.7, 2.0, 1.0])
    together = polygon_keep(chains, tols)
    for c, t, k in zip(chains, tols, together, strict=True):
        np.testing.assert_array_equal(k, polygon_keep([c], float(t))[0])
    # a scalar is every chain's tolerance
    for k0, k1 in zip(polygon_keep(chains, 1.0), polygon_keep(chains, np.ones(5)), strict=True):
        np.testing.assert_array_equal(k0, k1)


def _disc_fit(r0, n, thick, seed):
    rng = np.random.default_rng(seed)
    th = rng.uniform(0, 2 * np.pi, n)
    uv = r0 * np.stack([np.cos(th), np.sin(th)], axis=1)
    sol = solidify(rasterize(uv, R), radius_cap=6, open_radius_cap=24, chord_factor=2.0)
    dense = mask_to_rings(sol.mask, simplify_px=0.0, raster=R)
    return fit_rings(dense, uv, pixel=P, thick_tol_px=thick, solid=sol.mask)


def test_thick_tolerance_coarsens_a_large_disc_within_it():
    fine = _disc_fit(0.4, 3000, 0.0, 3)  # 51 px radius, half-thickness >> 8 px
    coarse = _disc_fit(0.4, 3000, 2.0, 3)
    assert len(fine) == len(coarse) == 1
    # a 2 px tolerance against ~0.5 px: about half the vertices (sqrt(4) fewer)
    assert len(coarse[0]) < 0.7 * len(fine[0]), (len(coarse[0]), len(fine[0]))
    err = (np.hypot(*_on_polygon(coarse[0]).T) - 0.4) / P
    assert np.abs(err).max() < 1.3  # balanced chords: within ~ +-1 px of the circle
    assert abs(err.mean()) < 0.15


def test_thick_tolerance_leaves_small_rings_and_thin_panels_fine():
    # a 6 px disc: a tenth of its radius is below the fine tolerance
    small = [_disc_fit(0.047, 400, t, 5) for t in (0.0, 4.0)]
    np.testing.assert_array_equal(small[0][0], small[1][0])
    # a panel seen edge-on, thickened to 3 px: its tolerance is at most half its
    # half-thickness, so the panel keeps its width and its fine polygon's shape
    uv, sol, dense, w = _panel()
    kw = dict(pixel=P, w=w, solid=sol.mask)
    fine = fit_rings(dense, uv, **kw)
    coarse = fit_rings(dense, uv, thick_tol_px=4.0, **kw)
    from scipy.spatial import cKDTree

    a, b = _on_polygon(fine[0]), _on_polygon(coarse[0])
    hausdorff = max(cKDTree(a).query(b)[0].max(), cKDTree(b).query(a)[0].max()) / P
    assert hausdorff < 0.8, hausdorff  # within the 0.75 px cap (and the fine 0.5 px)
    # (seen edge-on: 2.5 px, `test_thin_panel_keeps_its_width`)
    assert 2.45 < np.ptp(coarse[0][:, 1]) / P < 2.85


@pytest.mark.parametrize("bad", [-0.5, 17.0, float("nan")])
def test_impossible_thick_tolerance_is_refused(bad):
    with pytest.raises(NeusogaError, match="thick_tol_px"):
        Params(thick_tol_px=bad).validate()


def test_files_without_thick_tolerance_load_with_it_off():
    from neusoga_warp.model import Model

    assert "thick_tol_px" not in Params().to_dict()  # off: files as before the key
    assert Params(thick_tol_px=2.0).to_dict()["thick_tol_px"] == 2.0
    rng = np.random.default_rng(2)
    th = rng.uniform(0, 2 * np.pi, 2000)
    pts = np.stack([np.cos(th), np.sin(th), rng.uniform(-1, 1, 2000)], axis=1)
    from neusoga_warp.observe import observe_cloud

    m, _ = observe_cloud(pts, Params(raster=64, consensus="vote", thick_tol_px=2.0), workers=1)
    d = m.to_dict()
    d["params"].pop("thick_tol_px")
    assert Model.from_dict(d).params.thick_tol_px == 0.0


def test_polygon_bound_is_the_fewest_balanced_vertices():
    # bench/polygon_bound.py: the fewest vertices of a polygon within +-e of a
    # circle of radius r; checked against the regular n-gon balanced about the circle
    import importlib.util

    root = FIXTURES.parents[1]
    spec = importlib.util.spec_from_file_location("pb", root / "bench" / "polygon_bound.py")
    pb = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pb)

    def deviation(r, n):  # vertices at R, chord midpoints at R cos(pi/n), balanced about r
        c = np.cos(np.pi / n)
        big = 2 * r / (1 + c)
        return max(big - r, r - big * c)

    for r, e in [(100.0, 1.0), (30.0, 0.5), (5.0, 1.5), (60.0, 0.25)]:
        n = pb.circle_bound(np.array([r]), e)
        assert deviation(r, n) <= e + 1e-9 < deviation(r, n - 1)
    assert pb.circle_bound(np.array([100.0, 30.0]), 1.0) == 16 + 9


def test_spline_chains_counts_the_fewest_spline_points():
    # bench/spline_chains.py: a smooth 100 px half circle needs far fewer cubic
    # B-spline control points than Douglas-Peucker vertices at 0.5 px; a chain with a
    # 1 px zigzag of 6 px period (detail at the tolerance's scale) gets no fewer
    import importlib.util

    from neusoga_warp.observe.simplify import approximate_polygon

    root = FIXTURES.parents[1]
    spec = importlib.util.spec_from_file_location("sc", root / "bench" / "spline_chains.py")
    sc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sc)
    th = np.linspace(0.0, np.pi, 400)
    arc = 100.0 * np.stack([np.cos(th), np.sin(th)], axis=1)
    dp = len(approximate_polygon(arc, 0.5)) - 1
    n = sc.fewest_spline_points(arc, 0.5, dp)
    assert n <= dp / 3, (n, dp)
    assert sc.spline_fits(arc, n + 1, 0.5) and not sc.spline_fits(arc, n, 0.5)
    x = np.linspace(0.0, 120.0, 241)
    zig = np.stack([x, 1.2 * np.abs(((x / 3.0) % 2.0) - 1.0)], axis=1)
    dp = len(approximate_polygon(zig, 0.5)) - 1
    assert sc.fewest_spline_points(zig, 0.5, dp) == dp


# -- the coarser smoothing where the solid is thick (fit._thick_smoothed) --------------
def _traced(mask):
    """A mask's one traced ring, resampled and smoothed as `fit_ring` starts (pixel units)."""
    from neusoga_warp.observe.fit import SMOOTH_PX, STEP_PX, _resample, _smooth_periodic

    (ring,) = mask_to_rings(mask, simplify_px=0.0, raster=R)
    c = _resample(ring / P, STEP_PX)
    return c, _smooth_periodic(c, SMOOTH_PX / STEP_PX)


def _depth(mask):
    """Distance (px) to the outside of ``mask`` at any (k, 2) pixel-unit position."""
    from scipy import ndimage

    dist = ndimage.distance_transform_edt(np.pad(mask, 1))

    def depth(xy):  # pixel (i, j) has its centre at i + 0.5 - R / 2; the pad shifts by 1
        return ndimage.map_coordinates(dist, (xy + R / 2 + 0.5).T, order=1)

    return depth


def _roughness(ring):
    """RMS of the second difference of the radius along a ring: the pixel-scale ripple."""
    return float(np.sqrt(np.mean(np.diff(np.hypot(*ring.T), 2) ** 2)))


def test_thick_smoothing_takes_the_pixel_steps_off_a_disc_without_shrinking_it():
    from neusoga_warp.observe.fit import THICK_SMOOTH_PX, _thick_smoothed

    assert THICK_SMOOTH_PX == 4.0
    ij = np.arange(R) + 0.5 - R / 2
    for r0 in (20.0, 38.4, 80.0):  # px
        mask = np.hypot(*np.meshgrid(ij, ij, indexing="ij")) <= r0
        c, fine = _traced(mask)
        thick = _thick_smoothed(c, fine, _depth(mask), np.zeros(len(c), bool))
        # the raster's steps: the 2 px smoothing leaves a ripple the 4 px one halves
        assert _roughness(thick) < 0.6 * _roughness(fine), (_roughness(thick), _roughness(fine))
        # ... and no shrinking: the traced ring's mean radius (a 2 px Gaussian shrinks
        # it by ~sigma^2 / 2r, a plain 4 px one would by 4x that)
        rc, rf, rt = (np.hypot(*x.T).mean() for x in (c, fine, thick))
        assert abs(rt - rc) < 0.02, (r0, rt, rc)
        assert rc - rf > 0.015, (r0, rc, rf)


def test_thick_smoothing_leaves_thin_parts_and_corners_alone():
    from neusoga_warp.observe.fit import STEP_PX, THICK_SMOOTH_PX, _thick_smoothed

    # a 3 px strip: 1.5 px deep, far below THICK_SMOOTH_PX: the fine smoothing, exactly
    mask = np.zeros((R, R), bool)
    mask[100:103, 60:200] = True
    c, fine = _traced(mask)
    none = np.zeros(len(c), bool)
    np.testing.assert_array_equal(_thick_smoothed(c, fine, _depth(mask), none), fine)
    # a 60 px disc with two samples marked sharp (corners, to the fit): around them
    # the ring keeps the fine smoothing (the weight is 0 within 2 * THICK_SMOOTH_PX,
    # then smoothed: a few per cent of the move at the corner itself)
    ij = np.arange(R) + 0.5 - R / 2
    mask = np.hypot(*np.meshgrid(ij, ij, indexing="ij")) <= 60.0
    c, fine = _traced(mask)
    sharp = np.zeros(len(c), bool)
    sharp[[10, len(c) // 2]] = True
    out = _thick_smoothed(c, fine, _depth(mask), sharp)
    g = round(2.0 * THICK_SMOOTH_PX / STEP_PX)
    move = np.hypot(*(out - fine).T)
    typical = np.median(move[3 * g : len(c) // 2 - 3 * g])
    assert typical > 0.005, typical
    for i in (10, len(c) // 2):
        assert move[i - 1 : i + 2].max() < min(0.2 * typical, 0.01), (move[i - 1 : i + 2], typical)


def _tilted_strip(slope, spacing_px=4.0, gamma=0.75, n=400, seed=12):
    """A thin panel nearly parallel to the slices, in one slab: its mid-plane crosses
    the slab plane along v = 0.1 + slope * w (u along the panel).  The fit's points
    span +-1.5 spacings in w, the raster only the slab's +-gamma spacings."""
    rng = np.random.default_rng(seed)
    d = spacing_px * P
    w = rng.uniform(-1.5 * d, 1.5 * d, n)
    u = rng.uniform(-0.4, 0.4, n)
    uv = np.stack([u, 0.1 + slope * w], axis=1)
    raster = np.abs(w) <= gamma * d
    sol = solidify(rasterize(uv[raster], R), radius_cap=6, chord_factor=2.0, sheet_px=1)
    return uv, w, sol, mask_to_rings(sol.mask, simplify_px=0.0, raster=R)


def test_fast_moving_thin_part_keeps_its_footprint():
    # a panel 30 degrees off the slices moves 1 / tan(30) = 1.7 px per px of w: its
    # section is a line (kept 3 px by the thin-part guard), its footprint over the
    # slab's +-0.75 spacings (4 px) a band ~7 px wide; strips that thin a spacing
    # apart would not meet in the PSPS blend, so the band is kept
    from neusoga_warp.rings import signed_area

    uv, w, sol, dense = _tilted_strip(1.0 / np.tan(np.radians(30.0)))
    band = sol.mask.sum() / np.ptp(np.argwhere(sol.mask)[:, 0])  # mean width, px

    def width(rings):
        assert len(rings) == 1
        return abs(signed_area(rings[0])) / np.ptp(rings[0][:, 0]) / P

    kw = dict(pixel=P, w=w, solid=sol.mask)
    section = width(fit_rings(dense, uv, **kw))  # no gamma: toward the section
    kept = width(fit_rings(dense, uv, gamma=0.75, **kw))
    assert band > 6.0
    assert section < 0.8 * band, (section, band)
    assert kept > 0.95 * band, (kept, band)


def test_thick_slab_still_reads_the_section_with_gamma():
    # the sphere slab of test_slab_fit_reads_the_section_at_the_slice: thick, so the
    # footprint rule leaves the fit at the section
    z0 = 0.3
    sl = _sphere_slab(z0)
    sol = solidify(rasterize(sl[:, :2], R), radius_cap=6, chord_factor=2.0, sheet_px=1)
    dense = mask_to_rings(sol.mask, simplify_px=0.0, raster=R)
    kw = dict(pixel=P, w=sl[:, 2] - z0, solid=sol.mask)
    a, b = fit_rings(dense, sl[:, :2], **kw), fit_rings(dense, sl[:, :2], gamma=0.75, **kw)
    assert len(a) == len(b) == 1
    np.testing.assert_array_equal(a[0], b[0])


def test_panel_near_the_slices_is_whole_in_their_stack():
    # a 0.01-thick plate 35 degrees off the z slices, 10k points: the z stack alone
    # covers 0.89 of its mid-surface (field >= 0.5), 0.76 before the footprint rule
    # (stripes across the plate); the fused field 0.992 (0.984 before)
    import trimesh

    from neusoga_warp.pipeline import build_model

    R3 = trimesh.transformations.rotation_matrix(np.radians(35.0), [1, 0, 0])
    plate = trimesh.creation.box((1.6, 1.6, 0.01))
    plate.apply_transform(R3)
    pts, _ = trimesh.sample.sample_surface(plate, 10000, seed=0)
    model = build_model(pts, Params(consensus="vote"), workers=1)
    u = np.random.default_rng(0).uniform(-0.6, 0.6, (4000, 2))
    mid = np.c_[u, np.zeros(len(u))] @ R3[:3, :3].T
    q = ((mid @ np.asarray(model.rotation).T) - model.center) / model.scale
    parts = get_backend("numpy").evaluate_points(model, q, parts=True)
    assert (parts["z"] >= 0.5).mean() > 0.86
    assert (parts["field"] >= 0.5).mean() > 0.99
