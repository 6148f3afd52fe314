"""Robust observation (issue 6): each heuristic, its parameter and default."""

import numpy as np
import pytest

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
