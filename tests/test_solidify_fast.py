"""The fast paths of solidify (issue 15) compute what the plain EDT thresholds compute.

`sq_edt` (the ``edt`` package when installed, SciPy otherwise), the 3x3-cross
disk of radius 1 and the per-radius memo must leave every mask bit-identical
to ``scipy.ndimage.distance_transform_edt`` thresholds.
"""

import importlib

import numpy as np
import pytest
from scipy import ndimage

# the module (neusoga_warp.observe exports the function of the same name)
sol = solidify_mod = importlib.import_module("neusoga_warp.observe.solidify")


def dotted(seed, shape=(90, 120), p=0.03):
    rng = np.random.default_rng(seed)
    m = rng.random(shape) < p
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    ring = np.abs(np.hypot(yy - 45, xx - 60) - 25) < 0.8
    m |= ring & (rng.random(shape) < 0.4)  # a dotted ring to close
    return m


@pytest.mark.parametrize("use_edt", [True, False])
def test_sq_edt_is_scipy_squared(use_edt, monkeypatch):
    if use_edt and solidify_mod._edt is None:
        pytest.skip("edt not installed")
    if not use_edt:
        monkeypatch.setattr(solidify_mod, "_edt", None)
    for seed in range(4):
        m = ~np.pad(dotted(seed), 3)
        d = ndimage.distance_transform_edt(m)
        d2 = sol.sq_edt(m)
        np.testing.assert_array_equal(d2, np.rint(d * d))  # exact integers
        for r in range(1, 9):
            np.testing.assert_array_equal(d2 <= r * r, d <= r)
            np.testing.assert_array_equal(d2 > r * r, d > r)
    full = np.ones((5, 6), bool)  # no background: SciPy's answer
    np.testing.assert_array_equal(
        sol.sq_edt(full), np.rint(ndimage.distance_transform_edt(full) ** 2)
    )


@pytest.mark.parametrize("r", [1, 2, 3])
def test_disk_dilate_erode_are_edt_thresholds(r):
    for seed in range(3):
        m = np.pad(dotted(seed, p=0.3), r + 1)
        np.testing.assert_array_equal(
            sol.dilate_disk(m, r), ndimage.distance_transform_edt(~m) <= r
        )
        np.testing.assert_array_equal(sol.erode_disk(m, r), ndimage.distance_transform_edt(m) > r)


def test_solidify_same_with_and_without_edt(monkeypatch):
    if solidify_mod._edt is None:
        pytest.skip("edt not installed")
    kw = dict(radius_cap=6, open_radius_cap=24, chord_factor=2.0, sheet_px=1)
    fast = [sol.solidify(dotted(s), **kw) for s in range(6)]
    monkeypatch.setattr(solidify_mod, "_edt", None)
    plain = [sol.solidify(dotted(s), **kw) for s in range(6)]
    for a, b in zip(fast, plain, strict=True):
        np.testing.assert_array_equal(a.mask, b.mask)
        assert a.radius == b.radius and a.tried == b.tried


def _before():
    """The frozen implementation before the occupied-box frame (tests/solidify_before.py)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    try:
        return importlib.import_module("solidify_before")
    finally:
        sys.path.pop(0)


def arcs(seed, shape=(80, 110)):
    """Dotted open arcs and a ring with a wide gap: the open-band rescues run."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    ang = np.arctan2(yy - 40, xx - 55)
    ring = np.abs(np.hypot(yy - 40, xx - 55) - 22) < 0.7
    m = ring & (np.abs(ang - rng.uniform(-3, 3)) > 0.9) & (rng.random(shape) < 0.5)
    m |= (np.abs(yy - 0.3 * xx - 5) < 0.6) & (xx < 40) & (rng.random(shape) < 0.3)
    return m


def gapped(seed, shape=(120, 130)):
    """A dense ring that fills at once beside a ring of dots 10-16 px apart: only
    `rescue_open_parts` closes the second."""
    rng = np.random.default_rng(seed)
    m = np.zeros(shape, bool)
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    m |= (np.abs(np.hypot(yy - 25, xx - 25) - 12) < 0.8) & (rng.random(shape) < 0.7)
    t = np.cumsum(rng.uniform(10, 16, 40)) / 40.0
    t = t[t < 2 * np.pi]
    m[np.rint(75 + 35 * np.sin(t)).astype(int), np.rint(80 + 35 * np.cos(t)).astype(int)] = True
    return m


@pytest.mark.parametrize("seed", range(8))
def test_solidify_bit_identical_to_before(seed):
    """Working on the occupied box (padded only as far as each radius needs), the
    fill by one labelling and the rescue on the thin parts' box change nothing:
    mask, radius and every tried radius's statistics equal the frozen copy's."""
    old = _before()
    rng = np.random.default_rng(100 + seed)
    images = [dotted(seed), arcs(seed), dotted(seed, p=0.01), gapped(seed)]
    # touching the image border (a crop at the raster's edge), and a shifted copy
    # (odd offsets: the chords' half-pixel rounding must follow the old frame)
    images.append(np.roll(dotted(seed), (int(rng.integers(1, 9)), -3), axis=(0, 1))[:70, 5:])
    images.append(arcs(seed)[3:, :-7])
    for img in images:
        for kw in (
            dict(radius_cap=6, open_radius_cap=24, chord_factor=2.0, sheet_px=1),
            dict(radius_cap=6, open_radius_cap=0, chord_factor=2.0, sheet_px=0),
            dict(radius=3, chord_factor=2.0, sheet_px=2),
            dict(radius=0),
        ):
            a, b = old.solidify(img, **kw), sol.solidify(img, **kw)
            np.testing.assert_array_equal(b.mask, a.mask)
            assert (b.radius, b.tried) == (a.radius, a.tried)


def test_fill_holes_is_scipy():
    """Every path of `fill_holes` (ring background or not, one or many background
    components, no background) is ``ndimage.binary_fill_holes``."""
    rng = np.random.default_rng(7)
    for k in range(40):
        m = rng.random((30 + k, 41)) < rng.uniform(0.2, 0.8)
        if k % 3 == 0:
            m = np.pad(m, 1)
        np.testing.assert_array_equal(sol.fill_holes(m), ndimage.binary_fill_holes(m))
    for m in (np.ones((5, 5), bool), np.zeros((5, 5), bool)):
        np.testing.assert_array_equal(sol.fill_holes(m), ndimage.binary_fill_holes(m))
