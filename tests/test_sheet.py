"""Sheet implicit spline (SPEC 2) at hand-computed points."""

import numpy as np
import pytest

from neusoga_warp.reference import sheet_edges, sheet_field

SQUARE = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])  # CCW
HOLE = np.array([[-0.2, -0.2], [-0.2, 0.2], [0.2, 0.2], [0.2, -0.2]])  # CW
DELTA = 0.02


def F(rings, pts, n=2, delta=DELTA):
    return sheet_field(rings, np.asarray(pts, float), delta=delta, n=n)


@pytest.mark.parametrize("n", [1, 2, 3, 8])
def test_square_exact_inside_outside(n):
    # farther than delta from every vertex (in u) and every edge line: exactly 1 / 0
    inside = [[0.0, 0.0], [0.3, -0.4], [-0.45, 0.45 - 0.03]]
    outside = [[0.0, 0.9], [0.9, 0.0], [-0.9, -0.9], [0.0, -0.6], [2.0, 2.0]]
    np.testing.assert_array_equal(F([SQUARE], inside, n), 1.0)
    np.testing.assert_array_equal(F([SQUARE], outside, n), 0.0)


@pytest.mark.parametrize("n", [1, 2, 5])
def test_half_on_edges_away_from_vertices(n):
    pts = [[0.0, 0.5], [0.1, -0.5], [-0.3, 0.5]]  # on horizontal edges
    np.testing.assert_allclose(F([SQUARE], pts, n), 0.5, atol=1e-15)
    # on the vertical edges: W is 1 over the u-spans of top/bottom edges,
    # H(d) = 1 - 0 inside, so the field there is the u-window's value: H(0) = 0.5
    np.testing.assert_allclose(F([SQUARE], [[0.5, 0.0], [-0.5, 0.1]], n), 0.5, atol=1e-15)


def test_ring_with_hole():
    rings = [SQUARE, HOLE]
    np.testing.assert_array_equal(F(rings, [[0.0, 0.0], [0.1, 0.1]]), 0.0)  # in the hole
    np.testing.assert_array_equal(F(rings, [[0.35, 0.0], [0.0, -0.35]]), 1.0)  # in the band
    np.testing.assert_allclose(F(rings, [[0.0, 0.2], [0.0, -0.2]]), 0.5, atol=1e-15)  # hole edge


def test_island_in_hole():
    island = np.array([[-0.05, -0.05], [0.05, -0.05], [0.05, 0.05], [-0.05, 0.05]])
    np.testing.assert_array_equal(F([SQUARE, HOLE, island], [[0.0, 0.0]], delta=0.01), 1.0)
    np.testing.assert_array_equal(F([SQUARE, HOLE, island], [[0.12, 0.0]], delta=0.01), 0.0)


def test_vertical_edges_skipped_and_orientation_matters():
    e = sheet_edges([SQUARE])
    assert len(e) == 2  # the two vertical edges of the square contribute exactly 0
    np.testing.assert_array_equal(F([SQUARE[::-1]], [[0.0, 0.0]]), -1.0)  # CW = negative


def test_small_overshoot_only_near_vertices():
    rng = np.random.default_rng(1234)
    pts = rng.uniform(-1, 1, (20000, 2))
    f = F([SQUARE, HOLE], pts)
    assert f.min() >= -0.1 and f.max() <= 1.1  # "a few %" near vertices
    corners = np.concatenate([SQUARE, HOLE])
    far = np.min(np.abs(pts[:, None, 0] - corners[None, :, 0]), axis=1) > DELTA
    assert np.all((f[far] >= -1e-12) & (f[far] <= 1 + 1e-12))
