"""The reconstruction pipeline: points -> symbolic model -> field on a grid -> mesh.

model = build_model(points, Params())           # observation (SPEC 6), consensus chosen
result = reconstruct(points, Params(), grid=256)  # + field + marching cubes

Observation itself is `neusoga_warp.observe.observe_cloud`; this module
chooses ``consensus="auto"`` against the points, evaluates and meshes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import NeusogaError
from .grid import GridSpec, check_output_fits
from .model import Model, Params
from .observe import observe_cloud
from .progress import Progress
from .timings import Timings, stage

__all__ = ["Reconstruction", "Timings", "build_model", "reconstruct", "resolve_consensus"]


def build_model(
    points: np.ndarray,
    params: Params | None = None,
    *,
    progress: Progress | None = None,
    timings: Timings | None = None,
    workers: int | None = None,
    backend="auto",
    resolve: bool = True,
) -> Model:
    """Observe a point cloud and build its symbolic model.

    With ``consensus="auto"`` (the default) and ``resolve`` the consensus
    mode is then chosen against the points (`resolve_consensus`, on
    ``backend``), so the model that comes back has a concrete mode and
    evaluates without the points; ``resolve=False`` leaves it at "auto".

    Observation is `neusoga_warp.observe.observe_cloud`: the per-image work
    runs in a process pool and the result is the same, bit for bit, for any
    number of workers.

    Parameters
    ----------
    points : (n, 3) float
        The cloud, any units; no normals needed.
    params : Params
        SPEC parameters (defaults when None).
    workers : int, optional
        Worker processes for the per-image work (default
        `neusoga_warp.observe.default_workers`; 1 runs everything in this process).
    backend : str or Backend
        Evaluates the candidates of ``consensus="auto"`` (see ``neusoga backends``).
    resolve : bool
        Choose ``consensus="auto"`` now (default) or leave it to the caller.

    Returns
    -------
    Model
    """
    model, kept = observe_cloud(points, params, progress=progress, timings=timings, workers=workers)
    if resolve and model.params.consensus == "auto":
        resolve_consensus(model, kept, backend, timings=timings)
    return model


def resolve_consensus(
    model: Model,
    points,
    backend="auto",
    *,
    max_memory: int | None = None,
    show_progress: bool | None = False,
    timings: Timings | None = None,
    mesh_method: str = "auto",
):
    """Choose ``consensus="auto"`` against the points, in place (`neusoga_warp.autoselect`).

    Evaluates and meshes each candidate mode on the `select_grid`^3 grid,
    scores it against ``points`` and writes the winner into
    ``model.params.consensus`` and the scores into
    ``metadata["consensus_auto"]``.  A model whose mode is already concrete
    is left as it is.

    Returns
    -------
    (grid, field, mesh) of the chosen mode on the selection grid, or
    (None, None, None) when there was nothing to choose.
    """
    from dataclasses import replace

    from .autoselect import CANDIDATES, choose_with_second_look, select_grid
    from .backends import get_backend
    from .reference import consensus_from_parts

    if model.params.consensus != "auto":
        return None, None, None
    be = get_backend(backend) if isinstance(backend, str) else backend
    sel = GridSpec.cube(select_grid(model.params))
    field_s = []
    parts = {}  # NumPy's parts on one grid: {"grid": GridSpec, the parts ...}

    def evaluate(grid, mode):
        t0 = time.perf_counter()
        if be.name == "numpy":
            # NumPy computes every part for any mode: evaluate them once, combine per mode
            if parts.get("grid") != grid:
                parts.clear()
                with Progress(grid.shape[0], "field (parts)", enabled=show_progress) as prog:
                    parts.update(
                        be.evaluate_grid(
                            model,
                            grid,
                            parts=True,
                            consensus=mode,
                            max_memory=max_memory,
                            progress=prog,
                        )
                    )
                parts["grid"] = grid
            f = consensus_from_parts(parts, mode, model.params.eps).astype(np.float32)
        else:  # a kernel evaluates one mode faster than NumPy combines the parts
            with Progress(grid.shape[0], f"field ({mode})", enabled=show_progress) as prog:
                f = be.evaluate_grid(
                    model, grid, consensus=mode, max_memory=max_memory, progress=prog
                )
        field_s.append(time.perf_counter() - t0)
        if timings is not None:
            timings.add(f"field {mode} ({be.label}, {grid.shape[0]}^3)", field_s[-1])
        return f

    mesh_kw = {
        "method": mesh_method,
        "device": be.device if be.name == "warp" else None,
        "max_memory": max_memory,
    }
    t0 = time.perf_counter()
    first = sel.shape[0]
    sel, mode, scores, fields, meshes = choose_with_second_look(
        model, points, evaluate, sel, mesh_kw=mesh_kw
    )
    if timings is not None:
        grids = f"{first}^3"
        if "coarse" in scores:  # the second look (`autoselect.recheck_grid`)
            grids += f", then {sel.shape[0]}^3 (thin walls)"
        timings.add(
            f"consensus auto: mesh + score ({grids})", time.perf_counter() - t0 - sum(field_s)
        )
    model.params = replace(model.params, consensus=mode)
    model.metadata["consensus_auto"] = {"chosen": mode, "candidates": list(CANDIDATES), **scores}
    return sel, fields[mode], meshes[mode]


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
    workers: int | None = None,
    mesh_method: str = "auto",
) -> Reconstruction:
    """Points in, watertight mesh and symbolic model out.

    Parameters
    ----------
    points : (n, 3) float
    grid : int or GridSpec
        ``G`` for the default ``G^3`` grid over the domain [-1, 1]^3.
    backend, device : see ``neusoga backends``.
    workers : int, optional
        Processes for the per-image observation work (`build_model`).
    mesh_method : {"auto", "vtk", "skimage", "warp"}
        Marching cubes (`neusoga_warp.mesh.mesh_from_field`); ``auto`` uses
        Warp's on a CUDA backend, else VTK's flying edges when installed,
        else scikit-image's.
    """
    from .backends import get_backend
    from .mesh import mesh_from_field

    timings = Timings()
    params = (params or Params()).validate()
    gspec = grid if isinstance(grid, GridSpec) else GridSpec.cube(grid)
    check_output_fits(gspec, bytes_per_voxel=4)  # the field volume: refuse before observing
    be = get_backend(backend, device)
    if log and getattr(be, "auto_reason", None):
        log(be.auto_reason)
    model, kept = observe_cloud(
        points,
        params,
        progress=Progress(1, "observe", enabled=show_progress),
        timings=timings,
        workers=workers,
    )
    model.metadata["backend"] = be.label
    volume = mesh = None
    if params.consensus == "auto":
        sel, field, sel_mesh = resolve_consensus(
            model,
            kept,
            be,
            max_memory=max_memory,
            show_progress=show_progress,
            timings=timings,
            mesh_method=mesh_method,
        )
        if gspec == sel:  # the chosen field and mesh were made on the way
            volume, mesh = field, sel_mesh
        if log:
            from .autoselect import describe

            log(describe(model.metadata["consensus_auto"]))
    if volume is None:
        t0 = time.perf_counter()
        with Progress(gspec.shape[0], "field", enabled=show_progress) as prog:
            volume = be.evaluate_grid(model, gspec, max_memory=max_memory, progress=prog)
        timings.add(f"field ({be.label})", time.perf_counter() - t0)
    if mesh is None:
        with stage(timings, "marching cubes"):
            mesh = mesh_from_field(
                volume,
                gspec,
                model.center,
                model.scale,
                method=mesh_method,
                device=be.device if be.name == "warp" else None,
                max_memory=max_memory,
                rotation=model.rotation,
            )
    if len(mesh.faces) == 0:
        raise NeusogaError("marching cubes produced an empty mesh")
    return Reconstruction(model, gspec, volume, mesh, be.label, timings)
