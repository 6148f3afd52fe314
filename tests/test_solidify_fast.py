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
