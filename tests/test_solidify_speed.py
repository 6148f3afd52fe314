"""The labelling shortcuts of solidify (issue 15) give what labelling gives, exactly.

`holes_within` (the background labelled on a box, not the frame), `euler4`
and `dilation_topology` (no labelling when a growing radius changes no
topology) are compared with ``ndimage.label`` / ``binary_fill_holes`` on
random masks and dotted images, radius after radius.
"""

import importlib

import numpy as np
import pytest
from scipy import ndimage
from test_observe_fast import random_masks as _random_masks

# the module (neusoga_warp.observe exports the function of the same name)
sol = importlib.import_module("neusoga_warp.observe.solidify")
CROSS, SQUARE = sol.CROSS, sol.SQUARE


def random_masks(seed, n):
    """`test_observe_fast.random_masks`, up to 50 px a side."""
    return _random_masks(seed, n, max_side=50)


def dot_images(seed, n):
    """Dots: sparse random ones, dotted rings with gaps (loops close as the disk
    grows), diagonal pairs (disks that touch only at a corner)."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        h, w = (int(x) for x in rng.integers(8, 70, 2))
        m = rng.random((h, w)) < rng.uniform(0.003, 0.08)
        yy, xx = np.mgrid[:h, :w]
        for _ in range(k % 4):
            c = rng.uniform(0, h), rng.uniform(0, w)
            rad = rng.uniform(3, 25)
            ring = np.abs(np.hypot(yy - c[0], xx - c[1]) - rad) < 0.7
            m |= ring & (rng.random((h, w)) < rng.uniform(0.1, 0.6))
        if k % 5 == 0:  # pairs (i, j), (i + d, j + d): diagonal contacts at r = 1, 2
            for _ in range(3):
                i, j, d = int(rng.integers(0, h)), int(rng.integers(0, w)), int(rng.integers(2, 4))
                m[i, j] = True
                m[min(i + d, h - 1), min(j + d, w - 1)] = True
        yield m


def holes_of(m):
    """``binary_fill_holes(m) & ~m``."""
    return ndimage.binary_fill_holes(m) & ~m


def test_fill_holes_on_the_box_is_scipy():
    """`fill_holes` labels the background on the occupied box only, also for masks
    touching the image border or not touching it by many pixels."""
    rng = np.random.default_rng(5)
    for k, m in enumerate(random_masks(3, 400)):
        if k % 2:
            m = np.pad(m, [tuple(int(x) for x in rng.integers(0, 6, 2)) for _ in range(2)])
        np.testing.assert_array_equal(sol.fill_holes(m), ndimage.binary_fill_holes(m))


def test_euler4_is_components_minus_holes():
    """``euler4`` = 4-connected components - 8-connected holes (labelled)."""
    for m in random_masks(4, 400):
        c4 = ndimage.label(m, structure=CROSS)[1]
        h8 = ndimage.label(~np.pad(m, 1), structure=SQUARE)[1] - 1
        assert sol.euler4(m) == c4 - h8


def test_holes_within_the_dots_box():
    """The holes of a disk dilation of dots, labelled on the dots' box only."""
    for r in (1, 2, 3, 5, 9):
        for m in dot_images(r, 60):
            if not m.any():
                continue
            big = np.pad(m, r + 1)
            box = sol._box(big)
            dil = sol.dilate_disk(big, r)
            want = holes_of(dil)
            beyond = np.ones_like(big)
            beyond[box] = False
            assert not want[beyond].any()
            got, count = sol.holes_within(~dil[box])
            assert count == ndimage.label(want, structure=CROSS)[1]
            got = np.zeros_like(big[box]) if got is None else got
            np.testing.assert_array_equal(got, want[box])


@pytest.mark.parametrize("seed", range(4))
def test_dilation_topology_is_labelling(seed):
    """Radius after radius (each told the one before, or a random smaller one), the
    components and holes of `dilation_topology` are those of ``ndimage.label`` and
    ``binary_fill_holes``."""
    rng = np.random.default_rng(seed)
    R = 14
    steps = dict.fromkeys(["labelled", "derived", "diagonal", "straight"], 0)
    for m in dot_images(10 + seed, 40):
        if not m.any():
            continue
        big = np.pad(m, R + 2)
        box = sol._box(big)
        h, w = m.shape
        p = R + 2
        got = {}
        for r in range(1, R + 1):
            dil = sol.dilate_disk(big, r)
            ring = (slice(p - r - 1, p + h + r + 1), slice(p - r - 1, p + w + r + 1))
            if r > 1 and rng.random() < 0.3:  # a smaller radius than the one before
                before = got[int(rng.integers(1, r))]
            else:
                before = got.get(r - 1)
            n, holes = sol.dilation_topology(dil, box, ring, before)
            got[r] = (n, holes)
            assert n == ndimage.label(dil, structure=CROSS)[1]
            want = holes_of(dil)[box]
            np.testing.assert_array_equal(np.zeros_like(want) if holes is None else holes, want)
            if before is not None:
                y = dil.copy()
                if before[1] is not None:
                    y[box] |= before[1]
                steps["derived" if sol.euler4(~y[ring]) == 1 - n else "labelled"] += 1
            steps["diagonal" if sol._diagonal(dil[ring]) else "straight"] += 1
    assert all(steps.values())  # every path ran


def test_drop_small_is_the_labelled_filter():
    """`drop_small` (no labelling when every pixel has enough neighbours) removes what
    the 8-connected component areas say, for every threshold."""
    for k, m in enumerate(random_masks(6, 300)):
        if k % 2:
            m = ndimage.binary_closing(m, iterations=2)  # solid parts, no specks
        lab, n = ndimage.label(m, structure=SQUARE)
        sizes = np.bincount(lab.ravel(), minlength=n + 1)
        for min_area in (1, 2, 3, 5, 9, 12):
            keep = sizes >= min_area
            keep[0] = False
            np.testing.assert_array_equal(sol.drop_small(m, min_area), keep[lab])


def test_closed_components_are_component_areas():
    """On closings (no holes, background border) `closed_components` is `component_areas`
    (labels as a partition, the same areas per component)."""
    n_one = 0
    for k, m in enumerate(dot_images(7, 120)):
        r = 1 + k % 6
        big = np.pad(m, r + 1)
        solid = sol.erode_disk(sol.fill_holes(sol.dilate_disk(big, r)), r)
        lab, area = sol.closed_components(solid)
        want_lab, want_area = sol.component_areas(solid)
        np.testing.assert_array_equal(area, want_area)
        np.testing.assert_array_equal(lab, want_lab)  # one component: label 1 on it
        n_one += len(area) == 2
    assert 0 < n_one < 120  # both paths ran


def test_labels_on_the_rim_are_those_touching_the_outside():
    """The nesting's bands and regions beside the outside (`_labels_on` the `_rim`) are
    the ones `_touching` pairs with it, also where the solid meets the image border."""
    from neusoga_warp.observe import nesting

    rng = np.random.default_rng(8)
    for m in random_masks(9, 300):
        near = rng.random(m.shape) < 0.5
        for lab in (
            ndimage.label(m & near, structure=SQUARE)[0],
            ndimage.label(m & ~near, structure=CROSS)[0],
        ):
            want = nesting._touching(lab, (~m).astype(np.int64))[:, 0]
            np.testing.assert_array_equal(nesting._labels_on(lab, nesting._rim(m)), np.unique(want))


@pytest.mark.parametrize("dist", [1.0, 1.5, 2.0, 2.9, 3.0, 2 * 1.7, 4.0, 5.0])
def test_pairs_within_is_the_tree(dist):
    """`_pairs_within` (an image of indices up to 4 px, a tree beyond) finds the pairs
    the k-d tree finds, each as (i, j) with i < j, also at the image border."""
    from scipy.spatial import cKDTree

    n = 0
    for m in random_masks(12, 200):
        ij = np.argwhere(m)
        if len(ij) < 2:
            continue
        got = sol._pairs_within(ij, m.shape, dist)
        want = cKDTree(ij).query_pairs(dist, output_type="ndarray")
        assert sorted(map(tuple, got.tolist())) == sorted(map(tuple, want.tolist()))
        n += len(want)
    assert n > 1000
