"""The outlier filter past `EXACT_MAX_POINTS` (one representative per grid cell) and the
fast exact sorts of the 10^7-point path (issue 15)."""

import numpy as np
import pytest

from neusoga_warp.observe import outliers
from neusoga_warp.observe.raster import (
    RADIX_MIN,
    _stable_argsort_values,
    pixel_index,
    stable_argsort,
)


def sphere_cloud(rng, n, n_near, n_far):
    """``n`` unit-sphere points, 1:5 denser at x = 1 than at x = -1, and strays: ``n_near``
    0.03-0.1 off the sphere, ``n_far`` 0.3-0.6 off it (few: far from each other too)."""
    p = rng.normal(size=(int(n * 1.9), 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    keep = rng.uniform(size=len(p)) < 0.2 + 0.8 * (p[:, 0] + 1) / 2
    surf = p[keep][:n]
    assert len(surf) == n
    d = rng.normal(size=(n_near + n_far, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = np.concatenate([rng.uniform(1.03, 1.1, n_near), rng.uniform(1.3, 1.6, n_far)])
    return surf, d * r[:, None]


def exact_mask(cloud, monkeypatch):
    """The exact rule (`outlier_mask` below its threshold equals `outlier_mask_reference`,
    tests/test_robust.py), whatever the cloud's size."""
    with monkeypatch.context() as m:
        m.setattr(outliers, "EXACT_MAX_POINTS", 10**9)
        return outliers.outlier_mask(cloud)


def test_thinned_rule_drops_strays_keeps_surface(monkeypatch):
    rng = np.random.default_rng(7)
    n = 400_000
    surf, strays = sphere_cloud(rng, n, 300, 40)
    cloud = np.concatenate([surf, strays])
    exact = exact_mask(cloud, monkeypatch)
    # 400k points over a 3.2-wide box: 347k cells of 2^10, 243k of 2^9, 103k of 2^8, so a
    # threshold of 200k thins to 2^8 cells (0.0125 wide, ~1/3 of the sparse side's spacing
    # of the near strays' band)
    monkeypatch.setattr(outliers, "EXACT_MAX_POINTS", 200_000)
    drop = outliers.outlier_mask(cloud)
    key = outliers.morton_keys(cloud) >> np.uint32(3 * (outliers.MORTON_BITS - 8))
    # a point shares its cell's fate: the mask is constant on every 2^8 cell
    order = np.argsort(key, kind="stable")
    ks, ds = key[order], drop[order]
    same_cell = ks[1:] == ks[:-1]
    assert same_cell.sum() > n // 2  # the cloud was thinned, not kept point by point
    assert not (ds[1:] != ds[:-1])[same_cell].any()
    off = np.linalg.norm(strays, axis=1) - 1.0
    got = drop[n:]
    # measured (seed 7): no surface point dropped; every stray 0.05 or more off dropped
    # (4 cells: the representatives' own k-th neighbour lies ~1.6 cells away), 89% of
    # those 0.03-0.05 off (the exact rule: 98%, its surface spacing is finer)
    assert drop[:n].mean() < 1e-4, drop[:n].sum()
    assert got[off >= 0.05].mean() >= 0.98, got[off >= 0.05].mean()
    assert got[off > 0.25].all()  # the far strays, alone in their cells
    assert got[(off >= 0.03) & (off < 0.05)].mean() >= 0.7
    # agreement with the exact rule: measured 99.9988% of the points
    assert (drop == exact).mean() >= 0.9995, (drop == exact).mean()


@pytest.mark.slow
def test_thinned_rule_agrees_with_exact_rule_on_3e6_points(monkeypatch):
    rng = np.random.default_rng(11)
    n = 3_000_000
    surf, strays = sphere_cloud(rng, n, 1500, 100)
    cloud = np.concatenate([surf, strays])
    assert len(cloud) > outliers.EXACT_MAX_POINTS  # the default path thins it
    drop = outliers.outlier_mask(cloud)
    exact = exact_mask(cloud, monkeypatch)
    agree = (drop == exact).mean()
    # measured: 99.9994% of the points (the exact rule drops 18 surface points, this one
    # none), 2^10 cells (1.34M representatives); strays caught 97.4% by either rule
    assert agree >= 0.9999, agree
    assert drop[:n].mean() < 1e-4
    assert drop[n:].mean() >= exact[n:].mean() - 0.02, (drop[n:].mean(), exact[n:].mean())


def test_thinned_rule_small_and_degenerate(monkeypatch):
    monkeypatch.setattr(outliers, "EXACT_MAX_POINTS", 5)
    # 40 points in one cell of every grid: a single representative, nothing to judge
    p = np.random.default_rng(1).normal(size=(40, 3)) * 1e-9
    p[0] = [1.0, 1.0, 1.0]  # the box: one far point makes every other cell empty
    assert not outliers.outlier_mask(p, k=8).any()
    assert not outliers.outlier_mask(p, ratio=0).any()


def test_sort_u32_is_the_stable_sort():
    rng = np.random.default_rng(3)
    for hi in (7, 1 << 16, 1 << 30, (1 << 32) - 1):
        key = rng.integers(0, hi, 50_000, endpoint=True).astype(np.uint32)
        order, ks = outliers.sort_u32(key)
        np.testing.assert_array_equal(order, np.argsort(key, kind="stable"))
        np.testing.assert_array_equal(ks, key[order])
    order, ks = outliers.sort_u32(np.zeros(0, np.uint32))
    assert len(order) == len(ks) == 0


def test_morton_keys_match_the_bitwise_code():
    rng = np.random.default_rng(5)
    p = rng.uniform(-3, 7, (5000, 3))
    key = outliers.morton_keys(p, 10)
    lo = p.min(axis=0)
    span = float((p.max(axis=0) - lo).max())
    c = np.clip(((p - lo) * (1024 / span)).astype(np.int64), 0, 1023)
    ref = np.zeros(len(p), np.uint64)
    for b in range(10):  # bit b of x, y, z -> bits 3b + 2, 3b + 1, 3b
        for a in range(3):
            ref |= ((c[:, a].astype(np.uint64) >> np.uint64(b)) & np.uint64(1)) << np.uint64(
                3 * b + 2 - a
            )
    np.testing.assert_array_equal(key.astype(np.uint64), ref)
    with pytest.raises(ValueError, match="Morton bits"):
        outliers.morton_keys(p, 11)


@pytest.mark.parametrize(
    "make",
    [
        lambda rng: rng.random(200_000),  # distinct values
        lambda rng: np.round(rng.normal(size=300_000), 2),  # ties everywhere
        lambda rng: np.concatenate([np.zeros(70_000), -np.zeros(900), rng.random(900)]),  # +-0
        lambda rng: rng.random(100_000) * 1e-300,  # a range too small for the key
        lambda rng: np.r_[rng.random(100_000), 1e300, -1e300],  # one too large
        lambda rng: rng.random(RADIX_MIN - 1),  # NumPy's own sort
        lambda rng: rng.normal(size=(100_000, 3))[:, 1],  # a strided column
        lambda rng: np.full(100_000, 0.25),
    ],
)
def test_stable_argsort_is_numpys_stable_sort(make):
    w = make(np.random.default_rng(9))
    ref = np.argsort(w, kind="stable")
    np.testing.assert_array_equal(stable_argsort(w), ref)
    order, ws = _stable_argsort_values(w)  # the values in order come with it
    np.testing.assert_array_equal(order, ref)
    np.testing.assert_array_equal(ws, w[ref])


def test_pixel_index_is_the_clipped_floor():
    rng = np.random.default_rng(2)
    u = np.r_[rng.uniform(-1.3, 1.3, 20_000), -1.0, 1.0, -1 - 1e-17, 1 - 1e-16, -5, 5]
    u = np.r_[u, np.nextafter(-1.0, 0), np.nextafter(1.0, 0), 1e12, -1e12]
    for R in (16, 256, 8192):
        ref = np.clip(np.floor((u + 1.0) / (2.0 / R)).astype(np.int64), 0, R - 1)
        got = pixel_index(u, R)
        assert got.dtype == np.int32
        np.testing.assert_array_equal(got, ref)
