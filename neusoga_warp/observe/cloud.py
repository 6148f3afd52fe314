"""SPEC 6 as one call: a point cloud -> the observed model (views and slice stacks).

`observe_cloud` drops outliers, chooses the frame, normalizes, rasterizes
every view and slab in this process (the cloud is sorted along each axis
once; every slab is a contiguous range of pixel indices, counted with one
``bincount``), runs the per-image work (solidify, trace, fit the rings to
the slab's points and simplify them to control polygons: a pure function of
the small cropped mask and the slab's points, `observe_image`) in a process
pool, a run of neighbouring slices per task (`observe_chunk`), mends slices
from their neighbours on the way and records the metadata.  The result is
the same, bit for bit, for any number of workers.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from .. import __version__
from ..errors import NeusogaError
from ..io import validate_points
from ..model import AXIS_NAMES, PLANE_AXES, VIEW_NAMES, Model, Params, Sheet, Stack
from ..progress import NullProgress, Progress
from ..rings import signed_area
from ..timings import Timings, stage
from .contours import mask_to_rings
from .fit import FIT_SLAB_SPACINGS, even_subsample, fit_cap
from .normalize import normalize, pca_frame
from .outliers import outlier_mask
from .raster import pixel_index, raster_counts, slab_layouts
from .solidify import mend_between, solidify

__all__ = [
    "ImageResult",
    "ImageTask",
    "crop_box",
    "default_workers",
    "image_task",
    "mend_seam",
    "mend_stack",
    "observe_chunk",
    "observe_cloud",
    "observe_image",
    "quantize_rings",
    "run_images",
    "trace_rings",
]


@dataclass(frozen=True)
class ImageTask:
    """One view's or slab's image for the pool: plain data, pickled to a worker.

    ``crop``: the occupied part of the R x R raster mask (`crop_box`), None
    for an empty image; ``offset``: its first pixel (iu, iv) in the raster;
    ``points``: the points its rings are fitted to (`trace_rings`): a slab's
    (m, 3) float32 ``(u, v, w - alpha)``, a view's (m, 2) ``(u, v)`` (the
    silhouette goes through the outermost points), or None.
    ``is_slice``: a slab's image (its holes come from nesting, `Params.holes`),
    not a view's silhouette.
    """

    crop: np.ndarray | None
    offset: tuple[int, int]
    params: Params
    points: np.ndarray | None = None
    is_slice: bool = False


@dataclass
class ImageResult:
    """What `observe_image` sends back: the sheet, the closing radius and seconds spent.

    ``solid``: for a slice solidified to be mended (``trace=False``),
    ``(np.packbits(mask), mask.shape, offset)`` of the solid area (None for
    an empty image); it stays in the worker (`observe_chunk`).
    ``thin``: for a slice observed with ``delta_px = 0`` (auto), the solid's
    area and the part of it thinner than the auto delta could keep
    (`fit.thin_area`), pixels; else None.
    ``mended``, ``mend_s``: for a slice traced by `mend_slice`, whether its
    neighbours mended it and the seconds that took; ``bridged``, ``bridge_s``
    the same for the bridging across the stacks (`run_bridged`).
    ``cells``: for a slice solidified with ``holes="compartments"``, its cells
    and proven cells (`nesting.compartment_cells`) as ``(np.packbits(cells),
    np.packbits(proven))`` in ``solid``'s frame, until `carve_stack` has
    opened them; else None.  ``opened``: whether `carve_stack` opened compartments
    in the slice's solid.
    """

    sheet: Sheet | None
    radius: int
    solidify_s: float
    trace_s: float
    solid: tuple | None = None
    thin: tuple[int, int] | None = None
    mended: bool = False
    mend_s: float = 0.0
    bridged: bool = False
    bridge_s: float = 0.0
    cells: tuple | None = None
    opened: bool = False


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


def image_task(
    mask: np.ndarray,
    params: Params,
    points: np.ndarray | None = None,
    is_slice: bool = False,
) -> ImageTask:
    """The task of a full R x R raster mask: its `crop_box` crop (None when empty)."""
    box = crop_box(mask, params)
    if box is None:
        return ImageTask(None, (0, 0), params, is_slice=is_slice)
    crop = np.ascontiguousarray(mask[box[0] : box[1], box[2] : box[3]])
    return ImageTask(crop, (box[0], box[2]), params, points, is_slice)


def trace_rings(
    solid: np.ndarray, offset: tuple[int, int], params: Params, pts: np.ndarray | None
) -> list[np.ndarray]:
    """A solid (crop) -> its stored rings (SPEC 6.5).

    ``params.fit == "points"``: the dense traced contour is smoothed, fitted
    to the image's points ``pts`` ((m, 3): plane coordinates and the slab
    coordinate relative to the slice; (m, 2): a view's plane coordinates, fitted
    as a silhouette; None: smoothing only) and reduced to a
    control polygon (`neusoga_warp.observe.fit`), its coordinates snapped to
    the model grid (`quantize_rings`).  ``"raster"``: the pixel-lattice
    contour simplified with ``simplify_px`` (format-1 files).

    The solid is traced on its occupied box plus one pixel (the crop's margin
    for the closing is only background): the same contours, shifted, on a
    quarter of the pixels.
    """
    rows, cols = np.flatnonzero(solid.any(axis=1)), np.flatnonzero(solid.any(axis=0))
    if len(rows):
        i0, j0 = max(rows[0] - 1, 0), max(cols[0] - 1, 0)
        solid = solid[i0 : rows[-1] + 2, j0 : cols[-1] + 2]
        offset = (offset[0] + i0, offset[1] + j0)
    if params.fit != "points":
        return mask_to_rings(
            solid, simplify_px=params.simplify_px, raster=params.raster, offset=offset
        )
    from .fit import fit_rings

    dense = mask_to_rings(solid, simplify_px=0.0, raster=params.raster, offset=offset)
    uv = w = None
    if pts is not None and len(pts):
        uv = pts[:, :2].astype(np.float64)
        w = pts[:, 2].astype(np.float64) if pts.shape[1] > 2 else None
    rings = fit_rings(
        dense,
        uv,
        pixel=params.pixel,
        w=w,
        tol_px=params.simplify_px,
        thick_tol_px=params.thick_tol_px,
        corner_deg=params.corner_deg,
        local=params.fit_spacing == "local",
        outer=uv is not None and w is None,
        solid=solid,
        solid_offset=offset,
        gamma=params.gamma,
    )
    return quantize_rings(rings, params.raster)


def quantize_rings(rings: list[np.ndarray], raster: int) -> list[np.ndarray]:
    """Rings snapped to the model grid ``-1 + k * unit`` (`neusoga_warp.model.ring_unit`).

    Observation stores these exact values, so the file's integer form is
    lossless (load + evaluate reproduces the field of the run that wrote
    it); repeated vertices are merged and rings that collapse dropped.
    """
    from ..model import ring_unit

    unit = ring_unit(raster)
    out = []
    for r in rings:
        k = np.round((np.asarray(r, np.float64) + 1.0) / unit)
        k = k[np.any(k != np.roll(k, 1, axis=0), axis=1)]
        if len(k) < 3:
            continue
        q = -1.0 + k * unit
        if abs(signed_area(q)) < 1e-15:
            continue
        out.append(np.ascontiguousarray(q))
    return out


def observe_image(task: ImageTask, trace: bool = True) -> ImageResult:
    """One image -> oriented rings (SPEC 6.4, 6.5).  Pure: the pool runs it in workers.

    ``trace=False`` (a slice that `mend_slice` traces once its neighbours are
    solid): solidify only; the result's ``sheet`` is None and ``solid`` holds
    the solid area.
    """
    params = task.params
    if task.crop is None:
        return ImageResult(Sheet([]) if trace else None, 0, 0.0, 0.0)
    t0 = time.perf_counter()
    sol = solidify(
        task.crop,
        radius=params.radius,
        radius_cap=params.radius_cap,
        open_radius_cap=params.open_radius_cap,
        chord_factor=params.chord_factor,
        sheet_px=params.sheet_px,
        link_ends=task.is_slice,
    )
    cells = None
    if params.holes in ("compartments", "nested") and task.is_slice:
        # (a view is a silhouette: filled)
        from .nesting import compartment_cells, cut_nested_holes

        seen: dict = {}
        sol.mask = cut_nested_holes(task.crop, sol.mask, sol.radius, dots_d2=sol.dots_d2, seen=seen)
        if params.holes == "compartments" and not trace:
            # opened across the stack's slices (`carve_stack`) before they are traced
            found = compartment_cells(task.crop, sol.mask, sol.radius, seen=seen)
            if found is not None:
                cells = (np.packbits(found[0]), np.packbits(found[1]))
    t1 = time.perf_counter()
    rings = trace_rings(sol.mask, task.offset, params, task.points) if trace else None
    t2 = time.perf_counter()
    # a slice's solid area, bit-packed, for `mend_slice`
    solid = None if trace else (np.packbits(sol.mask), sol.mask.shape, task.offset)
    thin = None
    if params.delta_px == 0 and task.points is not None and task.points.shape[1] == 3:
        from .fit import thin_area
        from .solidify import _box

        # on the solid's occupied box (the counts do not depend on the margin)
        box = _box(sol.mask)
        thin = thin_area(sol.mask[box] if box is not None else sol.mask)
    sheet = Sheet(rings) if trace else None
    return ImageResult(sheet, sol.radius, t1 - t0, t2 - t1, solid, thin, cells=cells)


def carve_stack(results: list[ImageResult], a: int, b: int, tasks, apply: bool = True) -> bool:
    """Open the compartments of the slices ``results[a:b]`` (one whole stack, in
    order) in place; whether any opens.  `nesting.carve_cells` decides across the
    slices, and each slice's ``solid`` loses its open cells grown by its closing
    radius less `nesting.CELL_SKIN_PX` (`cut_nested_holes` grows a hole by the
    whole radius, back to the dots).  ``tasks``: the slices' `ImageTask` (their
    dots and frames; a slice between two with cells takes their common dot-free
    part).  ``apply=False`` only decides (the solids may be gone).  ``cells`` is
    cleared."""
    from .nesting import CELL_PROVEN_SLICES, CELL_SKIN_PX, carve_cells
    from .solidify import dilate_disk, open_crop

    have = [j for j in range(a, b) if results[j].cells is not None]
    found = [(j, results[j].cells) for j in have]
    for j in have:
        results[j].cells = None
    # a run opens only where at least CELL_PROVEN_SLICES of its slices are proven
    if sum(bool(p.any()) for _, (_, p) in found) < CELL_PROVEN_SLICES:
        return False
    R = tasks[a].params.raster
    lo, hi = have[0], have[-1] + 1
    cells = np.zeros((hi - lo, R, R), bool)
    proven = np.zeros_like(cells)
    for j, (c, p) in found:
        frame = (tasks[j].crop.shape, tasks[j].offset)  # the solid's crop, as solidified
        _unpack((c, *frame), R, out=cells[j - lo])
        _unpack((p, *frame), R, out=proven[j - lo])
    for k in range(1, hi - lo - 1):
        # a slice between two with cells: their common part, where it is dot-free
        # here too, is a cell of this slice (its own compartment merged or leaked)
        j = lo + k
        both = cells[k - 1] & cells[k + 1] & ~cells[k]
        if not both.any() or tasks[j].crop is None:
            continue
        r = max(int(results[j].radius), 1)
        (i0, j0), (h, w) = tasks[j].offset, tasks[j].crop.shape
        part = both[i0 : i0 + h, j0 : j0 + w] & ~dilate_disk(tasks[j].crop, r)
        part = open_crop(part, r)
        cells[k, i0 : i0 + h, j0 : j0 + w] |= part
    opened = carve_cells(cells, proven)
    if not apply:
        return bool(opened.any())
    some = False
    for j in range(lo, hi):
        if results[j].solid is None or not opened[j - lo].any():
            continue
        bits, (h, w), (i0, j0) = results[j].solid
        cut = opened[j - lo, i0 : i0 + h, j0 : j0 + w]
        if not cut.any():
            continue
        mask = np.unpackbits(bits, count=h * w).reshape(h, w).astype(bool)
        grow = max(int(results[j].radius) - CELL_SKIN_PX, 0)
        mask &= ~(dilate_disk(cut, grow) if grow else cut)
        results[j].solid = (np.packbits(mask), (h, w), (i0, j0))
        results[j].opened = some = True
    return some


def _unpack(solid, R: int, out: np.ndarray | None = None) -> np.ndarray | None:
    """The full (R, R) mask of a bit-packed solid crop (None stays None); written into
    ``out`` (an all-False (R, R) bool array) when given."""
    if solid is None:
        return None
    bits, (h, w), (i0, j0) = solid
    m = np.zeros((R, R), bool) if out is None else out
    m[i0 : i0 + h, j0 : j0 + w] = np.unpackbits(bits, count=h * w).reshape(h, w)
    return m


def mend_slice(task: ImageTask, prev, cur, nxt) -> tuple[Sheet, bool, float, float]:
    """A slice's sheet once its neighbours are solid: (sheet, mended, mend s, trace s).

    ``prev``, ``cur``, ``nxt``: bit-packed solid crops (`ImageResult.solid`)
    of the slice before, this one and the one after, as observed (None:
    empty, or no such slice).  With both neighbours present the slice is
    mended from them (`mend_between`, ``params.mend_px``); the rings are
    traced from the mended solid, else from the slice's own.
    """
    params = task.params
    t0 = time.perf_counter()
    new = None
    if params.mend_px > 0 and prev is not None and nxt is not None:
        R = params.raster
        here = _unpack(cur, R) if cur is not None else np.zeros((R, R), bool)
        new = mend_between(_unpack(prev, R), here, _unpack(nxt, R), params.mend_px)
    t1 = time.perf_counter()
    if new is not None:
        box = crop_box(new, params)
        rings = trace_rings(
            new[box[0] : box[1], box[2] : box[3]], (box[0], box[2]), params, task.points
        )
    elif cur is None:
        rings = []
    else:
        bits, (h, w), off = cur
        mask = np.unpackbits(bits, count=h * w).reshape(h, w).astype(bool)
        rings = trace_rings(mask, off, params, task.points)
    return Sheet(rings), new is not None, t1 - t0, time.perf_counter() - t1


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


CHUNK_SLICES = 16  # slices per pool task (`_chunks`)

_TASKS: list | None = None  # a pool worker's tasks, inherited by fork (`_worker_init`)


def _worker_init(parent: int, tasks: list) -> None:
    from .. import lifecycle

    lifecycle.worker_init(parent)
    global _TASKS
    _TASKS = tasks


def _chunk_task(a: int, b: int, stack) -> list[ImageResult]:
    return observe_chunk(_TASKS, a, b, stack)


def _seam_task(b: int, solids: list) -> list[tuple[Sheet, bool, float, float]]:
    return mend_seam(_TASKS, b, solids)


def observe_chunk(tasks: list[ImageTask], a: int, b: int, stack=None) -> list[ImageResult]:
    """The `ImageResult` of ``tasks[a:b]``, in order (one pool task).

    ``stack``: ``(start, stop)`` of the slice stack that holds ``a .. b - 1``:
    every slice is solidified, then mended from its neighbours and traced
    (`mend_slice`), except a slice next to another chunk of the stack: its
    ``sheet`` is left None for `mend_seam`, and the two slices on this side
    of each such seam keep their ``solid``.  None: each task observed in one
    step (`observe_image`).
    """
    if stack is None:
        return [observe_image(t) for t in tasks[a:b]]
    out = [observe_image(t, trace=False) for t in tasks[a:b]]

    def packed(j):
        return out[j - a].solid if a <= j < b else None

    lo, hi = stack
    for j in range(a if a == lo else a + 1, b if b == hi else b - 1):
        r = out[j - a]
        r.sheet, r.mended, r.mend_s, r.trace_s = mend_slice(
            tasks[j], packed(j - 1), r.solid, packed(j + 1)
        )
    seams = ([a, a + 1] if a > lo else []) + ([b - 2, b - 1] if b < hi else [])
    for j, r in enumerate(out, a):
        if j not in seams:
            r.solid = None  # the other solids stay in the worker
    return out


def mend_seam(
    tasks: list[ImageTask], b: int, solids: list
) -> list[tuple[Sheet, bool, float, float]]:
    """`mend_slice` of slices ``b - 1`` and ``b``, the two sides of a seam between chunks.

    ``solids``: the bit-packed solids of slices ``b - 2 .. b + 1``.
    """
    return [mend_slice(tasks[b - 1 + k], *solids[k : k + 3]) for k in (0, 1)]


def _chunks(tasks: list[ImageTask], groups, workers: int) -> list[tuple[int, int, object]]:
    """The tasks ``(a, b, stack)`` of `observe_chunk`, the largest first.

    With several workers each stack is cut into runs of about `CHUNK_SLICES`
    slices (at least 2, for `mend_seam`), in this process one run per stack;
    the other tasks go one by one.  The size of a task is its crops' pixels.
    """
    n = len(tasks)
    in_stack = np.zeros(n, bool)
    out = []
    for start, count in groups:
        in_stack[start : start + count] = True
        m = max(1, min(count // 2, round(count / CHUNK_SLICES))) if workers > 1 else 1
        cuts = start + (np.arange(m + 1) * count) // m
        stack = (start, start + count)
        out += [(a, b, stack) for a, b in zip(cuts[:-1].tolist(), cuts[1:].tolist(), strict=True)]
    out += [(j, j + 1, None) for j in np.flatnonzero(~in_stack).tolist()]
    size = np.cumsum([0] + [t.crop.size if t.crop is not None else 0 for t in tasks])
    return sorted(out, key=lambda c: (-int(size[c[1]] - size[c[0]]), c[0]))


def _pool(workers: int, tasks: list):
    """A process pool (fork where the platform has it: the workers start in ms and
    inherit ``tasks``, nothing of them is pickled), or None."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    methods = mp.get_all_start_methods()
    if "fork" not in methods:
        return None  # spawn would re-import everything per worker: not worth it for ~1 s of work
    from .. import lifecycle

    # the workers die with this process however it ends (lifecycle.worker_init:
    # parent-death signal + watchdog); SIGTERM here kills them first
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context("fork"),
        initializer=_worker_init,
        initargs=(os.getpid(), tasks),
    )
    lifecycle.register_pool(pool)
    return pool


def run_images(
    tasks: list[ImageTask],
    workers: int,
    progress: Progress,
    groups=(),
    stacks=None,
    two_pass: bool = False,
):
    """The final `ImageResult` of every task, in order; a process pool when workers > 1.

    ``groups``: ``(start, count)`` of each slice stack in ``tasks``.  Those
    slices are solidified, mended from their neighbours and traced by
    `observe_chunk`, a run of neighbouring slices per pool task (one stack
    per task in this process), the two slices at a seam between runs by
    `mend_seam` once both runs are done; the result's ``sheet`` is the final
    one, ``trace_s`` the tracing, and ``mended`` / ``mend_s`` are set.  The
    other tasks are observed one by one (`observe_image`).  Work is handed
    out largest first, the seams as they become ready, so both workers stay
    busy to the end; the results do not depend on the order, the runs or the
    number of workers.

    With ``stacks`` (each stack's slice positions and spacing) the slices are
    bridged across the stacks between solidifying and tracing (`run_bridged`);
    ``two_pass`` (``Params.holes = "compartments"``) takes that route without
    bridging: the compartments are decided on each whole stack.
    """
    if groups and (stacks is not None or two_pass):
        return run_bridged(tasks, workers, progress, groups, stacks)
    n = len(tasks)
    results: list = [None] * n
    chunks = _chunks(tasks, groups, workers)
    pool = _pool(workers, tasks) if workers > 1 and len(chunks) > 1 else None
    if pool is None:
        for a, b, stack in chunks:
            results[a:b] = observe_chunk(tasks, a, b, stack)
            progress.update(b - a)
        return results
    import warnings
    from concurrent.futures import FIRST_COMPLETED, wait

    # a seam b (between chunks [., b) and [b, .)) waits on its two chunks
    waiting = {a: 2 for a, _, stack in chunks if stack is not None and a > stack[0]}
    with pool, warnings.catch_warnings():
        # Python >= 3.12 warns when forking a process that has threads (a Warp
        # or PoCL thread pool may exist here); the workers only run NumPy/SciPy
        # on their own data and never touch those libraries.
        warnings.filterwarnings(
            "ignore", message=r".*fork\(\) may lead to deadlocks", category=DeprecationWarning
        )
        pending = {pool.submit(_chunk_task, *c): c for c in chunks}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    a, b, stack = pending.pop(fut)
                    if stack == "seam":  # slices a, a + 1
                        for r, res in zip(results[a:b], fut.result(), strict=True):
                            r.sheet, r.mended, r.mend_s, r.trace_s = res
                        progress.update(2)
                        continue
                    results[a:b] = fut.result()
                    progress.update(sum(r.sheet is not None for r in results[a:b]))
                    for seam in (a, b):
                        if seam not in waiting:
                            continue
                        waiting[seam] -= 1
                        if not waiting[seam]:
                            solids = [results[k].solid for k in range(seam - 2, seam + 2)]
                            fut = pool.submit(_seam_task, seam, solids)
                            pending[fut] = (seam - 1, seam + 1, "seam")
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)  # a task failed: drop the rest
            raise
    for r in results:
        r.solid = None
    return results


def _solid_task(a: int, b: int) -> list[ImageResult]:
    return [observe_image(t, trace=False) for t in _TASKS[a:b]]


#: a worker's unpacked copy of what `run_bridged`'s second pass reads: (token, every
#: stack's solids as a (K, R, R) volume, the stacks' positions, their spacings, each
#: slice's bit-packed solid, each stack's `cross.nearest_slices`)
_BRIDGE: tuple | None = None


def _bridge_state(shared) -> tuple:
    """This process's `_BRIDGE` for ``shared`` = (token, bit-packed solids, groups,
    stacks, near, R), unpacked once per worker and pass (``stacks`` None: nothing to
    bridge, the solids as they are)."""
    global _BRIDGE
    token, solids, groups, stacks, near, R = shared
    if stacks is None:
        _BRIDGE = (token, None, None, None, solids, None)
    elif _BRIDGE is None or _BRIDGE[0] != token:
        vols = []
        for start, count in groups:
            vol = np.zeros((count, R, R), bool)
            for k in range(count):
                _unpack(solids[start + k], R, out=vol[k])
            vols.append(vol)
        positions, spacings = [p for p, _ in stacks], [sp for _, sp in stacks]
        _BRIDGE = (token, vols, positions, spacings, solids, near)
    return _BRIDGE


def _bridged_solid(j: int, a: int, k: int):
    """Slice ``k`` of stack ``a`` (task ``j``): its bit-packed solid once bridged across
    the stacks (`cross.bridge_slice`), or as solidified where nothing was bridged."""
    from . import cross

    _, vols, positions, spacings, solids, near = _BRIDGE
    packed = solids[j]
    if packed is None or vols is None:
        return packed
    params = _TASKS[j].params
    R = params.raster
    reach = float(params.cross_px)
    _, (h, w), (i0, j0) = packed
    g = int(np.ceil(reach)) + 2  # a candidate crossing the frame holds a pixel beyond reach
    box = (max(i0 - g, 0), min(i0 + h + g, R), max(j0 - g, 0), min(j0 + w + g, R))
    own = vols[a][k][box[0] : box[1], box[2] : box[3]]
    others = cross.others_agree(vols, positions, spacings, R, a, k, box=box, near=near)
    new = cross.bridge_slice(own, others, reach)
    if new is None:
        return packed
    return (np.packbits(new), new.shape, (box[0], box[2]))


def _bridge_task(a: int, b: int, lo: int, hi: int, stack: int, shared):
    """Slices ``a .. b - 1`` of the stack ``stack`` (tasks ``lo .. hi - 1``): bridged, then
    mended from their (bridged) neighbours and traced: `mend_slice`'s tuples, each
    with whether the slice was bridged and the seconds that took (the slices just
    outside the run, bridged here for the mending, count with the run's ends).
    ``shared``: see `_bridge_state`."""
    before = _bridge_state(shared)[4]
    solids, took = {}, {}
    for j in range(max(a - 1, lo), min(b + 1, hi)):
        t0 = time.perf_counter()
        solids[j] = _bridged_solid(j, stack, j - lo)
        own = min(max(j, a), b - 1)  # the run's slice this one's time counts with
        took[own] = took.get(own, 0.0) + time.perf_counter() - t0
    out = []
    for j in range(a, b):
        res = mend_slice(_TASKS[j], solids.get(j - 1), solids[j], solids.get(j + 1))
        out.append((*res, solids[j] is not before[j], took.get(j, 0.0)))
    return out


def run_bridged(tasks, workers: int, progress: Progress, groups, stacks):
    """`run_images` in two passes: the compartments opened across each whole stack
    (`carve_stack`), and with ``stacks`` the slices bridged across the stacks
    (`cross.bridge_slice`; None: not bridged).

    Two passes over one process pool: every image is solidified (the
    views traced as well); then, with every stack's solids at hand, each slice's
    compartments open (`Params.holes`), it is bridged where the other two stacks
    agree, mended from its bridged neighbours and traced, a run of neighbouring
    slices per task (the two slices around a run are bridged by both tasks that
    need them: the same pure function of the solids).  A result's ``bridged``
    says whether the slice gained pixels.  The same results for any number of
    workers.
    """
    global _BRIDGE, _TASKS
    n = len(tasks)
    # the runs of `run_images` (largest first), each with its stack's index for pass 2
    stack_of = {start: s for s, (start, _) in enumerate(groups)}
    chunks = _chunks(tasks, groups, workers)
    runs = [(a, b, st[0], st[1], stack_of[st[0]]) for a, b, st in chunks if st is not None]

    def each(pool, jobs):
        """[fn(*args) for fn, args in jobs], all submitted before any is awaited."""
        if pool is None:
            return [fn(*args) for fn, args in jobs]
        futs = [pool.submit(fn, *args) for fn, args in jobs]
        try:
            return [f.result() for f in futs]
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)  # a task failed: drop the rest
            raise

    results: list = [None] * n
    _TASKS = tasks  # (this process: workers = 1, or no fork)
    pool = _pool(workers, tasks) if workers > 1 else None
    from .cross import nearest_slices

    try:
        jobs = [(_solid_task, (a, b)) if st else (_chunk_task, (a, b, None)) for a, b, st in chunks]
        for (a, b, _), res in zip(chunks, each(pool, jobs), strict=True):
            results[a:b] = res
        progress.update(sum(st is None for *_, st in chunks))
        for start, count in groups:  # compartments, decided across each whole stack
            carve_stack(results, start, start + count, tasks)
        # the second pass reads every slice's solid: the bit-packed crops travel with
        # each task (a few hundred KiB) and each worker unpacks them once
        R = tasks[0].params.raster
        near = [nearest_slices(p, sp, R) for p, sp in stacks] if stacks is not None else None
        token = (os.getpid(), time.perf_counter_ns())
        stk = list(stacks) if stacks is not None else None
        shared = (token, [r.solid for r in results], list(groups), stk, near, R)
        second = each(pool, [(_bridge_task, (*job, shared)) for job in runs])
    finally:
        _BRIDGE = None
        if pool is not None:
            pool.shutdown()
    for (a, b, *_), res in zip(runs, second, strict=True):
        for r, (sheet, mended, mend_s, trace_s, bridged, bridge_s) in zip(
            results[a:b], res, strict=True
        ):
            r.sheet, r.mended, r.mend_s, r.trace_s = sheet, mended, mend_s, trace_s
            r.bridged, r.bridge_s = bridged, bridge_s
        progress.update(b - a)
    for r in results:
        r.solid = None
    return results


def observe_cloud(
    points: np.ndarray,
    params: Params | None = None,
    *,
    progress: Progress | None = None,
    timings: Timings | None = None,
    workers: int | None = None,
) -> tuple[Model, np.ndarray]:
    """Observe a point cloud (SPEC 6): (model, the points the outlier filter kept).

    The model's consensus is ``params.consensus`` as given ("auto" is left
    for `neusoga_warp.pipeline.resolve_consensus`, which needs the kept points).

    Parameters
    ----------
    points : (n, 3) float
        The cloud, any units; no normals needed.
    params : Params
        SPEC parameters (defaults when None).
    progress : Progress, optional
        Advanced once per image.
    timings : Timings, optional
        Receives the seconds of every stage.
    workers : int, optional
        Worker processes for the per-image work (default `default_workers`;
        1 runs everything in this process).
    """
    params = (params or Params()).validate()
    points = validate_points(points)
    n_input = len(points)
    with stage(timings, "outliers"):
        drop = outlier_mask(points, k=params.outlier_k, ratio=params.outlier_ratio)
    if drop.any():
        points = validate_points(points[~drop], "point cloud without its outliers")
    workers = default_workers() if workers is None else max(1, int(workers))
    slices_auto = None
    if params.slices == 0:  # auto: from the number of points kept (model.auto_slices)
        from dataclasses import replace

        from ..model import auto_slices

        params = replace(params, slices=auto_slices(len(points)))
        slices_auto = {"n_points": len(points), "slices": params.slices}
    with stage(timings, "normalize"):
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
    # views (SPEC 6.3): every point in each plane
    # the view along axis a and the slices along axis a share one plane: the
    # flat pixel index of every point in it is computed once
    plane_pix = []
    axis_pix = {}  # each axis's pixel indices, computed once for its two planes
    for a in range(3):
        with stage(timings, f"view {VIEW_NAMES[a]}: rasterize"):
            u, v = PLANE_AXES[a]
            for k in (u, v):
                if k not in axis_pix:
                    axis_pix[k] = pixel_index(q[:, k], R)
            pix = axis_pix[u] * R + axis_pix[v]
            plane_pix.append(pix)
            mask = raster_counts(pix, R) >= params.min_points_px
            # a view is a silhouette (Phase I, an upper bound): its ring goes
            # through the outermost points near it (most of its points lie inside);
            # past the fit's cap only the even subsample it would read (the same points)
            vp = None
            if params.fit == "points":
                sel = even_subsample(len(q), fit_cap(R, view=True))
                vp = np.empty((len(sel), 2), np.float32)
                vp[:, 0], vp[:, 1] = q[sel, u], q[sel, v]
            tasks.append(image_task(mask, params, points=vp))
            stage_of.append(f"view {VIEW_NAMES[a]}")
    del axis_pix
    # slices: one sort per axis (the three side by side), slabs are contiguous ranges of it
    fit = params.fit == "points"
    slab_cap = fit_cap(R)  # the most points a slice's fit reads (`fit.fit_cap`)
    with stage(timings, "slices: sort"):
        layouts = slab_layouts(
            q, slices=params.slices, gamma=params.gamma, R=R, threads=min(workers, 2)
        )
    borrowed = [None, None, None]
    n_lent = [0, 0, 0]  # points lent to slices besides their own slabs', per axis
    from . import cross, tangent

    lending = params.borrow_spacings > 0 and len(q) <= tangent.TANGENT_MAX_POINTS
    if lending:
        with stage(timings, "slices: borrow along the tangent planes"):
            normals, planar, turn = tangent.local_normals(q, threads=min(workers, 2), turn=True)
            borrowed = [
                tangent.borrowed_pixels(
                    lay, q, normals, planar, R, params.borrow_spacings, turn=turn
                )
                for lay in layouts
            ]
            del normals, planar, turn

    for a in range(3):
        with stage(timings, f"slices {AXIS_NAMES[a]}: rasterize"):
            lay = layouts[a]
            pix = plane_pix[a][lay.order]
            plane_pix[a] = None
            # the slab's own points travel with its task: (u, v, w - alpha), float32
            # (wider than the slab, FIT_SLAB_SPACINGS: the fit's line in w reads the
            # section at alpha from the neighbouring slabs' points too, so the
            # rings of neighbouring slices share points and do not jitter)
            if fit:
                # (u, v) in float32 and w, in the axis order (one gather each)
                ws = lay.sorted_w
                uvc = list(PLANE_AXES[a])
                hw = max(lay.half_width, FIT_SLAB_SPACINGS * lay.spacing)
                f0 = np.searchsorted(ws, lay.positions - hw, side="left")
                f1 = np.searchsorted(ws, lay.positions + hw, side="right")
                # a cloud whose slabs exceed the fit's cap (~10^5 points and more)
                # gathers each slab's subsample straight from q; else (u, v) of all
                # points once
                uv32 = None
                if (f1 - f0).max(initial=0) <= slab_cap:
                    uv32 = np.empty((len(q), 2), np.float32)
                    uv32[:, 0], uv32[:, 1] = q[lay.order, uvc[0]], q[lay.order, uvc[1]]
            for k, ((i0, i1), alpha) in enumerate(zip(lay.bounds, lay.positions, strict=True)):
                counts[a].append(int(i1 - i0))
                sp = None
                if fit and i1 > i0:
                    # the even subsample fit_rings would take of a slab over its cap (the
                    # same points in the same order), gathered here instead of all of them
                    m = f1[k] - f0[k]
                    sel = f0[k] + even_subsample(m, slab_cap)
                    sp = np.empty((len(sel), 3), np.float32)
                    if uv32 is not None:
                        sp[:, :2] = uv32[sel]
                    else:
                        rows = lay.order[sel]
                        sp[:, 0], sp[:, 1] = q[rows, uvc[0]], q[rows, uvc[1]]
                    sp[:, 2] = ws[sel] - alpha
                if i1 == i0:
                    tasks.append(ImageTask(None, (0, 0), params, is_slice=True))
                else:
                    own = pix[i0:i1]
                    if borrowed[a] is not None and len(borrowed[a][k]):
                        n_lent[a] += len(borrowed[a][k])
                        own = np.concatenate((own, borrowed[a][k]))
                    mask = raster_counts(own, R) >= params.min_points_px
                    tasks.append(image_task(mask, params, sp, is_slice=True))
                stage_of.append(f"slices {AXIS_NAMES[a]}")
            del pix
            borrowed[a] = None
            lay.order = lay.sorted_w = None  # only the positions are needed from here on
            if fit:
                del ws, uv32
    progress.total = len(tasks)
    # slices are traced once mended from their neighbours (`mend_slice`, in the pool)
    mending = params.mend_px > 0
    groups, start = [], 3
    for lay in layouts:
        groups.append((start, len(lay.positions)))
        start += len(lay.positions)
    t0 = time.perf_counter()
    # slices bridged across the stacks (observe.cross): sparse clouds only
    bridging = params.cross_px > 0 and len(q) <= cross.CROSS_MAX_POINTS
    stack_at = [(np.asarray(lay.positions), float(lay.spacing)) for lay in layouts]
    results = run_images(tasks, workers, progress, groups, stack_at if bridging else None)
    if params.holes == "compartments" and not bridging:
        # (bridged: opened in `run_bridged`.)  The one-pass route traced the slices
        # as nested; where a stack has compartments to open, observe again in two
        # passes, which open them across each whole stack
        if any(carve_stack(results, s0, s0 + c, tasks, apply=False) for s0, c in groups):
            # the bar goes on over the second observation (half done at its start)
            progress.total += len(tasks)
            progress.desc = f"{progress.desc} (compartments)".strip()
            results = run_images(tasks, workers, progress, groups, None, two_pass=True)
    wall = time.perf_counter() - t0
    progress.close()
    if timings is not None:
        for r, st in zip(results, stage_of, strict=True):
            timings.add_worker(f"{st}: solidify", r.solidify_s)
            timings.add_worker(f"{st}: trace+simplify", r.trace_s)
            if st.startswith("slices") and mending:
                timings.add_worker(f"{st}: mend", r.mend_s)
            if st.startswith("slices") and bridging:
                timings.add_worker(f"{st}: bridge", r.bridge_s)
        timings.workers = workers
        timings.add("solidify+trace+mend (pool)", wall)
    views = [r.sheet for r in results[:3]]
    view_r = [r.radius for r in results[:3]]
    stacks, radii, n_mended, n_bridged, n_opened = [], [], [], [], []
    k = 3
    for lay in layouts:
        K = len(lay.positions)
        part = results[k : k + K]
        k += K
        sheets = [r.sheet for r in part]
        if mending:
            n_mended.append(sum(r.mended for r in part))
        n_bridged.append(sum(r.bridged for r in part))
        n_opened.append(sum(r.opened for r in part))
        stacks.append(
            Stack(
                axis=lay.axis,
                positions=lay.positions,
                spacing=lay.spacing,
                sheets=sheets,
            )
        )
        radii.append([r.radius for r in part])
    meta = {
        "generator": f"neusoga-warp {__version__}",
        "n_points": n_input,
        "outliers_dropped": int(drop.sum()),
        # column by column: a reduction along axis 0 of an (n, 3) array is ~3x slower
        "bounds_min": [float(points[:, k].min()) for k in range(3)],
        "bounds_max": [float(points[:, k].max()) for k in range(3)],
        "closing_radius_px": {"views": view_r, **{AXIS_NAMES[a]: radii[a] for a in range(3)}},
        "slice_point_counts": {AXIS_NAMES[a]: counts[a] for a in range(3)},
    }
    if slices_auto is not None:
        meta["slices_auto"] = slices_auto
    if mending:
        meta["slices_mended"] = {AXIS_NAMES[a]: n_mended[a] for a in range(3)}
    if bridging:
        meta["slices_bridged"] = {AXIS_NAMES[a]: n_bridged[a] for a in range(3)}
    if params.holes == "compartments":
        meta["slices_compartments"] = {AXIS_NAMES[a]: n_opened[a] for a in range(3)}
    if lending:
        meta["points_borrowed"] = {AXIS_NAMES[a]: n_lent[a] for a in range(3)}
    if params.delta_px == 0:  # auto: from the slices just observed (fit.auto_delta_px)
        from dataclasses import replace

        from .fit import auto_delta_px

        with stage(timings, "delta auto"):
            thin = np.sum([r.thin for r in results[3:] if r.thin is not None], axis=0)
            d, why = auto_delta_px(stacks, params.pixel, thin_share=_share(thin))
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


def _share(area_thin) -> float:
    """thin / area of summed (area, thin) pairs; 0 for none."""
    a = np.asarray(area_thin, dtype=np.float64).reshape(-1)
    return float(a[1] / a[0]) if a.size == 2 and a[0] > 0 else 0.0


def mend_stack(solids: list, params: Params, pts: list | None = None) -> dict[int, Sheet]:
    """New sheets for the slices `mend_between` changes: {slice index: Sheet}.

    ``solids``: per slice ``(np.packbits(crop), crop.shape, (i0, j0))`` of its
    solid area, or None for an empty slice.  Each slice is compared with its
    two neighbours as observed (a mended slice does not mend the next).
    ``pts``: per slice the points its rings are fitted to (`trace_rings`), or None.
    (The pipeline does this inside the pool, `mend_slice`, tracing each slice once.)
    """
    out = {}
    for i in range(1, len(solids) - 1):
        if solids[i - 1] is None or solids[i + 1] is None:
            continue
        R = params.raster
        cur = _unpack(solids[i], R) if solids[i] is not None else np.zeros((R, R), bool)
        if (
            mend_between(_unpack(solids[i - 1], R), cur, _unpack(solids[i + 1], R), params.mend_px)
            is None
        ):
            continue
        task = ImageTask(None, (0, 0), params, pts[i] if pts else None, is_slice=True)
        out[i] = mend_slice(task, solids[i - 1], solids[i], solids[i + 1])[0]
    return out
