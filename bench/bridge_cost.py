"""What bridging the slices across the stacks costs: observation with and without it.

    python bench/bridge_cost.py --mesh ../shared/data/bunny.ply --points 10000 --repeat 8

Observes the same cloud with ``cross_px`` at its default and at 0, alternating,
``--repeat`` times each in one process (after one warm-up of each), and prints
the median seconds of both and their difference: the second pass of the pool
(`neusoga_warp.observe.cloud.run_bridged`) and the bridging itself.  A cloud
of more than ``observe.cross.CROSS_MAX_POINTS`` points is not bridged (both
columns then observe the same way).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # (param_cost.py)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", required=True, help="a mesh to sample the cloud from")
    ap.add_argument("--points", type=int, default=10000)
    ap.add_argument("--repeat", type=int, default=8)
    ap.add_argument("--workers", type=int, default=None, help="pool workers (default: cores)")
    args = ap.parse_args(argv)

    from param_cost import alternate

    from neusoga_warp.io import load_points
    from neusoga_warp.model import Params
    from neusoga_warp.observe import observe_cloud

    pts = np.asarray(load_points(args.mesh, sample=args.points), np.float32)
    settings = {"bridged": Params(), "not bridged": Params(cross_px=0)}
    times, bridged = alternate(
        lambda p: observe_cloud(pts, p, workers=args.workers)[0].metadata.get("slices_bridged"),
        settings,
        args.repeat,
    )
    bridged = bridged["bridged"][-1]
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{args.mesh}, {len(pts)} points, slices bridged: {bridged}")
    for k, v in times.items():
        print(f"  observe, {k:<12} {med[k]:.3f} s  ({min(v):.3f}-{max(v):.3f}, {len(v)} runs)")
    print(f"  difference          {med['bridged'] - med['not bridged']:+.3f} s")


if __name__ == "__main__":
    main()
