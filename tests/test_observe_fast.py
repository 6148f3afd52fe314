"""The fast paths of the observation (issue 15, item 3) compute exactly what they replace.

Every test compares bit for bit (``assert_array_equal``, ``==`` on floats):
the fast paths must leave masks, rings and models unchanged, so there is no
tolerance to state.
"""

import importlib

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial import cKDTree
from skimage.measure import find_contours

from neusoga_warp.observe.contours import find_contours_binary, mask_to_rings
from neusoga_warp.observe.nesting import MAX_NEST_PX, cut_nested_holes, nested_holes

# the module (neusoga_warp.observe exports the function of the same name)
sol = importlib.import_module("neusoga_warp.observe.solidify")


def random_masks(seed, n, max_side=60):
    """Random masks of every density and shape, some smoothed (runs, holes, saddles)."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        h, w = (int(x) for x in rng.integers(1, max_side, 2))
        m = rng.random((h, w)) < rng.uniform(0.02, 0.95)
        if k % 3 == 1:
            m = ndimage.binary_opening(m) | ndimage.binary_closing(m)
        yield m


@pytest.mark.parametrize("r", range(1, 9))
def test_morph_is_ndimage(r):
    """`_morph` (shifted ORs / ANDs) is ndimage's binary dilation and erosion by the disk,
    with either border value, on every shape down to one pixel wide."""
    st = sol.disk(r)
    for m in random_masks(r, 300):
        np.testing.assert_array_equal(
            sol._morph(m, sol._half_widths(r), erode=False), ndimage.binary_dilation(m, st)
        )
        np.testing.assert_array_equal(
            sol._morph(m, sol._half_widths(r), erode=True), ndimage.binary_erosion(m, st)
        )
        np.testing.assert_array_equal(
            sol._morph(m, sol._half_widths(r), erode=True, border=True),
            ndimage.binary_erosion(m, st, border_value=1),
        )


def test_morph_square_and_disk_edt():
    """The 3x3 square (the chords' edge) and the disk thresholds of the EDT."""
    for m in random_masks(11, 300):
        np.testing.assert_array_equal(
            sol._morph(m, [1, 1], erode=True), ndimage.binary_erosion(m, np.ones((3, 3), bool))
        )
    for r in range(1, 11):  # both sides of SMALL_DISK_PX
        for m in random_masks(20 + r, 20):
            if not m.any():  # (SciPy's transform of an image without background is no distance)
                continue
            m = np.pad(m, r + 1)
            np.testing.assert_array_equal(
                sol.dilate_disk(m, r), ndimage.distance_transform_edt(~m) <= r
            )
            np.testing.assert_array_equal(
                sol.erode_disk(m, r), ndimage.distance_transform_edt(m) > r
            )


def _spacing_tree(mask):
    """The k-d tree `point_spacing_px` of before the window of offsets."""
    ij = np.argwhere(mask)
    if len(ij) < 2:
        return 1.0
    ij_q = ij[:: len(ij) // 20000 + 1] if len(ij) > 20000 else ij
    d, _ = cKDTree(ij).query(ij_q, k=2)
    return float(np.percentile(d[:, 1], 90))


def test_point_spacing_is_the_tree_query():
    """Dense, sparse (pixels without a neighbour in the window: the tree fallback),
    empty and subsampled (> 20000 pixels) masks."""
    rng = np.random.default_rng(3)
    for _ in range(400):
        h, w = (int(x) for x in rng.integers(1, 160, 2))
        m = rng.random((h, w)) < 10 ** rng.uniform(-3.5, -0.3)
        assert sol.point_spacing_px(m) == _spacing_tree(m)
    big = rng.random((400, 400)) < 0.2
    assert sol.point_spacing_px(big) == _spacing_tree(big)


@pytest.mark.parametrize("length", [2.0, 5.0, 8.0, 12.0, 13.0, 30.0])
def test_gabriel_is_the_tree_test(length):
    """`_gabriel` (exact integers on a window, or a tree beyond 12 px) keeps the pairs
    the tree query kept (midpoint's nearest dot at >= half the chord - 1e-9)."""
    rng = np.random.default_rng(int(length * 10))
    n = 0
    for _ in range(150):
        h, w = (int(x) for x in rng.integers(3, 70, 2))
        m = rng.random((h, w)) < 10 ** rng.uniform(-2.5, -0.5)
        dots = np.argwhere(m)
        if len(dots) < 2:
            continue
        pairs = cKDTree(dots).query_pairs(length, output_type="ndarray")
        if not len(pairs):
            continue
        a, b = dots[pairs[:, 0]], dots[pairs[:, 1]]
        mid = 0.5 * (a + b).astype(np.float64)
        half = 0.5 * np.linalg.norm((b - a).astype(np.float64), axis=1)
        dist, _ = cKDTree(dots).query(mid, k=1)
        np.testing.assert_array_equal(sol._gabriel(m, a, b, length), dist >= half - 1e-9)
        n += len(pairs)
    assert n > 1000  # the test saw pairs


def test_find_contours_binary_is_skimage():
    """Same contours, same vertices, same order, same start point as scikit-image."""
    for m in random_masks(5, 600):
        want = find_contours(np.pad(m, 1).astype(np.float64), 0.5)
        got = find_contours_binary(m)
        assert len(got) == len(want)
        for g, w in zip(got, want, strict=True):
            assert g.shape == w.shape
            np.testing.assert_array_equal(g, w)
    assert find_contours_binary(np.zeros((4, 5), bool)) == []
    # the rings of a crop with an offset, traced and mapped as before
    m = next(random_masks(9, 1, 40))
    np.testing.assert_array_equal(
        np.concatenate(mask_to_rings(m, simplify_px=0.0, raster=256, offset=(17, 3))),
        np.concatenate(
            [
                -1.0 + (c[:-1][::-1] - 1.0 + np.array([17.0, 3.0]) + 0.5) * (2.0 / 256)
                for c in find_contours(np.pad(m, 1).astype(np.float64), 0.5)
                if len(c) > 3
            ]
        ),
    )


def _cut_before(crop, solid, radius, min_area_px=9):
    """`cut_nested_holes` before it read each radius on the solid's own box: the crop
    padded once for the first radius, then by the widest."""
    r0 = max(int(radius), 1)
    radii = [r0]
    while radii[-1] < MAX_NEST_PX:
        radii.append(min(2 * radii[-1], MAX_NEST_PX))
    if not crop.any() or not solid.any():
        return solid
    pad = 0
    for r in radii:
        if r + 1 > pad:
            pad = r + 1 if r == r0 else radii[-1] + 1
            dots = np.pad(crop, pad)
            sp = np.pad(solid, pad)
            dist2 = np.rint(ndimage.distance_transform_edt(~dots) ** 2)
        holes, grow = nested_holes(dots, sp, r, min_area_px, with_grow=True, dist2=dist2)
        if holes.any():
            cut = ndimage.distance_transform_edt(~holes) <= r
            return solid & ~cut[pad:-pad, pad:-pad]
        if not grow:
            break
    return solid


def nested_rings(seed, shape=(150, 170)):
    """Dotted rings inside rings (holes to cut), some with gaps (wider radii read)."""
    rng = np.random.default_rng(seed)
    m = np.zeros(shape, bool)
    c = (75 + rng.integers(-5, 5), 85 + rng.integers(-5, 5))
    for rad, step, gap in ((60, 1.5, 0.0), (35, 1.8, 0.3), (15, rng.uniform(2, 6), 0.6)):
        t = np.arange(0, 2 * np.pi, step / rad) + rng.uniform(0, 1)
        t = t[np.abs(np.angle(np.exp(1j * (t - rng.uniform(0, 6))))) >= rng.uniform(0, gap)]
        i, j = np.rint(c[0] + rad * np.sin(t)), np.rint(c[1] + rad * np.cos(t))
        m[i.astype(int), j.astype(int)] = True
    return m


@pytest.mark.parametrize("seed", range(1, 7))
def test_cut_nested_holes_frame_free(seed):
    """The nesting on the solid's box (with or without solidify's transform) is the one
    on the crop padded as before, also for a crop touching its border."""
    kw = dict(radius_cap=6, open_radius_cap=24, chord_factor=2.0, sheet_px=1)
    cut = []
    for crop in (nested_rings(seed), nested_rings(seed)[20:, 31:]):
        s = sol.solidify(crop, **kw)
        want = _cut_before(crop, s.mask, s.radius)
        np.testing.assert_array_equal(cut_nested_holes(crop, s.mask, s.radius), want)
        got = cut_nested_holes(crop, s.mask, s.radius, dots_d2=s.dots_d2)
        np.testing.assert_array_equal(got, want)
        cut.append((want != s.mask).any())
        # with the transform a radius beyond SMALL_DISK_PX made (read where it covers)
        s = sol.solidify(crop, radius=sol.SMALL_DISK_PX + 1, sheet_px=1)
        assert s.dots_d2 is not None
        want = _cut_before(crop, s.mask, s.radius)
        got = cut_nested_holes(crop, s.mask, s.radius, dots_d2=s.dots_d2)
        np.testing.assert_array_equal(got, want)
    assert cut[0]  # the whole image has a hole to cut


def test_dots_d2_is_the_distance_to_the_dots():
    """`SolidifyResult.dots_d2` holds the squared distance of its frame's pixels to the dots."""
    crop = nested_rings(1)
    # (a radius beyond SMALL_DISK_PX: the closing makes the transform; below it, none)
    assert sol.solidify(crop, radius=3).dots_d2 is None
    s = sol.solidify(crop, radius=sol.SMALL_DISK_PX + 2)
    d2, (i0, j0) = s.dots_d2
    h, w = d2.shape
    big = np.zeros((crop.shape[0] + 200, crop.shape[1] + 200), bool)
    big[100:-100, 100:-100] = crop
    full = np.rint(ndimage.distance_transform_edt(~big) ** 2)
    np.testing.assert_array_equal(d2, full[100 + i0 : 100 + i0 + h, 100 + j0 : 100 + j0 + w])
