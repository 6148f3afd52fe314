"""Throughput of ``neusoga batch`` (run_batch on a LocalCluster): 1 worker vs N workers.

    python bench/dist_batch.py --workers 1 2 --repeat 1 --sample 10000 \
        --out bench/results/dist_batch.json

The 17 development shapes: the 12 shared meshes (../shared/data) and the 5
synthetic solids of bench/quality.py (their marching-cubes truth meshes,
written to a temporary folder), each sampled with ``--sample`` points.
Worker counts alternate within each repeat (1, 2, 1, 2, ...) so both see
the same machine load.  Every run writes into a fresh output folder (no
resume).  Reported: shapes/minute from the first task submitted to the
last row (cluster start and the per-worker backend warm-up excluded, and
reported apart), median seconds per shape, and the ratio to 1 worker.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests"))


def dev_shapes(data_dir: Path, tmp: Path, synthetic: bool = True) -> list[Path]:
    shared = sorted(
        p
        for p in data_dir.iterdir()
        if p.suffix.lower() in {".off", ".obj", ".stl", ".ply", ".glb"}
    )
    if not synthetic:
        return shared
    from quality import SYNTHETIC, synthetic_truth

    out = []
    for name in SYNTHETIC:
        mesh, _ = synthetic_truth(name)
        p = tmp / f"{name}.ply"
        mesh.export(p)
        out.append(p)
    return shared + out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--sample", type=int, default=10000)
    ap.add_argument("--grid", type=int, default=256)
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--no-synthetic", action="store_true", help="only the shared meshes")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "dist_batch.json"))
    args = ap.parse_args(argv)

    from neusoga_warp.dist.batch import run_batch

    tmp = Path(tempfile.mkdtemp(prefix="neusoga-dist-bench-"))
    try:
        inputs = dev_shapes(Path(args.data), tmp, synthetic=not args.no_synthetic)
        runs = []
        for rep in range(args.repeat):
            for w in args.workers:
                out = tmp / f"out-{rep}-{w}"
                t0 = time.perf_counter()
                res = run_batch(
                    inputs, out, sample=args.sample, grid=args.grid, workers=w, progress=True
                )
                total = time.perf_counter() - t0
                s = res.summary
                runs.append(
                    {
                        "repeat": rep,
                        "workers": w,
                        "shapes": s["shapes"],
                        "ok": s["ok"],
                        "failed": s["failed"],
                        "watertight": s["watertight"],
                        "wall_seconds": s["wall_seconds"],
                        "startup_seconds": s["startup_seconds"],
                        "total_seconds": total,
                        "shapes_per_minute": s["shapes_per_minute"],
                        "median_seconds": s["median_seconds"],
                        "median_peak_mib": s["median_peak_mib"],
                        "failures": s["failures"],
                    }
                )
                print(res.table(), file=sys.stderr)
                shutil.rmtree(out, ignore_errors=True)
        by_w = {
            w: statistics.median(r["shapes_per_minute"] for r in runs if r["workers"] == w)
            for w in args.workers
        }
        base = by_w.get(1)
        print(f"\n{'workers':>8}{'shapes/min':>12}{'x 1 worker':>12}")
        for w, v in by_w.items():
            print(f"{w:>8}{v:>12.2f}{(v / base if base else float('nan')):>12.2f}")
        result = {
            "command": "python bench/dist_batch.py " + " ".join(argv or sys.argv[1:]),
            "shapes": [p.name for p in inputs],
            "machine": {
                "cores": len(os.sched_getaffinity(0)),
                "load_average_at_end": os.getloadavg(),
                "note": "shared with other jobs while measured",
            },
            "runs": runs,
            "median_shapes_per_minute": by_w,
            "speedup_vs_1": {w: (v / base if base else None) for w, v in by_w.items()},
        }
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.out}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
