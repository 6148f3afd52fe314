"""``Params.psps_n``: the order of H in the PSPS basis, apart from the sheets' ``n``.

SPEC 4 blends slices with ``G_i = H((w - m_i) / h, n)``.  With ``n = 2`` the
blend is flat at every slice (``G' = 0`` at both ends of a knot's span), so
a surface sloped across the slices is parallel to the stacking axis at each
slice and twice as steep half-way: terraces under shading.  ``psps_n = 1``
(the default) makes the blend a linear loft; the sheets keep ``n``.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from neusoga_warp import reference as ref
from neusoga_warp.errors import NeusogaError
from neusoga_warp.model import Params, Sheet, Stack, load_model, save_model


def _circle(r, m=128, c=(0.0, 0.0)):
    t = np.linspace(0.0, 2.0 * np.pi, m, endpoint=False)
    return np.stack([c[0] + r * np.cos(t), c[1] + r * np.sin(t)], axis=1)


def _model():
    """A real observed model (the torus fixture; its params are rewritten per test)."""
    return load_model(Path(__file__).parent / "fixtures" / "model_torus.json")


def _stack():
    sp = 0.1
    sheets = [Sheet([_circle(0.30)]), Sheet([_circle(0.36, c=(0.02, 0.0))]), Sheet([_circle(0.33)])]
    return Stack(axis=2, positions=[-sp, 0.0, sp], spacing=sp, sheets=sheets)


def test_order_one_is_linear_interpolation_between_slices():
    st = _stack()
    rng = np.random.default_rng(3)
    uv = rng.uniform(-0.45, 0.45, (400, 2))
    delta = 0.05
    F = [ref.sheet_field(s.rings, uv, delta=delta, n=2) for s in st.sheets]
    for t in (0.0, 0.1, 0.25, 0.5, 0.8, 1.0):
        w = -0.1 + t * 0.1  # between slice 1 (w = -0.1) and slice 2 (w = 0)
        pts = np.column_stack([uv, np.full(len(uv), w)])
        got = ref.stack_field(st, pts, delta=delta, n=2, tau=1.0, psps_n=1)
        # float64 rounding of H(s, 1) = (s + 1) / 2 and of the sums only
        np.testing.assert_allclose(got, (1 - t) * F[0] + t * F[1], atol=1e-12)


def test_order_two_is_flat_at_the_slices():
    # SPEC 4 as written (psps_n = n = 2): a quarter of the way, the next slice
    # weighs H(-0.5, 2) = 1/8, not 1/4
    st = _stack()
    B = ref.psps_weights([-0.075], st.positions, st.spacing, tau=1.0, n=2)[0]
    np.testing.assert_allclose(B[1:3], [0.875, 0.125], atol=1e-12)
    B1 = ref.psps_weights([-0.075], st.positions, st.spacing, tau=1.0, n=1)[0]
    np.testing.assert_allclose(B1[1:3], [0.75, 0.25], atol=1e-12)


def test_psps_n_none_is_n():
    st = _stack()
    pts = np.random.default_rng(0).uniform(-0.4, 0.4, (300, 3))
    a = ref.stack_field(st, pts, delta=0.05, n=3, tau=0.8)
    b = ref.stack_field(st, pts, delta=0.05, n=3, tau=0.8, psps_n=3)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("psps_n", [1, 2, 3])
def test_kernel_backends_follow_psps_n(kernel_backend, psps_n):
    """Grid and point paths of every kernel backend against the reference, for the
    stack primitive and the whole model (float32 kernels: 1e-4, the backends' bound)."""
    from dataclasses import replace

    from neusoga_warp.backends import get_backend
    from neusoga_warp.grid import GridSpec

    st = _stack()
    pts = np.random.default_rng(1).uniform(-0.45, 0.45, (2000, 3))
    want = ref.stack_field(st, pts, delta=0.05, n=2, tau=1.0, psps_n=psps_n)
    got = kernel_backend.stack_field(st, pts, delta=0.05, n=2, tau=1.0, psps_n=psps_n)
    np.testing.assert_allclose(got, want, atol=1e-4)

    model = _model()
    model.params = replace(model.params, psps_n=psps_n, consensus="vote")
    g = GridSpec.cube(24)
    want_g = get_backend("numpy").evaluate_grid(model, g, parts=True)
    got_g = kernel_backend.evaluate_grid(model, g, parts=True)
    for k in want_g:
        np.testing.assert_allclose(got_g[k], want_g[k], atol=1e-4, err_msg=k)
    q = pts * 2.0
    want_p = get_backend("numpy").evaluate_points(model, q)
    np.testing.assert_allclose(kernel_backend.evaluate_points(model, q), want_p, atol=1e-4)


def test_old_files_load_with_psps_n_equal_to_n(tmp_path):
    from dataclasses import replace

    model = _model()
    model.params = replace(model.params, psps_n=1)
    path = save_model(model, tmp_path / "m.json")
    d = json.loads(path.read_text())
    assert d["params"]["psps_n"] == 1
    del d["params"]["psps_n"]  # a file written before the key existed
    d["params"]["n"] = 3
    old = tmp_path / "old.json"
    old.write_text(json.dumps(d))
    assert load_model(old).params.psps_n == 3


@pytest.mark.parametrize("bad", [0, 9, 1.5])
def test_bad_psps_n_is_one_clear_error(bad):
    with pytest.raises(NeusogaError, match="psps_n"):
        Params(psps_n=bad).validate()


def test_linear_loft_is_smoother_on_a_sphere():
    """The reason for the default: on a sphere (the truth's normals are radial),
    the mean |cos| between mesh and true normals is higher with the linear loft."""
    import trimesh

    from neusoga_warp.pipeline import reconstruct

    truth = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
    pts = np.asarray(trimesh.sample.sample_surface(truth, 10000, seed=0)[0])
    nc = {}
    for pn in (1, 2):
        res = reconstruct(pts, Params(psps_n=pn, consensus="vote"), grid=256, backend="auto")
        m = res.mesh
        c = np.abs(
            (
                m.face_normals
                * (m.triangles_center / np.linalg.norm(m.triangles_center, axis=1)[:, None])
            ).sum(1)
        )
        nc[pn] = float(np.average(c, weights=m.area_faces))
    # measured 2026-12-15 at 256^3: 0.9928 against 0.9814 (README design notes);
    # asserted: at least half that gain
    assert nc[1] > nc[2] + 0.005, nc
