"""Marching cubes on both cores (issue 15): VTK's threaded flying edges, the reused slab
buffer and the threaded padding give the mesh the sequential code gives, bit for bit."""

import numpy as np
import pytest

from neusoga_warp.mesh import (
    LEVEL_GAP,
    PAD_THREAD_MIN,
    _padded_slab,
    marching_cubes_chunked,
    vtk_available,
)

needs_vtk = pytest.mark.skipif(not vtk_available(), reason="vtk not installed")


def _noisy_torus(G, seed=3):
    """A torus field plus noise (ambiguous cells everywhere near the surface), with
    samples at and near the level."""
    x = np.linspace(-1, 1, G)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    d = np.hypot(np.hypot(X, Y) - 0.55, Z) - 0.25
    rng = np.random.default_rng(seed)
    v = (0.5 - d / 0.2).clip(0, 1) + rng.normal(0, 0.05, d.shape)
    v = v.astype(np.float32)
    v[::4, ::3, ::5] = 0.5
    v[1::7, ::2, 1::3] = 0.5 + LEVEL_GAP / 3
    return v


def _reference_pad(vol, a, b, level):
    """The plain rule: pad with one layer of 0, take planes [a, b], nudge the samples
    within LEVEL_GAP of the level (the padding too when the level is near 0)."""
    ref = np.pad(vol, 1)[a : b + 1].copy()
    lv, gap = np.float32(level), np.float32(LEVEL_GAP)
    s = ref if abs(lv) < gap else ref[:, 1:-1, 1:-1]
    near = np.abs(s - lv) < gap
    s[near] = np.where(s[near] > lv, lv + gap, lv - gap)
    return ref


@pytest.mark.parametrize("workers", ["1", "2"])
@pytest.mark.parametrize("level", [0.5, 0.0004])
def test_padded_slab_threads_and_reused_buffer(level, workers, monkeypatch):
    monkeypatch.setenv("NEUSOGA_WORKERS", workers)  # "2": large slabs on two threads
    vol = _noisy_torus(120)
    npad = vol.shape[0] + 2
    buf = np.full((PAD_THREAD_MIN + 20, npad, npad), 7.0, np.float32)  # stale values
    # one-thread and two-thread slabs, the first, a middle and the last one
    for a, b in [(0, 10), (0, PAD_THREAD_MIN + 5), (30, 30 + PAD_THREAD_MIN + 3), (110, 121)]:
        assert b < npad
        ref = _reference_pad(vol, a, b, level)
        np.testing.assert_array_equal(_padded_slab(vol, a, b, level), ref)
        got = _padded_slab(vol, a, b, level, out=buf)
        assert np.shares_memory(got, buf)
        np.testing.assert_array_equal(got, ref)


@needs_vtk
def test_vtk_threads_give_the_sequential_mesh(monkeypatch):
    from vtkmodules.vtkCommonCore import vtkSMPTools

    vol = _noisy_torus(72)
    monkeypatch.setenv("VTK_SMP_BACKEND_IN_USE", "as set here")  # keep the backends below
    before = vtkSMPTools.GetBackend()
    try:
        out = {}
        for backend in ("Sequential", "STDThread"):
            vtkSMPTools.SetBackend(backend)
            assert vtkSMPTools.GetBackend() == backend
            # several slabs: the reused buffer and the welds too
            out[backend] = marching_cubes_chunked(vol, 0.5, method="vtk", max_memory=2 << 20)
    finally:
        vtkSMPTools.SetBackend(before)
    (v1, f1), (v2, f2) = out["Sequential"], out["STDThread"]
    assert len(f1) > 10000
    np.testing.assert_array_equal(v1, v2)
    np.testing.assert_array_equal(f1, f2)


@needs_vtk
def test_vtk_meshing_turns_threads_on(monkeypatch):
    from vtkmodules.vtkCommonCore import vtkSMPTools

    before = vtkSMPTools.GetBackend()
    monkeypatch.delenv("VTK_SMP_BACKEND_IN_USE", raising=False)
    try:
        vtkSMPTools.SetBackend("Sequential")
        monkeypatch.setenv("NEUSOGA_WORKERS", "2")
        marching_cubes_chunked(_noisy_torus(16), 0.5, method="vtk")
        assert vtkSMPTools.GetBackend() == "STDThread"
        assert vtkSMPTools.GetEstimatedNumberOfThreads() == 2
        # one worker (an oversubscribed machine): one thread
        monkeypatch.setenv("NEUSOGA_WORKERS", "1")
        marching_cubes_chunked(_noisy_torus(16), 0.5, method="vtk")
        assert vtkSMPTools.GetBackend() == "Sequential"
        # a backend the user chose through VTK's variable is left alone
        monkeypatch.setenv("NEUSOGA_WORKERS", "2")
        monkeypatch.setenv("VTK_SMP_BACKEND_IN_USE", "Sequential")
        marching_cubes_chunked(_noisy_torus(16), 0.5, method="vtk")
        assert vtkSMPTools.GetBackend() == "Sequential"
    finally:
        vtkSMPTools.SetBackend(before)
