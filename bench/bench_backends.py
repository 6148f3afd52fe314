"""Benchmark the field backends side by side: NumPy reference, Warp CPU, Warp CUDA, OpenCL.

    python bench/bench_backends.py --grids 64 128 256 512 \\
        --backends numpy warp-cpu-1 warp-cpu opencl warp-cuda

Backend ids: ``numpy``; ``warp-cpu`` (all cores), ``warp-cpu-N`` (N threads),
``warp-cuda``; add ``-direct`` to a Warp id for the per-voxel fused kernel
without planes (``warp-cpu-direct``); ``opencl`` (the OpenCL backend, skipped
with the reason when absent).

asv-like: model building, backend construction, kernel compilation and one
warm-up evaluation happen outside the timed region; each timed run is a full
``evaluate_grid`` into a preallocated float32 volume (its result is a host
array, so the device is synchronised before the clock stops).  Reported: the
median of ``--repeat`` runs and their spread (min-max), Mvoxel/s, the ratio
to the NumPy reference measured in the same run at the same size, the kernel
compile / cache-load time, and the peak resident memory of the evaluation
(Linux VmHWM, reset before each configuration; the output volume counts).

Models: built from shared meshes with ``neusoga_warp.pipeline.build_model``
(``--meshes``), else the fixture model ``tests/fixtures/model_synthetic.json``.
Results: a table on stdout and JSON in ``bench/results/``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
DATA = REPO.parent / "shared" / "data"
FIXTURE_MODEL = REPO / "tests" / "fixtures" / "model_synthetic.json"

from neusoga_warp.memstat import peak_rss_mib, reset_peak_rss, rss_mib, status_kib  # noqa: E402


# -- memory ----------------------------------------------------------------------
class RssSampler:
    """Peak anonymous / file-backed RSS seen by a background thread (memmap pages are file RSS)."""

    def __init__(self, period: float = 0.05):
        import threading

        self.period = period
        self.peak_anon = 0.0
        self.peak_file = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            a, f = status_kib("RssAnon"), status_kib("RssFile")
            if a is not None:
                self.peak_anon = max(self.peak_anon, a / 1024.0)
            if f is not None:
                self.peak_file = max(self.peak_file, f / 1024.0)
            self._stop.wait(self.period)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


# -- backends ----------------------------------------------------------------------
def make_backend(bid: str):
    """A backend for a bench id, or raise BackendUnavailable / ValueError."""
    from neusoga_warp.backends import get_backend

    if bid == "numpy":
        return get_backend("numpy")
    if bid == "opencl":
        return get_backend("opencl")
    if bid.startswith("warp-"):
        from neusoga_warp.backends.warp_backend import WarpBackend

        parts = bid.split("-")[1:]
        grid_path = "separable"
        if parts and parts[-1] == "direct":
            grid_path = "direct"
            parts = parts[:-1]
        if not parts or parts[0] not in ("cpu", "cuda"):
            raise ValueError(f"unknown bench backend {bid!r}")
        threads = int(parts[1]) if parts[0] == "cpu" and len(parts) > 1 else None
        return WarpBackend(parts[0], threads=threads, grid_path=grid_path)
    raise ValueError(f"unknown bench backend {bid!r}")


# -- models ------------------------------------------------------------------------
def load_models(meshes: list[str], n_points: int):
    """[(name, Model, note)] from shared meshes, or the fixture model if the pipeline is absent."""
    from neusoga_warp.model import Model, Params

    try:
        from neusoga_warp.io import sample_mesh
        from neusoga_warp.pipeline import build_model
    except ImportError as exc:
        note = f"neusoga_warp.pipeline not importable ({exc}); fixture model used"
        print(note, file=sys.stderr)
        meshes = []
    models = []
    for m in meshes:
        path = Path(m) if Path(m).exists() else DATA / m
        t0 = time.perf_counter()
        pts = sample_mesh(path, n_points, seed=0)
        model = build_model(pts, Params(consensus="vote"))  # timed mode: vote, as before
        note = f"{n_points} points, build {time.perf_counter() - t0:.1f} s"
        models.append((path.name, model, note))
    if not models:
        model = Model.from_dict(json.loads(FIXTURE_MODEL.read_text()), source="fixture")
        models.append(("model_synthetic", model, "fixture"))
    return models


def model_stats(model) -> dict:
    from neusoga_warp.backends.plan import pack_model

    pk = pack_model(model)
    return {
        "slices": [len(st.sheets) for st in model.stacks],
        "edges": len(pk.edges),
        "mean_edges_per_bin": round(pk.mean_edges_per_bin(), 3),
        "bin_width": pk.bin_width,
        "delta": pk.delta,
        "consensus": model.params.consensus,
    }


# -- timing ------------------------------------------------------------------------
def time_config(backend, model, grid_n: int, consensus: str, repeat: int, warmup: bool = True):
    import numpy as np

    from neusoga_warp.grid import GridSpec

    grid = GridSpec.cube(grid_n)
    out = np.empty(grid.shape, np.float32)
    out[...] = 0.0  # touch the pages outside the timed region
    reset_peak_rss()
    base = rss_mib()
    if warmup:
        backend.evaluate_grid(model, grid, consensus=consensus, out=out)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        backend.evaluate_grid(model, grid, consensus=consensus, out=out)
        times.append(time.perf_counter() - t0)
    peak = peak_rss_mib()
    return times, (None if base is None or peak is None else peak - base + out.nbytes / 2**20), out


def run_memmap(backend, bid, model_entry, g, consensus, folder):
    """One chunked evaluation of g^3 into np.lib.format.open_memmap; time and peak RSS."""
    import numpy as np

    from neusoga_warp.grid import GridSpec, default_max_memory

    name, model, _ = model_entry
    grid = GridSpec.cube(g)
    budget = default_max_memory()
    per_row = grid.shape[1] * grid.shape[2] * backend.working_bytes_per_voxel
    slabs = -(-grid.shape[0] // max(1, budget // per_row))
    with tempfile.TemporaryDirectory(dir=folder) as d:
        path = Path(d) / f"field_{g}.npy"
        out = np.lib.format.open_memmap(path, mode="w+", dtype=np.float32, shape=grid.shape)
        reset_peak_rss()
        base = rss_mib()
        base_anon = (status_kib("RssAnon") or 0) / 1024.0
        with RssSampler() as sampler:
            t0 = time.perf_counter()
            backend.evaluate_grid(model, grid, consensus=consensus, out=out)
            out.flush()
            sec = time.perf_counter() - t0
        peak = peak_rss_mib()
        size = path.stat().st_size
        sample = float(out[g // 2, g // 2, g // 2])
        del out
    return {
        "model": name,
        "grid": g,
        "backend": bid,
        "seconds": sec,
        "mvoxel_s": g**3 / sec / 1e6,
        "slabs": int(slabs),
        "budget_mib": budget / 2**20,
        "peak_rss_mib": peak,
        "rss_before_mib": base,
        "peak_anon_rss_mib": sampler.peak_anon,
        "anon_rss_before_mib": base_anon,
        "peak_file_rss_mib": sampler.peak_file,
        "file_gib": size / 2**30,
        "centre_value": sample,
    }


def cold_compile_seconds() -> float | None:
    """Kernel compile time of the Warp module with an empty cache (a subprocess)."""
    code = (
        "import numpy as np\n"
        "from neusoga_warp.backends.warp_backend import WarpBackend\n"
        "be = WarpBackend('cpu'); be.transition(np.zeros(2), 2); print(be.compile_seconds)\n"
    )
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, WARP_CACHE_PATH=d)
        r = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600
        )
    if r.returncode != 0:
        return None
    return float(r.stdout.strip().splitlines()[-1])


def machine_info() -> dict:
    """The same machine description as ``neusoga bench`` (CPU, cores, memory, GPUs, versions)."""
    from neusoga_warp.benchmark import machine_info as _machine_info

    return _machine_info()


def fmt(x, spec):
    return "-" if x is None else format(x, spec)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--grids", type=int, nargs="+", default=[64, 128, 256])
    ap.add_argument("--backends", nargs="+", default=["numpy", "warp-cpu-1", "warp-cpu", "opencl"])
    ap.add_argument(
        "--meshes",
        nargs="*",
        default=["bunny.ply", "torus.STL"],
        help="shared meshes (names in ../shared/data or paths); none: fixture model",
    )
    ap.add_argument("--points", type=int, default=100_000, help="points sampled per mesh")
    ap.add_argument("--consensus", default=None, help="hull | intersection | vote (model default)")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per configuration")
    ap.add_argument("--numpy-repeat", type=int, default=2, help="timed runs of the reference")
    ap.add_argument(
        "--numpy-max", type=int, default=256, help="skip the NumPy reference above this grid size"
    )
    ap.add_argument(
        "--cold-compile",
        action="store_true",
        help="also measure the Warp compile time with an empty kernel cache",
    )
    ap.add_argument(
        "--memmap",
        type=int,
        default=None,
        metavar="G",
        help="also evaluate G^3 once with the first Warp backend into a memory-mapped "
        ".npy (chunked in x-slabs within the default memory budget)",
    )
    ap.add_argument("--memmap-dir", type=Path, default=None, help="folder for that .npy (temp)")
    ap.add_argument("--out", type=Path, default=None, help="JSON file (default bench/results/...)")
    args = ap.parse_args(argv)

    import numpy as np

    from neusoga_warp.errors import BackendUnavailable
    from neusoga_warp.grid import GridSpec

    models = load_models(args.meshes, args.points)
    backends, skipped = {}, {}
    for bid in args.backends:
        try:
            backends[bid] = make_backend(bid)
        except (BackendUnavailable, ImportError, ValueError) as exc:
            skipped[bid] = str(exc)
            print(f"skipping {bid}: {exc}", file=sys.stderr)

    rows = []
    for mname, model, note in models:
        stats = model_stats(model)
        mode = args.consensus or model.params.consensus
        print(
            f"\nmodel {mname} ({note}); slices {stats['slices']}, {stats['edges']} edges, "
            f"mean edges per bin {stats['mean_edges_per_bin']}; consensus {mode}",
            flush=True,
        )
        for g in args.grids:
            ref_median = None
            ref_field = None
            for bid, be in backends.items():
                row = {
                    "model": mname,
                    "grid": g,
                    "backend": bid,
                    "label": be.label,
                    "consensus": mode,
                    **{f"model_{k}": v for k, v in stats.items()},
                }
                if bid == "numpy" and g > args.numpy_max:
                    row["status"] = f"skipped: reference not run above {args.numpy_max}^3"
                    rows.append(row)
                    continue
                t_setup = time.perf_counter()
                be.prepare(model)
                be.evaluate_grid(model, GridSpec.cube(8), consensus=mode)  # compiles on first use
                row["setup_s"] = time.perf_counter() - t_setup
                row["compile_s"] = getattr(be, "compile_seconds", None)
                rep = args.numpy_repeat if bid == "numpy" else args.repeat
                times, peak, out = time_config(be, model, g, mode, rep, warmup=bid != "numpy")
                med = statistics.median(times)
                row.update(
                    status="ok",
                    times_s=times,
                    median_s=med,
                    min_s=min(times),
                    max_s=max(times),
                    mvoxel_s=g**3 / med / 1e6,
                    peak_rss_mib=peak,
                    threads=getattr(be, "threads", None),
                )
                if bid == "numpy":
                    ref_median, ref_field = med, out.copy()
                elif ref_median is not None:
                    row["speedup_vs_numpy"] = ref_median / med
                    row["max_abs_diff_vs_numpy"] = float(np.max(np.abs(out - ref_field)))
                rows.append(row)
                print(
                    f"  {g:5d}^3 {bid:18s} median {med:9.4f} s  "
                    f"[{min(times):.4f}-{max(times):.4f}]"
                    f"  {row['mvoxel_s']:8.2f} Mvox/s  x{fmt(row.get('speedup_vs_numpy'), '.1f')}"
                    f"  peak {fmt(peak, '.0f')} MiB",
                    flush=True,
                )
    for bid, why in skipped.items():
        rows.append({"backend": bid, "status": f"unavailable: {why}"})

    cold = cold_compile_seconds() if args.cold_compile else None
    memmap = None
    if args.memmap:
        warp_ids = [b for b in backends if b.startswith("warp-")]
        if warp_ids:
            memmap = run_memmap(
                backends[warp_ids[0]],
                warp_ids[0],
                models[0],
                args.memmap,
                args.consensus,
                args.memmap_dir,
            )

    # -- table ------------------------------------------------------------------
    print(
        "\n| model | grid | backend | median s | spread s | Mvoxel/s | x numpy | peak MiB |"
        " compile s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "grid" not in r:
            continue
        if r["status"] != "ok":
            print(f"| {r['model']} | {r['grid']}^3 | {r['backend']} | {r['status']} |||||| ")
            continue
        print(
            f"| {r['model']} | {r['grid']}^3 | {r['backend']} | {r['median_s']:.4f} | "
            f"{r['min_s']:.4f}-{r['max_s']:.4f} | {r['mvoxel_s']:.2f} | "
            f"{fmt(r.get('speedup_vs_numpy'), '.1f')} | {fmt(r['peak_rss_mib'], '.0f')} | "
            f"{fmt(r.get('compile_s'), '.2f')} |"
        )
    for bid, why in skipped.items():
        print(f"(skipped {bid}: {why})")
    if cold is not None:
        print(f"Warp kernel compile with an empty cache: {cold:.2f} s")
    print(f"NumPy reference not run above {args.numpy_max}^3.")

    if memmap is not None:
        print(
            f"{memmap['grid']}^3 into a memory-mapped .npy with {memmap['backend']}: "
            f"{memmap['seconds']:.1f} s ({memmap['mvoxel_s']:.1f} Mvoxel/s), {memmap['slabs']} "
            f"x-slabs (budget {memmap['budget_mib']:.0f} MiB); peak RSS "
            f"{memmap['peak_rss_mib']:.0f} MiB (before: {memmap['rss_before_mib']:.0f}), "
            f"of which anonymous {memmap['peak_anon_rss_mib']:.0f} MiB "
            f"(before: {memmap['anon_rss_before_mib']:.0f}),"
            f" file-backed (the memmap) {memmap['peak_file_rss_mib']:.0f} MiB;"
            f" file {memmap['file_gib']:.2f} GiB"
        )
    result = {
        "machine": machine_info(),
        "argv": sys.argv,
        "cold_compile_s": cold,
        "memmap": memmap,
        "skipped": skipped,
        "rows": rows,
    }
    out_path = args.out or (HERE / "results" / f"bench_{time.strftime('%Y%m%d_%H%M%S')}.json")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(result, indent=1, default=float))
    print(f"wrote {out_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
