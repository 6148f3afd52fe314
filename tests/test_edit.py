"""Editing API: new models, exact locality of slice and view edits (SPEC 4, 7)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from neusoga_warp import load_model, save_model
from neusoga_warp.backends import get_backend
from neusoga_warp.errors import NeusogaError
from neusoga_warp.reference.psps import PLANE_AXES
from neusoga_warp.rings import area_centroid, signed_area
from neusoga_warp.tools.edit import (
    add_ring,
    edit_file,
    get_sheet,
    remove_ring,
    replace_ring,
    replace_sheet,
    slice_support,
    transform,
)

FIXTURE = Path(__file__).parent / "fixtures" / "model_synthetic.json"
MODES = ("hull", "intersection", "vote")


@pytest.fixture(scope="module")
def model():
    return load_model(FIXTURE)


@pytest.fixture(scope="module")
def points():
    rng = np.random.default_rng(1234)
    return rng.uniform(-0.95, 0.95, size=(3000, 3))


def _field(model, q, mode):
    return get_backend("numpy").evaluate_points(model, q, consensus=mode, parts=True)


def test_input_not_mutated(model):
    before = json.dumps(model.to_dict())
    m2 = transform(model, "slice", "z", 4, scale=1.2)
    m3 = replace_ring(m2, "view", "top", 0, 1, [[0, 0], [0.1, 0], [0, 0.1]])
    remove_ring(m3, "slice", 2, 4, 1)
    assert json.dumps(model.to_dict()) == before
    assert "edits" not in model.metadata
    assert m3.metadata["edits"] == ["scale slice z[4]", "replace ring 1 of view top"]


def test_translate_world(model):
    t = np.array([0.3, -0.6])
    m2 = transform(model, "view", "side", translate=t)
    c = model.center[list(PLANE_AXES[0])]
    for r0, r1 in zip(model.views[0].rings, m2.views[0].rings, strict=True):
        np.testing.assert_allclose(
            c + model.scale * r1, c + model.scale * r0 + t, rtol=0, atol=1e-12
        )


def test_matrix_world_about_origin(model):
    """A world rotation is applied about the world origin, not the model centre."""
    th = 0.3
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    m2 = transform(model, "slice", 1, 5, matrix=R)
    c = model.center[list(PLANE_AXES[1])]
    w0 = c + model.scale * model.stacks[1].sheets[5].rings[0]
    w1 = c + model.scale * m2.stacks[1].sheets[5].rings[0]
    np.testing.assert_allclose(w1, w0 @ R.T, rtol=0, atol=1e-12)
    # normalized coordinates: the same matrix about the normalized origin
    m3 = transform(model, "slice", 1, 5, matrix=R, coords="normalized")
    np.testing.assert_allclose(
        m3.stacks[1].sheets[5].rings[0],
        model.stacks[1].sheets[5].rings[0] @ R.T,
        rtol=0,
        atol=1e-12,
    )


def test_scale_about_centroid_keeps_centroid_and_area(model):
    sheet = model.stacks[2].sheets[5]  # ring + hole
    m2 = transform(model, "slice", "z", 5, scale=1.5)
    new = m2.stacks[2].sheets[5]
    np.testing.assert_allclose(
        area_centroid(new.rings), area_centroid(sheet.rings), rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(
        [signed_area(r) for r in new.rings],
        [2.25 * signed_area(r) for r in sheet.rings],
        rtol=1e-12,
    )
    # one ring only, about its own centroid
    m3 = transform(model, "slice", "z", 5, scale=0.5, ring=1)
    np.testing.assert_array_equal(m3.stacks[2].sheets[5].rings[0], sheet.rings[0])
    np.testing.assert_allclose(
        area_centroid([m3.stacks[2].sheets[5].rings[1]]),
        area_centroid([sheet.rings[1]]),
        rtol=0,
        atol=1e-12,
    )


def test_mirror_keeps_orientation(model):
    m2 = transform(model, "view", "top", matrix=[[-1, 0], [0, 1]])
    for r0, r1 in zip(model.views[2].rings, m2.views[2].rings, strict=True):
        np.testing.assert_allclose(signed_area(r1), signed_area(r0), rtol=1e-12)
    # the mirrored field is the mirror image: F'(u, v) = F(-u', v) in world u
    be = get_backend("numpy")
    rng = np.random.default_rng(1234)
    uv_w = rng.uniform(-1.0, 3.0, size=(200, 2))  # world (x, y)
    c = model.center[[0, 1]]
    f1 = be.sheet_field(m2.views[2], (uv_w - c) / model.scale, delta=model.params.delta, n=2)
    mir = uv_w * [-1, 1]
    f0 = be.sheet_field(model.views[2], (mir - c) / model.scale, delta=model.params.delta, n=2)
    np.testing.assert_allclose(f1, f0, rtol=0, atol=1e-9)


def test_replace_sheet_world_coords_round_trip(model, tmp_path):
    sq = np.array([[0.0, -3.0], [2.0, -3.0], [2.0, -1.0], [0.0, -1.0]])  # world (x, y)
    m2 = replace_sheet(model, "slice", "z", [sq], index=6)
    c = model.center[[0, 1]]
    np.testing.assert_allclose(c + model.scale * m2.stacks[2].sheets[6].rings[0], sq, atol=1e-12)
    m3 = edit_file(
        save_model(m2, tmp_path / "a.json"),
        tmp_path / "b.json",
        add_ring,
        "slice",
        "z",
        6,
        sq * 0.1 + [0.9, -1.8],
    )
    back = load_model(tmp_path / "b.json")
    assert len(back.stacks[2].sheets[6].rings) == 2
    np.testing.assert_array_equal(
        back.stacks[2].sheets[6].rings[1], m3.stacks[2].sheets[6].rings[1]
    )
    m4 = replace_sheet(model, "view", "front", [])
    assert m4.views[1].empty


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(("axis", "index"), [(0, 3), (2, 6), (1, 0)])
def test_slice_edit_is_local(model, points, mode, axis, index):
    """Editing slice i changes nothing (bit for bit) where w is outside supp B_{i+1}."""
    m2 = transform(model, "slice", axis, index, scale=1.3, translate=[0.2, -0.1])
    lo, hi = slice_support(model, axis, index)
    st = model.stacks[axis]
    h = model.params.tau * st.spacing / 2
    np.testing.assert_allclose(lo, st.positions[index] - st.spacing / 2 - h, atol=1e-15)
    # add points exactly on the support's ends: B is exactly 0 there too
    q = points.copy()
    q[:50, axis] = lo
    q[50:100, axis] = hi
    f0, f1 = _field(model, q, mode), _field(m2, q, mode)
    w = q[:, axis]
    out = (w <= lo) | (w >= hi)
    assert out.sum() > 1000
    for k in ("x", "y", "z", "field"):
        np.testing.assert_array_equal(f1[k][out], f0[k][out])
    # and the edit did change the stack inside the support
    assert np.max(np.abs(f1["xyz"[axis]][~out] - f0["xyz"[axis]][~out])) > 0.1


def _edge_reach(edges, uv, delta, n):
    """Per point: (touched, below).

    touched: some edge's term W_k H(d_k / delta) can be non-zero there;
    below: every edge whose window reaches the point has H = 1, so the
    terms are the windows alone, which telescope to 0 around each ring.
    """
    from neusoga_warp.reference import H

    x0, y0, x1, y1 = (edges[:, k][None, :] for k in range(4))
    u, v = uv[:, :1], uv[:, 1:]
    in_span = (u > np.minimum(x0, x1) - delta) & (u < np.maximum(x0, x1) + delta)
    m = (y1 - y0) / (x1 - x0)
    d = ((y0 + m * (u - x0)) - v) / np.sqrt(1 + m * m)
    h = H(d / delta, n)
    reach = in_span & (h > 0)
    touched = reach.any(axis=1)
    below = touched & np.all(~in_span | (h == 1.0), axis=1)
    return touched, below


@pytest.mark.parametrize("view", [0, 2])
def test_view_edit_is_local(model, points, view):
    """A view edit: no change at all in "intersection"; else only where its edges reach."""
    m2 = transform(model, "view", view, scale=0.8, translate=[0.15, 0.0])
    p = model.params
    # "intersection" never reads the views
    np.testing.assert_array_equal(
        _field(m2, points, "intersection")["field"], _field(model, points, "intersection")["field"]
    )
    uv = points[:, list(PLANE_AXES[view])]
    edges = np.concatenate([model.views[view].edges(), m2.views[view].edges()])
    touched, below = _edge_reach(edges, uv, p.delta, p.n)
    exact = ~touched
    assert exact.sum() > 300 and below.sum() > 50
    for mode in ("hull", "vote"):
        f0, f1 = _field(model, points, mode), _field(m2, points, mode)
        np.testing.assert_array_equal(f1["field"][exact], f0["field"][exact])
        np.testing.assert_allclose(f1["field"][below], f0["field"][below], rtol=0, atol=1e-12)
        inside = touched & ~below
        assert np.max(np.abs(f1["field"][inside] - f0["field"][inside])) > 0.1


def test_errors(model):
    with pytest.raises(NeusogaError, match="out of range"):
        transform(model, "slice", "x", 99, scale=2)
    with pytest.raises(NeusogaError, match="singular"):
        transform(model, "view", "top", matrix=[[1, 2], [2, 4]])
    with pytest.raises(NeusogaError, match="ring index"):
        replace_ring(model, "view", 0, 0, 5, [[0, 0], [1, 0], [0, 1]])
    with pytest.raises(NeusogaError, match=r"m >= 3"):
        replace_sheet(model, "view", 0, [[[0, 0], [1, 0]]])
    with pytest.raises(NeusogaError, match="unknown axis"):
        get_sheet(model, "slice", "w", 0)
    with pytest.raises(NeusogaError, match="either matrix or scale"):
        transform(model, "view", 0, matrix=np.eye(2), scale=2)
