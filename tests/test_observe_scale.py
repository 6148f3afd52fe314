"""Observation at scale: vectorized simplification and the worker pool change nothing."""

import numpy as np
import pytest
from skimage.measure import approximate_polygon as sk_approximate_polygon
from skimage.measure import find_contours
from synthetic import SHAPES

from neusoga_warp.observe import rasterize, solidify
from neusoga_warp.observe.raster import pixel_index, raster_counts
from neusoga_warp.observe.simplify import approximate_polygon, approximate_polygons
from neusoga_warp.pipeline import build_model


def _contours():
    rng = np.random.default_rng(1234)
    out = []
    for _ in range(12):
        img = rng.random((48, 48)) > 0.45
        out += find_contours(np.pad(img, 1).astype(float), 0.5)
    pts = rng.normal(size=(4000, 2)) * 0.3
    sol = solidify(rasterize(np.clip(pts, -0.99, 0.99), 128)).mask
    out += find_contours(np.pad(sol, 1).astype(float), 0.5)
    t = np.linspace(0, 2 * np.pi, 400)
    out.append(np.stack([np.cos(t) * 30 + 0.1 * np.sin(7 * t), np.sin(t) * 20], axis=1))
    out.append(np.zeros((2, 2)))
    out.append(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]]))
    return out


@pytest.mark.parametrize("tol", [0.0, 0.1, 0.5, 1.0, 3.0])
def test_simplify_bit_identical_to_skimage(tol):
    conts = _contours()
    batched = approximate_polygons(conts, tol)
    for c, b in zip(conts, batched, strict=True):
        ref = sk_approximate_polygon(c, tol)
        np.testing.assert_array_equal(approximate_polygon(c, tol), ref)
        np.testing.assert_array_equal(b, ref)


def test_raster_counts_matches_rasterize():
    rng = np.random.default_rng(1234)
    uv = rng.uniform(-1, 1, size=(5000, 2))
    R = 64
    pix = pixel_index(uv[:, 0], R) * R + pixel_index(uv[:, 1], R)
    np.testing.assert_array_equal(raster_counts(pix, R) >= 2, rasterize(uv, R, min_count=2))


def _rings(model):
    out = [r for sh in model.views for r in sh.rings]
    for st in model.stacks:
        for sh in st.sheets:
            out += list(sh.rings)
    return out


def test_workers_bit_identical():
    rng = np.random.default_rng(1234)
    pts, _ = SHAPES["torus"](6000, rng)
    serial = build_model(pts, workers=1)
    pooled = build_model(pts, workers=2)
    a, b = _rings(serial), _rings(pooled)
    assert len(a) == len(b) > 10
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert serial.metadata["closing_radius_px"] == pooled.metadata["closing_radius_px"]
    assert serial.metadata["slice_point_counts"] == pooled.metadata["slice_point_counts"]
    assert serial.metadata["slices_mended"] == pooled.metadata["slices_mended"]


@pytest.mark.parametrize("cross_px", [0, 12])
def test_chunked_pool_matches_serial(monkeypatch, tmp_path, cross_px):
    """Runs of 2-4 slices per pool task, mended across the seams between runs (or,
    bridged across the stacks, each run bridging its neighbours too): the same model
    file as one process observing each stack in one run."""
    import neusoga_warp.observe.cloud as cloud
    from neusoga_warp.model import Params, save_model

    pts, _ = SHAPES["box"](1500, np.random.default_rng(1234))
    # without the borrowed dots (observe.tangent), which close most of what the
    # mending would: here the mending across the seams is what is tested
    params = Params(raster=128, borrow_spacings=0.0, cross_px=cross_px)
    monkeypatch.setattr(cloud, "CHUNK_SLICES", 3)
    files = []
    for workers in (1, 2):
        model = build_model(pts, params, workers=workers, resolve=False)
        files.append(tmp_path / f"w{workers}.json")
        save_model(model, files[-1])
    assert sum(model.metadata["slices_mended"].values()) > 10  # mending is exercised
    if cross_px:
        assert sum(model.metadata["slices_bridged"].values()) > 0  # and so is bridging
    assert [len(st.sheets) for st in model.stacks] == [28, 19, 14]  # 9, 6 and 5 runs
    assert files[0].read_bytes() == files[1].read_bytes()


_ORIGINAL = {}


def _failing_chunk(a, b, stack):  # module level: the pool pickles it by name
    if a <= 7 < b:
        raise ValueError("observing image 7 failed")
    return _ORIGINAL["chunk"](a, b, stack)


def _failing_seam(b, solids):
    raise RuntimeError(f"mending slice {b} failed")


def _failing_solid(a, b):
    if a <= 7 < b:
        raise ValueError("observing image 7 failed")
    return _ORIGINAL["solid"](a, b)


def _failing_bridge(*args):
    raise RuntimeError("bridging slice failed")


def test_pool_task_error_reaches_the_caller(monkeypatch):
    """A task that fails in a worker raises its error in the caller (the rest of
    the queue is dropped): a run of slices, and a seam between two runs; with the
    slices bridged across the stacks (`run_bridged`), either pass."""
    import neusoga_warp.observe.cloud as cloud
    from neusoga_warp.model import Params

    rng = np.random.default_rng(1234)
    pts, _ = SHAPES["torus"](3000, rng)
    plain = Params(cross_px=0)
    _ORIGINAL["chunk"] = cloud._chunk_task
    monkeypatch.setattr(cloud, "_chunk_task", _failing_chunk)
    with pytest.raises(ValueError, match="image 7"):
        build_model(pts, plain, workers=2)
    monkeypatch.setattr(cloud, "_chunk_task", _ORIGINAL["chunk"])
    monkeypatch.setattr(cloud, "_seam_task", _failing_seam)
    with pytest.raises(RuntimeError, match="mending slice"):
        build_model(pts, plain, workers=2)
    _ORIGINAL["solid"] = cloud._solid_task
    monkeypatch.setattr(cloud, "_solid_task", _failing_solid)
    with pytest.raises(ValueError, match="image 7"):
        build_model(pts, workers=2)
    monkeypatch.setattr(cloud, "_solid_task", _ORIGINAL["solid"])
    monkeypatch.setattr(cloud, "_bridge_task", _failing_bridge)
    with pytest.raises(RuntimeError, match="bridging slice"):
        build_model(pts, workers=2)
