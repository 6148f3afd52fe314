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
