"""Slices' holes by the nesting of their dotted boundaries (observe/nesting.py, Params.holes)."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import torus

from neusoga_warp.model import Model, Params
from neusoga_warp.observe.cloud import observe_cloud
from neusoga_warp.observe.nesting import cut_nested_holes, nested_holes
from neusoga_warp.observe.solidify import solidify


def dotted_circle(img, c, r, step_px=1.6, rng=None, gap_deg=0.0):
    """Pixels of a dotted circle (one dot every ``step_px`` of arc), an optional gap."""
    n = int(2 * np.pi * r / step_px)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    if rng is not None:
        t = t + rng.uniform(-0.3, 0.3, n) * step_px / r
    keep = (np.degrees(t) % 360) >= gap_deg
    i = np.round(c[0] + r * np.cos(t[keep])).astype(int)
    j = np.round(c[1] + r * np.sin(t[keep])).astype(int)
    img[i, j] = True
    return img


def disc(shape, c, r):
    ii, jj = np.indices(shape)
    return (ii - c[0]) ** 2 + (jj - c[1]) ** 2 <= r * r


def closed(dots):
    sol = solidify(dots)
    return sol, cut_nested_holes(dots, sol.mask, sol.radius)


def test_annulus_gets_its_hole_back():
    dots = np.zeros((200, 200), bool)
    dotted_circle(dots, (100, 100), 80, rng=np.random.default_rng(0))
    dotted_circle(dots, (100, 100), 40, rng=np.random.default_rng(1))
    sol, out = closed(dots)
    truth = disc(dots.shape, (100, 100), 80) & ~disc(dots.shape, (100, 100), 40)
    assert sol.mask[100, 100]  # fill_holes filled the hole (SPEC 6.4 as written)
    assert not out[100, 100]
    iou = (out & truth).sum() / (out | truth).sum()
    assert iou > 0.97, iou  # the annulus within about a pixel of its two circles
    # nothing outside the hole changed
    assert not (out & ~sol.mask).any()


def test_single_boundary_and_thin_wall_unchanged():
    one = dotted_circle(np.zeros((200, 200), bool), (100, 100), 70)
    sol, out = closed(one)
    np.testing.assert_array_equal(out, sol.mask)
    # two boundaries closer than the closing merge into one band: a wall stays filled
    # (nothing to tell it from a solid section's single band), as before
    wall = dotted_circle(np.zeros((200, 200), bool), (100, 100), 70)
    dotted_circle(wall, (100, 100), 68)
    sol, out = closed(wall)
    np.testing.assert_array_equal(out, sol.mask)


def test_island_in_hole_in_annulus():
    dots = np.zeros((240, 240), bool)
    for r in (100, 65, 30):  # depth 1 (solid), 2 (hole), 3 (island: solid again)
        dotted_circle(dots, (120, 120), r)
    _, out = closed(dots)
    assert out[120, 120 + 80]  # the annulus
    assert not out[120, 120 + 48]  # the hole between r = 30 and 65
    assert out[120, 120]  # the island inside the hole


def test_inner_gap_wider_than_the_closing():
    # the inner circle has a 25-degree gap (17 px): the closing at its radius leaves the
    # hole connected to the annulus; the nesting is read again at 2x and 3x the radius
    dots = np.zeros((200, 200), bool)
    dotted_circle(dots, (100, 100), 80)
    dotted_circle(dots, (100, 100), 40, gap_deg=25.0)
    _, out = closed(dots)
    assert not out[100, 100]
    assert out[100, 100 + 60]


def test_nested_holes_needs_two_levels():
    band = np.zeros((50, 50), bool)
    band[10:40, 10:40] = True
    h = nested_holes(np.zeros_like(band), band, 2)
    assert not h.any()


@pytest.mark.parametrize("holes", ["nested", "fill"])
def test_torus_z_slices(holes):
    pts, _ = torus(10000, np.random.default_rng(3))
    model, _ = observe_cloud(pts, Params(holes=holes), workers=1)
    st = model.stacks[2]
    two = sum(len(s.rings) == 2 for s in st.sheets)
    # the torus' z-sections through its hole are annuli (an outer ring and a hole);
    # filled, every one is a disc
    if holes == "nested":
        assert two >= len(st.sheets) - 4, [len(s.rings) for s in st.sheets]
    else:
        assert two == 0


def test_old_files_read_as_fill(tmp_path):
    p = Params()
    d = p.to_dict()
    d.pop("holes")
    m = Model.from_dict(
        {
            "format": "neusoga-model",
            "version": 2,
            "transform": {"center": [0, 0, 0], "scale": 1.0},
            "params": d,
            "views": [{"axis": a, "rings": []} for a in range(3)],
            "stacks": [
                {"axis": a, "positions": [0.0], "spacing": 0.1, "sheets": [{"rings": []}]}
                for a in range(3)
            ],
        }
    )
    assert m.params.holes == "fill"
    with pytest.raises(Exception, match="holes must be one of"):
        Params(holes="parity").validate()
