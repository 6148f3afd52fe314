"""The auto ``delta`` measure (`contour_displacement_px`) and its densified rings."""

import numpy as np
import pytest

from neusoga_warp.observe.fit import _densify, contour_displacement_px


def _square(half, n_side=1):
    c = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * half
    return c if n_side == 1 else np.repeat(c, n_side, axis=0)


def test_densify_steps_along_every_ring_and_counts_them():
    """Each closed ring is cut into steps of at most one pixel, its closing edge included;
    the samples come ring after ring with each ring's count."""
    pixel = 0.5
    rings = [_square(1.0), np.array([[0.0, 0.0], [1.5, 0.0], [0.0, 0.2]])]
    pts, per_ring = _densify(rings, pixel)
    # square of side 2 (4 px) per edge: 4 steps per edge; the triangle: 3 + 4 + 1 steps
    assert list(per_ring) == [16, 8]
    np.testing.assert_array_equal(pts[0], rings[0][0] / pixel)
    np.testing.assert_array_equal(pts[16], rings[1][0] / pixel)
    steps = np.hypot(*np.diff(pts[:16], axis=0, append=pts[:1]).T)
    np.testing.assert_allclose(steps, 1.0)  # 1 px apart, back to the start
    empty, counts = _densify([], pixel)
    assert empty.shape == (0, 2) and len(counts) == 0


class _Sheet:
    def __init__(self, rings):
        self.rings = rings


class _Stack:
    def __init__(self, sheets):
        self.sheets = sheets


def test_contour_displacement_of_growing_squares():
    """Concentric squares growing by 2 px of half-width per slice: every densified sample
    lies 2 px from the next square's edge (away from the corners), so the displacement
    is 2 px up to the corners' share; empty slices break the pairs."""
    pixel = 0.01
    sheets = [_Sheet([_square(h * pixel)]) for h in (40, 42, 44)]
    d = contour_displacement_px([_Stack(sheets)], pixel)
    assert d == pytest.approx(2.0, abs=0.1)
    gap = [_Sheet([_square(40 * pixel)]), _Sheet([]), _Sheet([_square(60 * pixel)])]
    assert contour_displacement_px([_Stack(gap)], pixel) == 0.0
