"""Mesh files that keep the precision of the mesh (called by `mesh.export_mesh`).

PLY, STL and GLB as trimesh writes them store float32 coordinates: far from
the origin (a georeferenced scan at 5e6 m) float32 rounds vertices by a good
part of a voxel and merges neighbours, and past ~3.4e38 every coordinate is
``inf``.  So, per format:

* PLY: float32 while float32 moves no vertex by more than `MAX_ROUNDING` of
  the output's voxel size; binary ``double`` coordinates otherwise (standard
  PLY, read by trimesh, MeshLab, Open3D, VTK).
* STL, GLB (float32 only by their specifications): refused with the error
  figure when float32 would move a vertex by more than `MAX_ROUNDING` of the
  voxel size (or overflow); write PLY, OBJ or OFF instead.
* OBJ, OFF (text): as many decimals as keep the rounding under
  `MAX_ROUNDING` of the voxel size (at least trimesh's 8 and 10), so they
  are exact to that tolerance at any offset and any scale.

The voxel size is the caller's (grid spacing in world units) or, when not
given, the median edge length of the mesh (a marching-cubes edge is 0.5..1.7
voxels, so the median is at most about one voxel: the test is no looser).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .errors import NeusogaError

#: largest float32 rounding of a vertex allowed, as a fraction of the voxel size
MAX_ROUNDING = 0.01
FLOAT32_ONLY = {".stl", ".glb"}


def voxel_size(mesh) -> float:
    """The median edge length of ``mesh`` (world units); 0.0 when it has no edges."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) == 0 or len(v) == 0:
        return 0.0
    sq = np.zeros(f.shape)
    for k in range(3):  # axis by axis: a gather of one coordinate per corner, no (f, 3, 3)
        c = v[:, k].take(f)
        e = c[:, [1, 2, 0]] - c
        sq += e * e
    lengths = np.sqrt(sq).ravel()
    lengths = lengths[np.isfinite(lengths) & (lengths > 0)]
    return float(np.median(lengths)) if len(lengths) else 0.0


def float32_rounding(vertices) -> float:
    """Largest distance a coordinate moves when stored as float32 (inf on overflow)."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.size == 0:
        return 0.0
    with np.errstate(over="ignore"):
        v32 = v.astype(np.float32).astype(np.float64)
    if not np.all(np.isfinite(v32)):
        return math.inf
    return float(np.max(np.abs(v32 - v)))


def _figure(err: float, voxel: float, vmax: float) -> str:
    if not math.isfinite(err):
        return f"coordinates up to {vmax:.3g} overflow float32 (every such vertex would be inf)"
    rel = err / voxel if voxel > 0 else math.inf
    return (
        f"float32 would move vertices by up to {err:.3g} ({100 * rel:.3g}% of the voxel size "
        f"{voxel:.3g}; the limit is {100 * MAX_ROUNDING:g}%)"
    )


def check_format_holds(path, points, voxel: float) -> None:
    """Refuse early an STL/GLB ``path`` that cannot hold meshes around ``points``.

    The mesh lies within about a voxel of the points' box; its float32
    rounding is at most half a float32 ulp of the largest |coordinate|.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in FLOAT32_ONLY or not len(points):
        return
    vmax = float(np.max(np.abs(points))) + 2 * float(voxel)
    with np.errstate(over="ignore"):
        big = np.float32(vmax)
    err = math.inf if not np.isfinite(big) else float(np.spacing(big)) / 2
    if err > MAX_ROUNDING * voxel:
        raise NeusogaError(
            f"cannot write {path}: {ext[1:].upper()} stores float32 and "
            f"{_figure(err, voxel, vmax)}; write .ply, .obj or .off instead"
        )


def write_mesh(mesh, tmp: str, ext: str, path: Path, voxel: float | None = None) -> str:
    """Write ``mesh`` to the file ``tmp`` in format ``ext``; returns the coordinate type used.

    ``path`` is only for messages.  Raises `NeusogaError` for a float32-only
    format that cannot hold the mesh.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if v.size and not np.all(np.isfinite(v)):
        raise NeusogaError(f"cannot write {path}: the mesh has non-finite vertices")
    vox = float(voxel) if voxel else voxel_size(mesh)
    tol = MAX_ROUNDING * vox
    err = float32_rounding(v)
    vmax = float(np.max(np.abs(v))) if v.size else 0.0
    lossy = err > tol if tol > 0 else err > 0
    if ext in FLOAT32_ONLY:
        if lossy:
            raise NeusogaError(
                f"cannot write {path}: {ext[1:].upper()} stores float32 and "
                f"{_figure(err, vox, vmax)}; write .ply, .obj or .off instead"
            )
        _export(mesh, tmp, ext[1:])
        return "float32"
    if ext == ".ply":
        if lossy:
            write_ply_double(tmp, v, np.asarray(mesh.faces))
            return "float64"
        _export(mesh, tmp, "ply")
        return "float32"
    if ext in (".obj", ".off"):
        digits = 8 if ext == ".obj" else 10
        if tol > 0:
            # "%.Nf" rounds by at most 0.5e-N: keep that under the tolerance
            digits = max(digits, math.ceil(-math.log10(2 * tol)))
        _export(mesh, tmp, ext[1:], digits=min(digits, 40))
        return f"{digits} decimals"
    _export(mesh, tmp, ext[1:])
    return "default"


def _export(mesh, tmp: str, file_type: str, **kw) -> None:
    """trimesh's writer into a file we open and close (it leaks its own on ENOSPC)."""
    with open(tmp, "wb") as f:
        mesh.export(file_obj=f, file_type=file_type, **kw)


def write_ply_double(path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary little-endian PLY with ``double`` x, y, z and int32 triangle indices."""
    v = np.ascontiguousarray(vertices, dtype="<f8").reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise NeusogaError("mesh faces index vertices that do not exist")
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment neusoga-warp: double coordinates\n"
        f"element vertex {len(v)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    rec = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rec["n"] = 3
    rec["i"] = f
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(v.tobytes())
        fh.write(rec.tobytes())
