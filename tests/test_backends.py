"""Every backend against the fixtures the float64 reference wrote (SPEC section 9).

Two kinds (``conftest.MODEL_FIXTURE_KINDS``, in the test ids): ``reference``
fixtures are hand-built inputs (sheets, stacks, the synthetic model)
evaluated by the NumPy reference; the ``snapshot`` model (torus) is a golden
snapshot of the whole pipeline, regenerated whenever observation changes.
The contract with closed-form answers, which checks the reference itself, is
test_contract.py.

Tolerances: SPEC 9 asks float32 backends to match the float64 reference to
atol = 1e-4 on fields, and exactly on the non-zero PSPS indices (observed:
<= 2.1e-6 on these fixtures for Warp CPU and PoCL).  The NumPy backend is
compared at atol 0: that is a snapshot guard (the fixtures and the reference
have not drifted apart), not a check of the reference.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_json_fixture, load_npz_fixture, model_fixture_params

from neusoga_warp.grid import GridSpec
from neusoga_warp.model import Model, Sheet, Stack

FIELD_ATOL = 1e-4


#: the NumPy backend evaluates the float64 reference itself: it matches the fixtures
#: but for the last bits NumPy's ufuncs round differently from release to release
#: (numpy 2.4 moved 1.6% of the order-3 transition values by one ulp, 5.6e-17)
NUMPY_ATOL = 1e-12


def atol_for(backend) -> float:
    return NUMPY_ATOL if backend.name == "numpy" else FIELD_ATOL


def test_transition_fixture(backend):
    d = load_npz_fixture("h.npz")
    for n in range(1, 9):
        got = np.asarray(backend.transition(d["s"], n), dtype=np.float64)
        np.testing.assert_allclose(
            got, d[f"H{n}"], rtol=0, atol=atol_for(backend), err_msg=f"n={n}"
        )


def test_csg_fixture(backend):
    d = load_npz_fixture("csg.npz")
    A, B, C = d["A"], d["B"], d["C"]
    for eps in (0.2, 0.05):
        key = str(eps).replace(".", "p")
        tol = atol_for(backend)
        np.testing.assert_allclose(backend.s_abs(A - B, eps), d[f"s_abs_{key}"], rtol=0, atol=tol)
        np.testing.assert_allclose(backend.soft_min(A, B, eps), d[f"min_{key}"], rtol=0, atol=tol)
        np.testing.assert_allclose(backend.soft_max(A, B, eps), d[f"max_{key}"], rtol=0, atol=tol)
        np.testing.assert_allclose(
            backend.soft_median(A, B, C, eps), d[f"median_{key}"], rtol=0, atol=tol
        )


@pytest.mark.parametrize("case", range(len(load_json_fixture("sheets.json"))))
def test_sheet_fixture(backend, case):
    c = load_json_fixture("sheets.json")[case]
    sheet = Sheet([np.asarray(r) for r in c["rings"]])
    got = backend.sheet_field(sheet, np.asarray(c["uv"]), delta=c["delta"], n=c["n"])
    np.testing.assert_allclose(
        np.asarray(got, np.float64),
        np.asarray(c["F"]),
        rtol=0,
        atol=atol_for(backend),
        err_msg=f"{c['name']} delta={c['delta']} n={c['n']}",
    )


def _stack(c) -> Stack:
    return Stack(
        axis=c["axis"],
        positions=np.asarray(c["positions"]),
        spacing=c["spacing"],
        sheets=[Sheet([np.asarray(r) for r in rings]) for rings in c["sheets"]],
    )


@pytest.mark.parametrize("case", range(len(load_json_fixture("psps.json"))))
def test_psps_fixture(backend, case):
    c = load_json_fixture("psps.json")[case]
    st = _stack(c)
    pts = np.asarray(c["points"])
    got = backend.stack_field(st, pts, delta=c["delta"], n=c["n"], tau=c["tau"])
    np.testing.assert_allclose(
        np.asarray(got, np.float64), np.asarray(c["F"]), rtol=0, atol=atol_for(backend)
    )
    sup = backend.psps_support(st, pts[:, c["axis"]], n=c["n"], tau=c["tau"])
    np.testing.assert_array_equal(np.asarray(sup), np.asarray(c["support"], dtype=np.int32))


def _model(name) -> Model:
    return Model.from_dict(load_json_fixture(f"model_{name}.json"), source=name)


@pytest.mark.parametrize("name", model_fixture_params())
@pytest.mark.parametrize("mode", ["hull", "intersection", "vote"])
def test_model_points_fixture(backend, name, mode):
    d = load_npz_fixture(f"model_{name}_eval.npz")
    got = backend.evaluate_points(_model(name), d["points"], consensus=mode)
    np.testing.assert_allclose(
        np.asarray(got, np.float64), d[f"points_{mode}"], rtol=0, atol=atol_for(backend)
    )


@pytest.mark.parametrize("name", model_fixture_params())
@pytest.mark.parametrize("mode", ["hull", "intersection", "vote"])
def test_model_grid_fixture(backend, name, mode):
    d = load_npz_fixture(f"model_{name}_eval.npz")
    got = backend.evaluate_grid(_model(name), GridSpec.cube(32), consensus=mode)
    assert got.dtype == np.float32 and got.shape == (32, 32, 32)
    np.testing.assert_allclose(got, d[f"grid_{mode}"], rtol=0, atol=atol_for(backend))


@pytest.mark.parametrize("name", model_fixture_params())
def test_model_grid_parts_fixture(backend, name):
    d = load_npz_fixture(f"model_{name}_eval.npz")
    parts = backend.evaluate_grid(_model(name), GridSpec.cube(32), parts=True)
    for key in ("side", "front", "top", "x", "y", "z", "field"):
        np.testing.assert_allclose(
            parts[key], d[f"part_{key}"], rtol=0, atol=atol_for(backend), err_msg=key
        )


@pytest.mark.parametrize("name", model_fixture_params())
def test_grid_matches_points_and_chunking(backend, name):
    """The grid path (separable / fused) equals the per-point path at the grid samples,
    and slab-by-slab evaluation under a tiny memory budget equals one block."""
    model = _model(name)
    grid = GridSpec((-0.9, -1.0, -0.8), (0.07, 0.06, 0.05), (20, 33, 30))  # not a cube
    full = backend.evaluate_grid(model, grid)
    pts = backend.evaluate_points(model, grid.points())
    np.testing.assert_allclose(full.ravel(), np.asarray(pts, np.float64), rtol=0, atol=2e-6)
    tiny = backend.evaluate_grid(model, grid, max_memory=1 << 20)  # forces many slabs
    np.testing.assert_array_equal(tiny, full)
