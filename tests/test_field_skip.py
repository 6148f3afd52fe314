"""The skipping grid kernels against the plain ones, bit for bit.

Both kernel backends evaluate regular grids on the CPU with kernels that skip
constant work (``skip=True``, the default there):

* plane columns (``k_sheet_columns`` / ``sheet_columns_kernel``) evaluate H
  only in each edge's transition run and add W_k (H = 1 exactly) or nothing
  (H = 0 exactly) elsewhere;
* OpenCL: voxels whose views / stack fields are exactly 0 or 1 take their
  field from a table the same float32 functions computed
  (``k_grid_voxels8s_*``);
* Warp CPU: voxel rows run in native C++ that clang vectorizes
  (``grid_rows``), the same float32 operations without FMA contraction.

Every float32 operation a computed value goes through is the one the plain
kernels (``skip=False``) do, in the same order, and a skipped one provably
has the plain result (see the kernels' comments), so the comparison is
``assert_array_equal`` on the bit patterns: tolerance 0, not a float one.
The real models come from four shared meshes (curved, with holes, with
sharp features), the grids are a whole cube, sub-boxes, odd sizes (the scalar
OpenCL voxel kernels) and sizes where the grid spacing is a fraction of
delta (long transition runs).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from conftest import SHARED, load_json_fixture, make_backend

from neusoga_warp.grid import GridSpec
from neusoga_warp.model import Model, Params

MESHES = ("bunny.ply", "torus.STL", "fandisk.obj", "teapot.stl")
MODES = ("vote", "intersection", "hull")


@cache
def real_model(mesh: str) -> Model:
    """A vote model of 6000 points sampled from a shared mesh (seeded)."""
    from neusoga_warp.benchmark import sample_cloud
    from neusoga_warp.pipeline import build_model

    path = SHARED / "data" / mesh
    if not path.exists():
        pytest.skip(f"shared mesh {path} not found")
    pts, _ = sample_cloud(str(path), 6000, seed=3)
    return build_model(pts, Params(consensus="vote"), workers=1)


def fixture_model(name: str) -> Model:
    return Model.from_dict(load_json_fixture(f"model_{name}.json"), source=name)


@cache
def backend_pair(backend_id: str):
    """(plain, skipping) backends of one kind."""
    if backend_id == "opencl":
        from neusoga_warp.backends.opencl_backend import OpenCLBackend

        make_backend("opencl")  # skips (or fails when required) if absent
        return OpenCLBackend(skip=False), OpenCLBackend(skip=True)
    from neusoga_warp.backends.warp_backend import WarpBackend

    make_backend("warp-cpu")
    return WarpBackend("cpu", skip=False), WarpBackend("cpu", skip=True)


GRIDS = {
    "cube64": GridSpec.cube(64),
    # odd sizes: OpenCL's scalar voxel kernels, columns of any length
    "odd": GridSpec((-0.93, -1.0, -0.71), (0.0371, 0.0297, 0.0413), (47, 61, 37)),
    # spacing well below delta: transition runs of many samples; a sub-box
    "fine": GridSpec((-0.3, -0.2, -0.25), (0.0021, 0.0023, 0.0025), (24, 96, 160)),
    # wider than the domain: the bins clamp, every column ends in a constant run
    "wide": GridSpec((-1.3, -1.25, -1.2), (0.05, 0.05, 0.05), (52, 50, 48)),
}


def assert_bitwise(a: np.ndarray, b: np.ndarray, what: str):
    assert a.shape == b.shape and a.dtype == b.dtype == np.float32, what
    # tolerance 0: the skipping kernels must give the plain kernels' float32 bits
    np.testing.assert_array_equal(a.view(np.uint32), b.view(np.uint32), err_msg=what)


@pytest.mark.parametrize("backend_id", ["warp-cpu", "opencl"])
@pytest.mark.parametrize("mesh", MESHES)
def test_skip_matches_plain_real_models(backend_id, mesh):
    plain, skip = backend_pair(backend_id)
    assert skip.skip and not plain.skip
    model = real_model(mesh)
    for gname, grid in GRIDS.items():
        for mode in MODES:
            a = plain.evaluate_grid(model, grid, consensus=mode)
            b = skip.evaluate_grid(model, grid, consensus=mode)
            assert_bitwise(a, b, f"{backend_id} {mesh} {gname} {mode}")


@pytest.mark.parametrize("backend_id", ["warp-cpu", "opencl"])
@pytest.mark.parametrize("name", ["synthetic", "torus"])
def test_skip_matches_plain_fixture_models_and_parts(backend_id, name):
    """Parts mode runs the plain voxel kernels on the planes of the skipping
    column kernels: every intermediate volume is bit-identical too."""
    plain, skip = backend_pair(backend_id)
    model = fixture_model(name)
    for gname in ("cube64", "odd", "fine"):
        grid = GRIDS[gname]
        for mode in MODES:
            assert_bitwise(
                plain.evaluate_grid(model, grid, consensus=mode),
                skip.evaluate_grid(model, grid, consensus=mode),
                f"{backend_id} {name} {gname} {mode}",
            )
        pa = plain.evaluate_grid(model, grid, consensus="vote", parts=True)
        pb = skip.evaluate_grid(model, grid, consensus="vote", parts=True)
        for k in pa:
            assert_bitwise(pa[k], pb[k], f"{backend_id} {name} {gname} parts {k}")


@pytest.mark.parametrize("backend_id", ["warp-cpu", "opencl"])
def test_skip_paths_are_taken(backend_id):
    """Not vacuous: on the bunny at 64^3 most plane samples and many voxels are
    in the constant cases the skipping kernels shortcut (views and stacks
    exactly 0 or 1: constant column runs; OpenCL's table), and those voxels
    carry at most the 64 tabulated values."""
    plain, _ = backend_pair(backend_id)
    model = real_model("bunny.ply")
    parts = plain.evaluate_grid(model, GridSpec.cube(64), consensus="vote", parts=True)
    binary = {k: (v == 0.0) | (v == 1.0) for k, v in parts.items() if k != "field"}
    for k, b in binary.items():
        assert b.mean() > 0.4, k  # plane values are mostly exact 0 / 1 (constant runs)
    all6 = np.logical_and.reduce(list(binary.values()))
    assert all6.mean() > 0.1  # voxels looked up in the 64-entry table
    # those voxels hold at most a handful of distinct values (table entries)
    assert len(np.unique(parts["field"][all6])) <= 64
