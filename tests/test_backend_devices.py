"""Device requests a backend cannot serve end as one line, in Python and on the command line."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import FIXTURES

from neusoga_warp.backends import NumpyBackend, get_backend
from neusoga_warp.errors import BackendUnavailable


@pytest.mark.parametrize("device", ["cuda", "cuda:0", "opencl:0:0"])
def test_numpy_backend_other_device_is_unavailable(device):
    with pytest.raises(BackendUnavailable) as exc:
        NumpyBackend(device)
    msg = str(exc.value)
    assert "\n" not in msg and "cpu" in msg and repr(device) in msg
    with pytest.raises(BackendUnavailable):
        get_backend("numpy", device)


def test_numpy_backend_cpu_and_auto():
    assert NumpyBackend().device == NumpyBackend("auto").device == NumpyBackend("cpu").device


def test_cli_numpy_on_cuda_is_one_line_error(tmp_path):
    rng = np.random.default_rng(1234)
    p = rng.normal(size=(2000, 3))
    np.save(tmp_path / "c.npy", p / np.linalg.norm(p, axis=1, keepdims=True))
    out = tmp_path / "o.ply"
    dev = ["--backend", "numpy", "--device", "cuda"]
    for cmd in (
        ["reconstruct", tmp_path / "c.npy", "-o", out],
        ["evaluate", FIXTURES / "model_synthetic.json", "-o", out, "--grid", 16],
    ):
        r = subprocess.run(
            [sys.executable, "-m", "neusoga_warp", *map(str, cmd), *dev],
            capture_output=True,
            text=True,
            timeout=300,
        )
        lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr, r.stderr
        assert lines[-1].startswith("neusoga: error:") and "cpu" in lines[-1], r.stderr
        assert not out.exists()
