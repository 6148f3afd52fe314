"""Bricked grids on Dask: the bricked field equals the in-memory field bit for bit, and
the brick-by-brick mesh is the one-block mesh (same triangles, watertight, same volume).

A real LocalCluster of 2 worker processes and a real Zarr store; small
grids (48..100) so CI can afford it.
"""

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree

pytest.importorskip("dask")
pytest.importorskip("distributed")
pytest.importorskip("zarr")

from synthetic import two_boxes

from neusoga_warp.errors import NeusogaError
from neusoga_warp.grid import GridSpec
from neusoga_warp.mesh import marching_cubes_chunked, mesh_from_field
from neusoga_warp.model import Params

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def noise_field(shape, rng) -> np.ndarray:
    """Every marching-cubes case, and samples exactly at the level (as test_mesh_chunked)."""
    v = rng.random(shape).astype(np.float32)
    v[::3, ::4, ::5] = 0.5
    return v


@pytest.fixture(scope="module")
def client():
    from neusoga_warp.dist.cluster import connect

    with connect(workers=2, timeout=120) as c:
        yield c


@pytest.fixture(scope="module")
def model():
    from neusoga_warp.pipeline import build_model

    pts, _ = two_boxes(3000, np.random.default_rng(1234))
    return build_model(pts, Params(raster=64, slices=16, consensus="intersection"), workers=1)


def test_sub_grid_samples_the_parents_coordinates():
    from neusoga_warp.dist.bricks import sub_grid

    g = GridSpec.cube(33)  # odd: the centre sample is 0, where float64 rounding shows
    naive_differs = 0
    for s in range(0, 33, 16):
        n = min(16, 33 - s)
        sub = sub_grid(g, (s, 0, 0), (n, 33, 33))
        np.testing.assert_array_equal(sub.axis_coords(0), g.axis_coords(0)[s : s + n])
        if n >= 9:  # a slab of a sub-grid is the parent's too
            np.testing.assert_array_equal(
                sub.slab(3, 9).axis_coords(0), g.axis_coords(0)[s + 3 : s + 9]
            )
        shifted = GridSpec(sub.origin, g.spacing, sub.shape)  # what a rebuilt origin gives
        a = np.float32(shifted.axis_coords(0))
        naive_differs += not np.array_equal(a, np.float32(g.axis_coords(0)[s : s + n]))
    # why SubGrid exists: a shifted origin rounds some float32 coordinates differently
    assert naive_differs > 0
    with pytest.raises(NeusogaError, match="outside the grid"):
        sub_grid(g, (30, 0, 0), (4, 1, 1))


@pytest.mark.parametrize("G,brick", [(96, 32), (61, 16)])
def test_field_array_equals_evaluate_grid(backend, model, G, brick):
    """In this process (Dask's synchronous scheduler), every backend, uneven edge bricks."""
    from neusoga_warp.dist.bricks import field_array

    grid = GridSpec.cube(G)
    full = backend.evaluate_grid(model, grid)
    arr = field_array(model, grid, brick=brick, backend=backend.name, device=backend.device)
    assert arr.chunks[0] == ((32, 32, 32) if G == 96 else (16, 16, 16, 13))
    np.testing.assert_array_equal(arr.compute(scheduler="sync"), full)


def test_zarr_on_cluster_bit_exact_and_mesh_welds(client, model, tmp_path):
    import zarr

    from neusoga_warp.backends import get_backend
    from neusoga_warp.dist.bricks import evaluate_to_zarr, mesh_zarr

    grid = GridSpec.cube(96)
    out = tmp_path / "field.zarr"
    info = evaluate_to_zarr(model, grid, out, brick=32, client=client)
    assert info["bricks"] == 27
    assert len(info["peak_rss_mib"]) == 2  # both worker processes reported
    be = get_backend(info["backends"][0].split(":")[0])  # the backend the workers chose
    assert len(info["backends"]) == 1
    full = be.evaluate_grid(model, grid)
    z = zarr.open_array(str(out), mode="r")
    assert z.chunks == (32, 32, 32)
    assert z.dtype == np.float32
    # bit for bit: the same sample coordinates, the same backend
    np.testing.assert_array_equal(z[:], full)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp folder left

    one = mesh_from_field(full, grid, model.center, model.scale, rotation=model.rotation)
    bricked = mesh_zarr(out, client=client)  # the store's chunk edge: 32
    _assert_same_mesh(bricked, one, scale=model.scale)

    # a second write replaces the store (atomically) with the same content
    info2 = evaluate_to_zarr(model, grid, out, brick=48, client=client, consensus="hull")
    z2 = zarr.open_array(str(out), mode="r")
    assert z2.chunks == (48, 48, 48) and info2["bricks"] == 8
    np.testing.assert_array_equal(z2[:], be.evaluate_grid(model, grid, consensus="hull"))
    assert dict(z2.attrs)["neusoga"]["consensus"] == "hull"


def _assert_same_mesh(bricked, one, *, scale):
    assert bricked.is_watertight and one.is_watertight
    assert len(bricked.vertices) == len(one.vertices)
    assert len(bricked.faces) == len(one.faces)
    # positions: equal up to the float32 rounding of scikit-image's vertex
    # coordinates at different index offsets (< 1e-5 cell; world = scale * 2/G per cell)
    d, idx = cKDTree(one.vertices).query(bricked.vertices)
    assert d.max() <= 1e-6 * scale
    assert len(np.unique(idx)) == len(one.vertices)
    t1 = {tuple(t) for t in np.sort(one.faces, axis=1)}
    t2 = {tuple(t) for t in np.sort(idx[bricked.faces], axis=1)}
    assert t1 == t2  # the same triangles
    # the same enclosed volume: the same triangles, positions within 1e-6 relative
    assert bricked.volume > 0
    np.testing.assert_allclose(bricked.volume, one.volume, rtol=1e-6)


@pytest.mark.parametrize("brick", [7, 16, 50])
@pytest.mark.parametrize("field", ["boxes", "noise"])
def test_mesh_bricked_equals_one_block(model, field, brick):
    """In this process from a numpy volume: bricks that do not divide the grid; a noise
    field makes every marching-cubes case (and in-plane triangles) occur at brick seams."""
    from neusoga_warp.backends import get_backend
    from neusoga_warp.dist.bricks import mesh_bricked, weld

    grid = GridSpec.cube(24 if field == "noise" else 40)
    if field == "noise":
        vol = noise_field(grid.shape, np.random.default_rng(1234))
        center, scale, rot = np.zeros(3), 1.0, None
    else:
        vol = get_backend("numpy").evaluate_grid(model, grid)
        center, scale, rot = model.center, model.scale, model.rotation
    one = mesh_from_field(vol, grid, center, scale, rotation=rot)
    bricked = mesh_bricked(vol, grid, center, scale, rotation=rot, brick=brick)
    _assert_same_mesh(bricked, one, scale=scale)
    # the pieces themselves: every face of the one-block marching cubes in exactly one brick
    v, f = marching_cubes_chunked(vol, 0.5)
    assert len(weld([(v, f)])[1]) == len(f)


def test_mesh_zarr_local_and_errors(model, tmp_path):
    from neusoga_warp.dist.bricks import evaluate_to_zarr, mesh_zarr, open_field

    with pytest.raises(NeusogaError, match=r"\.zarr folder"):
        evaluate_to_zarr(model, GridSpec.cube(8), tmp_path / "f.npy")
    auto = Params(raster=64, slices=16)  # consensus auto, not chosen yet
    m2 = dataclasses.replace(model, params=auto)
    with pytest.raises(NeusogaError, match="consensus is 'auto'"):
        evaluate_to_zarr(m2, GridSpec.cube(8), tmp_path / "f.zarr")
    assert not list(tmp_path.iterdir())  # nothing written
    with pytest.raises(NeusogaError, match=r"no such \.zarr folder"):
        open_field(tmp_path / "missing.zarr")
    (tmp_path / "plain.zarr").mkdir()
    with pytest.raises(NeusogaError, match="not a Zarr array"):
        mesh_zarr(tmp_path / "plain.zarr", local=True)


def test_without_dist_extra_one_line_hint(tmp_path):
    """No dask: importing the package works and imports no dask; bricks/batch fail with the hint."""
    code = f"""
import sys
sys.modules["zarr"] = None  # as if not installed
sys.path.insert(0, {ROOT!r})
import neusoga_warp, neusoga_warp.dist, neusoga_warp.dist.bricks, neusoga_warp.dist.batch
assert "dask" not in sys.modules and "distributed" not in sys.modules, "imported dask"
from neusoga_warp.errors import NeusogaError
from neusoga_warp import GridSpec
for call in (lambda: neusoga_warp.dist.batch.run_batch(["x.ply"], {str(tmp_path)!r}),
             lambda: neusoga_warp.dist.bricks.open_field({str(tmp_path)!r})):
    try:
        call()
    except NeusogaError as exc:
        print(exc)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 2
    for line in lines:
        assert "zarr is not installed" in line and 'pip install "neusoga-warp[dist]"' in line
