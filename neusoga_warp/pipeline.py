"""The reconstruction pipeline: points -> symbolic model -> field on a grid -> mesh.

    model = build_model(points, Params())           # observation (SPEC 6)
    result = reconstruct(points, Params(), grid=256)  # + field + marching cubes
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from . import __version__
from .errors import NeusogaError
from .grid import GridSpec
from .io import validate_points
from .model import AXIS_NAMES, PLANE_AXES, VIEW_NAMES, Model, Params, Sheet, Stack
from .observe import mask_to_rings, normalize, rasterize, slab_layout, solidify
from .progress import NullProgress, Progress


@dataclass
class Timings:
    """Seconds per stage, in the order they ran."""

    stages: dict[str, float] = field(default_factory=dict)

    def add(self, name: str, seconds: float) -> None:
        self.stages[name] = self.stages.get(name, 0.0) + seconds

    def table(self) -> str:
        total = sum(self.stages.values())
        lines = [f"{'stage':<28}{'seconds':>10}{'share':>8}"]
        for k, v in self.stages.items():
            lines.append(f"{k:<28}{v:>10.3f}{100 * v / max(total, 1e-12):>7.1f}%")
        lines.append(f"{'total':<28}{total:>10.3f}")
        return "\n".join(lines)


class _timer:
    def __init__(self, timings: Timings | None, name: str):
        self.t, self.name = timings, name

    def __enter__(self):
        self.t0 = time.perf_counter()

    def __exit__(self, *exc):
        if self.t is not None:
            self.t.add(self.name, time.perf_counter() - self.t0)
        return False


def observe_plane(uv: np.ndarray, params: Params, timings: Timings | None = None,
                  stage: str = "") -> tuple[Sheet, int]:
    """Points in one plane -> oriented rings (SPEC 6.2, 6.4, 6.5). Returns (sheet, radius)."""
    with _timer(timings, f"{stage}rasterize"):
        mask = rasterize(uv, params.raster, min_count=params.min_points_px)
        # work on the occupied bounding box plus a margin the closing cannot
        # cross (radius cap + 1): same result as the full raster, much cheaper
        occ = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        if len(occ[0]) == 0:
            return Sheet([]), 0
        m = (params.radius if params.radius is not None else params.radius_cap) + 2
        i0, i1 = max(occ[0][0] - m, 0), min(occ[0][-1] + m + 1, params.raster)
        j0, j1 = max(occ[1][0] - m, 0), min(occ[1][-1] + m + 1, params.raster)
        crop = mask[i0:i1, j0:j1]
    with _timer(timings, f"{stage}solidify"):
        sol = solidify(crop, radius=params.radius, radius_cap=params.radius_cap)
    with _timer(timings, f"{stage}trace+simplify"):
        rings = mask_to_rings(sol.mask, simplify_px=params.simplify_px,
                              raster=params.raster, offset=(i0, j0))
    return Sheet(rings), sol.radius


def build_model(
    points: np.ndarray,
    params: Params | None = None,
    *,
    progress: Progress | None = None,
    timings: Timings | None = None,
) -> Model:
    """Observe a point cloud and build its symbolic model (no field evaluation).

    Parameters
    ----------
    points : (n, 3) float
        The cloud, any units; no normals needed.
    params : Params
        SPEC parameters (defaults when None).

    Returns
    -------
    Model
    """
    params = (params or Params()).validate()
    points = validate_points(points)
    with _timer(timings, "normalize"):
        q, c, s = normalize(points)
    layouts = [
        slab_layout(q, a, slices=params.slices, gamma=params.gamma, R=params.raster)
        for a in range(3)
    ]
    total = 3 + sum(len(lay.positions) for lay in layouts)
    progress = progress or NullProgress()
    progress.total = total
    views, view_r = [], []
    for a in range(3):
        sheet, r = observe_plane(q[:, list(PLANE_AXES[a])], params, timings, f"view {VIEW_NAMES[a]}: ")
        views.append(sheet)
        view_r.append(r)
        progress.update()
    stacks, radii, counts = [], [], []
    for lay in layouts:
        a = lay.axis
        plane = list(PLANE_AXES[a])
        sheets, rs, ns = [], [], []
        for k in range(len(lay.positions)):
            i0, i1 = lay.bounds[k]
            idx = lay.order[i0:i1]
            ns.append(int(i1 - i0))
            if len(idx) == 0:
                sheets.append(Sheet([]))
                rs.append(0)
            else:
                sheet, r = observe_plane(q[idx][:, plane], params, timings, f"slices {AXIS_NAMES[a]}: ")
                sheets.append(sheet)
                rs.append(r)
            progress.update()
        stacks.append(Stack(axis=a, positions=lay.positions, spacing=lay.spacing, sheets=sheets))
        radii.append(rs)
        counts.append(ns)
    progress.close()
    meta = {
        "generator": f"neusoga-warp {__version__}",
        "n_points": len(points),
        "bounds_min": points.min(axis=0).tolist(),
        "bounds_max": points.max(axis=0).tolist(),
        "closing_radius_px": {"views": view_r, **{AXIS_NAMES[a]: radii[a] for a in range(3)}},
        "slice_point_counts": {AXIS_NAMES[a]: counts[a] for a in range(3)},
    }
    return Model(center=c, scale=s, params=params, views=views, stacks=stacks, metadata=meta)


@dataclass
class Reconstruction:
    model: Model
    grid: GridSpec
    volume: np.ndarray
    mesh: object  # trimesh.Trimesh
    backend: str
    timings: Timings


def reconstruct(
    points: np.ndarray,
    params: Params | None = None,
    *,
    grid: int | GridSpec = 256,
    backend: str = "auto",
    device: str | None = None,
    max_memory: int | None = None,
    show_progress: bool | None = None,
    log: Callable[[str], None] | None = None,
) -> Reconstruction:
    """Points in, watertight mesh and symbolic model out.

    Parameters
    ----------
    points : (n, 3) float
    grid : int or GridSpec
        ``G`` for the default ``G^3`` grid over the domain [-1, 1]^3.
    backend, device : see ``neusoga backends``.
    """
    from .backends import get_backend
    from .mesh import mesh_from_field

    timings = Timings()
    params = (params or Params()).validate()
    gspec = grid if isinstance(grid, GridSpec) else GridSpec.cube(grid)
    be = get_backend(backend, device)
    if log and getattr(be, "auto_reason", None):
        log(be.auto_reason)
    model = build_model(
        points, params, timings=timings,
        progress=Progress(1, "observe", enabled=show_progress),
    )
    model.metadata["backend"] = be.label
    t0 = time.perf_counter()
    with Progress(gspec.shape[0], "field", enabled=show_progress) as prog:
        volume = be.evaluate_grid(model, gspec, max_memory=max_memory, progress=prog)
    timings.add(f"field ({be.label})", time.perf_counter() - t0)
    with _timer(timings, "marching cubes"):
        mesh = mesh_from_field(volume, gspec, model.center, model.scale)
    if len(mesh.faces) == 0:
        raise NeusogaError("marching cubes produced an empty mesh")
    return Reconstruction(model, gspec, volume, mesh, be.label, timings)
