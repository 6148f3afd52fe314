"""Dots borrowed along the tangent planes (observe.tangent, Params.borrow_spacings)."""

from __future__ import annotations

import numpy as np
import pytest

from neusoga_warp.model import Params
from neusoga_warp.observe import tangent
from neusoga_warp.observe.cloud import observe_cloud
from neusoga_warp.observe.raster import slab_layouts

R = 256
PX = 2.0 / R


def _sphere(n, r=0.8, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    return r * p / np.linalg.norm(p, axis=1, keepdims=True)


def _plate(n, seed=0, half=(0.85, 0.85), thick=0.0):
    """Points on the plane x = 0 (and, with ``thick``, on x = thick too)."""
    rng = np.random.default_rng(seed)
    p = np.zeros((n, 3))
    p[:, 1] = rng.uniform(-half[0], half[0], n)
    p[:, 2] = rng.uniform(-half[1], half[1], n)
    if thick:
        p[n // 2 :, 0] = thick
    return p


def test_normals_of_a_sphere_are_radial():
    q = _sphere(6000)
    nrm, ok = tangent.local_normals(q)
    assert ok.mean() > 0.99
    cos = np.abs(np.sum(nrm * q / np.linalg.norm(q, axis=1, keepdims=True), axis=1))
    assert np.median(cos) > 0.995
    assert np.percentile(cos, 5) > 0.97


def test_normals_of_a_wall_sampled_on_both_faces():
    # both faces (3 px apart) within most neighbourhoods: the smallest axis is
    # still the wall's normal, and PLANAR_MAX keeps it (0.05 kept ~20%)
    q = _plate(8000, thick=3 * PX)
    nrm, ok = tangent.local_normals(q)
    assert ok.mean() > 0.95
    c = np.abs(nrm[:, 0])
    assert np.median(c) > 0.95 and np.percentile(c, 10) > 0.8


def _interior_right(q, nrm, axis=0, cos=0.9):
    """Share of the points away from a plate's rim whose normal is the plate's (x)."""
    inner = (np.abs(q[:, 1]) < 0.7) & (np.abs(q[:, 2]) < 0.7)
    return float((np.abs(nrm[inner, axis]) > cos).mean())


@pytest.mark.parametrize("n", [2000, 3000, 4000])
def test_normals_of_a_thick_wall_sampled_on_both_faces(n):
    # faces 8 px apart, 3-5 px between a face's points: 16 neighbours spread as
    # far across the wall as along it, and their smallest axis lies in the wall
    # at half the points (measured: 0.51 / 0.43 / 0.48 of the interior right);
    # the wider neighbourhoods there find the wall's normal
    q = _plate(n, thick=8 * PX)
    alone, _ = tangent.local_normals(q, scales=())
    nrm, ok = tangent.local_normals(q)
    assert _interior_right(q, alone) < 0.6  # the case exists
    assert _interior_right(q, nrm) > 0.9, _interior_right(q, nrm)
    assert ok.mean() > 0.99


def test_wider_neighbourhoods_only_where_the_normal_is_ill_defined():
    # every 16-neighbourhood of a dense sphere defines its plane: the normals are
    # exactly those of 16 neighbours alone
    q = _sphere(6000)
    a, ok_a = tangent.local_normals(q, scales=())
    b, ok_b = tangent.local_normals(q)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ok_a, ok_b)


def test_a_thick_edge_on_wall_lends_its_band():
    # the 8 px wall seen edge-on by the z-slices: nearly every point of a slice's
    # band outside its slab lends a dot, on the wall's two lines
    q = _plate(3000, seed=2, thick=8 * PX)
    lay, bor = _borrowed(q, 2)
    lent, band = 0, 0
    for k, alpha in enumerate(lay.positions):
        d = np.abs(q[:, 2] - alpha)
        inner = np.abs(q[:, 1]) < 0.7
        band += int(np.sum(inner & (d > lay.half_width) & (d <= 2.0 * lay.spacing)))
        x = -1 + (bor[k] // R + 0.5) * PX
        y = -1 + (bor[k] % R + 0.5) * PX
        lent += int(np.sum(np.abs(y) < 0.7))
        # each dot on one of the two faces (x = 0 or 8 px), within the shift
        on = np.minimum(np.abs(x), np.abs(x - 8 * PX))
        assert on.max(initial=0.0) <= (tangent.TANGENT_SHIFT_PX + 1.0) * PX
    assert lent > 0.9 * band, (lent, band)


def test_a_dot_never_moves_farther_than_the_shift():
    # whatever the normals (an isotropic scatter has none worth the name), a
    # borrowed dot lies within TANGENT_SHIFT_PX (plus a pixel's rounding) of
    # the plane position of a point of its band
    from scipy.spatial import cKDTree

    q = np.random.default_rng(1).uniform(-0.5, 0.5, (3000, 3))
    lay, bor = _borrowed(q, 1)
    u, v = 0, 2
    for k, alpha in enumerate(lay.positions):
        if not len(bor[k]):
            continue
        band = np.abs(q[:, 1] - alpha) <= 2.0 * lay.spacing
        tree = cKDTree(q[band][:, [u, v]])
        x = -1 + (bor[k] // R + 0.5) * PX
        y = -1 + (bor[k] % R + 0.5) * PX
        d, _ = tree.query(np.c_[x, y])
        assert d.max() <= (tangent.TANGENT_SHIFT_PX + np.sqrt(0.5) + 1e-9) * PX


def test_points_at_one_spot_have_no_normal():
    q = np.zeros((20, 3))
    _, ok = tangent.local_normals(q)
    assert not ok.any()


def _borrowed(q, axis, band=2.0):
    lay = slab_layouts(q, slices=64, gamma=0.75, R=R)[axis]
    nrm, ok = tangent.local_normals(q)
    return lay, tangent.borrowed_pixels(lay, q, nrm, ok, R, band)


def test_borrowed_dots_land_on_the_section():
    # a sphere's z-slices: each borrowed dot lies where the sphere crosses the
    # slice plane (radius sqrt(r^2 - alpha^2)) within the shift allowed plus the
    # second-order error and a pixel's rounding
    r = 0.8
    q = _sphere(10000, r)
    lay, bor = _borrowed(q, 2)
    total = 0
    for k, alpha in enumerate(lay.positions):
        pix = bor[k]
        if not len(pix):
            continue
        total += len(pix)
        x = -1 + (pix // R + 0.5) * PX
        y = -1 + (pix % R + 0.5) * PX
        rc = np.sqrt(max(r * r - alpha * alpha, 0.0))
        err = np.abs(np.hypot(x, y) - rc) / PX
        # near the poles the section is small and the move is limited by the
        # shift; everywhere within shift + rounding + curvature
        assert np.percentile(err, 95) < 2.0, (k, alpha)
    assert total > 5000  # they are many (the band outside the slab)


def test_edge_on_wall_borrows_and_face_on_wall_does_not():
    q = _plate(4000)
    # x = 0 plane: seen edge-on by the z-slices (a line along y), face-on by x-slices
    lay, bor = _borrowed(q, 2)
    k = len(lay.positions) // 2
    i0, i1 = lay.bounds[k]
    assert len(bor[k]) > 1.5 * (i1 - i0)  # the band outside the slab: more than the slab
    x = -1 + (bor[k] // R + 0.5) * PX
    assert np.abs(x).max() < 1.5 * PX  # not moved off the wall's line
    lay, bor = _borrowed(q, 0)
    assert sum(len(b) for b in bor) == 0  # face-on: every move is unbounded


def test_band_of_zero_width_borrows_nothing():
    q = _sphere(3000)
    _, bor = _borrowed(q, 1, band=0.75)  # the band is the slab itself
    assert sum(len(b) for b in bor) == 0


def _breaks(model, axis):
    """Rings per non-empty slice of a stack (a broken line is several rings)."""
    st = model.stacks[axis]
    n = [len(s.rings) for s in st.sheets if len(s.rings)]
    return float(np.mean(n)), len(n)


def test_a_sparse_edge_on_wall_stays_whole():
    # 1500 points on a 1.7 x 1.7 wall (two faces 0.02 apart): a z-slab's line
    # has gaps wider than the closing; borrowing the band's points mends most
    q = _plate(1500, seed=3, thick=0.02)
    off = Params(borrow_spacings=0.0, slices=64)
    on = Params(slices=64)
    m_off, _ = observe_cloud(q, off, workers=1)
    m_on, _ = observe_cloud(q, on, workers=1)
    rings_off, n_off = _breaks(m_off, 2)
    rings_on, n_on = _breaks(m_on, 2)
    # measured: 2.53 rings per slice without, 1.34 with (breaks 1.53 -> 0.34)
    assert rings_off - 1 > 1.0  # the line breaks without
    assert rings_on - 1 < (rings_off - 1) / 3, (rings_off, rings_on)
    assert n_on >= n_off
    assert m_on.params.borrow_spacings == 2.0
    assert m_off.params.borrow_spacings == 0.0


def test_dense_clouds_borrow_nothing(monkeypatch):
    import neusoga_warp.observe.cloud as cloud

    q = _plate(1500, seed=3, thick=0.02)
    monkeypatch.setattr(tangent, "TANGENT_MAX_POINTS", 1000)
    m_capped, _ = cloud.observe_cloud(q, Params(slices=64), workers=1)
    m_off, _ = cloud.observe_cloud(q, Params(borrow_spacings=0.0, slices=64), workers=1)
    assert "points_borrowed" not in m_capped.metadata
    for a in range(3):
        for s0, s1 in zip(m_capped.stacks[a].sheets, m_off.stacks[a].sheets, strict=True):
            assert len(s0.rings) == len(s1.rings)
            for r0, r1 in zip(s0.rings, s1.rings, strict=True):
                np.testing.assert_array_equal(r0, r1)


def test_closed_form_eigenvectors_match_eigh():
    rng = np.random.default_rng(5)
    a = rng.normal(size=(2000, 3, 3))
    c = np.einsum("nij,nkj->nik", a, a)  # symmetric positive semi-definite
    c[:10] = np.diag([1.0, 2.0, 3.0])  # diagonal ones
    c[10:20] = np.diag([1.0, 1.0, 0.0])  # a repeated eigenvalue above the smallest
    v = tangent.smallest_eigenvectors(c)
    w = np.linalg.eigh(c)[1][:, :, 0]
    np.testing.assert_allclose(np.abs(np.sum(v * w, axis=1)), 1.0, atol=1e-6)


@pytest.mark.parametrize("bad", [0.5, -1.0, 9.0, float("nan")])
def test_impossible_band_is_refused(bad):
    from neusoga_warp.errors import NeusogaError

    with pytest.raises(NeusogaError, match="borrow_spacings"):
        Params(borrow_spacings=bad).validate()


def test_files_without_the_key_load_as_off():
    from neusoga_warp.model import Model

    q = _sphere(2000)
    m, _ = observe_cloud(q, Params(), workers=1)
    d = m.to_dict()
    d["params"].pop("borrow_spacings")
    assert Model.from_dict(d).params.borrow_spacings == 0.0


def test_a_stray_in_empty_space_lends_nothing():
    q = np.concatenate([_sphere(4000), [[0.0, 0.0, 0.05], [0.05, 0.0, 0.0]]])
    _, ok = tangent.local_normals(q)
    assert not ok[-2:].any()  # their 16th neighbours lie on the sphere, 0.75 away
    assert ok[:-2].mean() > 0.99


def test_a_point_off_its_neighbours_plane_lends_nothing():
    # a stray 3 px beside a clean wall (the outlier filter keeps such points): its
    # 15 neighbours lie on the wall, it does not; a noisy wall's points all lend
    q = _plate(6000, seed=4)
    q = np.concatenate([q, [[3 * PX, 0.1, 0.1], [-3 * PX, -0.2, 0.3]]])
    _, ok = tangent.local_normals(q)
    assert not ok[-2:].any()
    assert ok[:-2].mean() > 0.99
    noisy = _plate(6000, seed=5)
    noisy[:, 0] += np.random.default_rng(6).normal(0.0, 1.0 * PX, len(noisy))
    _, ok = tangent.local_normals(noisy)
    assert ok.mean() > 0.9


def _tilted_plate(n, deg, seed=0, half=0.6):
    """Points on a square plate through the origin whose normal is ``deg`` degrees
    out of the z-slices' plane (0: the plate is edge-on to them): ``y = z tan(deg)``."""
    rng = np.random.default_rng(seed)
    t = np.radians(deg)
    nrm = np.array([0.0, -np.cos(t), np.sin(t)])
    e1 = np.array([1.0, 0.0, 0.0])
    e2 = np.cross(nrm, e1)
    a, b = rng.uniform(-half, half, (2, n))
    return a[:, None] * e1 + b[:, None] * e2


def test_normal_turn_is_the_curvature():
    # about 1 / r on a sphere of radius r; about 0 on a plate, one face or two
    for r in (0.4, 0.8):
        q = _sphere(8000, r)
        _, ok, turn = tangent.local_normals(q, turn=True)
        assert ok.mean() > 0.99
        assert abs(np.median(turn) * r - 1.0) < 0.25, (r, np.median(turn) * r)
    q = _plate(8000)
    _, _, turn = tangent.local_normals(q, turn=True)
    assert np.median(turn) < 0.1, np.median(turn)  # a sphere of r = 0.8: 1.25
    # a wall sampled on both faces 3 px apart: each neighbourhood holds both, and
    # the normals scatter as much as on a sphere of r ~ 0.75 (measured 1.35):
    # such a wall still lends ~5 px far (~7 px at a 0.25 px tolerance), not the cap
    q = _plate(8000, thick=3 * PX)
    _, _, turn = tangent.local_normals(q, turn=True)
    reach = np.sqrt(2 * tangent.TANGENT_CURVE_TOL_PX / (np.median(turn) * PX))
    assert 4.0 < reach < tangent.TANGENT_SHIFT_MAX_PX, reach


def _dots_xy(pix):
    return -1 + (pix // R + 0.5) * PX, -1 + (pix % R + 0.5) * PX


def test_a_flat_wall_at_an_angle_lends_farther_and_on_its_section():
    # a plate 75 degrees from edge-on to the z-slices: outside its slab, every
    # point moves more than TANGENT_SHIFT_PX along it (>= 0.75 spacings x tan 75
    # = 11 px), so without the normal turn nothing is lent; with it (a plane:
    # no turn) the band's points land on the plate's line in the slice
    # (y = z tan 75), within a pixel's rounding and the second-order tolerance,
    # and only those that move at most TANGENT_SHIFT_MAX_PX (the band's outer
    # part, up to 2 spacings x tan 75 = 29 px, is not lent)
    deg = 75
    q = _tilted_plate(6000, deg)
    lay = slab_layouts(q, slices=64, gamma=0.75, R=R)[2]
    n, ok, turn = tangent.local_normals(q, turn=True)
    plain = tangent.borrowed_pixels(lay, q, n, ok, R, 2.0)
    far = tangent.borrowed_pixels(lay, q, n, ok, R, 2.0, turn=turn)
    assert sum(len(b) for b in plain) == 0
    tan = np.tan(np.radians(deg))
    total = 0
    for k, alpha in enumerate(lay.positions):
        if len(far[k]):
            total += len(far[k])
            _, y = _dots_xy(far[k])
            err = np.abs(y - alpha * tan) / PX
            assert err.max() <= tangent.TANGENT_CURVE_TOL_PX + np.sqrt(0.5) + 0.05, (k, err)
    d = np.abs(q[:, 2, None] - lay.positions[None, :])
    inband = (d <= 2.0 * lay.spacing) & (d > lay.half_width)
    move = d * tan / PX
    assert (inband & (move <= tangent.TANGENT_SHIFT_MAX_PX - 0.5)).sum() <= total
    assert total <= (inband & (move <= tangent.TANGENT_SHIFT_MAX_PX + 0.5)).sum()
    assert 0 < total < inband.sum()


def test_a_curved_surface_lends_no_farther_than_it_is_flat():
    # on a sphere the moved dots stay within the second-order tolerance of the
    # section (plus rounding and the tangent-plane error of the normals), and
    # the small sphere, four times as curved, lends less far than the large one
    shifts = []
    for r in (0.2, 0.8):
        q = _sphere(10000, r)
        lay = slab_layouts(q, slices=64, gamma=0.75, R=R)[2]
        n, ok, turn = tangent.local_normals(q, turn=True)
        bor = tangent.borrowed_pixels(lay, q, n, ok, R, 2.0, turn=turn)
        errs = []
        for k, alpha in enumerate(lay.positions):
            if len(bor[k]):
                x, y = _dots_xy(bor[k])
                rc = np.sqrt(max(r * r - alpha * alpha, 0.0))
                errs.append(np.abs(np.hypot(x, y) - rc) / PX)
        err = np.concatenate(errs)
        assert np.percentile(err, 95) < 1.5, (r, np.percentile(err, 95))
        kappa = np.median(turn) * PX
        shifts.append(np.sqrt(2 * tangent.TANGENT_CURVE_TOL_PX / kappa))
    assert shifts[0] < shifts[1] / 1.5
