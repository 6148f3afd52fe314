"""Reconstruction of synthetic solids whose inside is known analytically.

20,000 clean surface points, default parameters, 64^3 grid, the NumPy
reference backend.  Thresholds are per shape and consensus mode, set about
0.02-0.03 below the IoU measured when they were written (README, "Quality
on synthetic solids"), so a regression of the observation or the field
fails them while rounding-level changes do not.
"""

import numpy as np
import pytest
from synthetic import SHAPES

from neusoga_warp import reference as ref
from neusoga_warp.backends import get_backend
from neusoga_warp.grid import GridSpec
from neusoga_warp.mesh import mesh_from_field
from neusoga_warp.metrics import mask_iou
from neusoga_warp.model import PLANE_AXES, Params
from neusoga_warp.pipeline import build_model

#: minimum volumetric IoU against the analytic solid at 64^3
IOU_MIN = {
    "sphere": {"hull": 0.85, "intersection": 0.96, "vote": 0.96},
    "box": {"hull": 0.97, "intersection": 0.96, "vote": 0.97},
    "torus": {"hull": 0.58, "intersection": 0.94, "vote": 0.90},
    "l_block": {"hull": 0.97, "intersection": 0.95, "vote": 0.97},
    "two_boxes": {"hull": 0.97, "intersection": 0.96, "vote": 0.97},
}

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", params=sorted(SHAPES))
def reconstruction(request):
    rng = np.random.default_rng(1234)
    pts, inside = SHAPES[request.param](20000, rng)
    # every mode is combined from the same parts below; "auto" is chosen there too
    model = build_model(pts, Params(consensus="vote"))
    grid = GridSpec.cube(64)
    parts = get_backend("numpy").evaluate_grid(model, grid, parts=True)
    truth = inside(model.to_world(grid.points())).reshape(grid.shape)
    return request.param, model, grid, parts, truth, pts


@pytest.mark.parametrize("mode", ["hull", "intersection", "vote"])
def test_iou_and_watertight(reconstruction, mode):
    name, model, grid, parts, truth, _ = reconstruction
    F = ref.consensus_from_parts(parts, mode, model.params.eps)
    ours = F > 0.5
    iou = mask_iou(ours, truth)
    assert iou >= IOU_MIN[name][mode], f"{name}/{mode}: IoU {iou:.4f}"
    mesh = mesh_from_field(F, grid, model.center, model.scale)
    assert mesh.is_watertight, f"{name}/{mode}: mesh not watertight"
    assert mesh.volume > 0
    # the mesh volume agrees with the voxel count of the same field (marching
    # cubes vs voxels: within 3% for these smooth, well-resolved solids; 4% since
    # the fitted silhouettes of issue 14: the torus hull, whose views intersect
    # in sharp edges at 64^3, measured 3.6%)
    voxel_vol = ours.sum() * np.prod(grid.spacing) * model.scale**3
    assert mesh.volume == pytest.approx(voxel_vol, rel=0.04)


def test_grid_field_matches_pointwise_reference(reconstruction):
    """The grid evaluation (planes evaluated once and broadcast, slab blocks) against
    the reference formulas applied point by point at 300 seeded voxels."""
    _name, model, grid, parts, _truth, _ = reconstruction
    p = model.params
    rng = np.random.default_rng(7)
    idx = rng.choice(grid.size, size=300, replace=False)
    q = grid.points()[idx]
    views = [
        ref.sheet_field(model.views[a].rings, q[:, list(PLANE_AXES[a])], delta=p.delta, n=p.n)
        for a in range(3)
    ]
    vols = [
        ref.stack_field(st, q, delta=p.delta, n=p.n, tau=p.tau, psps_n=p.psps_n)
        for st in model.stacks
    ]
    F = ref.consensus(views, vols, p.consensus, p.eps)
    # the grid parts are stored as float32: values in [0, 1] round by <= 6e-8
    for name, want in zip(("side", "front", "top", "x", "y", "z"), [*views, *vols], strict=True):
        np.testing.assert_allclose(parts[name].ravel()[idx], want, rtol=0, atol=1e-7, err_msg=name)
    np.testing.assert_allclose(parts["field"].ravel()[idx], F, rtol=0, atol=1e-7)
    # and the sample is not trivial: it holds voxels inside and outside the solid
    assert (F > 0.5).any() and (F < 0.5).any()


def test_auto_picks_the_truer_mode(reconstruction):
    """The choice against the points (no truth involved) lands within 0.01 IoU of the
    best candidate by the analytic truth."""
    from neusoga_warp.autoselect import (
        CANDIDATES,
        NEAR_F,
        TIE_F,
        TIE_FINE,
        choose_consensus,
        thin_walled,
    )

    name, model, grid, parts, truth, pts = reconstruction
    mode, scores, fields, _ = choose_consensus(
        model, pts, lambda m: ref.consensus_from_parts(parts, m, model.params.eps), grid
    )
    iou = {m: mask_iou(fields[m] > 0.5, truth) for m in CANDIDATES}
    # among the candidates within NEAR_F of the best F, the earliest within TIE_FINE of
    # the best F at half the tolerance; a thin-walled model keeps vote where the F alone
    # (the earliest within TIE_F) picks it
    top = max(scores[m]["fscore"] for m in CANDIDATES)
    first = next(m for m in CANDIDATES if scores[m]["fscore"] >= top - TIE_F)
    near = [m for m in CANDIDATES if scores[m]["fscore"] >= top - NEAR_F]
    if (thin_walled(model) and first == "vote") or len(near) == 1:
        assert mode == first and all("fscore_fine" not in scores[m] for m in CANDIDATES)
    else:
        top_fine = max(scores[m]["fscore_fine"] for m in near)
        assert mode == next(m for m in near if scores[m]["fscore_fine"] >= top_fine - TIE_FINE)
    assert iou[mode] >= max(iou.values()) - 0.01, f"{name}: chose {mode}, {iou}, {scores}"
