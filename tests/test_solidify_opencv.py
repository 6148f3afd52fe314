"""OpenCV's per-image operations (issue 15, round 10) compute what the NumPy / SciPy
code computes: the same morphology sets, the same components and counts, the
same squared distances, and so the same solids and models, bit for bit.

Each test runs the OpenCV path (``solidify._cv2``, the ``[fast]`` extra) and the
plain one (``_cv2`` set to None) on the same images.
"""

import importlib

import numpy as np
import pytest
from scipy import ndimage

sol = importlib.import_module("neusoga_warp.observe.solidify")
cv2 = pytest.importorskip("cv2", reason="opencv-python-headless (the [fast] extra) not installed")

from test_solidify_fast import arcs, dotted, gapped  # noqa: E402


@pytest.fixture
def plain(monkeypatch):
    """A context in which solidify runs without OpenCV."""

    class Plain:
        def __enter__(self):
            monkeypatch.setattr(sol, "_cv2", None)

        def __exit__(self, *exc):
            monkeypatch.setattr(sol, "_cv2", cv2)

    assert sol._cv2 is not None  # the OpenCV path is the one under test
    return Plain()


def images(n, seed=0):
    """Random masks of many shapes and densities; some touch the image border, some
    are a single row or column, some are all True or all False."""
    rng = np.random.default_rng(seed)
    out = [np.ones((7, 9), bool), np.zeros((5, 6), bool), np.ones((1, 12), bool)]
    for _ in range(n):
        h, w = (int(x) for x in rng.integers(1, 140, 2))
        out.append(rng.random((h, w)) < rng.uniform(0.02, 0.8))
    out.append(dotted(1)[::-1, 3:])  # a non-contiguous view
    return out


HALVES = [sol._half_widths(r) for r in range(1, 9)] + [[1, 0], [1, 1], [2, 1], [0, 2]]


@pytest.mark.parametrize("half", HALVES, ids=str)
def test_morph_is_the_numpy_morph(half, plain):
    for m in images(40, seed=len(half)):
        got = [sol._morph(m, half, erode=e, border=b) for e, b in ((0, 0), (1, 0), (1, 1))]
        with plain:
            want = [sol._morph(m, half, erode=e, border=b) for e, b in ((0, 0), (1, 0), (1, 1))]
        for g, w in zip(got, want, strict=True):
            assert g.dtype == bool and g.shape == m.shape
            np.testing.assert_array_equal(g, w)


def test_morph_is_ndimage_with_the_border_rule():
    """Independently of the NumPy morph: ndimage's binary morphology with the same
    structure (outside the image: background, or foreground for ``border``)."""
    for half in HALVES:
        k = sol._kernel(tuple(half)).astype(bool)
        for m in images(15, seed=7):
            np.testing.assert_array_equal(
                sol._morph(m, half, erode=False), ndimage.binary_dilation(m, k)
            )
            np.testing.assert_array_equal(
                sol._morph(m, half, erode=True), ndimage.binary_erosion(m, k, border_value=0)
            )
            np.testing.assert_array_equal(
                sol._morph(m, half, erode=True, border=True),
                ndimage.binary_erosion(m, k, border_value=1),
            )


def _canonical(lab: np.ndarray) -> np.ndarray:
    """Labels renumbered by their first pixel in row-major order (0 stays 0)."""
    flat = lab.ravel()
    names, first = np.unique(flat, return_index=True)
    names = names[np.argsort(first)]
    names = names[names != 0]
    to = np.zeros(int(flat.max()) + 1 if flat.size else 1, np.int64)
    to[names] = np.arange(1, len(names) + 1)
    return to[lab]


@pytest.mark.parametrize("eight", [False, True])
def test_label_is_ndimage_label_as_a_partition(eight):
    st = sol.SQUARE if eight else sol.CROSS
    for m in images(120, seed=3 + eight):
        lab, n = sol.label(m, eight=eight)
        want, wn = ndimage.label(m, structure=st)
        assert n == wn
        assert lab.shape == m.shape and not lab[~m].any() and (lab[m] > 0).all()
        np.testing.assert_array_equal(_canonical(lab), want)  # ndimage numbers in that order


def test_sq_edt_is_the_exact_squared_transform(plain):
    rng = np.random.default_rng(5)
    masks = [~np.pad(dotted(s), 3) for s in range(4)] + images(30, seed=9)
    # the largest side OpenCV takes: one background pixel in a corner, every d^2 up
    # to 2 x 511^2 (float32 distances must square back exactly), and thin strips
    # (where OpenCV's float32 errs first beyond the limit)
    n = sol.CV2_EDT_MAX_PX
    for shape in ((n, n), (2, n), (n, 1), (40, n)):
        far = np.ones(shape, bool)
        far[0, 0] = False
        masks.append(far)
    wide = rng.random((sol.CV2_EDT_MAX_PX + 1, 30)) < 0.999  # beyond it: edt / SciPy
    masks.append(wide)
    for m in masks:
        got = sol.sq_edt(m)
        with plain:
            want = sol.sq_edt(m)
        d = ndimage.distance_transform_edt(m)
        np.testing.assert_array_equal(got, np.rint(d * d))
        np.testing.assert_array_equal(got, want)
        assert got.dtype == want.dtype


def test_solidify_is_the_same_without_opencv(plain):
    kws = (
        dict(radius_cap=6, open_radius_cap=24, chord_factor=2.0, sheet_px=1, link_ends=True),
        dict(radius_cap=6, open_radius_cap=0, chord_factor=2.0, sheet_px=0),
        dict(radius=3, chord_factor=2.0, sheet_px=2),
    )
    imgs = [f(s) for s in range(5) for f in (dotted, arcs, gapped)]
    imgs.append(dotted(2, p=0.01))
    got = [sol.solidify(m, **kw) for m in imgs for kw in kws]
    with plain:
        want = [sol.solidify(m, **kw) for m in imgs for kw in kws]
    radii = set()
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a.mask, b.mask)
        assert (a.radius, a.tried) == (b.radius, b.tried)
        radii.add(a.radius)
    assert len(radii) >= 3  # several closing radii were exercised


def test_model_is_the_same_without_opencv(plain, tmp_path):
    """A whole build (the process pool inherits the switch): identical model files."""
    from synthetic import torus

    from neusoga_warp.model import Params, save_model
    from neusoga_warp.pipeline import build_model

    pts, _ = torus(6000, np.random.default_rng(2))
    save_model(build_model(pts, Params()), tmp_path / "cv.json")
    with plain:
        save_model(build_model(pts, Params()), tmp_path / "plain.json")
    a, b = (tmp_path / "cv.json").read_bytes(), (tmp_path / "plain.json").read_bytes()
    assert len(a) > 1000 and a == b


@pytest.mark.parametrize("value, on", [("0", False), ("off", False), ("1", True), ("", True)])
def test_neusoga_opencv_switch(monkeypatch, value, on):
    monkeypatch.setenv("NEUSOGA_OPENCV", value)
    assert (sol._load_cv2() is not None) is on
