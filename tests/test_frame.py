"""The optional principal-axes frame (``Params(frame="pca")``, issue 6).

A box rotated by a known rotation (30 deg about z, then 20 deg about x) and
moved off the origin, 20,000 clean surface points, ``Params(raster=128,
slices=32)``, 64^3 grid, the NumPy reference backend.  IoU is volumetric,
against the analytic rotated box, on each model's own normalized grid.

Measured when written (seed 1234; seeds 1 and 2 within 0.01):

    frame   hull    intersection  vote
    axes    0.772   0.942         0.917
    pca     0.978   0.998         0.983

The thresholds are set about 0.01-0.02 below the pca numbers, and the
margins over the axes frame about 0.02-0.06 below the measured ones.
"""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from synthetic import box, boxes

from neusoga_warp import reference as ref
from neusoga_warp.backends import get_backend
from neusoga_warp.cli import build_parser
from neusoga_warp.errors import NeusogaError
from neusoga_warp.grid import GridSpec
from neusoga_warp.mesh import mesh_from_field
from neusoga_warp.metrics import mask_iou
from neusoga_warp.model import Model, Params, load_model, save_model
from neusoga_warp.observe import normalize, pca_frame
from neusoga_warp.pipeline import build_model, reconstruct
from neusoga_warp.tools.csg import csg, model_field
from neusoga_warp.tools.summary import summarize

FIXTURES = Path(__file__).parent / "fixtures"
PARAMS = Params(raster=128, slices=32)
G = 64
SHIFT = np.array([0.3, -0.2, 1.0])
HALF = np.array([0.6, 0.4, 0.3])  # box half-extents: three distinct variances

IOU_MIN_PCA = {"hull": 0.96, "intersection": 0.985, "vote": 0.97}
#: least IoU gain of pca over axes on the rotated box (measured 0.206, 0.056, 0.066 with
#: the raster contours; about 0.19, 0.01, 0.008-0.017 with rings fitted to the points, issue 14:
#: the axes frame itself got better; intersection 0.0045 with the linear loft between
#: slices, psps_n = 1, which follows the rotated box's sloped walls better again)
GAIN_MIN = {"hull": 0.15, "intersection": 0.002, "vote": 0.005}


def _rot(axis, deg):
    t = np.radians(deg)
    c, s = np.cos(t), np.sin(t)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i] = r[j, j] = c
    r[i, j], r[j, i] = -s, s
    return r


R0 = _rot(0, 20) @ _rot(2, 30)  # 30 deg about z, then 20 deg about x (column vectors)


@pytest.fixture(scope="module")
def rotated_box():
    rng = np.random.default_rng(1234)
    x, inside = boxes(20000, rng, [(tuple(-HALF), tuple(HALF))])
    pts = x @ R0.T + SHIFT

    def inside_world(p):
        return inside((np.asarray(p) - SHIFT) @ R0)

    return pts, inside_world


@pytest.fixture(scope="module")
def recs(rotated_box):
    pts, _ = rotated_box
    return {
        frame: reconstruct(
            pts, replace(PARAMS, frame=frame), grid=G, backend="numpy", show_progress=False
        )
        for frame in ("axes", "pca")
    }


def _ious(model, inside_world):
    g = GridSpec.cube(G)
    parts = get_backend("numpy").evaluate_grid(model, g, parts=True)
    truth = inside_world(model.to_world(g.points())).reshape(g.shape)
    out = {}
    for mode in ("hull", "intersection", "vote"):
        F = ref.consensus_from_parts(parts, mode, model.params.eps)
        out[mode] = mask_iou(F > 0.5, truth)
    return out


@pytest.mark.slow
def test_pca_frame_reconstructs_rotated_box(rotated_box, recs):
    _, inside_world = rotated_box
    iou = {f: _ious(recs[f].model, inside_world) for f in recs}
    for mode in IOU_MIN_PCA:
        pca, axes = iou["pca"][mode], iou["axes"][mode]
        assert pca >= IOU_MIN_PCA[mode], f"pca/{mode}: IoU {pca:.4f}"
        assert pca - axes >= GAIN_MIN[mode], f"{mode}: pca {pca:.4f} vs axes {axes:.4f}"
    # the recovered axes are the box's (up to sign): within a few degrees
    R = recs["pca"].model.rotation
    cosines = np.abs(np.sum(R * R0.T, axis=1))
    assert np.all(cosines > np.cos(np.radians(5))), cosines
    mesh = recs["pca"].mesh
    assert mesh.is_watertight and mesh.volume > 0
    assert mesh.volume == pytest.approx(np.prod(2 * HALF), rel=0.05)


@pytest.mark.slow
def test_mesh_is_in_world_coordinates(rotated_box, recs):
    pts, _ = rotated_box
    for frame, rec in recs.items():
        cell = 2.0 * rec.model.scale / G  # one grid cell, world units
        lo, hi = rec.mesh.bounds
        np.testing.assert_allclose(lo, pts.min(axis=0), atol=cell, err_msg=frame)
        np.testing.assert_allclose(hi, pts.max(axis=0), atol=cell, err_msg=frame)
    # and the mesh agrees with the 4x4 affine normalized -> world map of its vertices
    m = recs["pca"].model
    M = m.world_transform()
    q = m.to_normalized(recs["pca"].mesh.vertices[:100])
    w = (M @ np.c_[q, np.ones(len(q))].T).T[:, :3]
    np.testing.assert_allclose(w, recs["pca"].mesh.vertices[:100], atol=1e-12)


def test_rotation_is_proper_and_follows_the_convention(rotated_box):
    pts, _ = rotated_box
    R = pca_frame(pts)
    assert R.shape == (3, 3)
    np.testing.assert_allclose(R @ R.T, np.eye(3), rtol=0, atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    f = (pts - pts.mean(axis=0)) @ R.T
    var = f.var(axis=0)
    assert var[0] > var[1] > var[2]  # decreasing variance
    for k in (0, 1):  # entry of largest magnitude positive
        assert R[k, np.argmax(np.abs(R[k]))] > 0
    np.testing.assert_array_equal(pca_frame(pts), R)  # deterministic
    # the frame's covariance is diagonal
    cov = f.T @ f / len(f)
    assert np.max(np.abs(cov - np.diag(np.diag(cov)))) < 1e-12 * np.max(var)
    # a proper rotation even for a mirrored cloud
    R2 = pca_frame(pts * np.array([1.0, 1.0, -1.0]))
    assert np.linalg.det(R2) == pytest.approx(1.0, abs=1e-12)


def test_pca_model_maps_and_round_trips(tmp_path):
    rng = np.random.default_rng(7)
    x, _ = boxes(6000, rng, [(tuple(-HALF), tuple(HALF))])
    pts = x @ R0.T + SHIFT
    model = build_model(pts, Params(raster=64, slices=16, frame="pca"), workers=1)
    assert model.rotated and model.params.frame == "pca"
    R = model.rotation
    np.testing.assert_array_equal(R, pca_frame(pts))
    # q = (R p - c) / s, and SPEC 6.1 holds in the frame
    q = model.to_normalized(pts)
    q2, c, s = normalize(pts @ R.T)
    np.testing.assert_array_equal(q, q2)
    np.testing.assert_array_equal(model.center, c)
    assert model.scale == s
    np.testing.assert_allclose(model.to_world(q), pts, atol=1e-12)
    M = model.world_transform()
    np.testing.assert_allclose(M[:3, :3], s * R.T, rtol=0, atol=1e-15)
    np.testing.assert_allclose(M @ np.r_[q[0], 1.0], np.r_[pts[0], 1.0], atol=1e-12)
    # JSON: rotation under "transform", frame under "params"; exact round trip
    path = save_model(model, tmp_path / "m.json")
    d = json.loads(path.read_text())
    assert d["version"] == 2  # format 2 (integer rings, issue 14)
    assert d["transform"]["rotation"] == R.tolist()
    assert d["params"]["frame"] == "pca"
    back = load_model(path)
    np.testing.assert_array_equal(back.rotation, R)
    np.testing.assert_array_equal(back.center, model.center)
    assert back.scale == model.scale and back.params == model.params
    assert back.to_dict() == model.to_dict()
    be = get_backend("numpy")
    probe = np.random.default_rng(8).uniform(-1, 1, (2000, 3))
    np.testing.assert_array_equal(be.evaluate_points(back, probe), be.evaluate_points(model, probe))
    g = GridSpec.cube(24)
    np.testing.assert_array_equal(be.evaluate_grid(back, g), be.evaluate_grid(model, g))
    # a world point means the same in both
    np.testing.assert_array_equal(back.to_normalized(pts[:50]), model.to_normalized(pts[:50]))
    # summary: the world box holds the cloud, the transform shows the rotation
    s = summarize(model)
    assert s["transform"]["rotation"] == R.tolist()
    lo, hi = np.array(s["bounds"]["support"]["lo"]), np.array(s["bounds"]["support"]["hi"])
    assert np.all(lo <= pts.min(axis=0)) and np.all(hi >= pts.max(axis=0))


def test_bad_rotation_and_frame_refused():
    with pytest.raises(NeusogaError, match="frame"):
        Params(frame="obb").validate()
    m = Model.from_dict(json.loads((FIXTURES / "model_synthetic.json").read_text()))
    d = m.to_dict()
    d["transform"]["rotation"] = np.diag([1.0, 1.0, -1.0]).tolist()  # a mirror
    with pytest.raises(NeusogaError, match="proper rotation"):
        Model.from_dict(d)
    d["transform"]["rotation"] = [[1.0, 0.0], [0.0, 1.0]]
    with pytest.raises(NeusogaError, match="3x3"):
        Model.from_dict(d)


@pytest.mark.parametrize("name", ["model_synthetic.json", "model_torus.json"])
def test_older_files_load_as_axes_frame_and_write_back_identically(name):
    text = (FIXTURES / name).read_text()
    d = json.loads(text)
    assert "rotation" not in d["transform"] and "frame" not in d["params"]
    m = Model.from_dict(d)
    np.testing.assert_array_equal(m.rotation, np.eye(3))
    assert not m.rotated and m.params.frame == "axes"
    assert json.dumps(m.to_dict(), separators=(",", ":")) == text


def test_axes_frame_is_unchanged():
    rng = np.random.default_rng(3)
    pts, _ = box(5000, rng)
    pts = pts * 2.0 + SHIFT
    a = build_model(pts, Params(raster=64, slices=16), workers=1)
    b = build_model(pts, Params(raster=64, slices=16, frame="axes"), workers=1)
    np.testing.assert_array_equal(a.rotation, np.eye(3))
    assert a.to_dict() == b.to_dict()
    d = a.to_dict()
    assert set(d["transform"]) == {"center", "scale"} and "frame" not in d["params"]
    q, c, s = normalize(pts)
    np.testing.assert_array_equal(a.center, c)
    np.testing.assert_array_equal(a.to_normalized(pts), q)
    np.testing.assert_array_equal(a.to_world(q), c + s * q)
    # mesh_from_field: rotation None, the identity, or absent give the same mesh, bit for bit
    g = GridSpec.cube(24)
    F = get_backend("numpy").evaluate_grid(a, g)
    m0 = mesh_from_field(F, g, a.center, a.scale)
    m1 = mesh_from_field(F, g, a.center, a.scale, rotation=a.rotation)
    np.testing.assert_array_equal(m0.vertices, m1.vertices)
    np.testing.assert_array_equal(m0.faces, m1.faces)


def test_csg_with_a_rotated_model():
    rng = np.random.default_rng(5)
    x, _ = boxes(6000, rng, [(tuple(-HALF), tuple(HALF))])
    pts = x @ R0.T + SHIFT
    pca = build_model(pts, Params(raster=64, slices=16, frame="pca"), workers=1)
    axes = build_model(pts, Params(raster=64, slices=16), workers=1)
    be = get_backend("numpy")
    res = csg("intersection", pca, axes, resolution=32, backend=be)
    assert res.mesh is not None and res.mesh.is_watertight
    # model_field of a rotated model: its field at the world grid's points
    g = res.grid
    f = model_field(be, pca, g)
    want = be.evaluate_points(pca, pca.to_normalized(g.points())).reshape(g.shape)
    np.testing.assert_array_equal(f, want.astype(np.float32))
    # the common grid covers the rotated model's world box
    lo = np.asarray(g.origin)
    hi = lo + np.asarray(g.spacing) * np.asarray(g.shape)
    assert np.all(lo <= pts.min(axis=0)) and np.all(hi >= pts.max(axis=0))


def test_cli_offers_frame():
    p = build_parser()
    help_text = p._subparsers._group_actions[0].choices["reconstruct"].format_help()
    assert "--frame {axes,pca}" in help_text
    args = p.parse_args(["reconstruct", "in.xyz", "-o", "out.ply", "--frame", "pca"])
    assert args.frame == "pca"
    with pytest.raises(SystemExit):
        p.parse_args(["reconstruct", "in.xyz", "-o", "out.ply", "--frame", "obb"])
