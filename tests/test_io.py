"""Reading clouds and meshes, writing meshes, determinism of the model."""

import json

import numpy as np
import pytest
import trimesh

from neusoga_warp import NeusogaError
from neusoga_warp.io import load_points, sample_mesh
from neusoga_warp.mesh import export_mesh
from neusoga_warp.model import Params
from neusoga_warp.pipeline import build_model


@pytest.fixture(scope="module")
def pts():
    rng = np.random.default_rng(1234)
    return rng.uniform(-1, 1, (500, 3))


def test_point_formats_round_trip(pts, tmp_path):
    np.save(tmp_path / "p.npy", pts)
    np.savetxt(tmp_path / "p.xyz", pts)
    np.savetxt(tmp_path / "p.txt", np.c_[pts, np.ones(len(pts))], header="x y z intensity")
    np.savetxt(tmp_path / "p.csv", pts, delimiter=",", header="x,y,z", comments="")
    trimesh.PointCloud(pts).export(tmp_path / "p.ply")
    for name in ("p.npy", "p.xyz", "p.txt", "p.csv"):
        np.testing.assert_allclose(
            load_points(tmp_path / name), pts, rtol=0, atol=1e-15, err_msg=name
        )
    # PLY stores float32 vertices
    np.testing.assert_allclose(load_points(tmp_path / "p.ply"), pts, rtol=0, atol=1e-6)


def test_mesh_is_sampled_with_seed(tmp_path):
    trimesh.creation.icosphere(subdivisions=3).export(tmp_path / "s.off")
    a = load_points(tmp_path / "s.off", sample=2000, seed=3)
    b = load_points(tmp_path / "s.off", sample=2000, seed=3)
    c = load_points(tmp_path / "s.off", sample=2000, seed=4)
    assert a.shape == (2000, 3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # points lie on the unit icosphere (faces within 1.5% of the sphere)
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=0.015)


@pytest.mark.parametrize("ext", [".ply", ".stl", ".obj", ".off", ".glb"])
def test_export_formats(tmp_path, ext):
    m = trimesh.creation.box()
    path = export_mesh(m, tmp_path / f"box{ext}")
    back = trimesh.load(path, force="mesh")
    assert back.is_watertight
    assert back.volume == pytest.approx(1.0, rel=1e-6)
    assert [p.name for p in tmp_path.iterdir()] == [f"box{ext}"]  # no temporary left


def test_export_unknown_format(tmp_path):
    with pytest.raises(NeusogaError, match="unknown format"):
        export_mesh(trimesh.creation.box(), tmp_path / "box.xyz")


def test_same_input_same_model_bit_for_bit(shared_data):
    pts = sample_mesh(shared_data / "torus.STL", 4000, seed=0)
    params = Params(raster=96, slices=24)
    a = json.dumps(build_model(pts, params).to_dict())
    b = json.dumps(build_model(pts.copy(), params).to_dict())
    assert a == b


def _extents_centred(p):
    """`principal_extents` as it was: full covariance, centred projections."""
    mean = p.mean(axis=0)
    c = p - mean
    _, vecs = np.linalg.eigh(c.T @ c)
    proj = c @ vecs
    return np.sort(proj.max(axis=0) - proj.min(axis=0))[::-1]


def test_principal_extents_of_a_large_cloud():
    """Above one chunk (2^20 points) the axes come from an even stride: the extents
    of the full centred computation to sampling accuracy (the stride's axes turn by
    ~1e-4 rad: 0.1% of each extent here), a tilted plane at a 5e6 offset is still
    flat, and one point off it still counts."""
    from neusoga_warp.io import _CHUNK, principal_extents, validate_points

    rng = np.random.default_rng(21)
    n = _CHUNK + 12345
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    solid = (rng.uniform(-1, 1, (n, 3)) * [1.0, 0.5, 1e-3]) @ q + 5e6
    np.testing.assert_allclose(principal_extents(solid), _extents_centred(solid), rtol=2e-3)
    validate_points(solid)  # a 1e-3 thin plate is a solid
    plane = (rng.uniform(-1, 1, (n, 3)) * [1.0, 0.5, 0.0]) @ q + 5e6
    with pytest.raises(NeusogaError, match="coplanar"):
        validate_points(plane)
    k = 7  # not on the stride (every 2nd point): only the extents pass sees it
    assert k % -(-n // _CHUNK) != 0
    plane[k] += 0.01 * q[2]
    np.testing.assert_allclose(principal_extents(plane)[2], 0.01, rtol=1e-6)
