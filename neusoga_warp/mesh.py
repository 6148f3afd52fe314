"""Meshing (SPEC 8): marching cubes on the padded grid, outward faces, world coordinates."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import NeusogaError
from .grid import GridSpec
from .io import atomic_path

MESH_FORMATS = {".ply", ".stl", ".obj", ".off", ".glb"}


def mesh_from_field(volume: np.ndarray, grid: GridSpec, center, scale: float, *, level: float = 0.5):
    """Triangle mesh of ``{F > level}`` in world coordinates ``center + scale * q``.

    The volume is padded with one layer of 0 so the surface closes at the
    grid boundary; faces are oriented outward (positive volume).

    Parameters
    ----------
    volume : (nx, ny, nz) float, C order [x, y, z], samples of ``grid``

    Returns
    -------
    trimesh.Trimesh
    """
    import trimesh
    from skimage.measure import marching_cubes

    vol = np.asarray(volume)
    if vol.shape != grid.shape:
        raise NeusogaError(f"volume shape {vol.shape} does not match grid {grid.shape}")
    vmax = float(np.nanmax(vol)) if vol.size else 0.0
    if not vmax > level:
        raise NeusogaError(
            f"the field never exceeds {level} (max {vmax:.3g}): the reconstruction has no surface"
        )
    padded = np.pad(vol.astype(np.float32, copy=False), 1, mode="constant", constant_values=0.0)
    # A sample exactly at the level puts a marching-cubes vertex on a grid
    # point, and the degenerate triangles dropped there open the surface.
    # Count such samples as outside (one float32 ulp below the level).
    padded[padded == np.float32(level)] = np.nextafter(np.float32(level), np.float32(0))
    verts, faces, _, _ = marching_cubes(
        padded, level=level, spacing=grid.spacing, allow_degenerate=False
    )
    # padded index i -> sample i - 1 at origin + (i - 1 + 0.5) * spacing
    q = verts + np.asarray(grid.origin) - 0.5 * np.asarray(grid.spacing)
    world = np.asarray(center, dtype=np.float64) + float(scale) * q
    mesh = trimesh.Trimesh(vertices=world, faces=faces[:, ::-1], process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def mesh_stats(mesh) -> dict:
    return {
        "vertices": len(mesh.vertices),
        "faces": len(mesh.faces),
        "watertight": bool(mesh.is_watertight),
        "volume": float(mesh.volume),
        "area": float(mesh.area),
    }


def export_mesh(mesh, path) -> Path:
    """Write a mesh by extension (PLY, STL, OBJ, OFF, GLB), atomically."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in MESH_FORMATS:
        raise NeusogaError(
            f"cannot write mesh {path}: unknown format {ext or '(none)'}; use one of "
            + ", ".join(sorted(MESH_FORMATS))
        )
    with atomic_path(path) as tmp:
        mesh.export(tmp, file_type=ext[1:])
    return path
