"""Benchmark the field backends side by side: NumPy reference, Warp CPU, Warp CUDA, OpenCL.

    python bench/bench_backends.py --grids 64 128 256 512 \\
        --backends numpy warp-cpu-1 warp-cpu opencl warp-cuda

Backend ids: ``numpy``; ``warp-cpu`` (all cores), ``warp-cpu-N`` (N threads),
``warp-cuda``; add ``-direct`` to a Warp id for the per-voxel fused kernel
without planes (``warp-cpu-direct``); ``opencl`` (the OpenCL backend, skipped
with the reason when absent).

A command line over part 1 of ``neusoga bench`` (`neusoga_warp.benchmark`:
`make_backends`, `run_backends`, `run_memmap`; the timing loop and the
memory sampler are `neusoga_warp.measure`), for several models in one run,
plus a chunked evaluation into a memory-mapped .npy and the cold kernel
compile time.  asv-like: model building, backend construction, kernel
compilation and one warm-up evaluation happen outside the timed region; each
timed run is a full ``evaluate_grid`` into a preallocated float32 volume (its
result is a host array, so the device is synchronised before the clock
stops).  Reported: the median of ``--repeat`` runs and their spread
(min-max), Mvoxel/s, the ratio to the NumPy reference measured in the same
run at the same size, the kernel compile / cache-load time, and the memory of
the evaluation (``eval_rss_mib``: growth of the Linux VmHWM, reset before each
configuration, plus the output volume; ``peak_rss_mib`` is the high-water mark
itself).

Models: built from shared meshes with ``neusoga_warp.pipeline.build_model``
(``--meshes``), else the fixture model ``tests/fixtures/model_synthetic.json``.
Results: a table on stdout and JSON in ``bench/results/``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
FIXTURE_MODEL = REPO / "tests" / "fixtures" / "model_synthetic.json"
if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(REPO))

#: 2: rows from `neusoga_warp.benchmark.run_backends` (``peak_rss_mib`` is the
#: high-water mark; the evaluation's memory, the old ``peak_rss_mib``, is ``eval_rss_mib``)
SCHEMA_VERSION = 2


def load_models(meshes: list[str], n_points: int):
    """[(name, Model, note)] from shared meshes, or the fixture model when none is named."""
    from neusoga_warp.benchmark import find_mesh, sample_cloud
    from neusoga_warp.model import Model, Params
    from neusoga_warp.pipeline import build_model

    models = []
    for m in meshes:
        path = find_mesh(m)
        t0 = time.perf_counter()
        pts, _ = sample_cloud(str(path), n_points, seed=0)
        model = build_model(pts, Params(consensus="vote"))  # timed mode: vote, as before
        note = f"{n_points} points, build {time.perf_counter() - t0:.1f} s"
        models.append((path.name, model, note))
    if not models:
        model = Model.from_dict(json.loads(FIXTURE_MODEL.read_text()), source="fixture")
        models.append(("model_synthetic", model, "fixture"))
    return models


def fmt(x, spec):
    return "-" if x is None else format(x, spec)


def print_table(rows, skipped, cold, numpy_max, memmap) -> None:
    print(
        "\n| model | grid | backend | median s | spread s | Mvoxel/s | x numpy | peak MiB |"
        " compile s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if r["status"] != "ok":
            print(f"| {r['model']} | {r['grid']}^3 | {r['backend']} | {r['status']} |||||| ")
            continue
        print(
            f"| {r['model']} | {r['grid']}^3 | {r['backend']} | {r['median_s']:.4f} | "
            f"{r['min_s']:.4f}-{r['max_s']:.4f} | {r['mvoxel_s']:.2f} | "
            f"{fmt(r.get('speedup_vs_numpy'), '.1f')} | {fmt(r['eval_rss_mib'], '.0f')} | "
            f"{fmt(r.get('compile_s'), '.2f')} |"
        )
    for bid, why in skipped.items():
        print(f"(skipped {bid}: {why})")
    if cold is not None:
        print(f"Warp kernel compile with an empty cache: {cold:.2f} s")
    print(f"NumPy reference not run above {numpy_max}^3.")
    if memmap is not None:
        print(
            f"{memmap['grid']}^3 into a memory-mapped .npy with {memmap['backend']}: "
            f"{memmap['seconds']:.1f} s ({memmap['mvoxel_s']:.1f} Mvoxel/s), {memmap['slabs']} "
            f"x-slabs (budget {memmap['budget_mib']:.0f} MiB); peak RSS "
            f"{fmt(memmap['peak_rss_mib'], '.0f')} MiB "
            f"(before: {fmt(memmap['rss_before_mib'], '.0f')}), "
            f"of which anonymous {fmt(memmap['peak_anon_rss_mib'], '.0f')} MiB "
            f"(before: {fmt(memmap['anon_rss_before_mib'], '.0f')}),"
            f" file-backed (the memmap) {fmt(memmap['peak_file_rss_mib'], '.0f')} MiB;"
            f" file {memmap['file_gib']:.2f} GiB"
        )


def main(argv=None):
    from neusoga_warp.benchmark import add_timing_arguments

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
    add_timing_arguments(ap, repeat=5, numpy_max=256)
    ap.add_argument(
        "--numpy-repeat", type=int, default=2, help="timed runs of the reference (no warm-up)"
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
    if args.repeat < 1 or args.numpy_repeat < 1 or args.warmup < 0:
        ap.error("--repeat and --numpy-repeat must be >= 1 and --warmup >= 0")

    from neusoga_warp.benchmark import (
        cold_compile_seconds,
        machine_info,
        make_backends,
        model_stats,
        run_backends,
        run_memmap,
    )

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    models = load_models(args.meshes, args.points)
    backends, skipped = make_backends(args.backends, log=log)
    rows = []
    for mname, model, note in models:
        stats = model_stats(model)
        print(
            f"\nmodel {mname} ({note}); slices {stats['slices']}, {stats['edges']} edges, "
            f"mean edges per bin {stats['mean_edges_per_bin']}; "
            f"consensus {args.consensus or model.params.consensus}",
            flush=True,
        )
        model_rows, _ = run_backends(
            model,
            backends,
            args.grids,
            consensus=args.consensus,
            repeat=args.repeat,
            warmup=args.warmup,
            numpy_repeat=args.numpy_repeat,
            numpy_warmup=0,
            numpy_max=args.numpy_max,
            extra={"model": mname, **{f"model_{k}": v for k, v in stats.items()}},
            log=lambda msg: print(msg, flush=True),
        )
        rows += model_rows

    cold = cold_compile_seconds() if args.cold_compile else None
    memmap = None
    warp_ids = [b for b in backends if b.startswith("warp-")]
    if args.memmap and warp_ids:
        mname, model, _ = models[0]
        memmap = {
            "model": mname,
            **run_memmap(
                backends[warp_ids[0]],
                warp_ids[0],
                model,
                args.memmap,
                consensus=args.consensus,
                folder=args.memmap_dir,
            ),
        }
    print_table(rows, skipped, cold, args.numpy_max, memmap)
    rows += [{"backend": bid, "status": f"unavailable: {why}"} for bid, why in skipped.items()]
    result = {
        "schema": SCHEMA_VERSION,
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
