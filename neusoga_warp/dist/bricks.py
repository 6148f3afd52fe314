"""Bricked grids: a field larger than memory, evaluated and meshed brick by brick.

    arr = field_array(model, GridSpec.cube(2048), brick=256)   # dask.array of bricks
    info = evaluate_to_zarr(model, GridSpec.cube(2048), "field.zarr", brick=256)
    mesh = mesh_zarr("field.zarr")                              # watertight, welded

**Evaluation.**  Each brick is one task: the worker's best backend
(``get_backend("auto")`` on that worker, compiled once per worker process)
evaluates the brick's sub-grid with ``evaluate_grid``.  A brick's sub-grid
(`SubGrid`) samples *exactly* the parent grid's coordinates (the parent's
``axis_coords`` sliced; a sub-grid rebuilt from a shifted origin would round
some coordinates differently), so the bricked field equals the in-memory
``evaluate_grid`` of the whole grid bit for bit.  Bricks go straight into a
chunked Zarr store (chunk = brick, Zstd), written into a temporary folder
beside the output and renamed into place when every brick is there; the
store's attributes carry the grid and the model's world transform, so it
meshes without the model.  A worker holds one brick and its evaluation
working set (``max_memory``), never the grid.

**Meshing.**  The padded volume (one layer of 0 around the grid, SPEC 8) is
cut into bricks of *cells*; a brick's task reads its samples plus one layer
below (the overlap) straight from the store and runs the package's
marching cubes (`neusoga_warp.mesh.marching_cubes_chunked`) on them.  A
triangle lies in one cell ``[k, k + 1]^3``; it is kept by the brick that owns
the cell ``floor(min vertex coordinate)`` on every axis, so every triangle of
the one-block mesh is kept by exactly one brick (a triangle lying in the
plane between two cells belongs to the upper cell, which the owning brick
also marches, thanks to the overlap layer).  Marching cubes is local to a
cell, and a vertex shared by two bricks lies on their common plane: its
coordinate across that plane is an integer and the others are computed from
the same samples with the same local indices, so shared vertices come out
bit-identical and are welded by exact position -- crack-free and watertight.
The welded mesh has the one-block mesh's vertices and faces; positions
differ from it only by the float32 rounding of scikit-image's vertex
coordinates at different index offsets (tests: within 1e-6 of the model scale).
"""

from __future__ import annotations

import json
import os
import shutil
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import NeusogaError
from ..grid import GridSpec
from . import require_dist

#: default brick edge (samples): 256^3 float32 = 64 MiB per brick
DEFAULT_BRICK = 256
#: working-memory budget of one brick's evaluation (the backend chunks within it)
BRICK_MEMORY = 256 << 20
ZARR_ATTR = "neusoga"
FORMAT = 1


@dataclass(frozen=True)
class SubGrid(GridSpec):
    """A box of a parent grid whose sample coordinates are the parent's, exactly.

    ``origin`` and ``spacing`` describe it as any grid (for file headers);
    ``axis_coords`` and ``slab`` are taken from the parent, so a backend
    evaluating a SubGrid sees the same float coordinates as when it
    evaluates the parent.
    """

    parent: GridSpec | None = None
    start: tuple[int, int, int] = (0, 0, 0)

    def axis_coords(self, axis: int) -> np.ndarray:
        s = self.start[axis]
        return self.parent.axis_coords(axis)[s : s + self.shape[axis]]

    def slab(self, i0: int, i1: int) -> GridSpec:
        return sub_grid(
            self.parent, (self.start[0] + i0, *self.start[1:]), (i1 - i0, *self.shape[1:])
        )


def sub_grid(grid: GridSpec, start, shape) -> SubGrid:
    """The sub-grid of ``grid`` at index ``start`` (3 ints) of ``shape`` samples."""
    if isinstance(grid, SubGrid):
        start = tuple(int(a) + b for a, b in zip(start, grid.start, strict=True))
        grid = grid.parent
    start = tuple(int(s) for s in start)
    shape = tuple(int(n) for n in shape)
    if any(s < 0 or s + n > m for s, n, m in zip(start, shape, grid.shape, strict=True)):
        raise NeusogaError(f"sub-grid {start}+{shape} is outside the grid {grid.shape}")
    origin = tuple(o + s * h for o, s, h in zip(grid.origin, start, grid.spacing, strict=True))
    return SubGrid(origin, grid.spacing, shape, parent=grid, start=start)


def _check_brick(brick) -> int:
    if not isinstance(brick, (int, np.integer)) or brick < 2:
        raise NeusogaError(f"--brick must be an integer >= 2, got {brick!r}")
    return int(brick)


# -- evaluation ---------------------------------------------------------------
_MODELS: dict[str, object] = {}


def _worker_model(text: str):
    """The Model of a JSON text, parsed once per worker process (the backend's
    ``prepare`` cache is keyed by the Model object)."""
    import hashlib

    from ..model import Model

    key = hashlib.sha1(text.encode()).hexdigest()
    m = _MODELS.get(key)
    if m is None:
        m = Model.from_dict(json.loads(text), source="model")
        _MODELS.clear()  # one model at a time: bounded memory
        _MODELS[key] = m
    return m


def _eval_brick(dummy, text, grid_d, backend, device, consensus, max_memory, block_info=None):
    from ..backends import get_backend

    grid = GridSpec(**grid_d)
    start = tuple(loc[0] for loc in block_info[0]["array-location"])
    be = get_backend(backend, device)
    return be.evaluate_grid(
        _worker_model(text),
        sub_grid(grid, start, dummy.shape),
        consensus=consensus,
        max_memory=max_memory,
    )


def _concrete(model, consensus) -> str:
    mode = consensus or model.params.consensus
    if mode == "auto":
        raise NeusogaError(
            "this model's consensus is 'auto', not yet chosen against its points: give "
            "hull, intersection or vote"
        )
    return mode


def field_array(
    model,
    grid: GridSpec,
    *,
    brick: int = DEFAULT_BRICK,
    backend: str = "auto",
    device: str | None = None,
    consensus: str | None = None,
    max_memory: int | None = BRICK_MEMORY,
):
    """The model's field on ``grid`` as a lazy ``dask.array`` of ``brick^3`` float32 bricks.

    Each brick is evaluated, when computed, by ``get_backend(backend, device)``
    in the process that runs it (on a Dask worker: that worker's best
    backend).  The model travels once per worker, as one graph key.

    Returns
    -------
    dask.array.Array, float32 of ``grid.shape``, C order [x, y, z]
    """
    require_dist("a bricked field")
    import dask
    import dask.array as da

    brick = _check_brick(brick)
    mode = _concrete(model, consensus)
    text = json.dumps(model.to_dict(), separators=(",", ":"))
    if isinstance(grid, SubGrid):
        raise NeusogaError("field_array takes a whole grid, not a sub-grid")
    base = GridSpec(grid.origin, grid.spacing, grid.shape)
    dummy = da.zeros(grid.shape, chunks=(brick,) * 3, dtype=np.float32)
    return da.map_blocks(
        _eval_brick,
        dummy,
        dask.delayed(text, pure=True),
        base.to_dict(),
        backend,
        device,
        mode,
        max_memory,
        dtype=np.float32,
        meta=np.empty((0, 0, 0), np.float32),
        name="neusoga-field-" + dask.base.tokenize(text, base.to_dict(), brick, backend, mode),
    )


def _backend_label(backend, device):
    from ..backends import get_backend

    return get_backend(backend, device).label


def _peak_rss():
    from ..memstat import peak_rss_mib

    return peak_rss_mib()


def _reset_peak():
    from ..memstat import reset_peak_rss

    return reset_peak_rss()


class atomic_dir:
    """``with atomic_dir(path) as tmp:`` a folder beside ``path``, renamed onto it on success.

    An existing ``path`` is replaced only after the new one is complete
    (renamed aside, the new one renamed in, the old one removed); on error
    the temporary folder is removed and ``path`` is untouched.
    """

    def __init__(self, path):
        self.path = Path(path)
        parent = self.path.parent if str(self.path.parent) else Path(".")
        if not parent.is_dir():
            raise NeusogaError(f"cannot write {self.path}: directory {parent} does not exist")
        if not os.access(parent, os.W_OK):
            raise NeusogaError(f"cannot write {self.path}: directory {parent} is not writable")
        if self.path.exists() and not self.path.is_dir():
            raise NeusogaError(f"cannot write {self.path}: it exists and is not a folder")
        self.parent = parent

    def __enter__(self) -> Path:
        self.tmp = self.parent / f".{self.path.name}.tmp-{uuid.uuid4().hex[:12]}"
        self.tmp.mkdir()
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        old = None
        if self.path.exists():
            old = self.parent / f".{self.path.name}.old-{uuid.uuid4().hex[:12]}"
            os.rename(self.path, old)
        os.rename(self.tmp, self.path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return False


def _dir_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())


def evaluate_to_zarr(
    model,
    grid: GridSpec,
    path,
    *,
    brick: int = DEFAULT_BRICK,
    backend: str = "auto",
    device: str | None = None,
    consensus: str | None = None,
    max_memory: int | None = BRICK_MEMORY,
    client=None,
    scheduler: str | None = None,
    workers: int | None = None,
    log=None,
) -> dict:
    """Evaluate the field brick by brick on Dask into a Zarr store at ``path`` (a folder).

    The store is one float32 array of ``grid.shape``, chunks ``brick^3``,
    attributes ``neusoga`` = grid, world transform, consensus, backend.
    Runs on ``client``, else `connect` (``scheduler`` or a LocalCluster of
    ``workers`` processes).  The store appears at ``path`` only once complete.

    Returns
    -------
    dict: path, shape, brick, bricks, seconds, bytes (on disk), backends
    (labels used by the workers), peak_rss_mib (per worker, MiB).
    """
    require_dist("writing a .zarr field")
    import dask.array as da
    import zarr

    from .cluster import connect

    path = Path(os.path.abspath(path))  # workers write there: no relative path
    if path.suffix.lower() != ".zarr":
        raise NeusogaError(f"a bricked field is written to a .zarr folder, got {path}")
    brick = _check_brick(brick)
    mode = _concrete(model, consensus)
    arr = field_array(
        model,
        grid,
        brick=brick,
        backend=backend,
        device=device,
        consensus=mode,
        max_memory=max_memory,
    )
    from .. import __version__

    attrs = {
        "format": FORMAT,
        "generator": f"neusoga-warp {__version__}",
        "grid": grid.to_dict(),
        "layout": "float32 [x, y, z]; sample (i, j, k) at origin + (index + 0.5) * spacing",
        "center": np.asarray(model.center, float).tolist(),
        "scale": float(model.scale),
        "rotation": np.asarray(model.rotation, float).tolist(),
        "consensus": mode,
        "level": 0.5,
        "brick": brick,
    }
    with atomic_dir(path) as tmp, connect(scheduler, workers=workers, client=client, log=log) as c:
        # the backends each worker will use (also loads them before the clock starts)
        labels = sorted(set(c.run(_backend_label, backend, device).values()))
        attrs["backend"] = ",".join(labels)
        z = zarr.create_array(
            store=str(tmp),
            shape=grid.shape,
            chunks=(brick,) * 3,
            dtype="float32",
            fill_value=0.0,
            attributes={ZARR_ATTR: attrs},
        )
        c.run(_reset_peak)
        t0 = time.perf_counter()
        c.compute(da.store(arr, z, lock=False, compute=False)).result()
        seconds = time.perf_counter() - t0
        peaks = c.run(_peak_rss)
    return {
        "path": str(path),
        "shape": list(grid.shape),
        "brick": brick,
        "bricks": int(np.prod(arr.numblocks)),
        "seconds": seconds,
        "bytes": _dir_bytes(path),
        "backends": labels,
        "peak_rss_mib": sorted(v for v in peaks.values() if v is not None),
    }


def open_field(path):
    """(zarr array, attributes) of a store written by `evaluate_to_zarr` (read only)."""
    require_dist("reading a .zarr field")
    import zarr

    path = Path(path)
    if not path.is_dir():
        raise NeusogaError(f"cannot read {path}: no such .zarr folder")
    try:
        z = zarr.open_array(str(path), mode="r")
    except Exception as exc:  # zarr raises several types for a folder that is no array
        raise NeusogaError(f"cannot read {path}: not a Zarr array ({type(exc).__name__})") from None
    attrs = dict(z.attrs).get(ZARR_ATTR)
    if not isinstance(attrs, dict) or "grid" not in attrs:
        raise NeusogaError(f"{path}: not a field written by neusoga (no '{ZARR_ATTR}' attributes)")
    if z.ndim != 3:
        raise NeusogaError(f"{path}: expected a 3-D field, got shape {z.shape}")
    return z, attrs


# -- meshing ------------------------------------------------------------------
def cell_bricks(shape, brick: int):
    """Boxes ``(lo, hi)`` (3 ints each) of padded cells, ``brick`` per side.

    The padded volume has ``n + 2`` planes and ``n + 1`` cells per axis.
    """
    cuts = [[*range(0, n + 1, brick), n + 1] for n in shape]
    out = []
    for i in range(len(cuts[0]) - 1):
        for j in range(len(cuts[1]) - 1):
            for k in range(len(cuts[2]) - 1):
                lo = (cuts[0][i], cuts[1][j], cuts[2][k])
                hi = (cuts[0][i + 1], cuts[1][j + 1], cuts[2][k + 1])
                out.append((lo, hi))
    return out


def mesh_brick(volume, lo, hi, *, level: float = 0.5, method: str = "skimage", max_memory=None):
    """The triangles of the padded cells ``[lo, hi)`` of a volume (numpy, zarr, or a path).

    Reads the samples of padded planes ``lo - 1 .. hi`` (one layer of overlap
    below) and keeps the triangles whose cell (``floor`` of the smallest
    vertex coordinate per axis) lies in the box.

    Returns
    -------
    verts : (v, 3) float64, padded index coordinates of the whole volume
    faces : (f, 3) int64, outward for ``{F > level}``
    """
    from ..mesh import marching_cubes_chunked

    if isinstance(volume, (str, os.PathLike)):
        volume, _ = open_field(volume)
    shape = volume.shape
    # padded plane p is sample p - 1
    a = [max(lo[d] - 2, 0) for d in range(3)]
    b = [min(hi[d] - 1, shape[d] - 1) for d in range(3)]
    if any(b[d] < a[d] for d in range(3)):
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    region = np.asarray(volume[a[0] : b[0] + 1, a[1] : b[1] + 1, a[2] : b[2] + 1], np.float32)
    v, f = marching_cubes_chunked(region, level, method=method, max_memory=max_memory)
    if len(f) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    v = v + np.asarray(a, np.float64)  # local padded index + start sample = global padded index
    cell = np.floor(v[f].min(axis=1)).astype(np.int64)
    keep = np.all((cell >= np.asarray(lo)) & (cell < np.asarray(hi)), axis=1)
    f = f[keep]
    used = np.unique(f)
    return v[used], np.searchsorted(used, f).astype(np.int64)


def weld(pieces):
    """One mesh from brick pieces: vertices at identical positions become one.

    Returns
    -------
    verts : (v, 3) float64, faces : (f, 3) int64
    """
    pieces = [(v, f) for v, f in pieces if len(f)]
    if not pieces:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    offs = np.cumsum([0] + [len(v) for v, _ in pieces])
    verts = np.concatenate([v for v, _ in pieces])
    faces = np.concatenate([f + o for (_, f), o in zip(pieces, offs[:-1], strict=True)])
    uniq, inv = np.unique(verts, axis=0, return_inverse=True)
    return uniq, inv.reshape(-1)[faces]


def to_world(verts, grid: GridSpec, center, scale, rotation=None):
    """Padded index coordinates -> world (SPEC 8: padded index i is sample i - 1)."""
    sp = np.asarray(grid.spacing)
    q = verts * sp + (np.asarray(grid.origin) - 0.5 * sp)
    world = np.asarray(center, dtype=np.float64) + float(scale) * q
    if rotation is not None:
        rot = np.asarray(rotation, dtype=np.float64)
        if not np.array_equal(rot, np.eye(3)):
            world = world @ rot
    return world


def mesh_bricked(
    volume,
    grid: GridSpec,
    center,
    scale,
    *,
    rotation=None,
    brick: int = DEFAULT_BRICK,
    level: float = 0.5,
    method: str = "skimage",
    max_memory: int | None = None,
    client=None,
):
    """Watertight mesh of ``{F > level}`` from a volume (numpy or zarr array, or a .zarr path),
    brick by brick (`mesh_brick`), on ``client`` if given, welded (`weld`).

    Without ``client`` the bricks run one after another in this process,
    reading from ``volume`` as they go (a zarr array is never loaded whole).
    """
    import trimesh

    brick = _check_brick(brick)
    shape = tuple(volume.shape) if not isinstance(volume, (str, os.PathLike)) else grid.shape
    if shape != grid.shape:
        raise NeusogaError(f"volume shape {shape} does not match grid {grid.shape}")
    boxes = cell_bricks(grid.shape, brick)
    kw = {"level": level, "method": method, "max_memory": max_memory}
    if client is None:
        pieces = [mesh_brick(volume, lo, hi, **kw) for lo, hi in boxes]
    else:
        if not isinstance(volume, (str, os.PathLike)):
            raise NeusogaError("meshing on Dask reads the bricks from a .zarr path; give its path")
        src = os.fspath(volume)
        futs = [client.submit(mesh_brick, src, lo, hi, **kw, pure=False) for lo, hi in boxes]
        pieces = client.gather(futs)
    verts, faces = weld(pieces)
    if len(faces) == 0:
        raise NeusogaError(f"the field never exceeds {level}: the volume has no surface")
    world = to_world(verts, grid, center, scale, rotation)
    mesh = trimesh.Trimesh(vertices=world, faces=faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def mesh_zarr(
    path,
    *,
    brick: int | None = None,
    level: float | None = None,
    method: str = "skimage",
    max_memory: int | None = None,
    client=None,
    scheduler: str | None = None,
    workers: int | None = None,
    local: bool = False,
    log=None,
):
    """The watertight world-space mesh of a store written by `evaluate_to_zarr`.

    ``brick`` defaults to the store's chunk edge.  Runs on Dask (``client``,
    ``scheduler`` or a LocalCluster of ``workers``) unless ``local``: then
    brick after brick in this process.
    """
    z, attrs = open_field(path)
    grid = GridSpec(**attrs["grid"])
    if tuple(z.shape) != grid.shape:
        raise NeusogaError(f"{path}: array shape {z.shape} does not match its grid {grid.shape}")
    brick = int(brick or z.chunks[0])
    level = float(attrs.get("level", 0.5) if level is None else level)
    kw = {
        "rotation": attrs.get("rotation"),
        "brick": brick,
        "level": level,
        "method": method,
        "max_memory": max_memory,
    }
    if local:
        return mesh_bricked(z, grid, attrs["center"], attrs["scale"], **kw)
    from .cluster import connect

    with connect(scheduler, workers=workers, client=client, log=log) as c:
        return mesh_bricked(
            Path(path).resolve(), grid, attrs["center"], attrs["scale"], client=c, **kw
        )
