"""Robust observation (issue 6): each heuristic, its parameter and default."""

import numpy as np
import pytest
from scipy import ndimage

from neusoga_warp.errors import NeusogaError
from neusoga_warp.model import Params
from neusoga_warp.observe import rasterize, solidify
from neusoga_warp.observe.raster import pixel_centers

R = 256


def iou(a, b):
    return (a & b).sum() / (a | b).sum()


def sparse_rectangle(n_pts, rng):
    """A rectangle outline in a 256 raster, ~470 px around, dotted by n_pts points."""
    t = rng.uniform(0, 4, n_pts)
    side = t.astype(int)
    f = t - side
    x0, x1, y0, y1 = -0.45, 0.45, -0.45, 0.45
    x = np.select(
        [side == 0, side == 1, side == 2], [x0 + f * (x1 - x0), x1 + 0 * f, x1 - f * (x1 - x0)], x0
    )
    y = np.select(
        [side == 0, side == 1, side == 2],
        [y0 + 0 * f, y0 + f * (y1 - y0), y1 + 0 * f],
        y1 - f * (y1 - y0),
    )
    c = pixel_centers(R)
    uu, vv = np.meshgrid(c, c, indexing="ij")
    truth = (np.abs(uu) < 0.45) & (np.abs(vv) < 0.45)
    return rasterize(np.stack([x, y], axis=1), R), truth


def test_params_default_and_validation():
    assert Params().open_radius_cap == 24
    with pytest.raises(NeusogaError, match="open_radius_cap"):
        Params(open_radius_cap=-1).validate()


def test_open_band_rescue_closes_sparse_ring():
    # 90 dots on a ~460 px outline: gaps up to ~25 px, more than 2 * radius_cap
    rng = np.random.default_rng(1234)
    mask, truth = sparse_rectangle(90, rng)
    off = solidify(mask, open_radius_cap=0)  # rescue off: the old behaviour
    on = solidify(mask)
    assert iou(off.mask, truth) < 0.5, off.tried  # the ring did not close
    assert on.radius > 12
    assert iou(on.mask, truth) > 0.9, on.tried


def test_open_band_rescue_leaves_open_curve_open():
    # a single open arc has nothing to fill at any radius: same result as without rescue
    t = np.linspace(0.2, 2.6, 400)
    arc = rasterize(np.stack([0.5 * np.cos(t), 0.5 * np.sin(t)], axis=1), R)
    a = solidify(arc, open_radius_cap=0)
    b = solidify(arc)
    assert a.radius == b.radius
    np.testing.assert_array_equal(a.mask, b.mask)


def test_lone_point_grows_no_blob():
    rng = np.random.default_rng(1234)
    mask, truth = sparse_rectangle(2000, rng)
    mask[30, 30] = True  # an outlier far from the shape
    res = solidify(mask)
    assert not res.mask[25:36, 25:36].any()  # min_area_px drops what is left of it
    assert iou(res.mask, truth) > 0.95


# -- scallop chords (Params.chord_factor) ------------------------------------
def test_chord_factor_default_and_validation():
    assert Params().chord_factor == 2.0
    for bad in (-0.5, 2.5, float("nan")):
        with pytest.raises(NeusogaError, match="chord_factor"):
            Params(chord_factor=bad).validate()


@pytest.mark.parametrize("seed", [0, 2, 3])
def test_chords_fill_the_closing_scallops(seed):
    # 250 dots on a ~460 px square outline need a closing radius of 6..7 px;
    # the rolling disk sags into every gap, as deep as r at the widest.
    # Measured on these seeds: the deepest dent inside the true square is r
    # (6..7 px) without chords and 1..2 px with them (dents shallower than
    # min_sag = 1 px are left alone by design).
    from scipy import ndimage

    mask, truth = sparse_rectangle(250, np.random.default_rng(seed))
    off = solidify(mask, chord_factor=0)
    on = solidify(mask)
    assert on.radius == off.radius >= 6
    depth = ndimage.distance_transform_edt(truth)
    assert depth[truth & ~off.mask].max() >= off.radius
    assert depth[truth & ~on.mask].max() <= 2.0
    # the chords never reach past the dots: nothing beyond 1 px outside the square
    assert not (on.mask & ~ndimage.binary_dilation(truth)).any()
    assert (on.mask | off.mask).sum() == on.mask.sum()  # only ever adds pixels
    # and with min_sag = 0 every scallop is filled: 0.01..0.03 px missing per
    # perimeter pixel, against 0.66..0.74 without chords
    from neusoga_warp.observe.solidify import bridge_chords, close_fill

    perimeter = 4 * 0.9 / (2 / R)
    pad = on.radius + 1
    big = np.pad(mask, pad)
    closed, _ = close_fill(big, on.radius)
    full = bridge_chords(closed, big, on.radius, min_sag=0.0)[pad:-pad, pad:-pad]
    assert (truth & ~off.mask).sum() / perimeter > 0.6
    assert (truth & ~full).sum() / perimeter < 0.05


def test_chords_hold_a_dotted_rod_together():
    # a thin rod seen edge-on: single dots 5 px apart; at r = 4 the closing
    # leaves them as specks that the stray-point rule drops, the chords keep them
    mask = np.zeros((64, 64), bool)
    mask[32, 10:55:5] = True
    assert solidify(mask, radius=4, chord_factor=0).mask.sum() == 0
    rod = solidify(mask, radius=4).mask
    assert rod[32, 10:51].all() and rod.sum() == 41


def test_chords_keep_separate_parts_apart():
    # two solid squares whose corners are 7.1 px apart (< 2 r): the closing at
    # r = 4 keeps them apart (disks reach in from both sides), and so do the
    # chords: the corner-to-corner chord has outside on both sides
    from scipy import ndimage

    mask = np.zeros((96, 96), bool)
    mask[8:40, 8:40] = True
    mask[44:76, 44:76] = True
    off = solidify(mask, radius=4, chord_factor=0).mask
    on = solidify(mask, radius=4).mask
    np.testing.assert_array_equal(on, off)
    assert ndimage.label(on, structure=np.ones((3, 3), bool))[1] == 2


# -- open parts beside filled ones (rescue_open_parts) ------------------------
def ring_with_gap(n_pts, center, radius, gap, rng):
    """Dots on a circle, none within the angle ``gap`` (radians) around angle 0."""
    t = rng.uniform(gap / 2, 2 * np.pi - gap / 2, n_pts)
    return np.stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)], axis=1)


def test_open_ring_closes_although_another_part_filled():
    # a densely dotted small ring fills at r ~ 1-2 px; the big ring beside it
    # has one gap of ~34 px (> 2 * radius_cap), so only the rescue closes it
    rng = np.random.default_rng(7)
    small = ring_with_gap(400, (0.6, 0.0), 0.12, 0.0, rng)
    big = ring_with_gap(1500, (-0.3, 0.0), 0.45, 0.46, rng)
    mask = rasterize(np.concatenate([small, big]), R)
    c = pixel_centers(R)
    uu, vv = np.meshgrid(c, c, indexing="ij")
    truth_big = (uu + 0.3) ** 2 + vv**2 < 0.45**2
    off = solidify(mask, open_radius_cap=0)
    on = solidify(mask)
    assert off.radius <= 4 and on.radius == off.radius
    assert iou(off.mask & (uu < 0.2), truth_big) < 0.3  # the big ring stayed open
    assert iou(on.mask & (uu < 0.2), truth_big) > 0.9
    small_truth = (uu - 0.6) ** 2 + vv**2 < 0.12**2
    assert iou(on.mask & (uu > 0.3), small_truth) > 0.9  # the filled ring is kept as it was
    np.testing.assert_array_equal(on.mask & (uu > 0.3), off.mask & (uu > 0.3))


def test_open_arc_beside_a_filled_ring_stays_open():
    rng = np.random.default_rng(7)
    small = ring_with_gap(400, (0.6, 0.0), 0.12, 0.0, rng)
    t = np.linspace(0.9, 5.4, 600)  # an arc with a 100 px wide mouth
    arc = np.stack([-0.3 + 0.45 * np.cos(t), 0.45 * np.sin(t)], axis=1)
    mask = rasterize(np.concatenate([small, arc]), R)
    off = solidify(mask, open_radius_cap=0)
    on = solidify(mask)
    np.testing.assert_array_equal(on.mask, off.mask)


# -- local outlier filter (Params.outlier_k, outlier_ratio) -------------------
def outlier_cloud(rng):
    """Unit-sphere points with density 1:10 along x (spacing ~0.03 to ~0.1), plus 60
    strays 0.15-0.4 off it: several spacings, but within a closing radius of it."""
    p = rng.normal(size=(60000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    keep = rng.uniform(size=len(p)) < 0.1 + 0.9 * (p[:, 0] + 1) / 2
    surf = p[keep][:8000]
    d = rng.normal(size=(60, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    strays = d * rng.uniform(1.15, 1.4, (60, 1))
    return surf, strays


def test_outlier_filter_drops_strays_and_keeps_sparse_surface():
    from neusoga_warp.observe.outliers import outlier_mask

    rng = np.random.default_rng(3)
    surf, strays = outlier_cloud(rng)
    drop = outlier_mask(np.concatenate([surf, strays]), k=8, ratio=2.0)
    caught = drop[len(surf) :].mean()
    false = drop[: len(surf)]
    sparse = surf[:, 0] < -0.5  # the sparse side, about 1/5 of the dense side's density
    assert caught > 0.9, caught
    assert false.mean() < 0.005, false.sum()
    assert false[sparse].mean() < 0.01, false[sparse].sum()
    assert not outlier_mask(np.concatenate([surf, strays]), ratio=0).any()


def test_outlier_filter_drops_strays_detached_from_the_cloud():
    """Strays that are each other's neighbours pass the local rule (their d_k is
    their neighbours'); the detached rule drops them (their component of the
    neighbour graph holds no core point), and keeps every point of a surface
    sampled 1:10 along x."""
    from neusoga_warp.observe import outliers

    rng = np.random.default_rng(5)
    p = rng.normal(size=(40000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    keep = rng.uniform(size=len(p)) < 0.1 + 0.9 * (p[:, 0] + 1) / 2  # density 1:10 along x
    surf = p[keep][:8000]
    # 80 strays in 20 clusters of four, each cluster tight and far from the sphere
    centres = rng.uniform(-1.3, 1.3, (400, 3))
    centres = centres[np.abs(np.linalg.norm(centres, axis=1) - 1) > 0.35][:20]
    strays = np.repeat(centres, 4, axis=0) + rng.normal(0, 0.01, (80, 3))
    cloud = np.concatenate([surf, strays])
    drop = outliers.outlier_mask(cloud)
    assert not drop[: len(surf)].any()
    assert drop[len(surf) :].all()
    # the local rule alone misses about half of them (0.54 caught)
    monkey = outliers.DETACH_FACTOR
    try:
        outliers.DETACH_FACTOR = np.inf
        assert outliers.outlier_mask(cloud)[len(surf) :].mean() < 0.7
    finally:
        outliers.DETACH_FACTOR = monkey
    np.testing.assert_array_equal(outliers.outlier_mask_reference(cloud), drop)


def test_outlier_params_default_validation_and_metadata():
    import inspect

    from neusoga_warp.model import Model
    from neusoga_warp.observe.outliers import outlier_mask
    from neusoga_warp.pipeline import build_model

    assert Params().outlier_k == 8 and Params().outlier_ratio == 2.0
    sig = inspect.signature(outlier_mask).parameters  # the function's defaults are the same
    assert (sig["k"].default, sig["ratio"].default) == (Params().outlier_k, Params().outlier_ratio)
    with pytest.raises(NeusogaError, match="outlier_ratio"):
        Params(outlier_ratio=0.5).validate()
    with pytest.raises(NeusogaError, match="outlier_k"):
        Params(outlier_k=0).validate()
    rng = np.random.default_rng(3)
    surf, strays = outlier_cloud(rng)
    p = Params(raster=64, slices=16)
    model = build_model(np.concatenate([surf[:3000], strays[:20]]), p, workers=1)
    assert 17 <= model.metadata["outliers_dropped"] <= 22
    assert model.metadata["n_points"] == 3020
    d = model.to_dict()
    assert d["params"]["outlier_ratio"] == 2.0
    off = build_model(surf[:3000], Params(raster=64, slices=16, outlier_ratio=0), workers=1)
    d0 = off.to_dict()
    assert "outlier_ratio" not in d0["params"] and "outlier_k" not in d0["params"]
    assert Model.from_dict(d0).params.outlier_ratio == 0


# -- sheets seen edge-on (Params.sheet_px) -------------------------------------
def test_sheet_seen_edge_on_survives_in_the_field():
    from neusoga_warp.observe import mask_to_rings, rings_to_sheet_mask

    t = np.random.default_rng(5).uniform(0, 1, 100)
    line = np.stack([-0.6 + 1.2 * t, -0.1 + 0.25 * t], axis=1)  # a panel cut across
    mask = rasterize(line, R)
    s = np.linspace(0, 1, 2000)
    segment = rasterize(np.stack([-0.6 + 1.2 * s, -0.1 + 0.25 * s], axis=1), R)
    cover = {}
    for w in (0, 1):
        sol = solidify(mask, sheet_px=w)
        rings = mask_to_rings(sol.mask, raster=R)
        field = rings_to_sheet_mask(rings, R, delta=2.0 / R) if rings else np.zeros((R, R))
        cover[w] = (field[segment] > 0.5).mean()
        near = ndimage.distance_transform_edt(~segment) <= w + 1.5
        assert not ((field > 0.5) & ~near).any()  # no wider than 2 w + 1 around the panel
    assert cover[0] < 0.5, cover  # the bare closing: 1-2 px, the field mostly below 0.5
    assert cover[1] > 0.95, cover


def test_sheet_thickening_leaves_thick_parts_alone():
    from neusoga_warp.observe.solidify import thicken_sheets

    c = pixel_centers(R)
    uu, vv = np.meshgrid(c, c, indexing="ij")
    disk = uu**2 + vv**2 < 0.4**2
    out = thicken_sheets(disk, 1)
    assert (out ^ disk).sum() <= 0.002 * disk.sum()
    assert Params().sheet_px == 1
    with pytest.raises(NeusogaError, match="sheet_px"):
        Params(sheet_px=-1).validate()


# -- slices mended from their neighbours (Params.mend_px) ----------------------
def test_mend_between_fills_a_crack_and_leaves_slivers():
    from neusoga_warp.observe.solidify import mend_between

    c = pixel_centers(R)
    uu, vv = np.meshgrid(c, c, indexing="ij")
    prev = (np.abs(uu) < 0.5) & (np.abs(vv) < 0.4)
    nxt = (np.abs(uu - 0.01) < 0.5) & (np.abs(vv) < 0.4)  # shifted ~1 px
    empty = np.zeros_like(prev)
    out = mend_between(prev, empty, nxt, 2)
    assert iou(out, prev & nxt) > 0.99
    # a slice one pixel smaller than its neighbours differs by slivers only
    assert mend_between(prev, ndimage.binary_erosion(prev), nxt, 2) is None
    assert mend_between(prev, empty, nxt, 0) is None  # off
    # a region only one neighbour has is no crack
    assert mend_between(prev, empty, empty, 2) is None
    assert Params().mend_px == 2
    with pytest.raises(NeusogaError, match="mend_px"):
        Params(mend_px=-1).validate()


def cube_without_an_edge_strip(n, rng):
    """Points on the faces of [-1, 1]^3, minus the part of the top face (y = 1)
    and the upper side faces with |x| < 0.12: the x-slice at x = 0 sees an open
    U, 58 px across at R = 64, which no closing radius up to the cap bridges."""
    f = rng.integers(0, 6, n)
    p = rng.uniform(-1, 1, (n, 3))
    p[np.arange(n), f // 2] = np.where(f % 2 == 0, -1.0, 1.0)
    gap = (np.abs(p[:, 0]) < 0.12) & (p[:, 1] > 0.6)
    return p[~gap]


def test_mend_closes_the_crack_one_sparse_slice_cuts_through_the_solid():
    from neusoga_warp.backends import get_backend
    from neusoga_warp.model import Model
    from neusoga_warp.pipeline import build_model

    pts = cube_without_an_edge_strip(12000, np.random.default_rng(8))
    be = get_backend("numpy")
    centre = np.zeros((1, 3))
    got = {}
    for w in (0, 2):
        # without the borrowed dots, which close this crack by themselves (below)
        p = Params(raster=64, slices=16, consensus="intersection", mend_px=w, borrow_spacings=0)
        model = build_model(pts, p, workers=1)
        parts = be.evaluate_points(model, centre, parts=True)
        got[w] = (float(parts["x"][0]), float(parts["field"][0]), model)
    assert got[0][0] < 0.5 and got[0][1] < 0.5, got  # the crack (the setup is right)
    assert got[2][0] > 0.9 and got[2][1] > 0.9, got
    mended = got[2][2].metadata["slices_mended"]
    assert 1 <= mended["x"] <= 2, mended  # the slice at x = 0 (and no more than its neighbour)
    d = got[2][2].to_dict()
    assert d["params"]["mend_px"] == 2
    d0 = got[0][2].to_dict()  # off: the key is left out, and a file without it loads as off
    assert "mend_px" not in d0["params"] and "slices_mended" not in d0["metadata"]
    assert Model.from_dict(d0).params.mend_px == 0


def test_borrowed_dots_close_the_crack_without_mending():
    # the points beside the sparse slab, moved along their tangent planes onto the
    # slice (observe.tangent), fill its line where its own points do not
    from neusoga_warp.backends import get_backend
    from neusoga_warp.pipeline import build_model

    pts = cube_without_an_edge_strip(12000, np.random.default_rng(8))
    p = Params(raster=64, slices=16, consensus="intersection", mend_px=0)
    model = build_model(pts, p, workers=1)
    parts = get_backend("numpy").evaluate_points(model, np.zeros((1, 3)), parts=True)
    assert float(parts["x"][0]) > 0.9 and float(parts["field"][0]) > 0.9


def test_mend_leaves_a_clean_solid_alone():
    from neusoga_warp.pipeline import build_model

    rng = np.random.default_rng(9)
    p = rng.normal(size=(12000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    model = build_model(p, Params(raster=64, slices=16, consensus="vote"), workers=1)
    assert model.metadata["slices_mended"] == {"x": 0, "y": 0, "z": 0}


@pytest.mark.parametrize("k", [8, 5])
def test_outlier_mask_equals_the_plain_rule(k, monkeypatch):
    # Morton order, blocked queries and the sort-median give the rule's mask exactly
    from neusoga_warp.observe import outliers

    rng = np.random.default_rng(11)
    surf, strays = outlier_cloud(rng)
    noise = rng.normal(0.0, 0.02, surf.shape)  # distinct distances: no ties at rank k
    cloud = np.concatenate([surf + noise, strays, surf[:500] + noise[:500]])  # 500 duplicates
    cloud = cloud * np.array([3.0, 1.0, 0.2]) + np.array([5.0, -2.0, 1e3])  # any box
    ref = outliers.outlier_mask_reference(cloud, k=k, ratio=2.0)
    assert 10 < ref.sum() < 200  # the rule drops the strays, not the cloud
    monkeypatch.setattr(outliers, "QUERY_BLOCK", 997)  # many blocks, a ragged last one
    np.testing.assert_array_equal(outliers.outlier_mask(cloud, k=k, ratio=2.0), ref)
    perm = rng.permutation(len(cloud))  # the input order does not matter
    np.testing.assert_array_equal(outliers.outlier_mask(cloud[perm], k=k), ref[perm])


def test_morton_order_is_a_permutation_along_the_curve():
    from neusoga_warp.observe.outliers import morton_order

    g = np.stack(np.meshgrid(*[np.arange(4.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    order = morton_order(g[::-1], bits=2)
    assert sorted(order) == list(range(64))
    # the first 8 of a 4^3 grid in Z order: the 2^3 corner block at the origin
    assert g[::-1][order[:8]].max() == 1.0 and g[::-1][order[8:]].max(axis=1).min() >= 1.0


def test_mend_slice_and_mend_stack_agree():
    """The pool's `mend_slice` (mend, then trace once) gives the sheet `mend_stack`
    gives for a slice with a crack, and the slice's own rings where nothing mends."""
    from neusoga_warp.model import Params
    from neusoga_warp.observe.cloud import ImageTask, mend_slice, mend_stack, trace_rings

    params = Params(raster=64, fit="raster", mend_px=2)
    R = params.raster
    yy, xx = np.mgrid[:R, :R]
    disk = np.hypot(yy - 30, xx - 33) < 14

    def pack(m):
        return (np.packbits(m), m.shape, (0, 0))

    solids = [pack(disk), None, pack(disk), pack(disk)]  # slice 1 empty: a crack
    task = ImageTask(None, (0, 0), params)
    mended = mend_stack(solids, params)
    assert set(mended) == {1}
    sheet, did, _, _ = mend_slice(task, solids[0], solids[1], solids[2])
    assert did
    assert len(sheet.rings) == len(mended[1].rings) == 1
    np.testing.assert_array_equal(sheet.rings[0], mended[1].rings[0])  # same function
    # slice 2 (neighbours: the empty slice and a disk): nothing to add, its own rings
    sheet2, did2, _, _ = mend_slice(task, solids[1], solids[2], solids[3])
    assert not did2
    own = trace_rings(disk, (0, 0), params, None)
    assert len(sheet2.rings) == len(own) == 1
    np.testing.assert_array_equal(sheet2.rings[0], own[0])
    assert mend_slice(task, None, None, None)[0].rings == []


def test_mend_between_fills_a_thin_walls_gap_but_not_a_thin_sliver():
    """A wall 2 px thick seen edge-on, with a gap in this slice only: the gap is
    mended (the opening alone removes so thin a strip); a 1-2 px sliver along the
    slice's own boundary is not (`mend_between`, thin walls)."""
    from neusoga_warp.observe.solidify import mend_between

    wall = np.zeros((120, 120), bool)
    wall[10:110, 40:42] = True  # 2 px thick, 100 px long
    blob = np.zeros_like(wall)
    blob[20:60, 70:100] = True
    prev = nxt = wall | blob
    cur = prev.copy()
    cur[50:70, 40:42] = False  # the wall's dots left a 20 px gap here
    out = mend_between(prev, cur, nxt, 2)
    assert out is not None and np.array_equal(out, prev)
    # a gap shorter than 2 w + 1 px is the closing's job, and stays
    short = prev.copy()
    short[50:54, 40:42] = False
    assert mend_between(prev, short, nxt, 2) is None
    # neighbours 1-2 px wider than the slice all round: slivers only, left alone
    big = np.zeros_like(wall)
    big[18:62, 68:102] = True
    assert mend_between(big, blob, big, 2) is None


# -- thin straight parts linked end to end (solidify(link_ends=True)) ----------
def _dotted(segments, rng, spacing):
    """Points along straight segments ((x0, y0), (x1, y1)), ``spacing`` apart (jittered
    by a tenth of it), from end to end."""
    pts = []
    for (x0, y0), (x1, y1) in segments:
        n = max(2, int(np.hypot(x1 - x0, y1 - y0) / spacing) + 1)
        t = np.clip(np.linspace(0, 1, n) + rng.uniform(-0.1, 0.1, n) / (n - 1), 0, 1)
        pts.append(np.stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)], axis=1))
    return np.concatenate(pts)


def test_link_ends_joins_a_walls_gap_and_leaves_openings_alone():
    """A wall seen edge-on (a dotted line, 6 px between dots) with a 16 px gap the
    closing cannot bridge (its radius stops at 6): `link_ends` joins the two
    pieces; a 40 px opening (more than LINK_SPACINGS point spacings) stays open,
    and nothing links two parallel walls 14 px apart across."""
    from neusoga_warp.observe.solidify import LINK_SPACINGS

    rng = np.random.default_rng(12)
    P = 2.0 / R
    sp = 6 * P
    gap, opening = 16 * P, 40 * P
    wall = [((-0.6, 0.3), (-0.02 - gap / 2, 0.3)), ((-0.02 + gap / 2, 0.3), (0.6, 0.3))]
    # parallel walls 14 px apart: within reach across, but not ahead of either's ends
    par = [((-0.6, -0.1), (0.6, -0.1)), ((-0.6, -0.1 - 14 * P), (0.6, -0.1 - 14 * P))]
    wide = [((-0.6, -0.5), (-opening / 2, -0.5)), ((opening / 2, -0.5), (0.6, -0.5))]
    mask = rasterize(_dotted(wall + par + wide, rng, sp), R)
    plain = solidify(mask, sheet_px=1).mask
    linked = solidify(mask, sheet_px=1, link_ends=True).mask

    def row_cover(m, y, x0, x1):  # the share of x0..x1 covered within 2 px of y
        j = int((y + 1) / P)
        i0, i1 = int((x0 + 1) / P), int((x1 + 1) / P)
        return m[i0:i1, j - 2 : j + 3].any(axis=1).mean()

    # the wall's gap: open without the links, closed with them
    assert row_cover(plain, 0.3, -0.02 - gap / 2, -0.02 + gap / 2) < 0.5
    assert row_cover(linked, 0.3, -0.02 - gap / 2, -0.02 + gap / 2) == 1.0
    # the 40 px opening stays open (over LINK_SPACINGS spacings of 6 px)
    assert 16 <= LINK_SPACINGS * 6 < 40
    assert row_cover(linked, -0.5, -opening / 4, opening / 4) == 0.0
    # nothing is added across the parallel walls, nor anywhere far from the dots
    between = np.zeros_like(mask)  # (the first coordinate is the raster's rows)
    j0, j1 = int((-0.1 - 14 * P + 1) / P) + 3, int((-0.1 + 1) / P) - 2
    between[int(0.45 / P) : int(1.55 / P), j0:j1] = True
    assert not (linked & between).any()
    near = ndimage.distance_transform_edt(~mask) <= gap / P / 2 + 2
    assert not (linked & ~plain & ~near).any()
    # what is added is the gap's strip, 3 px thick (sheet_px = 1), and no more
    assert (linked & ~plain).sum() <= 3 * (16 + 4)


def test_link_ends_leaves_curves_and_blobs_alone():
    """A dotted arc (a curve: its pieces are not straight lines) and a filled disk
    are not linked to anything: the same solid with and without `link_ends`."""
    rng = np.random.default_rng(13)
    th = np.sort(rng.uniform(0.2, 2.6, 120))
    arc = 0.5 * np.stack([np.cos(th), np.sin(th)], axis=1)
    c = pixel_centers(R)
    uu, vv = np.meshgrid(c, c, indexing="ij")
    mask = rasterize(arc, R) | ((uu + 0.3) ** 2 + (vv + 0.4) ** 2 < 0.1**2)
    a = solidify(mask, sheet_px=1).mask
    b = solidify(mask, sheet_px=1, link_ends=True).mask
    assert (a ^ b).sum() <= 0.01 * a.sum()
