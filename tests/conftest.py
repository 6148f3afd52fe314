"""Shared fixtures: one test body runs on every backend present.

Backends: ``numpy``, ``warp-cpu``, ``warp-cuda``, ``opencl``.  An absent one
is skipped, unless it is named in ``NEUSOGA_REQUIRE_BACKENDS`` (comma
separated, e.g. ``numpy,warp-cpu,opencl``; ``warp`` means ``warp-cpu``), in
which case its absence fails the run: CI sets it so "absent" cannot pass
silently.
"""

from __future__ import annotations

import json
import os
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from neusoga_warp.backends import get_backend
from neusoga_warp.errors import BackendUnavailable

FIXTURES = Path(__file__).parent / "fixtures"
SHARED = Path(__file__).resolve().parents[1].parent / "shared"
BACKEND_IDS = ("numpy", "warp-cpu", "warp-cuda", "opencl")
_SPECS = {
    "numpy": ("numpy", "cpu"),
    "warp-cpu": ("warp", "cpu"),
    "warp-cuda": ("warp", "cuda:0"),
    "opencl": ("opencl", None),
}


def required_backends() -> set[str]:
    raw = os.environ.get("NEUSOGA_REQUIRE_BACKENDS", "")
    names = {t.strip() for t in raw.split(",") if t.strip()}
    return {"warp-cpu" if t == "warp" else t for t in names}


def make_backend(backend_id: str):
    """A backend by test id; ``warp-cpu-N`` is the Warp CPU backend with N threads."""
    try:
        if backend_id.startswith("warp-cpu-"):
            from neusoga_warp.backends.warp_backend import WarpBackend

            return WarpBackend("cpu", threads=int(backend_id.rsplit("-", 1)[1]))
        name, device = _SPECS[backend_id]
        return get_backend(name, device)
    except BackendUnavailable as exc:
        base = "warp-cpu" if backend_id.startswith("warp-cpu-") else backend_id
        if base in required_backends():
            pytest.fail(f"backend {backend_id} is required (NEUSOGA_REQUIRE_BACKENDS) but: {exc}")
        pytest.skip(f"{backend_id} not available: {exc}")


@pytest.fixture(params=BACKEND_IDS, scope="session")
def backend(request):
    """Every backend present (skips the absent ones)."""
    return make_backend(request.param)


@pytest.fixture(params=[b for b in BACKEND_IDS if b != "numpy"], scope="session")
def kernel_backend(request):
    """Every kernel backend present (not the reference)."""
    return make_backend(request.param)


@cache
def load_json_fixture(name: str):
    return json.loads((FIXTURES / name).read_text())


@cache
def load_npz_fixture(name: str) -> dict:
    with np.load(FIXTURES / name) as d:
        return {k: d[k] for k in d.files}


#: model fixtures by kind: "reference" = a hand-built model evaluated by the float64
#: reference (tests/fixtures/make_fixtures.py); "snapshot" = a golden snapshot of the
#: whole pipeline (a model reconstructed from a shared mesh, regenerated whenever
#: observation changes; it pins behaviour, it proves nothing about the SPEC).  The
#: SPEC 9 contract with closed-form answers is tests/fixtures/contract.json.
MODEL_FIXTURE_KINDS = {"synthetic": "reference", "torus": "snapshot"}


def model_fixture_names() -> list[str]:
    return sorted(p.stem.removeprefix("model_") for p in FIXTURES.glob("model_*.json"))


def model_fixture_params() -> list:
    """pytest params of the model fixtures, with ids saying which kind each is."""
    return [
        pytest.param(n, id=f"{MODEL_FIXTURE_KINDS.get(n, 'snapshot')}-{n}")
        for n in model_fixture_names()
    ]


@pytest.fixture(scope="session")
def shared_data() -> Path:
    d = SHARED / "data"
    if not d.is_dir():
        pytest.skip(f"shared data folder not found at {d}")
    return d


def mesh_methods(*, reference: bool = True) -> list:
    """Marching-cubes methods present here, as pytest params: scikit-image (the
    reference, unless ``reference=False``), VTK flying edges, Warp's (CPU)."""
    from neusoga_warp.mesh import vtk_available

    out = [pytest.param("skimage", id="skimage")] if reference else []
    if vtk_available():
        out.append(pytest.param("vtk", id="vtk"))
    try:
        import warp  # noqa: F401

        out.append(pytest.param("warp", id="warp-cpu"))
    except ImportError:
        pass
    return out
