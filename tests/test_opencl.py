"""OpenCL backend specifics: device strings, PYOPENCL_CTX, missing PyOpenCL,
program cache, vector/scalar kernel paths, and agreement with Warp CPU.

The shared fixture tests (tests/test_backends.py) cover the math; these cover
the host side.  Everything that needs an OpenCL device skips without one
(unless NEUSOGA_REQUIRE_BACKENDS names opencl, see conftest.py).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import load_json_fixture, make_backend

from neusoga_warp.errors import BackendUnavailable, NeusogaError
from neusoga_warp.grid import GridSpec
from neusoga_warp.model import Model

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ocl():
    return make_backend("opencl")


def _model() -> Model:
    return Model.from_dict(load_json_fixture("model_synthetic.json"), source="synthetic")


# -- device strings (no device needed) ---------------------------------------
@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (None, ("default", None)),
        ("auto", ("default", None)),
        ("opencl", ("default", None)),
        ("cpu", ("cpu", None)),
        ("opencl:gpu", ("gpu", None)),
        ("opencl:0:1", ("index", ("0", "1"))),
        ("opencl:2", ("index", ("2", "0"))),
        ("1:0", ("index", ("1", "0"))),
    ],
)
def test_parse_device(text, expected):
    from neusoga_warp.backends.opencl_backend import parse_device

    assert parse_device(text) == expected


@pytest.mark.parametrize("text", ["opencl:a:b", "opencl:0:0:0", "cuda:0", "opencl:-1", "0:x"])
def test_parse_device_rejects(text):
    from neusoga_warp.backends.opencl_backend import parse_device

    with pytest.raises(NeusogaError) as exc:
        parse_device(text)
    assert "\n" not in str(exc.value) and "opencl:P:D" in str(exc.value)


def test_bad_indices_are_one_line_errors(ocl):
    from neusoga_warp.backends.opencl_backend import OpenCLBackend

    for dev in ("opencl:99:0", "opencl:0:99"):
        with pytest.raises(BackendUnavailable) as exc:
            OpenCLBackend(dev)
        msg = str(exc.value)
        assert "\n" not in msg and "out of range" in msg


def test_explicit_device_and_label(ocl):
    from neusoga_warp.backends.opencl_backend import OpenCLBackend

    be = OpenCLBackend("opencl:0:0")
    assert be.label == "opencl:0:0" and be.device == "opencl:0:0"
    assert be.device_name  # "platform / device"


def test_pyopencl_ctx_honoured(ocl, monkeypatch):
    from neusoga_warp.backends.opencl_backend import OpenCLBackend

    monkeypatch.setenv("PYOPENCL_CTX", "0:0")
    assert OpenCLBackend().device == "opencl:0:0"
    monkeypatch.setenv("PYOPENCL_CTX", "0")
    assert OpenCLBackend(None).device == "opencl:0:0"
    monkeypatch.setenv("PYOPENCL_CTX", "99")
    with pytest.raises(BackendUnavailable, match="PYOPENCL_CTX"):
        OpenCLBackend()
    # an explicit device string wins over the environment
    assert OpenCLBackend("opencl:0:0").device == "opencl:0:0"


def test_probe_lists_devices(ocl):
    from neusoga_warp.backends.opencl_backend import OpenCLBackend

    infos = OpenCLBackend.probe()
    assert infos and all(i.name == "opencl" for i in infos)
    assert any(i.usable and i.device == ocl.device for i in infos)


def test_missing_pyopencl_message():
    """Without PyOpenCL: importing neusoga_warp works, the backend raises one line."""
    code = textwrap.dedent(
        """
        import sys
        sys.modules["pyopencl"] = None
        import neusoga_warp
        from neusoga_warp.backends import get_backend, list_backends
        from neusoga_warp.errors import BackendUnavailable
        assert "pyopencl" not in [m for m in sys.modules if sys.modules[m] is not None]
        try:
            get_backend("opencl")
        except BackendUnavailable as exc:
            print("MSG:" + str(exc))
        info = [i for i in list_backends() if i.name == "opencl"]
        print("PROBE:" + repr((info[0].usable, info[0].detail)))
        """
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    msg = [ln for ln in res.stdout.splitlines() if ln.startswith("MSG:")]
    assert len(msg) == 1
    assert 'pip install "neusoga-warp[opencl]"' in msg[0]
    assert "PROBE:(False," in res.stdout


def test_import_does_not_load_pyopencl():
    code = "import sys, neusoga_warp, neusoga_warp.backends; print('pyopencl' in sys.modules)"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=True,
    )
    assert res.stdout.strip() == "False"


def test_program_build_cached(ocl):
    from neusoga_warp.backends import opencl_backend as ob

    before = ob.BUILD_COUNT
    a = ob.OpenCLBackend(ocl.device)
    b = ob.OpenCLBackend(ocl.device)
    assert a.program is b.program is ocl.program
    assert ob.BUILD_COUNT == before
    # other options: a separate build, then cached as well
    c = ob.OpenCLBackend(ocl.device, build_options=("-DNEUSOGA_TEST_OPTION=1",))
    d = ob.OpenCLBackend(ocl.device, build_options=("-DNEUSOGA_TEST_OPTION=1",))
    assert c.program is d.program and c.program is not a.program
    assert ob.BUILD_COUNT == before + 1


def test_kernel_source_is_package_data():
    from neusoga_warp.backends.opencl_backend import kernel_file_text, kernel_source
    from neusoga_warp.backends.plan import opencl_source_prelude

    text = kernel_file_text()
    assert "__kernel void k_sheet_plane8" in text
    assert text == (ROOT / "kernels" / "neusoga.cl").read_text()
    # the program is the planner's H table, then the file
    assert kernel_source() == opencl_source_prelude() + text
    assert "IH_COEF" in opencl_source_prelude() and "IH_COEF[" not in text.split("NEU_DEFINE_H")[0]


# -- numerics -------------------------------------------------------------------
def test_transition_order_range(ocl):
    # SPEC 1: n in 1..8; H(-s) = 1 - H(s); H(+-1) exact
    s = np.linspace(-1.2, 1.2, 241)
    for n in range(1, 9):
        h = ocl.transition(s, n)
        np.testing.assert_allclose(h + ocl.transition(-s, n), 1.0, rtol=0, atol=3e-7)
        assert ocl.transition(np.array([-1.0, 1.0]), n).tolist() == [0.0, 1.0]
    for bad in (0, 9, 2.5):
        with pytest.raises(ValueError):
            ocl.transition(s, bad)


@pytest.mark.parametrize("mode", ["hull", "intersection", "vote"])
def test_vector_and_scalar_grid_kernels_agree_with_points(ocl, mode):
    """The float8 grid kernels (dims % 8 == 0) and the scalar ones give the
    per-point field (float32 rounding only: atol 2e-6, as test_backends)."""
    model = _model()
    grid = GridSpec((-0.93, -0.9, -0.85), (0.055, 0.06, 0.07), (16, 24, 32))
    pts = ocl.evaluate_points(model, grid.points(), consensus=mode)
    vec = ocl.evaluate_grid(model, grid, consensus=mode)
    try:
        ocl.vectorize = False
        sca = ocl.evaluate_grid(model, grid, consensus=mode)
    finally:
        ocl.vectorize = True
    np.testing.assert_allclose(vec.ravel(), pts, rtol=0, atol=2e-6)
    np.testing.assert_allclose(sca, vec, rtol=0, atol=2e-6)


def test_explicit_local_size_same_result(ocl):
    model = _model()
    grid = GridSpec.cube(24)
    ref = ocl.evaluate_grid(model, grid)
    try:
        ocl.grid_local_size = 16  # padded global sizes, guarded kernels
        got = ocl.evaluate_grid(model, grid)
    finally:
        ocl.grid_local_size = None
    np.testing.assert_array_equal(got, ref)


def test_parts_mode_matches_points(ocl):
    model = _model()
    grid = GridSpec((-0.9, -0.8, -0.7), (0.1, 0.1, 0.05), (8, 16, 24))
    parts = ocl.evaluate_grid(model, grid, parts=True)
    pp = ocl.evaluate_points(model, grid.points(), parts=True)
    for k in ("side", "front", "top", "x", "y", "z", "field"):
        np.testing.assert_allclose(parts[k].ravel(), pp[k], rtol=0, atol=2e-6, err_msg=k)


def test_device_alloc_limit_splits_block(ocl):
    """A block larger than CL_DEVICE_MAX_MEM_ALLOC_SIZE is evaluated in sub-slabs."""
    from neusoga_warp.backends.plan import sub_slabs

    model = _model()
    grid = GridSpec.cube(32)
    ref = ocl.evaluate_grid(model, grid)
    saved = ocl.max_alloc
    try:
        ocl.max_alloc = 4 * 32 * 32 * 5  # 5 x-rows per device block
        blocks = sub_slabs(grid, ocl._max_block_voxels(grid, parts=False))
        assert [b.shape[0] for b in blocks] == [5] * 6 + [2]
        got = ocl.evaluate_grid(model, grid)
    finally:
        ocl.max_alloc = saved
    np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize("name", ["synthetic", "torus"])
def test_agrees_with_warp_cpu(ocl, name):
    """The two float32 kernel backends run the same float32 sequences (H table,
    S_abs, edge distance, knot rounding; no fma contraction in OpenCL) on the
    same planner arrays: they agree to 1e-6 on the fixture models (observed: bit
    identical on PoCL / Warp CPU), grid, points and parts."""
    from conftest import load_npz_fixture

    try:
        from neusoga_warp.backends import get_backend

        warp = get_backend("warp", "cpu")
    except (ImportError, BackendUnavailable) as exc:
        pytest.skip(f"Warp CPU backend not available: {exc}")
    model = Model.from_dict(load_json_fixture(f"model_{name}.json"), source=name)
    pts = load_npz_fixture(f"model_{name}_eval.npz")["points"]
    grid = GridSpec.cube(32)
    for mode in ("hull", "intersection", "vote"):
        a = ocl.evaluate_grid(model, grid, consensus=mode)
        b = warp.evaluate_grid(model, grid, consensus=mode)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-6, err_msg=mode)
        a = ocl.evaluate_points(model, pts, consensus=mode)
        b = warp.evaluate_points(model, pts, consensus=mode)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-6, err_msg=mode)
    pa, pb = ocl.evaluate_grid(model, grid, parts=True), warp.evaluate_grid(model, grid, parts=True)
    for k in pa:
        np.testing.assert_allclose(pa[k], pb[k], rtol=0, atol=1e-6, err_msg=k)


def test_no_platform_is_backend_unavailable(monkeypatch):
    cl = pytest.importorskip("pyopencl")
    from neusoga_warp.backends.opencl_backend import OpenCLBackend

    monkeypatch.setattr(cl, "get_platforms", lambda: [])
    with pytest.raises(BackendUnavailable) as exc:
        OpenCLBackend()
    assert "no OpenCL platform" in str(exc.value) and "neusoga-warp[opencl]" in str(exc.value)
    assert OpenCLBackend.probe()[0].usable is False


def test_a_cpu_pocl_cannot_compile_for_is_explained_in_one_line():
    """PoCL whose LLVM predates the CPU (AMD family 26 with the 3.0 wheel): the build
    error says why and what to use instead; other build errors keep PoCL's words."""
    from neusoga_warp.backends.opencl_backend import _build_failure

    pocl = "clBuildProgram failed: BUILD_PROGRAM_FAILURE\n\nerror: unknown target CPU 'generic'\n"
    msg = _build_failure(RuntimeError(pocl))
    assert "cannot compile kernels on this CPU" in msg and "--backend warp" in msg
    assert "unknown target CPU 'generic'" in msg and "\n" not in msg
    other = _build_failure(RuntimeError("<source>:3:1: error: expected ';'\n"))
    assert other == "OpenCL program build failed: <source>:3:1: error: expected ';'"


def test_probe_reports_a_device_that_will_not_open_or_build():
    """`_compiles` turns a failing context or build into the device's reason (one line),
    not a traceback out of `neusoga backends`."""
    from neusoga_warp.backends import opencl_backend as ob

    class Err(Exception):
        pass

    class FakeCL:
        Error = Err
        RuntimeError = Err

        def __init__(self, ctx_fails):
            self.ctx_fails = ctx_fails

        def Context(self, devs):
            if self.ctx_fails:
                raise Err("clCreateContext failed:\nDEVICE_NOT_AVAILABLE")
            return object()

        def Program(self, ctx, src):
            class P:
                def build(self, options):
                    raise Err("clBuildProgram failed\nerror: unknown target CPU 'generic'")

            return P()

    keys = [(-1, -1), (-2, -2)]  # no real device's (platform, device) indices
    try:
        why = ob._compiles(FakeCL(True), *keys[0], object())
        assert why.startswith("OpenCL context creation failed:") and "\n" not in why
        why = ob._compiles(FakeCL(False), *keys[1], object())
        assert "cannot compile kernels on this CPU" in why
    finally:
        for k in keys:
            ob._PROBED.pop(k, None)
            ob._CONTEXTS.pop(k, None)
