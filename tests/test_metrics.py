"""Quality metrics on cases with hand-known values (neusoga_warp.metrics)."""

import numpy as np
import pytest
import trimesh

from neusoga_warp.metrics import chamfer_fscore, compare_meshes, diagonal, volumetric_iou


def sphere(r=1.0):
    # subdivision 5: 10242 vertices, the chord error (~3e-4 r) is far below every tolerance
    return trimesh.creation.icosphere(subdivisions=5, radius=r)


def test_identical_meshes_score_perfectly():
    m = sphere()
    res = compare_meshes(m, m, samples=20000, iou_resolution=48)
    assert res["chamfer_l1"] == 0.0  # same mesh, same seed: the very same samples
    assert res["fscore"]["0.01"] == 1.0 and res["fscore"]["0.005"] == 1.0
    assert res["normal_consistency"] == pytest.approx(1.0, abs=1e-12)
    assert res["iou"] == 1.0
    assert res["watertight"] and res["positive_volume"]


def test_sphere_vs_larger_sphere():
    small, big = sphere(1.0), sphere(1.05)
    diag = diagonal(small)  # 2 sqrt(3) for the unit sphere's bounding box
    assert diag == pytest.approx(2 * np.sqrt(3), rel=1e-3)
    res = compare_meshes(big, small)
    # every point is 0.05 off the other sphere; the sample-to-sample distance adds
    # the sampling floor (~0.003 at 100k samples), so allow 10% above, 2% below
    expect = 0.05 / diag  # 1.44% of the diagonal
    assert expect * 0.98 <= res["chamfer_l1"] <= expect * 1.10
    assert res["fscore"]["0.01"] < 0.01  # 1.44% > 1%: nothing matches at 1%
    assert res["fscore"]["0.02"] > 0.99  # ... and everything at 2%
    assert res["normal_consistency"] > 0.999  # concentric: normals are parallel
    # IoU = (1 / 1.05)^3 = 0.8638; 100k samples give a standard error of ~0.002
    assert res["iou"] == pytest.approx(1 / 1.05**3, abs=0.01)


def test_unit_is_truth_diagonal():
    rng = np.random.default_rng(1234)
    T = rng.uniform(0, 1, (5000, 3))
    P = T + np.array([0.0, 0.0, 0.1])  # every point moved by 0.1
    r1 = chamfer_fscore(P, T, diag=1.0)
    r2 = chamfer_fscore(P * 10, T * 10, diag=10.0)
    assert r1["chamfer_l1"] == pytest.approx(r2["chamfer_l1"], rel=1e-9)
    assert r1["chamfer_l1"] <= 0.1 + 1e-12  # nearest neighbour is at most the shift


def test_boxes_iou_by_hand():
    a = trimesh.creation.box(extents=(2, 2, 2))
    b = trimesh.creation.box(extents=(2, 2, 2))
    b.apply_translation((1.0, 0, 0))  # overlap 1x2x2 = 4, union 12
    # 64^3 centres over the union box padded 5% (cell 0.052): each face can be
    # off by half a cell on the 1-unit overlap, so allow 0.015 (~4.5%)
    iou = volumetric_iou(b, a, resolution=64)
    assert iou == pytest.approx(4 / 12, abs=0.015)
    analytic = volumetric_iou(
        b, a, resolution=64, truth_inside=lambda x: np.all(np.abs(x) < 1, axis=1)
    )
    assert analytic == pytest.approx(iou, abs=1e-9)  # parity agrees with the analytic test


def test_parity_matches_analytic_torus():
    from neusoga_warp.metrics import inside_parity

    R, r = 0.7, 0.25
    m = trimesh.creation.torus(major_radius=R, minor_radius=r, major_sections=96, minor_sections=48)
    lo, hi = np.array([-1.0, -1.0, -0.4]), np.array([1.0, 1.0, 0.4])
    ins = inside_parity(m, lo, hi, 40)
    axes = [lo[i] + (np.arange(40) + 0.5) * (hi[i] - lo[i]) / 40 for i in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    truth = (np.hypot(X, Y) - R) ** 2 + Z**2 < r * r
    # the polygonal torus differs from the analytic one by its chord error only
    assert (ins ^ truth).mean() < 0.01 * truth.mean()


def test_open_mesh_has_no_iou_and_flags():
    m = sphere()
    open_m = m.copy()
    open_m.update_faces(np.arange(len(m.faces)) != 0)  # punch one triangle out
    res = compare_meshes(open_m, m, samples=20000, iou_resolution=48)
    assert res["iou"] is None
    assert not res["watertight"] and not res["positive_volume"]
    assert res["fscore"]["0.01"] > 0.99  # the surface is still right


def test_empty_prediction():
    m = sphere()
    res = compare_meshes(trimesh.Trimesh(), m, samples=1000)
    assert res["empty"] and res["fscore"]["0.01"] == 0.0 and not res["watertight"]
