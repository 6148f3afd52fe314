"""Every primitive on every backend at >= 100k items, at the tolerance achieved.

Large inputs matter: the Warp CPU backend splits a launch of >= 32768 items
over threads, and a kernel that ignores its offset writes the head of the
output only (a bug that shipped; small fixtures could not see it).

Inputs are float32-representable (points, ring vertices, slice positions are
rounded to float32 first), so the float64 reference and the float32 kernels
evaluate the same function at the same arguments: what is left is float32
arithmetic, and the tolerances below are what it achieves (measured, with a
small margin), not the SPEC's 1e-4.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make_backend

from neusoga_warp import reference as ref
from neusoga_warp.model import Sheet, Stack

N_ITEMS = 120_000
SEED = 1234

#: the backends every primitive runs on: the Warp CPU backend with one thread
#: (one launch) and with two (split launches), and the default one (all cores)
LARGE_IDS = ("numpy", "warp-cpu-1", "warp-cpu-2", "warp-cpu", "warp-cuda", "opencl")

# Achieved float32-vs-float64 errors (max abs over the inputs below):
# Warp CPU and OpenCL (PoCL 2 cores) gave H 5.3e-7, CSG 2.4e-7, sheet 3.9e-7,
# stack 8.4e-7 (the two kernel languages are bit-identical on these inputs).
#: H(s, n), n = 1..8: near s = 0 the alternating sum's terms reach (n/2)^n/n! ~ 1.6
#: (n = 8) against a result of 0.5, so a few float32 ulp of the largest term remain
H_ATOL = 6e-7
#: S_abs and the soft CSG of values in [-0.1, 1.1]: a few ulp of 1
CSG_ATOL = 3e-7
#: one sheet (64-gon with a hole, delta = 2/256): a sum of a few edge terms
SHEET_ATOL = 5e-7
#: one PSPS stack: two weighted sheets
STACK_ATOL = 1e-6


@pytest.fixture(params=LARGE_IDS, scope="module")
def big_backend(request):
    return make_backend(request.param)


def f32(x) -> np.ndarray:
    """float64 values exactly representable in float32."""
    return np.asarray(x, dtype=np.float64).astype(np.float32).astype(np.float64)


def _circle(cx, cy, r, k, ccw=True):
    t = np.linspace(0.0, 2.0 * np.pi, k, endpoint=False)
    p = np.stack([cx + r * np.cos(t), cy + r * np.sin(t)], axis=1)
    return f32(p if ccw else p[::-1])


def _sheet() -> Sheet:
    return Sheet([_circle(0.05, -0.02, 0.75, 64), _circle(0.1, 0.0, 0.3, 40, ccw=False)])


def _stack(axis: int) -> Stack:
    spacing = 0.125  # a power of two: positions are exact in float32
    pos = -0.6875 + spacing * np.arange(12)
    sheets = []
    for i, w in enumerate(pos):
        r = np.sqrt(max(0.7**2 - w**2, 0.0))
        sheets.append(Sheet([_circle(0.0, 0.0, r, 24 + i)] if r > 0.05 else []))
    return Stack(axis=axis, positions=pos, spacing=spacing, sheets=sheets)


def _points(rng, m, dim) -> np.ndarray:
    return f32(rng.uniform(-1.0, 1.0, (m, dim)))


def _check(got, want, atol, what):
    got = np.asarray(got, dtype=np.float64)
    assert got.shape == want.shape, what
    assert np.all(np.isfinite(got)), f"{what}: non-finite values"
    np.testing.assert_allclose(got, want, rtol=0, atol=atol, err_msg=what)


@pytest.mark.parametrize("n", range(1, 9))
def test_transition_large(big_backend, n):
    s = f32(np.linspace(-1.1, 1.1, N_ITEMS))
    _check(big_backend.transition(s, n), ref.H(s, n), H_ATOL, f"H n={n}")


def test_csg_large(big_backend):
    rng = np.random.default_rng(SEED)
    A, B, C = f32(rng.uniform(-0.1, 1.1, (3, N_ITEMS)))
    for eps in (0.2, 0.05):
        _check(big_backend.s_abs(f32(A - B), eps), ref.s_abs(f32(A - B), eps), CSG_ATOL, "s_abs")
        _check(big_backend.soft_min(A, B, eps), ref.soft_min(A, B, eps), CSG_ATOL, "min")
        _check(big_backend.soft_max(A, B, eps), ref.soft_max(A, B, eps), CSG_ATOL, "max")
        _check(
            big_backend.soft_median(A, B, C, eps), ref.soft_median(A, B, C, eps), CSG_ATOL, "med"
        )


def test_sheet_field_large(big_backend):
    rng = np.random.default_rng(SEED + 1)
    sheet = _sheet()
    uv = _points(rng, N_ITEMS, 2)
    delta = 2.0 / 256.0
    want = ref.sheet_field(sheet.rings, uv, delta=delta, n=2)
    assert 0.2 < np.mean(want > 0.5) < 0.6  # the points cover inside and outside
    _check(big_backend.sheet_field(sheet, uv, delta=delta, n=2), want, SHEET_ATOL, "sheet")


@pytest.mark.parametrize("axis", [0, 2])
def test_stack_field_and_support_large(big_backend, axis):
    rng = np.random.default_rng(SEED + 2 + axis)
    st = _stack(axis)
    pts = _points(rng, N_ITEMS, 3)
    tau, n, delta = 0.6, 2, 2.0 / 256.0
    # leave out points within 1e-5 of a transition end m_k +- h, where float32
    # rounding may legitimately flip a weight between 0 and ~1e-10 (SPEC 9 fixtures do too)
    knots = ref.psps_knots(st.positions, st.spacing)
    h = tau * st.spacing / 2
    ends = np.concatenate([knots - h, knots + h])
    pts = pts[np.min(np.abs(pts[:, axis, None] - ends[None, :]), axis=1) > 1e-5]
    assert len(pts) >= 100_000
    want = ref.stack_field(st, pts, delta=delta, n=n, tau=tau)
    got = big_backend.stack_field(st, pts, delta=delta, n=n, tau=tau)
    _check(got, want, STACK_ATOL, f"stack axis {axis}")
    sup = big_backend.psps_support(st, pts[:, axis], n=n, tau=tau)
    want_sup = ref.psps_support(pts[:, axis], st.positions, st.spacing, tau=tau, n=n)
    np.testing.assert_array_equal(np.asarray(sup), want_sup)  # SPEC 9: exact
