"""The benchmark suite behind ``neusoga bench`` (and ``python -m bench`` in the repository).

Three parts, run in one process so their numbers are comparable:

1. **backends**: `Backend.evaluate_grid` for every backend/device present
   (NumPy reference, Warp CPU with 1 and all threads, OpenCL, Warp CUDA) at
   each grid size.  Model building, backend construction, kernel compilation
   and one warm-up evaluation happen outside the timed region; every timed
   run writes a preallocated float32 volume on the host (so a device is
   synchronised before the clock stops).
2. **end to end**: points sampled from a mesh -> watertight mesh at each
   (points, grid) pair, with the stage profile of `neusoga_warp.pipeline.reconstruct`
   (normalize, rasterize per view and axis, solidify + trace in the pool,
   field, marching cubes) plus export, and the peak resident memory.
3. **Open3D Poisson** (optional, ``pip install neusoga-warp[bench]``) on the
   same cloud: ``estimate_normals`` + ``orient_normals_consistent_tangent_plane(k)``
   + ``create_from_point_cloud_poisson(depth)``, each timed.

Every configuration runs ``warmup`` untimed and ``repeat`` timed times
(`neusoga_warp.measure.time_runs`); reported: the median, the spread
(min-max) and the peak RSS (`neusoga_warp.measure.PeakMemory`: Linux VmHWM
reset before the configuration, else a sampling thread; "delta" = peak minus
the RSS before it started).  Output: readable tables, a JSON document with
the machine (CPU, cores, memory, GPU, package versions), and optionally a PNG
chart (matplotlib).

``bench/bench_backends.py`` (several models, a memory-mapped 1024^3 run, the
cold compile time) is a command line over part 1: `make_backends`,
`run_backends`, `run_memmap`, `cold_compile_seconds` here.
"""

from __future__ import annotations

import functools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

from .measure import PeakMemory, machine_info, summarize, time_runs

__all__ = [
    "DEFAULT_BACKENDS",
    "SCHEMA_VERSION",
    "BenchConfig",
    "PeakMemory",
    "add_timing_arguments",
    "bench_id",
    "best_backend",
    "cold_compile_seconds",
    "machine_info",
    "main",
    "make_backend",
    "make_backends",
    "model_stats",
    "run_backends",
    "run_e2e",
    "run_memmap",
    "run_open3d",
    "run_suite",
    "summarize",
    "time_runs",
]

SCHEMA_VERSION = 1
#: bench backend ids: numpy | opencl | warp-cpu | warp-cpu-N (N threads) | warp-cuda,
#: a ``-direct`` suffix on a Warp id: the per-voxel fused kernel without planes
DEFAULT_BACKENDS = ("numpy", "warp-cpu-1", "warp-cpu", "opencl", "warp-cuda")
SHARED_DATA_CANDIDATES = ("shared/data", "../shared/data", "../../shared/data")


# -- helpers ----------------------------------------------------------------------
def find_mesh(name: str) -> Path:
    """A mesh path, or a name looked up in the shared data folder (repository layout)."""
    p = Path(name)
    if p.exists():
        return p
    roots = [Path.cwd(), *Path(__file__).resolve().parents]
    for root in roots:
        for sub in SHARED_DATA_CANDIDATES:
            q = root / sub / name
            if q.exists():
                return q
    from .errors import NeusogaError

    raise NeusogaError(f"mesh {name!r} not found (give a path; shared meshes live in shared/data)")


def sample_cloud(mesh: str, n: int, seed: int = 0) -> tuple:
    """(points, seconds) sampled from a mesh file; a built-in torus for ``mesh='torus:builtin'``."""
    import trimesh

    from .io import sample_mesh

    t0 = time.perf_counter()
    if mesh == "torus:builtin":
        src = trimesh.creation.torus(major_radius=1.0, minor_radius=0.35)
    else:
        src = find_mesh(mesh)
    pts = sample_mesh(src, n, seed=seed)
    return pts, time.perf_counter() - t0


# -- backends by bench id ------------------------------------------------------------
def parse_bench_id(bid: str) -> tuple[str, str | None, int | None, str]:
    """(backend name, device, threads, grid_path) of a bench id; ValueError when unknown."""
    if bid in ("numpy", "opencl"):
        return bid, None, None, "separable"
    parts = bid.split("-")
    if parts[0] == "warp":
        grid_path = "separable"
        if parts[-1] == "direct":
            grid_path, parts = "direct", parts[:-1]
        if len(parts) == 2 and parts[1] in ("cpu", "cuda"):
            return "warp", parts[1], None, grid_path
        if len(parts) == 3 and parts[1] == "cpu" and parts[2].isdigit() and int(parts[2]) > 0:
            return "warp", "cpu", int(parts[2]), grid_path
    raise ValueError(f"unknown bench backend {bid!r}; use one of {', '.join(DEFAULT_BACKENDS)}")


def make_backend(bid: str):
    """A backend for a bench id (raises BackendUnavailable / ImportError / ValueError).

    Plain ids go through `neusoga_warp.backends.get_backend`; a thread count
    or ``-direct`` are the documented options of the Warp backend's constructor.
    """
    from .backends import get_backend

    name, device, threads, grid_path = parse_bench_id(bid)
    if threads is None and grid_path == "separable":
        return get_backend(name, device)
    from .backends.warp_backend import WarpBackend

    return WarpBackend(device, threads=threads, grid_path=grid_path)


def make_backends(ids, log=None) -> tuple[dict, dict]:
    """({bench id: backend}, {bench id: why it is absent}) for the ids asked for."""
    from .errors import BackendUnavailable

    bes, skipped = {}, {}
    for bid in ids:
        try:
            bes[bid] = make_backend(bid)
        except (BackendUnavailable, ImportError, ValueError) as exc:
            skipped[bid] = str(exc).splitlines()[0]
            if log is not None:
                log(f"skipping {bid}: {skipped[bid]}")
    return bes, skipped


def bench_id(backend) -> str:
    """The bench id of a backend instance (``numpy``, ``opencl``, ``warp-cpu``, ``warp-cuda``)."""
    if backend.name in ("numpy", "opencl"):
        return backend.name
    return f"warp-{'cuda' if backend.device.startswith('cuda') else 'cpu'}"


def _backend_request(bid: str) -> tuple[str, str | None]:
    """(backend, device) for `reconstruct` from a bench id."""
    name, device, _, _ = parse_bench_id(bid)
    return name, device


def model_stats(model) -> dict:
    """Slices per stack, edges and mean edges per u-bin of the packed model."""
    from .backends.plan import pack_model

    pk = pack_model(model)
    return {
        "slices": [len(st.sheets) for st in model.stacks],
        "edges": len(pk.edges),
        "mean_edges_per_bin": round(pk.mean_edges_per_bin(), 3),
        "bin_width": pk.bin_width,
        "delta": pk.delta,
        "consensus": model.params.consensus,
    }


# -- 1. backends -------------------------------------------------------------------
def time_field(backend, model, g: int, *, consensus=None, repeat: int = 3, warmup: int = 1):
    """Time ``evaluate_grid`` of a g^3 grid; returns (row fields, the field volume).

    Untimed: ``prepare`` + an 8^3 evaluation (kernel compile or cache load),
    the preallocated and touched output volume, ``warmup`` evaluations.
    """
    import numpy as np

    from .grid import GridSpec

    t0 = time.perf_counter()
    backend.prepare(model)
    backend.evaluate_grid(model, GridSpec.cube(8), consensus=consensus)
    setup_s = time.perf_counter() - t0
    grid = GridSpec.cube(g)
    out = np.empty(grid.shape, np.float32)
    out[...] = 0.0  # touch the pages outside the timed region
    with PeakMemory() as mem:
        # the result is `out`, a host array: the device is synchronised before the clock stops
        runs = time_runs(
            lambda: backend.evaluate_grid(model, grid, consensus=consensus, out=out),
            repeat=repeat,
            warmup=warmup,
        )
    output_mib = out.nbytes / 2**20
    row = {
        "status": "ok",
        "setup_s": setup_s,
        "compile_s": getattr(backend, "compile_seconds", None),
        **summarize(runs.times),
        "mvoxel_s": g**3 / runs.median / 1e6,
        "peak_rss_mib": mem.peak_mib,
        "delta_rss_mib": mem.delta_mib,
        # growth during the evaluations plus the (pre-touched) output volume
        "eval_rss_mib": None if mem.delta_mib is None else mem.delta_mib + output_mib,
        "threads": getattr(backend, "threads", None),
    }
    return row, out


def write_floor(g: int, *, repeat: int = 5) -> dict:
    """The memory floor of a g^3 float32 field, in this process: seconds to fill the
    preallocated, touched volume (what `time_field` evaluates into) and to produce a
    fresh one (``np.full``); medians of ``repeat``."""
    import numpy as np

    out = np.empty((g, g, g), np.float32)
    out.fill(0.0)
    fill = time_runs(lambda: out.fill(0.5), repeat=repeat, warmup=1).median
    fresh = time_runs(lambda: np.full((g, g, g), 0.5, np.float32), repeat=repeat, warmup=1).median
    return {"floor_fill_s": fill, "floor_fresh_s": fresh}


def run_backends(
    model,
    backends,
    grids: list[int],
    *,
    consensus: str | None = None,
    repeat: int = 3,
    warmup: int = 1,
    numpy_repeat: int | None = None,
    numpy_warmup: int | None = None,
    numpy_max: int = 128,
    extra: dict | None = None,
    log=print,
) -> tuple[list[dict], dict]:
    """Time ``evaluate_grid`` per backend and grid size. Returns (rows, skipped).

    ``backends``: bench ids, or a ``{bench id: backend}`` dict from `make_backends`
    (reused across models).  The NumPy reference runs ``numpy_repeat`` /
    ``numpy_warmup`` times (default ``repeat`` / ``warmup``) up to ``numpy_max``^3;
    the other rows get the speed-up over it and the largest difference.
    ``extra``: fields copied into every row (model name, statistics).
    """
    import numpy as np

    if isinstance(backends, dict):
        bes, skipped = backends, {}
    else:
        bes, skipped = make_backends(backends)
    mode = consensus or model.params.consensus
    rows = []
    for g in grids:
        ref_med = ref_out = None
        floor = write_floor(g)  # measured beside the backends, in this process
        for bid, be in bes.items():
            row = {**(extra or {}), "backend": bid, "label": be.label, "grid": g, **floor}
            row["consensus"] = mode
            if bid == "numpy" and g > numpy_max:
                row["status"] = f"skipped above {numpy_max}^3 (reference; --numpy-max)"
                rows.append(row)
                continue
            ref = bid == "numpy"
            fields, out = time_field(
                be,
                model,
                g,
                consensus=mode,
                repeat=(numpy_repeat or repeat) if ref else repeat,
                warmup=(warmup if numpy_warmup is None else numpy_warmup) if ref else warmup,
            )
            row.update(fields)
            # how far from writing the same volume (the best any backend could do)
            row["x_floor_fill"] = row["median_s"] / floor["floor_fill_s"]
            row["x_floor_fresh"] = row["median_s"] / floor["floor_fresh_s"]
            if ref:
                ref_med, ref_out = row["median_s"], out
            elif ref_med is not None:
                row["speedup_vs_numpy"] = ref_med / row["median_s"]
                row["max_abs_diff_vs_numpy"] = float(np.max(np.abs(out - ref_out)))
            rows.append(row)
            log(
                f"  field {g:5d}^3 {bid:18s} {row['median_s']:9.4f} s "
                f"[{row['min_s']:.4f}-{row['max_s']:.4f}]  {row['mvoxel_s']:8.1f} Mvox/s"
                f"  x{_f(row.get('speedup_vs_numpy'), '.1f')}"
                f"  {row['x_floor_fill']:.1f}x the write floor"
                f"  peak {_f(row['eval_rss_mib'], '.0f')} MiB"
            )
            del out
    return rows, skipped


def best_backend(rows: list[dict]) -> str | None:
    """The fastest backend at the largest grid the backends ran (numpy only if alone)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return None
    non_ref = [r for r in ok if r["backend"] != "numpy"] or ok
    g = max(r["grid"] for r in non_ref)
    return min((r for r in non_ref if r["grid"] == g), key=lambda r: r["median_s"])["backend"]


def run_memmap(backend, bid: str, model, g: int, *, consensus=None, folder=None) -> dict:
    """One chunked evaluation of g^3 into ``np.lib.format.open_memmap``: time and peak RSS."""
    import numpy as np

    from .grid import GridSpec, default_max_memory

    grid = GridSpec.cube(g)
    budget = default_max_memory()
    per_row = grid.shape[1] * grid.shape[2] * backend.working_bytes_per_voxel
    slabs = -(-grid.shape[0] // max(1, budget // per_row))
    with tempfile.TemporaryDirectory(dir=folder) as d:
        path = Path(d) / f"field_{g}.npy"
        out = np.lib.format.open_memmap(path, mode="w+", dtype=np.float32, shape=grid.shape)

        def evaluate(target):
            backend.evaluate_grid(model, grid, consensus=consensus, out=target)
            target.flush()  # the pages reach the file inside the timed region

        with PeakMemory(0.05, split=True) as mem:
            runs = time_runs(functools.partial(evaluate, out), repeat=1)
        sec = runs.times[0]
        size = path.stat().st_size
        sample = float(out[g // 2, g // 2, g // 2])
        del out
    return {
        "grid": g,
        "backend": bid,
        "seconds": sec,
        "mvoxel_s": g**3 / sec / 1e6,
        "slabs": int(slabs),
        "budget_mib": budget / 2**20,
        "peak_rss_mib": mem.peak_mib,
        "rss_before_mib": mem.base_mib,
        "peak_anon_rss_mib": mem.peak_anon_mib,
        "anon_rss_before_mib": mem.anon_before_mib,
        "peak_file_rss_mib": mem.peak_file_mib,
        "file_gib": size / 2**30,
        "centre_value": sample,
    }


def cold_compile_seconds() -> float | None:
    """Kernel compile time of the Warp module with an empty cache (a subprocess)."""
    code = (
        "import numpy as np\n"
        "from neusoga_warp.backends import get_backend\n"
        "be = get_backend('warp', 'cpu')\n"
        "be.transition(np.zeros(2), 2)\n"
        "print(be.compile_seconds)\n"
    )
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, WARP_CACHE_PATH=d)
        r = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600
        )
    if r.returncode != 0:
        return None
    return float(r.stdout.strip().splitlines()[-1])


# -- 2. end to end -------------------------------------------------------------------
def run_e2e(
    points,
    n_sample_s: float,
    grid: int,
    backend_id: str,
    *,
    repeat: int = 3,
    warmup: int = 1,
    workers: int | None = None,
    max_memory: int | None = None,
    mesh_method: str = "auto",
    log=print,
) -> dict:
    """Points -> exported watertight mesh, stage by stage; the median over ``repeat`` runs."""
    from .lifecycle import immediate
    from .mesh import export_mesh, mesh_stats
    from .pipeline import reconstruct

    backend, device = _backend_request(backend_id)
    stats = None
    with tempfile.TemporaryDirectory(prefix="neusoga-bench-") as tmp:

        def one_run():
            with PeakMemory() as mem:
                res = reconstruct(
                    points,
                    grid=grid,
                    backend=backend,
                    device=device,
                    max_memory=max_memory,
                    show_progress=False,
                    workers=workers,
                    mesh_method=mesh_method,
                )
                t1 = time.perf_counter()
                with immediate():  # a scratch file, not one of the command's outputs
                    export_mesh(  # the voxel as `neusoga reconstruct` passes it
                        res.mesh,
                        Path(tmp) / "mesh.ply",
                        voxel=res.model.scale * min(res.grid.spacing),
                    )
                res.timings.add("export", time.perf_counter() - t1)
            return res, mem

        def keep(run):
            nonlocal stats
            res, mem = run
            if stats is None:  # the mesh statistics, outside the timed region
                stats = mesh_stats(res.mesh)
                stats["backend"] = res.backend
            return {
                "stages": dict(res.timings.stages),
                "worker": dict(res.timings.worker),
                "workers": res.timings.workers,
                "stage_peak_rss_mib": dict(res.timings.peak_rss_mib),
                "peak_rss_mib": mem.peak_mib,
                "delta_rss_mib": mem.delta_mib,
                "children_peak_rss_mib": mem.children_peak_mib,
            }

        timed = time_runs(one_run, repeat=repeat, warmup=warmup, keep=keep)
    runs = timed.results
    stage_names = list(runs[0]["stages"])
    stages = {k: summarize([r["stages"].get(k, 0.0) for r in runs]) for k in stage_names}
    worker = {
        k: statistics.median([r["worker"].get(k, 0.0) for r in runs]) for k in runs[0]["worker"]
    }
    row = {
        "points": len(points),
        "grid": grid,
        "backend": backend_id,
        "sample_s": n_sample_s,
        **summarize(timed.times),
        "stages": stages,
        "worker_s": worker,
        "stage_peak_rss_mib": runs[-1]["stage_peak_rss_mib"],
        "peak_rss_mib": max((r["peak_rss_mib"] or 0) for r in runs),
        "delta_rss_mib": max((r["delta_rss_mib"] or 0) for r in runs),
        "children_peak_rss_mib": runs[-1]["children_peak_rss_mib"],
        "workers": [r["workers"] for r in runs],
        "mesh": stats,
    }
    log(
        f"  e2e {len(points):>9d} pts {grid:5d}^3 {stats['backend']:<12s} {row['median_s']:8.3f} s "
        f"[{row['min_s']:.3f}-{row['max_s']:.3f}]  peak {row['peak_rss_mib']:.0f} MiB  "
        f"watertight={stats['watertight']}"
    )
    return row


# -- 3. Open3D Poisson --------------------------------------------------------------
def open3d_status() -> str | None:
    """None when Open3D imports, else the reason and the install hint."""
    try:
        import open3d  # noqa: F401
    except ImportError as exc:
        return (
            f"Open3D not available ({exc}); pip install 'neusoga-warp[bench]' "
            "(Open3D wheels exist for Python < 3.13)"
        )
    return None


def run_open3d(
    points,
    depth: int,
    *,
    k_orient: int = 15,
    knn: int = 30,
    repeat: int = 3,
    warmup: int = 0,
    log=print,
) -> dict:
    """Open3D Poisson with its own normals: estimate + orient (k) + reconstruct (depth)."""
    import numpy as np
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    mesh_info = None

    def one_run():
        with PeakMemory() as mem:
            t0 = time.perf_counter()
            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points)))
            pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=knn))
            t1 = time.perf_counter()
            pcd.orient_normals_consistent_tangent_plane(k_orient)
            t2 = time.perf_counter()
            mesh, _dens = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
                pcd, depth=depth
            )
            t3 = time.perf_counter()
        stages = {"estimate_normals": t1 - t0, "orient_normals": t2 - t1, "poisson": t3 - t2}
        return stages, mem, mesh

    def keep(run):
        nonlocal mesh_info
        stages, mem, mesh = run
        if mesh_info is None:  # outside the timed region
            mesh_info = {
                "vertices": len(mesh.vertices),
                "triangles": len(mesh.triangles),
                "watertight": bool(mesh.is_watertight()),
            }
        return {**stages, "peak": mem.peak_mib, "delta": mem.delta_mib}

    timed = time_runs(one_run, repeat=repeat, warmup=warmup, keep=keep)
    runs = timed.results
    row = {
        "method": f"open3d-poisson-d{depth}",
        "points": len(points),
        "depth": depth,
        "k_orient": k_orient,
        "knn": knn,
        **summarize(timed.times),
        "stages": {
            k: summarize([r[k] for r in runs])
            for k in ("estimate_normals", "orient_normals", "poisson")
        },
        "peak_rss_mib": max((r["peak"] or 0) for r in runs),
        "delta_rss_mib": max((r["delta"] or 0) for r in runs),
        "mesh": mesh_info,
    }
    log(
        f"  open3d {len(points):>9d} pts depth {depth}: {row['median_s']:8.3f} s "
        f"[{row['min_s']:.3f}-{row['max_s']:.3f}] (normals "
        f"{row['stages']['estimate_normals']['median_s']:.2f} + orient "
        f"{row['stages']['orient_normals']['median_s']:.2f} + poisson "
        f"{row['stages']['poisson']['median_s']:.2f})  peak {row['peak_rss_mib']:.0f} MiB"
    )
    return row


# -- suite ---------------------------------------------------------------------------
@dataclass
class BenchConfig:
    mesh: str = "bunny.ply"
    points: list[int] = field(default_factory=lambda: [100_000])
    grids: list[int] = field(default_factory=lambda: [256])  # end to end
    backends: list[str] = field(default_factory=lambda: list(DEFAULT_BACKENDS))
    backend_grids: list[int] = field(default_factory=lambda: [64, 128, 256])
    e2e_backend: str = "best"  # a bench id, or "best" (fastest in part 1) / "auto"
    repeat: int = 3
    warmup: int = 1
    numpy_max: int = 128
    workers: int | None = None
    max_memory: int | None = None
    mesh_method: str = "auto"
    open3d: bool = True
    poisson_depths: list[int] = field(default_factory=lambda: [8, 9])
    o3d_k: int = 15
    o3d_knn: int = 30
    skip_backends: bool = False
    skip_e2e: bool = False
    seed: int = 0


def run_suite(cfg: BenchConfig, log=print) -> dict:
    """Run the three parts; returns the JSON-ready result."""
    from .model import Params
    from .pipeline import build_model

    result = {
        "schema": SCHEMA_VERSION,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "machine": machine_info(),
        "config": cfg.__dict__.copy(),
        "sampling": [],
        "backends": [],
        "backends_skipped": {},
        "e2e": [],
        "open3d": [],
        "open3d_status": None,
    }
    clouds = {}
    for n in sorted(set(cfg.points)):
        pts, ts = sample_cloud(cfg.mesh, n, cfg.seed)
        clouds[n] = (pts, ts)
        result["sampling"].append({"points": n, "seconds": ts})
        log(f"sampled {n} points from {cfg.mesh} in {ts:.2f} s")
    e2e_bid = cfg.e2e_backend
    if not cfg.skip_backends:
        n0 = min(clouds)
        # backends are timed on the vote field (a fixed mode, comparable across runs)
        model = build_model(clouds[n0][0], Params(consensus="vote"), workers=cfg.workers)
        log(f"backends (model from {n0} points):")
        rows, skipped = run_backends(
            model,
            cfg.backends,
            cfg.backend_grids,
            repeat=cfg.repeat,
            warmup=cfg.warmup,
            numpy_max=cfg.numpy_max,
            log=log,
        )
        result["backends"], result["backends_skipped"] = rows, skipped
        for bid, why in skipped.items():
            log(f"  (skipped {bid}: {why})")
        if e2e_bid == "best":
            e2e_bid = best_backend(rows) or "auto"
    if e2e_bid in ("best", "auto"):
        from .backends import get_backend

        e2e_bid = bench_id(get_backend("auto"))
    result["e2e_backend"] = e2e_bid
    if not cfg.skip_e2e:
        log(f"end to end ({e2e_bid}):")
        for _n, (pts, ts) in sorted(clouds.items()):
            for g in cfg.grids:
                result["e2e"].append(
                    run_e2e(
                        pts,
                        ts,
                        g,
                        e2e_bid,
                        repeat=cfg.repeat,
                        warmup=cfg.warmup,
                        workers=cfg.workers,
                        max_memory=cfg.max_memory,
                        mesh_method=cfg.mesh_method,
                        log=log,
                    )
                )
    if cfg.open3d:
        why = open3d_status()
        result["open3d_status"] = why or "ok"
        if why:
            log(f"open3d: {why}")
        else:
            log("open3d Poisson (normals estimated and oriented, timed):")
            for _n, (pts, _) in sorted(clouds.items()):
                for d in cfg.poisson_depths:
                    result["open3d"].append(
                        run_open3d(
                            pts,
                            d,
                            k_orient=cfg.o3d_k,
                            knn=cfg.o3d_knn,
                            repeat=cfg.repeat,
                            warmup=0,
                            log=log,
                        )
                    )
    result["comparison"] = compare(result)
    return result


def compare(result: dict) -> list[dict]:
    """NeuSOGA end to end vs Open3D Poisson on the same cloud: seconds and ratio."""
    out = []
    for e in result["e2e"]:
        for o in result["open3d"]:
            if o["points"] == e["points"]:
                out.append(
                    {
                        "points": e["points"],
                        "grid": e["grid"],
                        "neusoga_s": e["median_s"],
                        "open3d": o["method"],
                        "open3d_s": o["median_s"],
                        "speedup": o["median_s"] / e["median_s"],
                    }
                )
    return out


# -- output ----------------------------------------------------------------------------
def _f(x, spec=".3f"):
    return "-" if x is None else format(x, spec)


def format_tables(result: dict) -> str:
    m = result["machine"]
    lines = [
        f"machine: {m['cpu']}, {m['usable_cores']} cores, {m['memory_gib']} GiB "
        f"(available {m['available_gib']}), load {m['loadavg']}, "
        f"GPUs: {', '.join(g['name'] for g in m['gpus']) or 'none'}"
    ]
    if result["backends"]:
        lines += [
            "",
            "field evaluation (evaluate_grid)",
            f"{'grid':>6} {'backend':<12} {'median s':>10} {'spread s':>17} {'Mvox/s':>9} "
            f"{'x numpy':>8} {'x floor':>8} {'peak MiB':>9}",
        ]
        for r in result["backends"]:
            if r.get("status") != "ok":
                lines.append(f"{r['grid']:>5}^3 {r['backend']:<12} {r['status']}")
                continue
            lines.append(
                f"{r['grid']:>5}^3 {r['backend']:<12} {r['median_s']:>10.4f} "
                f"{r['min_s']:>8.4f}-{r['max_s']:<8.4f} {r['mvoxel_s']:>9.1f} "
                f"{_f(r.get('speedup_vs_numpy'), '.1f'):>8} {_f(r.get('x_floor_fill'), '.1f'):>8} "
                f"{_f(r['peak_rss_mib'], '.0f'):>9}"
            )
        floors = {r["grid"]: r for r in result["backends"] if "floor_fill_s" in r}
        for g, r in sorted(floors.items()):
            lines.append(
                f"  write floor {g}^3 (same process): fill the volume {r['floor_fill_s']:.4f} s "
                f"({g**3 / r['floor_fill_s'] / 1e6:.0f} Mvox/s), a fresh np.full "
                f"{r['floor_fresh_s']:.4f} s; 'x floor' = median / the fill"
            )
        for bid, why in result["backends_skipped"].items():
            lines.append(f"  skipped {bid}: {why}")
    for e in result["e2e"]:
        lines += [
            "",
            f"end to end: {e['points']} points, {e['grid']}^3, {e['mesh']['backend']} "
            f"-> {e['mesh']['faces']} faces, watertight={e['mesh']['watertight']}; "
            f"sampling {e['sample_s']:.2f} s (not included)",
            f"{'stage':<38}{'median s':>10}{'spread s':>18}{'peak MiB':>10}",
        ]
        for k, s in e["stages"].items():
            pk = e["stage_peak_rss_mib"].get(k)
            lines.append(
                f"{k:<38}{s['median_s']:>10.3f} {s['min_s']:>8.3f}-{s['max_s']:<8.3f}"
                f"{_f(pk, '.0f'):>10}"
            )
        lines.append(
            f"{'total':<38}{e['median_s']:>10.3f} {e['min_s']:>8.3f}-{e['max_s']:<8.3f}"
            f"{_f(e['peak_rss_mib'], '.0f'):>10}"
        )
        if e["worker_s"]:
            lines.append(
                "  inside the observation pool (s, summed over tasks): "
                + ", ".join(f"{k} {v:.2f}" for k, v in e["worker_s"].items())
            )
    if result["open3d"]:
        lines += [
            "",
            "Open3D Poisson (normals estimated + oriented, all timed)",
            f"{'points':>9} {'depth':>5} {'median s':>10} {'spread s':>17} {'normals':>8} "
            f"{'orient':>8} {'poisson':>8} {'peak MiB':>9} {'watertight':>10}",
        ]
        for o in result["open3d"]:
            st = o["stages"]
            lines.append(
                f"{o['points']:>9} {o['depth']:>5} {o['median_s']:>10.3f} "
                f"{o['min_s']:>8.3f}-{o['max_s']:<8.3f} "
                f"{st['estimate_normals']['median_s']:>8.3f} "
                f"{st['orient_normals']['median_s']:>8.3f} {st['poisson']['median_s']:>8.3f} "
                f"{_f(o['peak_rss_mib'], '.0f'):>9} {o['mesh']['watertight']!s:>10}"
            )
    elif result.get("open3d_status") not in (None, "ok"):
        lines += ["", f"Open3D: {result['open3d_status']}"]
    if result["comparison"]:
        lines += ["", "NeuSOGA end to end vs Open3D Poisson (same cloud, same run)"]
        for c in result["comparison"]:
            lines.append(
                f"  {c['points']} points: NeuSOGA {c['grid']}^3 {c['neusoga_s']:.3f} s, "
                f"{c['open3d']} {c['open3d_s']:.3f} s -> NeuSOGA x{c['speedup']:.2f} faster"
                if c["speedup"] >= 1
                else f"  {c['points']} points: NeuSOGA {c['grid']}^3 {c['neusoga_s']:.3f} s, "
                f"{c['open3d']} {c['open3d_s']:.3f} s -> NeuSOGA x{1 / c['speedup']:.2f} slower"
            )
    return "\n".join(lines)


def plot(result: dict, path) -> str | None:
    """Write a PNG chart; returns None, or a one-line hint when matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "--plot needs matplotlib: pip install 'neusoga-warp[bench]'"
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    ax = axes[0]
    by = {}
    for r in result["backends"]:
        if r.get("status") == "ok":
            by.setdefault(r["backend"], []).append((r["grid"], r["median_s"]))
    for bid, pts in by.items():
        g, t = zip(*sorted(pts), strict=True)
        ax.plot(g, t, "o-", label=bid)
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="grid G (G^3 voxels)",
        ylabel="seconds (median)",
        title="field evaluation",
    )
    if by:
        ax.legend()
    ax = axes[1]
    labels, bottoms = [], []
    for i, e in enumerate(result["e2e"]):
        labels.append(f"{e['points']:.0e} pts\n{e['grid']}^3")
        b = 0.0
        for k, s in e["stages"].items():
            ax.bar(i, s["median_s"], bottom=b, label=k if i == 0 else None)
            b += s["median_s"]
        bottoms.append(b)
    off = len(labels)
    for j, o in enumerate(result["open3d"]):
        b = 0.0
        for k, s in o["stages"].items():
            ax.bar(
                off + j,
                s["median_s"],
                bottom=b,
                hatch="//",
                label=f"open3d {k}" if j == 0 else None,
            )
            b += s["median_s"]
        labels.append(f"{o['points']:.0e} pts\nPoisson d{o['depth']}")
    ax.set_xticks(range(len(labels)), labels, fontsize=7)
    ax.set(ylabel="seconds (median)", title="end to end")
    if labels:
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    from .io import atomic_path

    try:
        with atomic_path(path) as tmp:  # staged, renamed when whole
            fig.savefig(tmp, dpi=120, format=Path(path).suffix.lstrip(".").lower() or "png")
    finally:
        plt.close(fig)
    return None


# -- command line -------------------------------------------------------------------------
def add_timing_arguments(p, *, repeat: int, numpy_max: int) -> None:
    """``--repeat``, ``--warmup``, ``--numpy-max`` (this suite and ``bench/bench_backends.py``)."""
    p.add_argument("--repeat", type=int, default=repeat, help="timed runs per configuration")
    p.add_argument("--warmup", type=int, default=1, help="untimed runs before them")
    p.add_argument(
        "--numpy-max", type=int, default=numpy_max, help="largest grid for the NumPy reference"
    )


def add_arguments(p) -> None:
    p.add_argument(
        "--mesh",
        default="bunny.ply",
        help="mesh to sample (path, a name in shared/data, or torus:builtin)",
    )
    p.add_argument("--points", type=int, nargs="+", default=[100_000], help="cloud sizes")
    p.add_argument("--grids", type=int, nargs="+", default=[256], help="end-to-end grid sizes")
    p.add_argument(
        "--backends",
        nargs="+",
        default=list(DEFAULT_BACKENDS),
        help="backend ids: numpy warp-cpu warp-cpu-N warp-cuda opencl",
    )
    p.add_argument(
        "--backend-grids",
        type=int,
        nargs="+",
        default=[64, 128, 256],
        help="grid sizes of the backend comparison",
    )
    p.add_argument(
        "--e2e-backend",
        default="best",
        help="backend id for the end-to-end run: best (fastest measured), auto, or an id",
    )
    add_timing_arguments(p, repeat=3, numpy_max=128)
    p.add_argument(
        "--workers", type=int, default=None, help="observation processes (default: cores)"
    )
    p.add_argument("--max-memory", default=None, help="chunking budget, e.g. 512M, 2G")
    p.add_argument("--mesh-method", default="auto", choices=["auto", "vtk", "skimage", "warp"])
    p.add_argument("--no-open3d", dest="open3d", action="store_false", help="skip Open3D Poisson")
    p.add_argument("--poisson-depths", type=int, nargs="+", default=[8, 9])
    p.add_argument(
        "--o3d-k", type=int, default=15, help="k of orient_normals_consistent_tangent_plane"
    )
    p.add_argument("--o3d-knn", type=int, default=30, help="neighbours of estimate_normals")
    p.add_argument("--skip-backends", action="store_true", help="no backend comparison")
    p.add_argument("--skip-e2e", action="store_true", help="no end-to-end runs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--json",
        dest="json_out",
        default=None,
        help="JSON output (default: neusoga-bench-<time>.json here)",
    )
    p.add_argument("--plot", default=None, help="also write a PNG chart here")
    p.add_argument("--quiet", "-q", action="store_true", help="tables only, no progress lines")


def config_from_args(args) -> BenchConfig:
    from .grid import parse_memory

    if args.repeat < 1 or args.warmup < 0:
        from .errors import NeusogaError

        raise NeusogaError("--repeat must be >= 1 and --warmup >= 0")
    # an unknown end-to-end backend id is a one-line error before any work, not a
    # traceback after the comparison (an unknown id in --backends is reported as
    # skipped, like an absent backend)
    if args.e2e_backend not in ("best", "auto"):
        try:
            parse_bench_id(args.e2e_backend)
        except ValueError as exc:
            from .errors import NeusogaError

            raise NeusogaError(f"--e2e-backend: {exc}") from None
    # every BenchConfig field is an option of the same name (add_arguments)
    values = {f.name: getattr(args, f.name) for f in fields(BenchConfig)}
    values["max_memory"] = parse_memory(args.max_memory) if args.max_memory else None
    return BenchConfig(**values)


def main_from_args(args) -> int:
    from .io import atomic_write_text

    cfg = config_from_args(args)

    def log(msg):
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    result = run_suite(cfg, log=log)
    print(format_tables(result))
    out = Path(args.json_out or f"neusoga-bench-{time.strftime('%Y%m%d-%H%M%S')}.json")
    atomic_write_text(out, json.dumps(result, indent=1, default=float))
    print(f"wrote {out}")
    if args.plot:
        hint = plot(result, args.plot)
        print(hint if hint else f"wrote {args.plot}")
    return 0


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(
        prog="neusoga bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(ap)
    from .errors import NeusogaError

    try:
        return main_from_args(ap.parse_args(argv))
    except NeusogaError as exc:
        print(f"neusoga bench: error: {exc}", file=sys.stderr)
        return 2
