"""Every backend against the SPEC 9 contract fixture (exact closed forms).

``tests/fixtures/contract.json`` is written by ``tests/fixtures/make_contract.py``
in exact rational arithmetic from SPEC 1-4 and 7: no pipeline, no backend,
not the NumPy reference either, so these tests check the reference too.  All
inputs are dyadic (exact in float32).

Tolerances: the float64 reference to 1e-12 (float64 arithmetic of the same
formulas; observed <= 2e-16); the float32 kernels at what they achieve on
these inputs, with a small margin (max observed on Warp CPU and PoCL, which
agree bit for bit, in brackets): H 4e-7 [2.3e-7], CSG 2e-7 [1.1e-7], the
two-slice blend 1e-7 [0: dyadic weights are exact], the box model's parts and
field 3e-7 [6.7e-8], all far inside SPEC 9's 1e-4; PSPS support indices exactly.
"""

from __future__ import annotations

import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURES

from neusoga_warp.grid import GridSpec
from neusoga_warp.model import Model, Params, Sheet, Stack

SCRIPT = Path(__file__).parent / "fixtures" / "make_contract.py"
TOL = {  # (reference, float32 kernels)
    "H": (1e-12, 4e-7),
    "csg": (1e-12, 2e-7),
    "blend": (1e-12, 1e-7),
    "box": (1e-12, 3e-7),
}


@cache
def contract() -> dict:
    import json

    return json.loads((FIXTURES / "contract.json").read_text())


def tol(backend, what) -> float:
    return TOL[what][0 if backend.name == "numpy" else 1]


def test_contract_fixture_is_current():
    """The checked-in file is what the script writes (seconds: pure Python fractions)."""
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--check"], capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0 and "same" in r.stdout, r.stdout + r.stderr


def test_h_exact(backend):
    d = contract()["H"]
    s = np.asarray(d["s"])
    for n in range(1, 9):
        got = np.asarray(backend.transition(s, n), np.float64)
        np.testing.assert_allclose(got, d["H"][str(n)], rtol=0, atol=tol(backend, "H"))


def test_csg_exact(backend):
    d = contract()["csg"]
    A, B, C = (np.asarray(d[k]) for k in "ABC")
    for eps in (0.25, 0.0625):
        want = d[str(eps)]
        t = tol(backend, "csg")
        np.testing.assert_allclose(backend.s_abs(A - B, eps), want["s_abs"], rtol=0, atol=t)
        np.testing.assert_allclose(backend.soft_min(A, B, eps), want["min"], rtol=0, atol=t)
        np.testing.assert_allclose(backend.soft_max(A, B, eps), want["max"], rtol=0, atol=t)
        np.testing.assert_allclose(
            backend.soft_median(A, B, C, eps), want["median"], rtol=0, atol=t
        )


def _sheet(rings) -> Sheet:
    return Sheet([np.asarray(r, np.float64) for r in rings])


def test_two_slice_blend_by_hand(backend):
    d = contract()["two_slice"]
    st = Stack(
        axis=d["axis"],
        positions=np.asarray(d["positions"]),
        spacing=d["spacing"],
        sheets=[_sheet(s) for s in d["sheets"]],
    )
    pts = np.asarray(d["points"])
    got = backend.stack_field(st, pts, delta=d["delta"], n=d["n"], tau=d["tau"])
    np.testing.assert_allclose(
        np.asarray(got, np.float64), d["F"], rtol=0, atol=tol(backend, "blend")
    )
    sup = backend.psps_support(st, pts[:, d["axis"]], n=d["n"], tau=d["tau"])
    np.testing.assert_array_equal(np.asarray(sup), np.asarray(d["support"], np.int32))
    # the cases the fixture covers: plateaus (one index), blends (two), caps
    two = np.asarray(d["support"])[:, 1] >= 0
    assert 0.2 < two.mean() < 0.8


@cache
def box_model() -> Model:
    d = contract()["box"]["model"]
    p = d["params"]
    params = Params(
        n=p["n"],
        tau=p["tau"],
        eps=p["eps"],
        raster=p["raster"],
        delta_px=p["delta_px"],
        consensus="vote",
    )
    assert params.delta == contract()["box"]["delta"]
    views = [_sheet(r) for r in d["views"]]
    stacks = [
        Stack(
            axis=a,
            positions=np.asarray(s["positions"]),
            spacing=s["spacing"],
            sheets=[_sheet(r) for r in s["sheets"]],
        )
        for a, s in enumerate(d["stacks"])
    ]
    return Model(center=np.zeros(3), scale=1.0, params=params, views=views, stacks=stacks)


@pytest.mark.parametrize("mode", ["hull", "intersection", "vote"])
def test_box_model_closed_form(backend, mode):
    d = contract()["box"]
    pts = np.asarray(d["points"])
    got = backend.evaluate_points(box_model(), pts, consensus=mode)
    np.testing.assert_allclose(
        np.asarray(got, np.float64), d["field"][mode], rtol=0, atol=tol(backend, "box")
    )


def test_box_model_parts_closed_form(backend):
    d = contract()["box"]
    pts = np.asarray(d["points"])
    parts = backend.evaluate_points(box_model(), pts, parts=True)
    for k, want in d["parts"].items():
        np.testing.assert_allclose(
            np.asarray(parts[k], np.float64), want, rtol=0, atol=tol(backend, "box"), err_msg=k
        )
    # the closed form has both values of every view and blends of every stack
    for k in ("side", "front", "top"):
        assert set(np.unique(d["parts"][k])) == {0.0, 1.0}
    assert 0.0 < np.mean(np.asarray(d["field"]["vote"]) > 0.5) < 1.0


def test_box_model_grid_matches_points(backend):
    """The grid path at dyadic grid samples away from the box's faces equals the closed form."""
    d = contract()["box"]
    pts = np.asarray(d["points"])
    # samples origin + (i + 0.5) * spacing = -3/4 + i/32: through the fixture's points
    # whose coordinates are all on that lattice
    grid = GridSpec((-0.75 - 1 / 64,) * 3, (1 / 32,) * 3, (49, 49, 49))
    idx = np.round((pts + 0.75) * 32).astype(int)
    sel = np.flatnonzero(np.all(np.abs(pts - (-0.75 + idx / 32)) == 0, axis=1))
    assert len(sel) > 20
    vol = backend.evaluate_grid(box_model(), grid, consensus="vote")
    got = vol[tuple(idx[sel].T)]
    # the grid is float32 output on every backend: 1e-7 covers its rounding for the reference
    atol = max(tol(backend, "box"), 1e-7)
    np.testing.assert_allclose(got, np.asarray(d["field"]["vote"])[sel], rtol=0, atol=atol)
