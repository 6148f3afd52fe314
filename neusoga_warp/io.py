"""Input (point clouds, meshes) and atomic output files."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import NeusogaError

POINT_EXTS = {".ply", ".xyz", ".txt", ".csv", ".pts", ".npy"}
MESH_EXTS = {".obj", ".stl", ".off", ".ply", ".glb", ".gltf"}


def atomic_write_text(path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def atomic_write_bytes(path, data: bytes) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)
    return path


class atomic_path:
    """Context manager yielding a temporary path beside ``path``; renamed on success.

    The directory must be writable; on any error the temporary file is removed
    and nothing is left at ``path``.
    """

    def __init__(self, path, suffix: str | None = None):
        self.path = Path(path)
        self.suffix = suffix if suffix is not None else self.path.suffix
        parent = self.path.parent if str(self.path.parent) else Path(".")
        if not parent.is_dir():
            raise NeusogaError(f"cannot write {self.path}: directory {parent} does not exist")
        if not os.access(parent, os.W_OK):
            raise NeusogaError(f"cannot write {self.path}: directory {parent} is not writable")
        if self.path.is_dir():
            raise NeusogaError(f"cannot write {self.path}: it is a directory")
        self.parent = parent

    def __enter__(self) -> str:
        fd, self.tmp = tempfile.mkstemp(
            prefix=f".{self.path.stem}.", suffix=self.suffix, dir=self.parent
        )
        os.close(fd)
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(self.tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual mode
            os.replace(self.tmp, self.path)
        else:
            try:
                os.unlink(self.tmp)
            except OSError:
                pass
        return False


def validate_points(points, source: str = "point cloud") -> np.ndarray:
    """(n, 3) float64, finite, at least 4 distinct points, non-zero extent on every axis."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise NeusogaError(f"{source}: points are not numeric") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise NeusogaError(f"{source}: expected an (n, 3) array of points, got shape {p.shape}")
    if len(p) == 0:
        raise NeusogaError(f"{source}: the point cloud is empty")
    bad = ~np.all(np.isfinite(p), axis=1)
    if bad.any():
        raise NeusogaError(f"{source}: {int(bad.sum())} of {len(p)} points contain NaN or infinity")
    if len(p) < 4:
        raise NeusogaError(f"{source}: needs at least 4 points, got {len(p)}")
    ext = p.max(axis=0) - p.min(axis=0)
    scale = max(float(ext.max()), 1e-300)
    flat = [("x", "y", "z")[a] for a in range(3) if ext[a] <= 1e-9 * scale]
    if ext.max() == 0:
        raise NeusogaError(f"{source}: all {len(p)} points are the same point")
    if flat:
        raise NeusogaError(
            f"{source}: the cloud has zero extent along {', '.join(flat)} (all points coplanar): "
            "no solid to reconstruct"
        )
    return p


def load_points(path, *, sample: int | None = None, seed: int = 0) -> np.ndarray:
    """Points from a file: PLY/XYZ/TXT/CSV/PTS/NPY point clouds, or a mesh sampled with ``sample``.

    A mesh file (OBJ, STL, OFF, GLB, or PLY with faces) needs ``sample`` (the
    number of surface points); a PLY with faces and no ``sample`` uses its
    vertices.
    """
    path = Path(path)
    if not path.exists():
        raise NeusogaError(f"cannot read {path}: no such file")
    if not path.is_file():
        raise NeusogaError(f"cannot read {path}: not a regular file")
    ext = path.suffix.lower()
    if ext not in POINT_EXTS | MESH_EXTS:
        raise NeusogaError(
            f"cannot read {path}: unknown format {ext or '(no extension)'}; use one of "
            + ", ".join(sorted(POINT_EXTS | MESH_EXTS))
        )
    if sample is not None and (not isinstance(sample, int) or sample < 4):
        raise NeusogaError(f"--sample must be an integer >= 4, got {sample}")
    if ext == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise NeusogaError(f"cannot read {path}: {exc}") from None
        return validate_points(arr, str(path))
    if ext in {".xyz", ".txt", ".csv", ".pts"}:
        return validate_points(_read_text_points(path), str(path))
    # trimesh formats
    geom = _read_trimesh(path)
    faces = getattr(geom, "faces", None)
    if faces is not None and len(faces) > 0:
        if sample is None:
            if ext == ".ply":
                return validate_points(np.asarray(geom.vertices), str(path))
            raise NeusogaError(
                f"{path} is a mesh: pass --sample N to sample N surface points from it"
            )
        return validate_points(sample_mesh(geom, sample, seed=seed), str(path))
    verts = getattr(geom, "vertices", None)
    if verts is None:
        raise NeusogaError(f"cannot read {path}: no vertices found")
    return validate_points(np.asarray(verts), str(path))


def _read_text_points(path: Path) -> np.ndarray:
    rows = []
    try:
        with open(path, errors="strict") as f:
            for lineno, line in enumerate(f, 1):
                s = line.strip()
                if not s or s[0] in "#/%":
                    continue
                toks = s.replace(",", " ").replace(";", " ").split()
                if len(toks) < 3:
                    if lineno == 1 and len(toks) == 1 and toks[0].isdigit():
                        continue  # a .pts count line
                    raise NeusogaError(f"{path}:{lineno}: expected at least 3 numbers per line")
                try:
                    rows.append([float(t) for t in toks[:3]])
                except ValueError:
                    if not rows:
                        continue  # header line
                    raise NeusogaError(f"{path}:{lineno}: not a number in {s[:40]!r}") from None
    except UnicodeDecodeError:
        raise NeusogaError(f"cannot read {path}: not a text point file") from None
    except OSError as exc:
        raise NeusogaError(f"cannot read {path}: {exc.strerror or exc}") from None
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3)


def _read_trimesh(path: Path):
    import trimesh

    try:
        geom = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise NeusogaError(f"cannot read {path}: {type(exc).__name__}: {exc}") from None
    if isinstance(geom, trimesh.Scene):
        if not geom.geometry:
            raise NeusogaError(f"cannot read {path}: the file holds no geometry")
        geom = geom.to_geometry() if hasattr(geom, "to_geometry") else geom.dump(concatenate=True)
    return geom


def sample_mesh(mesh_or_path, count: int, *, seed: int = 0) -> np.ndarray:
    """``count`` points sampled uniformly on a mesh surface, seeded."""
    import trimesh

    mesh = mesh_or_path
    if not isinstance(mesh, trimesh.Trimesh):
        mesh = _read_trimesh(Path(mesh_or_path))
    if len(mesh.faces) == 0:
        raise NeusogaError("cannot sample a mesh with no faces")
    pts, _ = trimesh.sample.sample_surface(mesh, int(count), seed=seed)
    return np.asarray(pts, dtype=np.float64)
