"""CSG on saved models: union, intersection, difference (SPEC 3).

Both models are evaluated on one grid in *world* coordinates that covers
both models' support boxes (`neusoga_warp.tools.summary.model_bounds` with
``margin=True``: outside it a model's field is below 0.5 for sure), with
``G`` cells on the longest side and cubic cells.  Each model sees that grid
in its own normalized coordinates (an axis-frame model's transform is a
uniform scale plus a translation, so a world grid is a grid there too; a
model with a rotation, ``Params.frame="pca"``, is evaluated at the grid's
points mapped by `Model.to_normalized`, slab by slab).  Then

    union        = softMax(A, B, eps)
    intersection = softMin(A, B, eps)
    difference   = softMin(A, complement(B), eps)      # A minus B

with ``eps`` defaulting to model A's ``params.eps``; the combination runs in
float64 with the reference operators, slab by slab, and is stored float32.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import reference as ref
from ..errors import NeusogaError
from ..grid import GridSpec, check_output_fits
from ..io import atomic_path, atomic_write_text
from ..model import Model
from .summary import model_bounds

__all__ = ["CSG_OPS", "CsgResult", "combine", "csg", "csg_grid", "model_field", "model_grid"]

CSG_OPS = ("union", "intersection", "difference")
#: cells of margin added around the union of the support boxes
MARGIN_CELLS = 2


@dataclass
class CsgResult:
    """volume : (nx, ny, nz) float32 [x, y, z] on ``grid`` (world coordinates)."""

    op: str
    eps: float
    grid: GridSpec
    volume: np.ndarray
    mesh: object | None = None


def combine(op: str, fa, fb, eps: float) -> np.ndarray:
    """The reference CSG operator ``op`` applied to two field arrays (float64)."""
    if op == "union":
        return ref.soft_max(fa, fb, eps)
    if op == "intersection":
        return ref.soft_min(fa, fb, eps)
    if op == "difference":
        return ref.soft_min(fa, ref.complement(fb), eps)
    raise NeusogaError(f"unknown CSG operation {op!r}; choose one of {', '.join(CSG_OPS)}")


def csg_grid(models, resolution: int) -> GridSpec:
    """World grid over the union of the models' support boxes.

    ``resolution`` cells on the longest side (cubic cells), `MARGIN_CELLS` of them margin.
    """
    if (
        not isinstance(resolution, (int, np.integer))
        or isinstance(resolution, bool)
        or resolution < 2
    ):
        raise NeusogaError(f"grid resolution must be an integer >= 2, got {resolution!r}")
    los, his = [], []
    for m in models:
        b = model_bounds(m, margin=True)
        if b is None:
            continue
        lo_w, hi_w = m.world_box(b[0], b[1])
        los.append(lo_w)
        his.append(hi_w)
    if not los:
        raise NeusogaError("both models are empty: nothing to combine")
    lo, hi = np.min(los, axis=0), np.max(his, axis=0)
    ext = hi - lo
    # cubic cells: `resolution` on the longest side, margin cells on every side
    h = float(ext.max()) / max(resolution - 2 * MARGIN_CELLS, 1)
    shape = [max(1, math.ceil(e / h - 1e-9)) + 2 * MARGIN_CELLS for e in ext]
    centre = (lo + hi) / 2.0
    origin = centre - np.array(shape) * h / 2.0
    return GridSpec(tuple(origin), (h, h, h), tuple(shape))


def model_grid(model: Model, world: GridSpec) -> GridSpec:
    """The world grid expressed in a model's normalized coordinates (axis-frame models only)."""
    if model.rotated:
        raise NeusogaError(
            "a rotated (frame='pca') model sees a world grid as a rotated "
            "grid; evaluate its points instead (see model_field)"
        )
    o = model.to_normalized(np.asarray(world.origin))
    s = np.asarray(world.spacing) / model.scale
    return GridSpec(tuple(o), tuple(s), world.shape)


def model_field(be, model: Model, world: GridSpec, *, max_memory: int | None = None) -> np.ndarray:
    """A model's field on a world grid, float32 [x, y, z].

    Axis-frame models: ``evaluate_grid`` on `model_grid`.  Rotated models:
    the grid's sample points, x-slab by x-slab, mapped to normalized
    coordinates and evaluated with ``evaluate_points``.
    """
    if not model.rotated:
        return be.evaluate_grid(model, model_grid(model, world), max_memory=max_memory)
    out = np.empty(world.shape, dtype=np.float32)
    plane = world.shape[1] * world.shape[2]
    rows = max(1, (16 << 20) // (8 * 3 * max(plane, 1)))
    for i0 in range(0, world.shape[0], rows):
        i1 = min(world.shape[0], i0 + rows)
        sub = world.slab(i0, i1)
        f = be.evaluate_points(model, model.to_normalized(sub.points()))
        out[i0:i1] = np.asarray(f, dtype=np.float32).reshape(sub.shape)
    return out


def csg(
    op: str,
    model_a: Model,
    model_b: Model,
    *,
    resolution: int = 128,
    eps: float | None = None,
    backend=None,
    mesh: bool = True,
    out: np.ndarray | None = None,
    max_memory: int | None = None,
) -> CsgResult:
    """Combine two models on a common world grid (and mesh the result).

    Parameters
    ----------
    op : "union" | "intersection" | "difference" (A minus B)
    resolution : int
        Cells on the longest side of the common grid.
    eps : float, optional
        Blending radius; default model A's ``params.eps``.
    backend : Backend or str, optional
        Evaluates each model's field; default the NumPy reference.
    mesh : bool
        Also build the mesh with `neusoga_warp.mesh.mesh_from_field` at 0.5.
    out : float32 array of the grid's shape, optional (e.g. a memory-mapped .npy)
    """
    from ..backends import Backend, get_backend

    if op not in CSG_OPS:
        raise NeusogaError(f"unknown CSG operation {op!r}; choose one of {', '.join(CSG_OPS)}")
    eps = float(model_a.params.eps if eps is None else eps)
    if not (math.isfinite(eps) and eps > 0):
        raise NeusogaError(f"eps must be a finite number > 0, got {eps}")
    be = backend if isinstance(backend, Backend) else get_backend(backend or "numpy")
    grid = csg_grid([model_a, model_b], resolution)
    if out is None:
        check_output_fits(grid, bytes_per_voxel=12)  # result + the two fields
        out = np.empty(grid.shape, dtype=np.float32)
    elif out.shape != grid.shape or out.dtype != np.float32:
        raise NeusogaError(f"output array must be float32 of shape {grid.shape}")
    fa = model_field(be, model_a, grid, max_memory=max_memory)
    fb = model_field(be, model_b, grid, max_memory=max_memory)
    rows = max(1, (32 << 20) // (8 * 6 * grid.shape[1] * grid.shape[2]))
    for i0 in range(0, grid.shape[0], rows):
        i1 = min(grid.shape[0], i0 + rows)
        out[i0:i1] = combine(op, fa[i0:i1], fb[i0:i1], eps)
    del fa, fb
    result = CsgResult(op=op, eps=eps, grid=grid, volume=out)
    if mesh:
        from ..mesh import mesh_from_field

        # the grid is in world coordinates: identity transform
        result.mesh = mesh_from_field(out, grid, np.zeros(3), 1.0, level=0.5)
    return result


def save_volume(
    path, volume: np.ndarray, grid: GridSpec, *, op: str, eps: float, sources=()
) -> tuple[Path, Path]:
    """Write ``volume`` as .npy and its world grid as ``<path>.json`` beside it, atomically."""
    path = Path(path)
    if path.suffix.lower() != ".npy":
        raise NeusogaError(f"--npy {path}: the volume file must end in .npy")
    with atomic_path(path, suffix=".npy") as tmp:
        np.save(tmp, np.ascontiguousarray(volume, dtype=np.float32))
    side = path.with_name(path.name + ".json")
    atomic_write_text(
        side,
        json.dumps(
            {
                "grid": grid.to_dict(),
                "coordinates": "world",
                "layout": "float32 C order [x, y, z]",
                "samples": "origin + (i + 0.5) * spacing",
                "op": op,
                "eps": eps,
                "sources": [str(s) for s in sources],
                "level": 0.5,
            },
            indent=2,
        ),
    )
    return path, side
