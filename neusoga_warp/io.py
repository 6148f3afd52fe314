"""Input (point clouds, meshes) and atomic output files."""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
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
    """Context manager yielding a staged path beside ``path``; renamed onto it on success.

    The directory must exist and be writable (checked at construction, which
    creates nothing: `check_output` uses that).  The staged file is named
    ``.<name>.neusoga-tmp-<pid>-<n><suffix>``; on any error it is removed and
    nothing is left at ``path``; an `OSError` while writing (a full disk,
    EIO) becomes a one-line `NeusogaError`.  Inside `lifecycle.transaction`
    the rename waits for the end of the transaction.  ``size``: bytes the
    file will take, checked against the free space first (see also `reserve`).
    """

    def __init__(self, path, suffix: str | None = None, *, size: int | None = None):
        self.path = Path(path)
        self.suffix = suffix if suffix is not None else self.path.suffix
        self.size = size
        parent = self.path.parent if str(self.path.parent) else Path(".")
        if not parent.is_dir():
            raise NeusogaError(f"cannot write {self.path}: directory {parent} does not exist")
        if not os.access(parent, os.W_OK):
            raise NeusogaError(f"cannot write {self.path}: directory {parent} is not writable")
        if self.path.is_dir():
            raise NeusogaError(f"cannot write {self.path}: it is a directory")
        self.parent = parent
        if size is not None:
            check_free_space(self.path, size)

    def __enter__(self) -> str:
        from . import lifecycle

        lifecycle.clean_stale(self.parent)
        dest = self.parent / self.path.name
        for _ in range(100):
            tmp = lifecycle.temp_name(dest, self.suffix)
            try:
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
                break
            except FileExistsError:
                continue
            except OSError as exc:
                raise NeusogaError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        else:  # pragma: no cover
            raise NeusogaError(f"cannot write {self.path}: no free temporary name")
        self.tmp = os.fspath(tmp)
        lifecycle.stage(self.tmp, self.path)
        os.close(fd)
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        from . import lifecycle

        if exc_type is None:
            try:
                lifecycle.finish(self.tmp, self.path)
            except OSError as exc2:
                lifecycle.unstage(self.tmp)
                raise NeusogaError(f"cannot write {self.path}: {exc2.strerror or exc2}") from None
            return False
        lifecycle.unstage(self.tmp)
        if isinstance(exc, OSError) and not isinstance(exc, NeusogaError):
            raise NeusogaError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        return False


def reserve(path, nbytes: int) -> None:
    """Allocate the blocks of ``path`` up to ``nbytes`` now (``posix_fallocate``).

    A memory-mapped file is sparse: on a disk that fills up while it is being
    written the process dies of SIGBUS.  Reserving the space first turns that
    into an `OSError` (ENOSPC) here, before any work.  No-op where the
    platform or file system cannot (the free-space check still ran).
    """
    if not hasattr(os, "posix_fallocate"):
        return
    fd = os.open(path, os.O_RDWR)
    try:
        # never past the current end: the file's size (an .npy's) stays as written
        os.posix_fallocate(fd, 0, min(int(nbytes), os.fstat(fd).st_size) or 1)
    except OSError as exc:
        if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
            raise NeusogaError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)


def check_output(path, allowed: set[str] | None = None, what: str = "output") -> Path:
    """Refuse an output path before any work: unknown format, missing or read-only folder."""
    path = Path(path)
    if allowed is not None and path.suffix.lower() not in allowed:
        raise NeusogaError(
            f"cannot write {what} {path}: unknown format {path.suffix or '(none)'}; use one of "
            + ", ".join(sorted(allowed))
        )
    atomic_path(path)  # checks the directory is there and writable, creates nothing
    return path


def make_output_dir(path) -> Path:
    """``mkdir -p path``; each folder it creates is removed again if the command fails."""
    from . import lifecycle

    path = Path(path)
    missing = []
    p = path
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    for d in reversed(missing):
        try:
            d.mkdir()
        except FileExistsError:
            continue
        except OSError as exc:
            raise NeusogaError(f"cannot create directory {d}: {exc.strerror or exc}") from None
        lifecycle.made_dir(d)
    if not path.is_dir():
        raise NeusogaError(f"cannot create directory {path}: a file is in the way")
    return path


def check_output_dir(path) -> Path:
    """Refuse before any work a folder that cannot be created or written."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise NeusogaError(f"cannot write into {path}: it is not a directory")
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    if not p.is_dir():
        raise NeusogaError(f"cannot create directory {path}: {p} is not a directory")
    if not os.access(p, os.W_OK):
        raise NeusogaError(f"cannot write into {path}: {p} is not writable")
    return path


def check_not_input(output, *inputs) -> None:
    """Refuse an output that is one of the inputs (it would overwrite what it reads)."""
    out = Path(output)
    for inp in inputs:
        if inp is None:
            continue
        i = Path(inp)
        same = os.path.realpath(out) == os.path.realpath(i)
        if not same and out.exists() and i.exists():
            with contextlib.suppress(OSError):
                same = os.path.samefile(out, i)
        if same:
            raise NeusogaError(f"cannot write {out}: it is the input {inp}; choose another name")


def check_free_space(path, nbytes: int, margin: int = 16 * 2**20) -> None:
    """Refuse a write of ``nbytes`` into ``path``'s folder when the disk cannot hold it."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    try:
        free = shutil.disk_usage(parent).free
    except OSError:
        return
    old = path.stat().st_size if path.is_file() else 0  # replaced only after the write
    if nbytes + margin > free:
        raise NeusogaError(
            f"cannot write {path}: it needs {_human(nbytes)} and {parent} has "
            f"{_human(free)} free" + (f" ({_human(old)} of it the file replaced)" if old else "")
        )


def _human(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"  # pragma: no cover


#: a cloud whose extent along a principal axis is at most this fraction of its
#: largest extent is flat there (a plane or a line, in any orientation); float64
#: rounding of a tilted plane at 1e7 from the origin is ~1e-9 of a unit extent
DEGENERATE_EXTENT = 1e-6
_CHUNK = 1 << 20


def principal_extents(p: np.ndarray) -> np.ndarray:
    """(3,) extents (max - min) of ``p`` along its principal axes, largest first.

    The axes are the eigenvectors of the covariance of at most `_CHUNK`
    points (an even stride through a larger cloud: a flat cloud's stride is
    just as flat, and a point off its plane still counts in the extents); the
    extents project every point, in chunks of `_CHUNK`, uncentred (the offset
    cancels in max - min, and rounding a projection is no worse than rounding
    a centred copy: ~1e-16 of the distance from the origin either way).
    """
    s = p[:: -(-len(p) // _CHUNK)] if len(p) > _CHUNK else p
    c = s - s.mean(axis=0)
    _, vecs = np.linalg.eigh(c.T @ c)
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for i in range(0, len(p), _CHUNK):
        proj = vecs.T @ p[i : i + _CHUNK].T  # (3, m): contiguous rows reduce fast
        lo, hi = np.minimum(lo, proj.min(axis=1)), np.maximum(hi, proj.max(axis=1))
    return np.sort(hi - lo)[::-1]


def validate_points(points, source: str = "point cloud") -> np.ndarray:
    """(n, 3) real float64, finite, at least 4 points, not all on one plane or line.

    Flatness is judged along the cloud's own principal axes (`principal_extents`),
    so a tilted plane or a diagonal line is refused like an axis-aligned one;
    a thin solid (thickness > `DEGENERATE_EXTENT` of its largest extent) is not.
    """
    if np.iscomplexobj(points):
        raise NeusogaError(f"{source}: points are complex numbers; expected real coordinates")
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise NeusogaError(f"{source}: points are not numeric") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise NeusogaError(f"{source}: expected an (n, 3) array of points, got shape {p.shape}")
    if len(p) == 0:
        raise NeusogaError(f"{source}: the point cloud is empty")
    if not np.isfinite(p).all():
        bad = ~np.all(np.isfinite(p), axis=1)
        raise NeusogaError(f"{source}: {int(bad.sum())} of {len(p)} points contain NaN or infinity")
    if len(p) < 4:
        raise NeusogaError(f"{source}: needs at least 4 points, got {len(p)}")
    ext = np.array([p[:, k].max() - p[:, k].min() for k in range(3)])  # column by column: faster
    if ext.max() == 0:
        raise NeusogaError(f"{source}: all {len(p)} points are the same point")
    pext = principal_extents(p)
    flat = int(np.sum(pext <= DEGENERATE_EXTENT * pext.max()))
    if flat >= 2:
        raise NeusogaError(
            f"{source}: the points lie on a line (extent across it {pext[1]:.3g} of "
            f"{pext[0]:.3g} along it): no solid to reconstruct"
        )
    if flat == 1:
        raise NeusogaError(
            f"{source}: the points lie in a plane (extent across it {pext[2]:.3g} of "
            f"{pext[0]:.3g} along it, coplanar): no solid to reconstruct"
        )
    return p


def load_points(
    path, *, sample: int | None = None, seed: int = 0, strict_sample: bool = False
) -> np.ndarray:
    """Points from a file: PLY/XYZ/TXT/CSV/PTS/NPY point clouds, or a mesh sampled with ``sample``.

    A mesh file (OBJ, STL, OFF, GLB, or PLY with faces) needs ``sample`` (the
    number of surface points); a PLY with faces and no ``sample`` uses its
    vertices.  ``strict_sample``: ``sample`` given for a point cloud is an
    error (the command line's ``--sample``: not silently ignored); otherwise
    it applies to mesh inputs only (a batch over a folder of both kinds).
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
    if sample is not None and (not isinstance(seed, int) or not 0 <= seed < 2**63):
        raise NeusogaError(f"--seed must be an integer in 0..2^63-1, got {seed}")
    not_a_mesh = (
        f"{path} is a point cloud: --sample applies to mesh inputs only (drop it to use "
        "the points as they are)"
    )
    if ext == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise NeusogaError(f"cannot read {path}: {exc}") from None
        if sample is not None and strict_sample:
            raise NeusogaError(not_a_mesh)
        return validate_points(arr, str(path))
    if ext in {".xyz", ".txt", ".csv", ".pts"}:
        if sample is not None and strict_sample:
            raise NeusogaError(not_a_mesh)
        return validate_points(_read_text_points(path), str(path))
    # trimesh formats
    if ext == ".ply":
        check_ply_complete(path)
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
    if sample is not None and strict_sample:
        raise NeusogaError(not_a_mesh)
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


_PLY_SIZES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2,
    "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}  # fmt: skip


def check_ply_complete(path: Path) -> None:
    """Refuse a PLY file shorter than its header says (trimesh reads it silently).

    ASCII: one line per element row, so the file needs at least the sum of the
    element counts in non-empty lines after ``end_header``.  Binary with only
    fixed-size properties: the exact byte size.  (Binary with list properties:
    trimesh's own reader detects the shortfall.)
    """
    try:
        with open(path, "rb") as f:
            head = f.read(65536)
    except OSError as exc:
        raise NeusogaError(f"cannot read {path}: {exc.strerror or exc}") from None
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        return  # not a PLY header we can judge: trimesh reports it
    nl = head.find(b"\n", end)
    body_start = nl + 1 if nl >= 0 else len(head)
    fmt, elements = None, []  # [name, count, row bytes or None (list property)]
    for line in head[:end].decode("ascii", "replace").splitlines():
        t = line.split()
        if not t:
            continue
        if t[0] == "format" and len(t) > 1:
            fmt = t[1]
        elif t[0] == "element" and len(t) == 3 and t[2].isdigit():
            elements.append([t[1], int(t[2]), 0])
        elif t[0] == "property" and elements:
            if len(t) > 1 and t[1] == "list":
                elements[-1][2] = None
            elif elements[-1][2] is not None:
                elements[-1][2] += _PLY_SIZES.get(t[1], 0) if len(t) > 1 else 0
    need = sum(c for _, c, _ in elements)
    if fmt == "ascii":
        with open(path, "rb") as f:
            f.seek(body_start)
            rows = sum(1 for ln in f if ln.strip())
        if rows < need:
            counts = ", ".join(f"{c} {n}" for n, c, _ in elements)
            raise NeusogaError(
                f"cannot read {path}: truncated, the header declares {counts} "
                f"({need} rows) but the file holds {rows}"
            )
    elif fmt in ("binary_little_endian", "binary_big_endian") and all(b for _, _, b in elements):
        size = path.stat().st_size - body_start
        want = sum(c * b for _, c, b in elements)
        if size < want:
            raise NeusogaError(
                f"cannot read {path}: truncated, the header declares {want} bytes of data "
                f"but the file holds {size}"
            )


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
