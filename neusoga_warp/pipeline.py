"""The reconstruction pipeline: points -> symbolic model -> field on a grid -> mesh.

model = build_model(points, Params())           # observation (SPEC 6), consensus chosen
result = reconstruct(points, Params(), grid=256)  # + field + marching cubes
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from . import __version__
from .errors import NeusogaError
from .grid import GridSpec
from .io import validate_points
from .memstat import peak_rss_mib
from .model import AXIS_NAMES, PLANE_AXES, VIEW_NAMES, Model, Params, Sheet, Stack
from .observe import mask_to_rings, normalize, pca_frame, rasterize, slab_layout, solidify
from .observe.outliers import outlier_mask
from .observe.raster import pixel_index, raster_counts
from .observe.solidify import mend_between
from .progress import NullProgress, Progress


@dataclass
class Timings:
    """Seconds per stage, in the order they ran, and peak resident memory.

    ``stages`` holds wall-clock seconds and sums to the run time.  Stages run
    by a worker pool are also in ``worker`` (seconds summed over the tasks,
    i.e. CPU-side work; their wall time is the pool stage in ``stages``).
    ``peak_rss_mib``: the process's resident-memory high-water mark (MiB)
    when each stage ended, so the stage that raised it is visible.
    """

    stages: dict[str, float] = field(default_factory=dict)
    worker: dict[str, float] = field(default_factory=dict)
    peak_rss_mib: dict[str, float] = field(default_factory=dict)
    workers: int = 1  # processes of the observation pool

    def add(self, name: str, seconds: float) -> None:
        self.stages[name] = self.stages.get(name, 0.0) + seconds
        peak = peak_rss_mib()
        if peak is not None:
            self.peak_rss_mib[name] = peak

    def add_worker(self, name: str, seconds: float) -> None:
        self.worker[name] = self.worker.get(name, 0.0) + seconds

    def table(self) -> str:
        total = sum(self.stages.values())
        lines = [f"{'stage':<36}{'seconds':>10}{'share':>8}{'peak MiB':>10}"]
        for k, v in self.stages.items():
            pk = self.peak_rss_mib.get(k)
            lines.append(
                f"{k:<36}{v:>10.3f}{100 * v / max(total, 1e-12):>7.1f}%"
                f"{'' if pk is None else f'{pk:>10.0f}'}"
            )
        lines.append(f"{'total':<36}{total:>10.3f}")
        if self.worker:
            lines.append(
                f"work inside the pool ({self.workers} processes; seconds summed over tasks):"
            )
            for k, v in self.worker.items():
                lines.append(f"  {k:<34}{v:>10.3f}")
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


def crop_box(mask: np.ndarray, params: Params) -> tuple[int, int, int, int] | None:
    """(i0, i1, j0, j1): the occupied bounding box plus a margin the closing cannot cross.

    Solidifying the crop gives the same result as the full raster, much
    cheaper.  None for an empty mask.
    """
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return None
    cap = max(params.radius_cap, getattr(params, "open_radius_cap", 0))
    m = (params.radius if params.radius is not None else cap) + 2
    R = params.raster
    return (
        max(rows[0] - m, 0),
        min(rows[-1] + m + 1, R),
        max(cols[0] - m, 0),
        min(cols[-1] + m + 1, R),
    )


def observe_mask(
    mask: np.ndarray, params: Params, pts: np.ndarray | None = None
) -> tuple[Sheet, int, float, float]:
    """Raster mask -> (sheet, closing radius, solidify seconds, trace seconds) (SPEC 6.4, 6.5).

    A pure function of its arguments: the pool runs it in worker processes.
    """
    box = crop_box(mask, params)
    if box is None:
        return Sheet([]), 0, 0.0, 0.0
    return _observe_crop(
        mask[box[0] : box[1], box[2] : box[3]], (box[0], box[2]), params, False, pts
    )


def _observe_crop(
    crop: np.ndarray,
    offset: tuple[int, int],
    params: Params,
    keep_mask: bool = False,
    pts: np.ndarray | None = None,
):
    t0 = time.perf_counter()
    sol = solidify(
        crop,
        radius=params.radius,
        radius_cap=params.radius_cap,
        open_radius_cap=params.open_radius_cap,
        chord_factor=params.chord_factor,
        sheet_px=params.sheet_px,
    )
    t1 = time.perf_counter()
    rings = trace_rings(sol.mask, offset, params, pts)
    out = Sheet(rings), sol.radius, t1 - t0, time.perf_counter() - t1
    # a slice's solid area travels back, bit-packed, for `mend_stack` (slices only)
    return (*out, (np.packbits(sol.mask), sol.mask.shape, offset)) if keep_mask else out


def trace_rings(
    solid: np.ndarray, offset: tuple[int, int], params: Params, pts: np.ndarray | None
) -> list[np.ndarray]:
    """A solid (crop) -> its stored rings (SPEC 6.5).

    ``params.fit == "points"``: the dense traced contour fitted to the image's
    points ``pts`` ((m, 2) plane coordinates, or (m, 3) with the slab
    coordinate relative to the slice as the third column) and reduced to a
    control polygon (`neusoga_warp.observe.fit`), coordinates quantized to
    the model grid (`quantize_rings`).  ``"raster"``: the pixel-lattice
    contour simplified with ``simplify_px`` (the behaviour of format-1 files).
    """
    if params.fit != "points":
        return mask_to_rings(
            solid, simplify_px=params.simplify_px, raster=params.raster, offset=offset
        )
    from .observe.fit import fit_rings

    dense = mask_to_rings(solid, simplify_px=0.0, raster=params.raster, offset=offset)
    uv = w = None
    if pts is not None and len(pts):
        uv = pts[:, :2].astype(np.float64)
        w = pts[:, 2].astype(np.float64) if pts.shape[1] > 2 else None
    rings = fit_rings(
        dense, uv, pixel=params.pixel, w=w, tol_px=params.simplify_px, corner_deg=params.corner_deg
    )
    return quantize_rings(rings, params.raster)


def quantize_rings(rings: list[np.ndarray], raster: int) -> list[np.ndarray]:
    """Rings snapped to the model grid ``-1 + k * unit`` (`neusoga_warp.model.ring_unit`).

    Observation stores these exact values, so the compact file form
    (integers k) is lossless; rings that collapse (< 3 distinct vertices or
    no area) are dropped.
    """
    from .model import ring_unit
    from .observe.contours import signed_area

    unit = ring_unit(raster)
    out = []
    for r in rings:
        k = np.round((np.asarray(r, np.float64) + 1.0) / unit)
        keep = np.any(k != np.roll(k, 1, axis=0), axis=1)
        k = k[keep]
        if len(k) < 3:
            continue
        q = -1.0 + k * unit
        if abs(signed_area(q)) < 1e-15:
            continue
        out.append(np.ascontiguousarray(q))
    return out


def _observe_task(task):
    crop, offset, params, *keep = task
    if crop is None:
        return (Sheet([]), 0, 0.0, 0.0, *([None] if keep and keep[0] else []))
    return _observe_crop(crop, offset, params, *keep)


def observe_plane(
    uv: np.ndarray, params: Params, timings: Timings | None = None, stage: str = ""
) -> tuple[Sheet, int]:
    """Points in one plane -> oriented rings (SPEC 6.2, 6.4, 6.5). Returns (sheet, radius)."""
    with _timer(timings, f"{stage}rasterize"):
        mask = rasterize(uv, params.raster, min_count=params.min_points_px)
    sheet, r, ts, tt = observe_mask(mask, params, uv)
    if timings is not None:
        timings.add(f"{stage}solidify", ts)
        timings.add(f"{stage}trace+simplify", tt)
    return sheet, r


def default_workers() -> int:
    """Worker processes for the per-image observation work.

    ``NEUSOGA_WORKERS`` if set, else the usable cores.  The result does not
    depend on the number of workers.  (An earlier version subtracted the load
    average; that made the choice depend on this process's own recent work
    and was dropped: oversubscribed machines can set ``NEUSOGA_WORKERS=1``.)
    """
    env = os.environ.get("NEUSOGA_WORKERS")
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise NeusogaError(f"NEUSOGA_WORKERS must be an integer, got {env!r}") from None
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _pool(workers: int):
    """A process pool (fork where the platform has it: the workers start in ms), or None."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    methods = mp.get_all_start_methods()
    if "fork" not in methods:
        return None  # spawn would re-import everything per worker: not worth it for ~1 s of work
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork"))


def _run_tasks(tasks: list, workers: int, progress: Progress):
    """``_observe_task`` over tasks, in order; a process pool when workers > 1."""
    pool = _pool(workers) if workers > 1 and len(tasks) > 1 else None
    if pool is None:
        for t in tasks:
            yield _observe_task(t)
            progress.update()
        return
    import warnings

    with pool, warnings.catch_warnings():
        # Python >= 3.12 warns when forking a process that has threads (a Warp
        # or PoCL thread pool may exist here); the workers only run NumPy/SciPy
        # on their own data and never touch those libraries.
        warnings.filterwarnings(
            "ignore", message=r".*fork\(\) may lead to deadlocks", category=DeprecationWarning
        )
        # chunks of a few tasks: fewer round trips, still balanced over the workers
        chunk = max(1, len(tasks) // (8 * workers))
        for res in pool.map(_observe_task, tasks, chunksize=chunk):
            yield res
            progress.update()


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

    Rasterization is vectorized in this process (the cloud is sorted along
    each axis once; every slab is a contiguous range of pixel indices,
    counted with one ``bincount``); the per-image work (solidify, trace,
    simplify) depends only on the small cropped mask and runs in a process
    pool.  The result is the same, bit for bit, for any number of workers.

    Parameters
    ----------
    points : (n, 3) float
        The cloud, any units; no normals needed.
    params : Params
        SPEC parameters (defaults when None).
    workers : int, optional
        Worker processes for the per-image work (default `default_workers`;
        1 runs everything in this process).

    backend : str or Backend
        Evaluates the candidates of ``consensus="auto"`` (see ``neusoga backends``).
    resolve : bool
        Choose ``consensus="auto"`` now (default) or leave it to the caller.

    Returns
    -------
    Model
    """
    model, kept = _observe_cloud(points, params, progress, timings, workers)
    if resolve and model.params.consensus == "auto":
        resolve_consensus(model, kept, backend, timings=timings)
    return model


def _observe_cloud(points, params, progress, timings, workers):
    """`build_model` without the consensus choice: (model, the points the outlier filter kept)."""
    params = (params or Params()).validate()
    points = validate_points(points)
    n_input = len(points)
    with _timer(timings, "outliers"):
        drop = outlier_mask(points, k=params.outlier_k, ratio=params.outlier_ratio)
    if drop.any():
        points = validate_points(points[~drop], "point cloud without its outliers")
    workers = default_workers() if workers is None else max(1, int(workers))
    with _timer(timings, "normalize"):
        if params.frame == "pca":
            # principal axes first, then SPEC 6.1 in that frame (Model: q = (R p - c) / s)
            rotation = pca_frame(points)
            q, c, s = normalize(points @ rotation.T)
        else:
            rotation = np.eye(3)
            q, c, s = normalize(points)
    R = params.raster
    progress = progress or NullProgress()
    tasks, stage_of, counts = [], [], [[], [], []]
    layouts = []
    # views (SPEC 6.3): every point in each plane
    # the view along axis a and the slices along axis a share one plane: the
    # flat pixel index of every point in it is computed once
    plane_pix = []
    fit = params.fit == "points"
    slab_pts = [[], [], []]  # per axis and slice: (m, 3) float32 (u, v, w - alpha) or None
    for a in range(3):
        with _timer(timings, f"view {VIEW_NAMES[a]}: rasterize"):
            u, v = PLANE_AXES[a]
            pix = pixel_index(q[:, u], R) * R + pixel_index(q[:, v], R)
            plane_pix.append(pix)
            mask = raster_counts(pix, R) >= params.min_points_px
            # a view is a silhouette (Phase I, an upper bound): its ring is smoothed
            # and simplified but not pulled to the points, most of which lie
            # inside it (trace_rings with no points)
            tasks.append(_crop_task(mask, params))
            stage_of.append(f"view {VIEW_NAMES[a]}")
    # slices: one sort per axis, slabs are contiguous ranges of it
    keep = params.mend_px > 0  # solid areas come back for mend_stack
    for a in range(3):
        with _timer(timings, f"slices {AXIS_NAMES[a]}: rasterize"):
            lay = slab_layout(q, a, slices=params.slices, gamma=params.gamma, R=R)
            layouts.append(lay)
            pix = plane_pix[a][lay.order]
            plane_pix[a] = None
            qs = q[lay.order][:, [*PLANE_AXES[a], a]] if fit else None
            for (i0, i1), alpha in zip(lay.bounds, lay.positions, strict=True):
                counts[a].append(int(i1 - i0))
                sp = None
                if fit and i1 > i0:
                    sp = qs[i0:i1].astype(np.float32)
                    sp[:, 2] = qs[i0:i1, 2] - alpha
                slab_pts[a].append(sp)
                if i1 == i0:
                    tasks.append((None, (0, 0), params, keep))
                else:
                    mask = raster_counts(pix[i0:i1], R) >= params.min_points_px
                    tasks.append((*_crop_task(mask, params), keep, sp))
                stage_of.append(f"slices {AXIS_NAMES[a]}")
            del pix
    progress.total = len(tasks)
    t0 = time.perf_counter()
    results = list(_run_tasks(tasks, workers, progress))
    wall = time.perf_counter() - t0
    progress.close()
    if timings is not None:
        for (_, _, ts, tt, *_), st in zip(results, stage_of, strict=True):
            timings.add_worker(f"{st}: solidify", ts)
            timings.add_worker(f"{st}: trace+simplify", tt)
        timings.workers = workers
        timings.add("solidify+trace (pool)", wall)
    views = [r[0] for r in results[:3]]
    view_r = [r[1] for r in results[:3]]
    stacks, radii, n_mended = [], [], []
    k = 3
    for lay in layouts:
        K = len(lay.positions)
        part = results[k : k + K]
        k += K
        sheets = [r[0] for r in part]
        if keep:
            with _timer(timings, f"slices {AXIS_NAMES[lay.axis]}: mend"):
                mended = mend_stack([r[4] for r in part], params, slab_pts[lay.axis])
            for i, sh in mended.items():
                sheets[i] = sh
            n_mended.append(len(mended))
        stacks.append(
            Stack(
                axis=lay.axis,
                positions=lay.positions,
                spacing=lay.spacing,
                sheets=sheets,
            )
        )
        radii.append([r[1] for r in part])
    meta = {
        "generator": f"neusoga-warp {__version__}",
        "n_points": n_input,
        "outliers_dropped": int(drop.sum()),
        "bounds_min": points.min(axis=0).tolist(),
        "bounds_max": points.max(axis=0).tolist(),
        "closing_radius_px": {"views": view_r, **{AXIS_NAMES[a]: radii[a] for a in range(3)}},
        "slice_point_counts": {AXIS_NAMES[a]: counts[a] for a in range(3)},
    }
    if keep:
        meta["slices_mended"] = {AXIS_NAMES[a]: n_mended[a] for a in range(3)}
    if params.delta_px == 0:  # auto: from the slices just observed (observe.fit.auto_delta_px)
        from dataclasses import replace

        from .observe.fit import auto_delta_px

        with _timer(timings, "delta auto"):
            d, why = auto_delta_px(stacks, params.pixel)
        params = replace(params, delta_px=round(d, 3))
        meta["delta_auto"] = why
    model = Model(
        center=c,
        scale=s,
        params=params,
        views=views,
        stacks=stacks,
        metadata=meta,
        rotation=rotation,
    )
    return model, points


def mend_stack(solids: list, params: Params, pts: list | None = None) -> dict[int, Sheet]:
    """New sheets for the slices `mend_between` changes: {slice index: Sheet}.

    ``solids``: per slice ``(np.packbits(crop), crop.shape, (i0, j0))`` of its
    solid area, or None for an empty slice.  Each slice is compared with its
    two neighbours as observed (a mended slice does not mend the next).
    ``pts``: per slice the points its rings are fitted to (`trace_rings`), or None.
    """
    R = params.raster

    def full(k):
        if k < 0 or k >= len(solids) or solids[k] is None:
            return None
        bits, (h, w), (i0, j0) = solids[k]
        m = np.zeros((R, R), bool)
        m[i0 : i0 + h, j0 : j0 + w] = np.unpackbits(bits, count=h * w).reshape(h, w)
        return m

    out = {}
    prev, cur = None, full(0)
    for i in range(len(solids)):
        nxt = full(i + 1)
        if prev is not None and nxt is not None:
            here = cur if cur is not None else np.zeros((R, R), bool)
            new = mend_between(prev, here, nxt, params.mend_px)
            if new is not None:
                box = crop_box(new, params)
                rings = trace_rings(
                    new[box[0] : box[1], box[2] : box[3]],
                    (box[0], box[2]),
                    params,
                    pts[i] if pts else None,
                )
                out[i] = Sheet(rings)
        prev, cur = cur, nxt
    return out


def _crop_task(mask: np.ndarray, params: Params):
    box = crop_box(mask, params)
    if box is None:
        return (None, (0, 0), params)
    return (np.ascontiguousarray(mask[box[0] : box[1], box[2] : box[3]]), (box[0], box[2]), params)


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

    from .autoselect import CANDIDATES, choose_consensus, select_grid
    from .backends import get_backend

    if model.params.consensus != "auto":
        return None, None, None
    be = get_backend(backend) if isinstance(backend, str) else backend
    sel = GridSpec.cube(select_grid(model.params))
    field_s = []

    def evaluate(mode):
        t0 = time.perf_counter()
        with Progress(sel.shape[0], f"field ({mode})", enabled=show_progress) as prog:
            f = be.evaluate_grid(model, sel, consensus=mode, max_memory=max_memory, progress=prog)
        field_s.append(time.perf_counter() - t0)
        if timings is not None:
            timings.add(f"field {mode} ({be.label})", field_s[-1])
        return f

    mesh_kw = {
        "method": mesh_method,
        "device": be.device if be.name == "warp" else None,
        "max_memory": max_memory,
    }
    t0 = time.perf_counter()
    mode, scores, fields, meshes = choose_consensus(model, points, evaluate, sel, mesh_kw=mesh_kw)
    if timings is not None:
        timings.add("consensus auto: mesh + score", time.perf_counter() - t0 - sum(field_s))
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
    mesh_method : {"auto", "skimage", "warp"}
        Marching cubes (`neusoga_warp.mesh.mesh_from_field`); ``auto`` uses
        Warp's on a CUDA backend, scikit-image's otherwise.
    """
    from .backends import get_backend
    from .mesh import mesh_from_field

    timings = Timings()
    params = (params or Params()).validate()
    gspec = grid if isinstance(grid, GridSpec) else GridSpec.cube(grid)
    be = get_backend(backend, device)
    if log and getattr(be, "auto_reason", None):
        log(be.auto_reason)
    model, kept = _observe_cloud(
        points, params, Progress(1, "observe", enabled=show_progress), timings, workers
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
        with _timer(timings, "marching cubes"):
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
