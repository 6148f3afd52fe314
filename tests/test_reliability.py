"""Issue 16: no silent corruption, no orphaned processes, no half-written outputs.

Each test names the finding it covers (F1..F7 in the issue's order).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import trimesh

from neusoga_warp.errors import NeusogaError
from neusoga_warp.mesh import export_mesh


def run(*args, env=None, timeout=600):
    """The CLI in a subprocess: (rc, stdout, stderr)."""
    r = subprocess.run(
        [sys.executable, "-m", "neusoga_warp", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
    return r.returncode, r.stdout, r.stderr


def one_line(stderr: str, needle: str) -> str:
    """stderr is exactly one line, ``neusoga: error: ...`` containing ``needle``."""
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("neusoga: error: "), stderr
    assert needle.lower() in lines[0].lower(), stderr
    return lines[0]


# -- F1: outputs keep the precision of their input ---------------------------


def _torus(offset=0.0, scale=1.0):
    m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.4, major_sections=48)
    return trimesh.Trimesh(m.vertices * scale + offset, m.faces, process=False)


def _edge_median(m) -> float:
    e = m.vertices[m.faces[:, [1, 2, 0]]] - m.vertices[m.faces]
    return float(np.median(np.linalg.norm(e, axis=2)))


@pytest.mark.parametrize("ext", [".ply", ".obj", ".off"])
def test_f1_offset_5e6_round_trip_keeps_vertices(tmp_path, ext):
    m = _torus(offset=5e6)
    voxel = _edge_median(m)
    path = export_mesh(m, tmp_path / f"t{ext}")
    back = trimesh.load(path, process=False)
    # float32 at 5e6 rounds by up to 0.25 (a third of this torus's edges) and
    # merged about half the vertices; the file must hold them to 1e-3 voxel
    assert len(back.vertices) == len(m.vertices)
    assert len(np.unique(np.asarray(back.vertices), axis=0)) == len(m.vertices)
    err = np.max(np.abs(np.asarray(back.vertices, dtype=np.float64) - m.vertices))
    assert err < 1e-3 * voxel, (err, voxel)


@pytest.mark.parametrize("ext", [".stl", ".glb"])
def test_f1_float32_formats_refused_with_figure(tmp_path, ext):
    m = _torus(offset=5e6)
    with pytest.raises(
        NeusogaError, match=r"float32 would move vertices by up to .*% of the voxel"
    ):
        export_mesh(m, tmp_path / f"t{ext}")
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_f1_scale_1e39_no_inf(tmp_path):
    m = _torus(scale=1e39)
    back = trimesh.load(export_mesh(m, tmp_path / "t.ply"), process=False)
    assert np.all(np.isfinite(back.vertices))
    # double coordinates: bit-exact
    np.testing.assert_array_equal(np.asarray(back.vertices), m.vertices)
    with pytest.raises(NeusogaError, match="overflow float32"):
        export_mesh(m, tmp_path / "t.stl")
    assert not (tmp_path / "t.stl").exists()


def test_f1_near_origin_ply_stays_float32(tmp_path):
    # no loss at the origin: the usual float32 PLY (smaller, byte-identical to before)
    m = _torus()
    path = export_mesh(m, tmp_path / "t.ply")
    assert b"property float x" in path.read_bytes()[:400]
    np.testing.assert_allclose(trimesh.load(path).vertices, m.vertices, atol=1e-6)


def test_f1_cli_reconstruct_at_offset(tmp_path):
    t = _torus()
    pts, _ = trimesh.sample.sample_surface(t, 6000, seed=7)
    pts = pts + np.array([5e6, -3e6, 2e6])
    np.save(tmp_path / "t.npy", pts)
    common = ["--grid", 32, "--raster", 64, "--slices", 16, "--backend", "numpy", "-q"]
    rc, _, err = run("reconstruct", tmp_path / "t.npy", "-o", tmp_path / "t.ply", *common)
    assert rc == 0, err
    back = trimesh.load(tmp_path / "t.ply", process=False)
    assert back.is_watertight
    assert len(np.unique(np.asarray(back.vertices), axis=0)) == len(back.vertices)
    rc, _, err = run("reconstruct", tmp_path / "t.npy", "-o", tmp_path / "t.stl", *common)
    assert rc == 2
    one_line(err, "float32 would move vertices")
    assert not (tmp_path / "t.stl").exists()
