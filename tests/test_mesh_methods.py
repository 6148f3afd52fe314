"""Every marching-cubes method against scikit-image's (the reference).

Each method present must give a watertight, consistently wound mesh with
outward faces, enclosing the same volume as scikit-image's mesh to 1e-3
relative, on analytic fields (sphere, torus) and on a real model's field.
"""

import numpy as np
import pytest
from conftest import FIXTURES, mesh_methods

from neusoga_warp.backends import get_backend
from neusoga_warp.grid import GridSpec
from neusoga_warp.mesh import (
    _padded_slab,
    mesh_from_field,
    resolve_method,
    signed_volume,
    vtk_available,
)
from neusoga_warp.model import load_model

#: the methods' tables triangulate ambiguous cells differently; the enclosed
#: volume agrees to 1e-3 relative (issue 15), measured ~1e-5 on these fields
VOLUME_RTOL = 1e-3


def _others():
    return mesh_methods(reference=False)


def _sphere(G):
    grid = GridSpec.cube(G)
    p = grid.points()
    d = np.linalg.norm(p - np.array([0.1, -0.05, 0.02]), axis=1) - 0.6
    return (0.5 - d / 0.1).clip(0, 1).astype(np.float32).reshape(grid.shape), grid


def _torus(G):
    grid = GridSpec.cube(G)
    p = grid.points()
    r = np.hypot(p[:, 0], p[:, 1])
    d = np.hypot(r - 0.55, p[:, 2]) - 0.25
    return (0.5 - d / 0.2).clip(0, 1).astype(np.float32).reshape(grid.shape), grid


def _model(G):
    model = load_model(FIXTURES / "model_torus.json")
    grid = GridSpec.cube(G)
    return get_backend("numpy").evaluate_grid(model, grid), grid


FIELDS = {"sphere": _sphere, "torus": _torus, "model": _model}


@pytest.mark.parametrize("method", _others())
@pytest.mark.parametrize("field", sorted(FIELDS))
def test_method_matches_skimage(method, field):
    vol, grid = FIELDS[field](48)
    center, scale = np.array([0.3, -1.0, 2.0]), 2.5
    dev = "cpu" if method == "warp" else None
    ref = mesh_from_field(vol, grid, center, scale, method="skimage")
    m = mesh_from_field(vol, grid, center, scale, method=method, device=dev)
    for mesh in (ref, m):
        assert mesh.is_watertight
        assert mesh.is_winding_consistent
        assert mesh.volume > 0  # outward faces
    assert m.euler_number == ref.euler_number  # same topology
    assert m.volume == pytest.approx(ref.volume, rel=VOLUME_RTOL)
    np.testing.assert_allclose(m.bounds, ref.bounds, atol=1e-6 * scale)  # same extreme vertices


def test_signed_volume_matches_trimesh():
    import trimesh

    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    assert signed_volume(box.vertices, box.faces) == pytest.approx(6.0, rel=1e-12)
    assert signed_volume(box.vertices, box.faces[:, ::-1]) == pytest.approx(-6.0, rel=1e-12)
    vol, grid = _torus(32)
    m = mesh_from_field(vol, grid, np.zeros(3), 1.0, method="skimage")
    assert signed_volume(m.vertices, m.faces) == pytest.approx(m.volume, rel=1e-9)


def test_padded_slab_nudges_like_the_one_pass_rule():
    # the plane-chunked nudge equals the plain whole-array rule, bit for bit
    rng = np.random.default_rng(7)
    vol = rng.random((70, 9, 11)).astype(np.float32)
    vol[rng.random(vol.shape) < 0.2] = 0.5
    vol[::5] = 0.5 + 2e-4
    for level in (0.5, 0.0005):
        out = _padded_slab(vol, 0, vol.shape[0] + 1, level)
        ref = np.pad(vol, 1)
        lv, gap = np.float32(level), np.float32(1e-3)
        near = np.abs(ref - lv) < gap
        ref[near] = np.where(ref[near] > lv, lv + gap, lv - gap)
        np.testing.assert_array_equal(out, ref)


def test_auto_method():
    assert resolve_method("auto", "cuda:0") == "warp"
    assert resolve_method("auto") == ("vtk" if vtk_available() else "skimage")
    assert resolve_method("skimage") == "skimage"
