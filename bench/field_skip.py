"""The skipping grid kernels against the plain ones, side by side in one process.

    PYTHONPATH=. python bench/field_skip.py --mesh bunny.ply --points 100000 \\
        --grids 256 --backends warp-cpu opencl --repeat 7

``skip=False`` runs the plain grid kernels (k_sheet_plane8 + k_grid_voxels8_*
on OpenCL, sheet_planes_kernel + grid_kernel on Warp CPU), ``skip=True`` the
ones that skip constant runs and cases (bit-identical results, checked here
once per configuration too).  Each round times every (backend, skip) pair
once and the write floor once (a fresh ``np.full`` and a fill of the touched
output), alternating, so a shared machine's load hits all alike; reported
are medians of wall and CPU (process) seconds, Mvox/s and the ratios to the
floors of the same rounds.  ``--model`` evaluates a saved model instead of
building one.  Results: a table on stdout, JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if __package__ in (None, ""):
    sys.path.insert(0, str(REPO))


def make(bid: str, skip: bool):
    if bid == "opencl":
        from neusoga_warp.backends.opencl_backend import OpenCLBackend

        return OpenCLBackend(skip=skip)
    if bid == "warp-cpu":
        from neusoga_warp.backends.warp_backend import WarpBackend

        return WarpBackend("cpu", skip=skip)
    raise SystemExit(f"field_skip: error: unknown backend {bid!r} (warp-cpu, opencl)")


def timed(fn):
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mesh", default="bunny.ply")
    ap.add_argument("--points", type=int, default=100000)
    ap.add_argument("--model", help="a saved model (JSON) instead of --mesh / --points")
    ap.add_argument("--grids", type=int, nargs="+", default=[256])
    ap.add_argument("--backends", nargs="+", default=["warp-cpu", "opencl"])
    ap.add_argument("--consensus", default="vote")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--no-check", action="store_true", help="skip the bitwise check")
    ap.add_argument("--json", dest="json_out")
    args = ap.parse_args(argv)

    import numpy as np

    from neusoga_warp.grid import GridSpec
    from neusoga_warp.model import Params, load_model

    if args.model:
        model, source = load_model(args.model), args.model
    else:
        from neusoga_warp.benchmark import sample_cloud
        from neusoga_warp.pipeline import build_model

        pts, _ = sample_cloud(args.mesh, args.points, seed=0)
        model = build_model(pts, Params(consensus="vote"), workers=1)
        source = f"{args.mesh}, {args.points} points"
    pairs = [(b, s) for b in args.backends for s in (False, True)]
    backends = {p: make(*p) for p in pairs}
    rows = []
    for g in args.grids:
        grid = GridSpec.cube(g)
        out = np.empty(grid.shape, np.float32)
        out.fill(0.0)
        for be in backends.values():  # warm-up: compile, plan, tables
            be.evaluate_grid(model, grid, consensus=args.consensus, out=out)
        same = {}
        if not args.no_check:
            for b in args.backends:
                a = backends[(b, False)].evaluate_grid(model, grid, consensus=args.consensus)
                c = backends[(b, True)].evaluate_grid(model, grid, consensus=args.consensus)
                same[b] = bool(np.array_equal(a.view(np.uint32), c.view(np.uint32)))
                del a, c
        times = {p: [] for p in pairs}
        fresh, fill = [], []
        for _ in range(args.repeat):
            fresh.append(timed(lambda g=grid: np.full(g.shape, 0.5, np.float32)))
            fill.append(timed(lambda o=out: o.fill(0.5)))
            for p, be in backends.items():
                times[p].append(
                    timed(
                        lambda be=be, g=grid, o=out: be.evaluate_grid(
                            model, g, consensus=args.consensus, out=o
                        )
                    )
                )
        f_fresh = statistics.median(t[0] for t in fresh)
        f_fill = statistics.median(t[0] for t in fill)
        for (b, s), ts in times.items():
            wall = statistics.median(t[0] for t in ts)
            cpu = statistics.median(t[1] for t in ts)
            rows.append(
                {
                    "grid": g,
                    "backend": b,
                    "skip": s,
                    "wall_s": wall,
                    "cpu_s": cpu,
                    "mvox_s": g**3 / wall / 1e6,
                    "x_fresh": wall / f_fresh,
                    "x_fill": wall / f_fill,
                    "floor_fresh_s": f_fresh,
                    "floor_fill_s": f_fill,
                    "bitwise_same": same.get(b),
                }
            )
    print(f"model: {source}; consensus {args.consensus}; {args.repeat} alternating rounds")
    print("| grid | backend | skip | median s | CPU s | Mvox/s | x np.full | x fill | same bits |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['grid']}^3 | {r['backend']} | {r['skip']} | {r['wall_s']:.4f} | "
            f"{r['cpu_s']:.4f} | {r['mvox_s']:.0f} | {r['x_fresh']:.1f} | {r['x_fill']:.1f} | "
            f"{r['bitwise_same']} |"
        )
    for g in args.grids:
        r = next(x for x in rows if x["grid"] == g)
        print(
            f"floor {g}^3: np.full {r['floor_fresh_s']:.4f} s "
            f"({g**3 / r['floor_fresh_s'] / 1e6:.0f} Mvox/s), fill {r['floor_fill_s']:.4f} s"
        )
    if args.json_out:
        Path(args.json_out).write_text(json.dumps({"source": source, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
