"""Warp-specific behaviour: devices, import hygiene, kernel cache, CUDA build, threads.

The numerical agreement with the reference is tested for every backend in
test_backends.py; here only what is particular to Warp.  Tests that are not
about the CPU (threads) or about a missing GPU run on every Warp device
present: the ``warp`` fixture is warp-cpu and warp-cuda (skipped without
CUDA, unless NEUSOGA_REQUIRE_BACKENDS names it).  No timing assertions
(speed lives in bench/).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from conftest import load_json_fixture, load_npz_fixture, make_backend

from neusoga_warp.errors import BackendUnavailable, NeusogaError
from neusoga_warp.grid import GridSpec
from neusoga_warp.model import Model, Sheet

warp = pytest.importorskip("warp", reason="warp-lang is not installed (pip install warp-lang)")

from neusoga_warp.backends.warp_backend import WarpBackend  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _run_python(code: str, env_updates: dict, *, drop=()) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    for k in drop:
        env.pop(k, None)
    env.update(env_updates)
    return subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module", params=["warp-cpu", "warp-cuda"])
def warp_be(request):
    """Every Warp device present."""
    return make_backend(request.param)


@pytest.fixture(scope="module")
def model() -> Model:
    return Model.from_dict(load_json_fixture("model_synthetic.json"), source="synthetic")


def _cuda_present() -> bool:
    WarpBackend("cpu")  # initialises Warp
    return warp.is_cuda_available()


# -- devices -------------------------------------------------------------------
def test_auto_device_choice_is_recorded():
    be = WarpBackend("auto")
    if _cuda_present():
        assert be.device.startswith("cuda")
        assert "CUDA is available" in be.auto_reason
    else:
        assert be.device == "cpu"
        assert be.auto_reason.startswith("auto chose cpu: CUDA is not available")
    assert be.device_choice == be.auto_reason


def test_cuda_request_without_cuda_is_unavailable():
    if _cuda_present():
        pytest.skip("CUDA is present here")
    with pytest.raises(BackendUnavailable, match=r"^cuda:0 requested but CUDA is not available: "):
        WarpBackend("cuda:0")
    with pytest.raises(BackendUnavailable):
        WarpBackend("cuda")


def test_unknown_device_is_unavailable():
    with pytest.raises(BackendUnavailable, match="not one of"):
        WarpBackend("tpu")


def test_probe_lists_cpu_and_says_why_not_cuda():
    infos = WarpBackend.probe()
    by_dev = {i.device: i for i in infos}
    assert by_dev["cpu"].usable and by_dev["cpu"].name == "warp"
    if not _cuda_present():
        assert not by_dev["cuda"].usable and by_dev["cuda"].detail


def test_threads_from_env_and_argument(monkeypatch):
    monkeypatch.setenv("NEUSOGA_THREADS", "3")
    assert WarpBackend("cpu").threads == 3
    assert WarpBackend("cpu", threads=1).threads == 1
    monkeypatch.setenv("NEUSOGA_THREADS", "many")
    with pytest.raises(NeusogaError, match="NEUSOGA_THREADS"):
        WarpBackend("cpu")
    monkeypatch.delenv("NEUSOGA_THREADS")
    assert WarpBackend("cpu").threads == (os.cpu_count() or 1)
    with pytest.raises(NeusogaError, match="grid_path"):
        WarpBackend("cpu", grid_path="fast")


def test_kernels_load_on_first_use():
    # the kernels load on the first call, not when the backend is made (how long the
    # load takes is recorded for `neusoga bench`, and is bench/'s business)
    be = WarpBackend("cpu")
    assert not be.kernels_loaded
    be.transition(np.zeros(4), 2)
    assert be.kernels_loaded


# -- import hygiene and kernel cache ------------------------------------------------
def test_importing_the_package_does_not_import_warp():
    code = (
        "import sys, neusoga_warp, neusoga_warp.backends\n"
        "from neusoga_warp.backends import get_backend, BACKEND_NAMES\n"
        "import neusoga_warp.kernels\n"
        "mods = [m for m in sys.modules if m == 'warp' or m.startswith('warp.')]\n"
        "print(json.dumps(sorted(mods)))\n"
    )
    r = _run_python("import json\n" + code, {})
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == []


def test_kernels_module_is_importable_as_package():
    from neusoga_warp.kernels import warp_field

    assert Path(warp_field.__file__).name == "warp_field.py"


def test_read_only_home_falls_back_to_temp_cache(tmp_path):
    """HOME is a regular file, so ~/.cache cannot be created by anyone (root included)."""
    home = tmp_path / "home-is-a-file"
    home.write_text("")
    code = (
        "import json, numpy as np\n"
        "from neusoga_warp.backends.warp_backend import WarpBackend\n"
        "be = WarpBackend('cpu')\n"
        "h = be.transition(np.array([-1.0, 0.0, 1.0]), 2)\n"
        "print(json.dumps({'dir': be.cache_dir, 'note': be.cache_note, 'h': h.tolist()}))\n"
    )
    r = _run_python(code, {"HOME": str(home)}, drop=("XDG_CACHE_HOME", "WARP_CACHE_PATH"))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["dir"].startswith(os.path.realpath(tempfile.gettempdir())) or out["dir"].startswith(
        tempfile.gettempdir()
    )
    assert "not writable" in out["note"]
    assert out["h"] == [0.0, 0.5, 1.0]


def test_warp_cache_path_is_honoured(tmp_path):
    code = (
        "from neusoga_warp.backends.warp_backend import WarpBackend\n"
        "print(WarpBackend('cpu').cache_dir)\n"
    )
    r = _run_python(code, {"WARP_CACHE_PATH": str(tmp_path)})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1].startswith(os.path.realpath(tmp_path))


def test_cuda_kernels_compile(tmp_path):
    """Warp's NVRTC is linked statically: CUDA code builds with no driver and no GPU."""
    WarpBackend("cpu")
    from warp._src.context import runtime

    if not getattr(runtime, "is_cuda_enabled", False):
        pytest.skip("this warp-lang build has no CUDA support, so CUDA kernels cannot be built")
    archs = sorted(getattr(runtime, "nvrtc_supported_archs", ()) or ())
    if not archs:
        pytest.skip("Warp's NVRTC reports no supported CUDA architecture")
    from neusoga_warp.kernels import warp_field

    arch = 86 if 86 in archs else archs[0]
    paths = warp.compile_aot_module(warp_field, arch=arch, module_dir=tmp_path)
    assert paths and all(Path(p).stat().st_size > 0 for p in paths)


# -- grid paths and threads ------------------------------------------------------
@pytest.mark.parametrize("mode", ["hull", "intersection", "vote"])
def test_direct_grid_kernel_equals_separable(warp_be, model, mode):
    """The per-voxel fused kernel (no planes) against the separable path."""
    grid = GridSpec((-0.9, -1.0, -0.8), (0.07, 0.06, 0.05), (20, 33, 30))
    sep = warp_be.evaluate_grid(model, grid, consensus=mode)
    direct = WarpBackend(warp_be.device, grid_path="direct").evaluate_grid(
        model, grid, consensus=mode
    )
    np.testing.assert_allclose(direct, sep, rtol=0, atol=2e-6)


def test_thread_count_does_not_change_results(model):
    """Threads split disjoint index ranges: results are bit identical."""
    grid = GridSpec.cube(48)
    one = WarpBackend("cpu", threads=1).evaluate_grid(model, grid)
    many = WarpBackend("cpu", threads=3).evaluate_grid(model, grid)
    np.testing.assert_array_equal(one, many)
    pts = np.random.default_rng(1234).uniform(-1, 1, (70000, 3))
    np.testing.assert_array_equal(
        WarpBackend("cpu", threads=1).evaluate_points(model, pts),
        WarpBackend("cpu", threads=3).evaluate_points(model, pts),
    )


def test_memmap_output_chunked(model, tmp_path, warp_be):
    grid = GridSpec.cube(40)
    ref = warp_be.evaluate_grid(model, grid)
    mm = np.lib.format.open_memmap(
        tmp_path / "f.npy", mode="w+", dtype=np.float32, shape=grid.shape
    )
    got = warp_be.evaluate_grid(model, grid, out=mm, max_memory=1 << 20)
    assert got is mm
    mm.flush()
    np.testing.assert_array_equal(np.load(tmp_path / "f.npy"), ref)


def test_point_parts_match_grid_parts(model, warp_be):
    d = load_npz_fixture("model_synthetic_eval.npz")
    grid = GridSpec.cube(32)
    parts = warp_be.evaluate_points(model, grid.points(), parts=True)
    gparts = warp_be.evaluate_grid(model, grid, parts=True)
    for key, vol in parts.items():
        # SPEC 9 against the reference (observed 6e-7); grid vs points: float32 rounding only
        np.testing.assert_allclose(
            vol.reshape(grid.shape), d[f"part_{key}"], rtol=0, atol=1e-4, err_msg=key
        )
        np.testing.assert_allclose(vol.reshape(grid.shape), gparts[key], rtol=0, atol=2e-6)


# -- float32 details ---------------------------------------------------------------
def test_edge_vertical_in_float32_is_dropped(warp_be):
    """x0 != x1 in float64 but equal in float32: no NaN, and it contributes ~nothing."""
    from neusoga_warp import reference as ref

    ring = np.array([[-0.5, -0.5], [0.3, -0.5], [0.3 + 1e-12, 0.5], [-0.5, 0.5]])
    uv = np.random.default_rng(1234).uniform(-1, 1, (3000, 2))
    got = warp_be.sheet_field(Sheet([ring]), uv, delta=2 / 256, n=2)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(
        got, ref.sheet_field([ring], uv, delta=2 / 256, n=2), rtol=0, atol=1e-4
    )


@pytest.mark.parametrize("n", range(1, 9))
def test_transition_symmetry_float32(warp_be, n):
    """H(-s) = 1 - H(s) in float32.

    Tolerance 1e-6: near s = 0 the alternating sum's terms reach (n/2)^n / n!
    (about 1.6 for n = 8) against a result of 0.5, so a few float32 ulp of the
    largest term (6e-8 each) remain.
    """
    s = np.linspace(-1.2, 1.2, 2401)
    h = warp_be.transition(s, n).astype(np.float64)
    hm = warp_be.transition(-s, n).astype(np.float64)
    np.testing.assert_allclose(h + hm, 1.0, rtol=0, atol=1e-6)
    assert np.all(np.diff(h) >= 0.0)  # monotone
