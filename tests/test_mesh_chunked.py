"""Marching cubes: slab-by-slab meshing welds into the one-shot mesh; outward and watertight.

Analytic field: a torus (genus 1, so a wrong weld shows up as boundary edges
or a changed Euler characteristic) plus a noise field (every ambiguous
marching-cubes case occurs).
"""

import numpy as np
import pytest
from conftest import mesh_methods
from scipy.spatial import cKDTree

from neusoga_warp.errors import NeusogaError
from neusoga_warp.grid import GridSpec
from neusoga_warp.mesh import (
    LEVEL_GAP,
    MC_BYTES_PER_VOXEL,
    marching_cubes_chunked,
    mesh_from_field,
)

#: vertex positions of chunked and one-shot meshes differ only by float32
#: rounding of the slab-local coordinates (index units, |x| <= 50 here)
VERTEX_ATOL = 1e-4


def torus_field(G: int) -> tuple[np.ndarray, GridSpec]:
    grid = GridSpec.cube(G)
    p = grid.points()
    r = np.hypot(p[:, 0], p[:, 1])
    d = np.hypot(r - 0.55, p[:, 2]) - 0.25
    return (0.5 - d / 0.2).clip(0, 1).astype(np.float32).reshape(grid.shape), grid


def noise_field(G: int) -> np.ndarray:
    rng = np.random.default_rng(1234)
    v = rng.random((G, G, G)).astype(np.float32)
    v[::3, ::4, ::5] = 0.5  # samples exactly at the level
    return v


def _methods():
    return mesh_methods(reference=True)


def _plane_bytes(G: int) -> int:
    return (G + 2) ** 2


def _edge_counts(faces: np.ndarray) -> np.ndarray:
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, c = np.unique(e, axis=0, return_counts=True)
    return c


@pytest.mark.parametrize("method", _methods())
@pytest.mark.parametrize("field", ["torus", "noise"])
def test_chunked_equals_one_shot(method, field):
    G = 40
    vol = torus_field(G)[0] if field == "torus" else noise_field(G)
    device = "cpu" if method == "warp" else None
    v1, f1 = marching_cubes_chunked(vol, 0.5, method=method, device=device, max_memory=1 << 40)
    # a budget of ~3 padded planes per slab: ~20 slabs, ~20 welded layers
    budget = 3 * _plane_bytes(G) * MC_BYTES_PER_VOXEL[method]
    v2, f2 = marching_cubes_chunked(vol, 0.5, method=method, device=device, max_memory=budget)
    assert len(v2) == len(v1)
    assert len(f2) == len(f1)
    d, idx = cKDTree(v1).query(v2)
    assert d.max() <= VERTEX_ATOL
    assert len(np.unique(idx)) == len(v1)  # a bijection of the vertex sets
    # the same triangles, once the vertices are matched
    t1 = {tuple(t) for t in np.sort(f1, axis=1)}
    t2 = {tuple(t) for t in np.sort(idx[f2], axis=1)}
    assert t1 == t2
    # every edge in exactly two faces: closed and manifold
    assert np.all(_edge_counts(f2) == 2)


@pytest.mark.parametrize("method", _methods())
def test_torus_mesh_watertight_outward(method):
    G = 48
    vol, grid = torus_field(G)
    center, scale = np.array([1.0, -2.0, 0.5]), 3.0
    dev = "cpu" if method == "warp" else None
    one = mesh_from_field(vol, grid, center, scale, method=method, device=dev)
    chunked = mesh_from_field(
        vol,
        grid,
        center,
        scale,
        method=method,
        device=dev,
        max_memory=4 * _plane_bytes(G) * MC_BYTES_PER_VOXEL[method],
    )
    for m in (one, chunked):
        assert m.is_watertight
        assert m.is_winding_consistent
        assert m.volume > 0  # outward
        assert m.euler_number == 0  # a torus
        # torus volume 2 pi^2 R r^2 in world units; marching cubes at 48^3 within 3%
        assert m.volume == pytest.approx(2 * np.pi**2 * 0.55 * 0.25**2 * scale**3, rel=0.03)
        lo, hi = m.bounds
        np.testing.assert_allclose(
            lo, center + scale * np.array([-0.8, -0.8, -0.25]), atol=scale * 0.03
        )
        np.testing.assert_allclose(
            hi, center + scale * np.array([0.8, 0.8, 0.25]), atol=scale * 0.03
        )
    assert len(chunked.faces) == len(one.faces)


def test_methods_agree_on_volume():
    pytest.importorskip("warp")
    vol, grid = torus_field(40)
    a = mesh_from_field(vol, grid, np.zeros(3), 1.0, method="skimage")
    b = mesh_from_field(vol, grid, np.zeros(3), 1.0, method="warp", device="cpu")
    # the two tables triangulate cells differently; the enclosed volume agrees to 0.5%
    assert b.volume == pytest.approx(a.volume, rel=5e-3)
    assert b.is_watertight


def test_level_gap_keeps_vertices_off_grid_nodes():
    # samples exactly at (or within LEVEL_GAP of) the level: no two vertices coincide
    vol = noise_field(24)
    vol[vol > 0.9] = 0.5 + LEVEL_GAP / 2
    v, f = marching_cubes_chunked(vol, 0.5, max_memory=1 << 40)
    assert len(np.unique(v, axis=0)) == len(v)
    assert np.all(_edge_counts(f) == 2)


def test_small_model_not_merged_by_tolerance():
    # a tiny world scale: vertices ~1e-9 apart must stay distinct (trimesh's
    # merge tolerance is 1e-8); the mesh must stay watertight
    vol, grid = torus_field(32)
    m = mesh_from_field(vol, grid, np.zeros(3), 1e-6)
    assert m.is_watertight
    assert m.volume > 0


def test_no_surface_and_bad_method():
    grid = GridSpec.cube(8)
    with pytest.raises(NeusogaError, match="never exceeds"):
        mesh_from_field(np.zeros(grid.shape, np.float32), grid, np.zeros(3), 1.0)
    with pytest.raises(NeusogaError, match="unknown marching-cubes method"):
        mesh_from_field(np.ones(grid.shape, np.float32), grid, np.zeros(3), 1.0, method="x")


def test_the_kept_slab_buffer_changes_no_mesh():
    """Marching cubes keeps its padded-slab buffer for the next call of the same plane
    size (`mesh._take_spare`): a mesh made after another field's, in that buffer, is
    the mesh made in a fresh one, array for array, for every method; a slab too large
    to keep is not kept, and concurrent calls each get a buffer of their own."""
    from concurrent.futures import ThreadPoolExecutor

    from neusoga_warp import mesh as M

    torus, _ = torus_field(40)
    noise = noise_field(40)
    for method in (p.values[0] for p in mesh_methods()):
        M.release_spare()
        fresh = marching_cubes_chunked(noise, 0.5, method=method)
        M.release_spare()
        marching_cubes_chunked(torus, 0.5, method=method)
        kept = M._SPARE[(42, 42)]
        again = marching_cubes_chunked(noise, 0.5, method=method)
        assert M._SPARE[(42, 42)] is kept  # the same buffer, used and kept again
        for a, b in zip(fresh, again, strict=True):
            np.testing.assert_array_equal(a, b)
        # several slabs (max_memory) reuse it too, and the result is the one-shot one's
        slabs = marching_cubes_chunked(noise, 0.5, method=method, max_memory=20 * 44 * 44 * 64)
        assert len(slabs[1]) == len(fresh[1])
    # concurrent calls: one takes the buffer, the others allocate their own
    M.release_spare()
    with ThreadPoolExecutor(4) as ex:
        outs = list(
            ex.map(lambda f: marching_cubes_chunked(f, 0.5, method="skimage"), [noise, torus] * 4)
        )
    want = [marching_cubes_chunked(f, 0.5, method="skimage") for f in (noise, torus)]
    for k, out in enumerate(outs):
        for a, b in zip(out, want[k % 2], strict=True):
            np.testing.assert_array_equal(a, b)
    # a buffer over the cap is not kept
    M.release_spare()
    old = M.SPARE_MAX_BYTES
    try:
        M.SPARE_MAX_BYTES = 1000
        marching_cubes_chunked(noise, 0.5, method="skimage")
        assert not M._SPARE
    finally:
        M.SPARE_MAX_BYTES = old
        M.release_spare()
