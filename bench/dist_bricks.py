"""A bricked field streamed to Zarr on a LocalCluster, and (optionally) meshed brick by brick.

    python bench/dist_bricks.py --grid 1024 --brick 256 --workers 2 --mesh \
        --out bench/results/dist_bricks_1024.json

The model: a shared mesh (default bunny.ply) sampled with 10,000 points,
default parameters (consensus auto, chosen in this process).  Timed:
`evaluate_to_zarr` (every brick evaluated by a worker's best backend and
written, Zstd-compressed, into a temporary store renamed into place), from
the first task to the last write; cluster start is not timed.  Reported:
seconds, Mvoxel/s, bytes on disk, the peak resident memory of every worker
process during the run (VmHWM reset before it), free disk; with ``--mesh``
also `mesh_zarr` (bricks read from the store) seconds, faces, watertight.
A 2048^3 projection is printed from the measured grid (8x the voxels per
doubling; the time scales with voxels, the bytes at most with them).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=1024)
    ap.add_argument("--brick", type=int, default=256)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--mesh-input", default=str(ROOT.parent / "shared" / "data" / "bunny.ply"))
    ap.add_argument("--sample", type=int, default=10000)
    ap.add_argument("--dir", default="/tmp", help="where the store is written (and removed)")
    ap.add_argument("--mesh", action="store_true", help="also mesh the store brick by brick")
    ap.add_argument("--keep", action="store_true", help="keep the store")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)

    from neusoga_warp.dist.bricks import evaluate_to_zarr, mesh_zarr
    from neusoga_warp.dist.cluster import connect
    from neusoga_warp.grid import GridSpec
    from neusoga_warp.io import load_points
    from neusoga_warp.pipeline import build_model

    pts = load_points(args.mesh_input, sample=args.sample, seed=0)
    model = build_model(pts, workers=1)
    grid = GridSpec.cube(args.grid)
    store = Path(args.dir) / f"neusoga-bench-{args.grid}.zarr"
    result = {
        "command": "python bench/dist_bricks.py " + " ".join(argv or sys.argv[1:]),
        "model": f"{Path(args.mesh_input).name}, {args.sample} points, consensus "
        f"{model.params.consensus}",
        "grid": args.grid,
        "brick": args.brick,
        "workers": args.workers,
        "note": "2-core machine shared with other jobs while measured",
        "load_average_at_start": os.getloadavg(),
    }
    try:
        with connect(workers=args.workers, log=lambda m: print(m, file=sys.stderr)) as c:
            info = evaluate_to_zarr(model, grid, store, brick=args.brick, client=c)
            vox = grid.size
            result["evaluate"] = {
                **{k: info[k] for k in ("bricks", "seconds", "bytes", "backends")},
                "mvox_per_s": vox / info["seconds"] / 1e6,
                "raw_bytes": 4 * vox,
                "compression": 4 * vox / max(info["bytes"], 1),
                "peak_rss_mib_per_worker": info["peak_rss_mib"],
            }
            print(
                f"{args.grid}^3 in {info['bricks']} bricks of {args.brick}^3: "
                f"{info['seconds']:.1f} s ({vox / info['seconds'] / 1e6:.1f} Mvox/s), "
                f"{info['bytes'] / 2**20:.1f} MiB on disk (raw {4 * vox / 2**30:.1f} GiB), "
                f"peak RSS per worker {info['peak_rss_mib']} MiB, backends {info['backends']}"
            )
            if args.mesh:
                c.run(_reset_peak)
                t0 = time.perf_counter()
                mesh = mesh_zarr(store, client=c)
                dt = time.perf_counter() - t0
                peaks = sorted(v for v in c.run(_peak).values() if v is not None)
                result["mesh"] = {
                    "seconds": dt,
                    "faces": len(mesh.faces),
                    "vertices": len(mesh.vertices),
                    "watertight": bool(mesh.is_watertight),
                    "volume": float(mesh.volume),
                    "peak_rss_mib_per_worker": peaks,
                }
                print(
                    f"mesh: {dt:.1f} s, {len(mesh.faces)} faces, "
                    f"watertight={mesh.is_watertight}, peak RSS per worker {peaks} MiB"
                )
        du = shutil.disk_usage(args.dir)
        scale = (2048 / args.grid) ** 3
        ev = result["evaluate"]
        result["disk_free_bytes"] = du.free
        result["load_average_at_end"] = os.getloadavg()
        result["projection_2048"] = {
            "raw_bytes": 4 * 2048**3,
            "bytes_at_most": ev["bytes"] * scale,
            "seconds": ev["seconds"] * scale,
            "basis": f"measured {args.grid}^3 x {scale:g} voxels",
        }
        if args.grid != 2048:
            print(
                f"projected 2048^3: {ev['seconds'] * scale / 60:.1f} min, at most "
                f"{ev['bytes'] * scale / 2**30:.1f} GiB on disk (raw 32 GiB); "
                f"free here {du.free / 2**30:.0f} GiB"
            )
    finally:
        if not args.keep:
            shutil.rmtree(store, ignore_errors=True)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


def _reset_peak():
    from neusoga_warp.memstat import reset_peak_rss

    return reset_peak_rss()


def _peak():
    from neusoga_warp.memstat import peak_rss_mib

    return peak_rss_mib()


if __name__ == "__main__":
    raise SystemExit(main())
