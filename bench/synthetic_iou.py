"""IoU of each consensus mode on the synthetic solids of tests/synthetic.py.

    python bench/synthetic_iou.py [--points 20000] [--grid 64] [--backend numpy]

Prints the markdown table quoted in the README ("Quality on synthetic solids").
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from synthetic import SHAPES

from neusoga_warp import reference as ref
from neusoga_warp.backends import get_backend
from neusoga_warp.grid import GridSpec
from neusoga_warp.metrics import mask_iou
from neusoga_warp.model import Params
from neusoga_warp.pipeline import build_model

MODES = ref.CONSENSUS_MODES


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--grid", type=int, default=64)
    ap.add_argument("--backend", default="numpy")
    args = ap.parse_args(argv)
    be = get_backend(args.backend)
    grid = GridSpec.cube(args.grid)
    print(f"{args.points} points, {args.grid}^3, backend {be.label}\n")
    print("| shape | " + " | ".join(MODES) + " | build s |")
    print("| --- |" + " --- |" * (len(MODES) + 1))
    for name in sorted(SHAPES):
        pts, inside = SHAPES[name](args.points, np.random.default_rng(1234))
        t0 = time.perf_counter()
        model = build_model(pts, Params(consensus="vote"))  # parts: every mode below
        tb = time.perf_counter() - t0
        parts = be.evaluate_grid(model, grid, parts=True)
        truth = inside(model.to_world(grid.points())).reshape(grid.shape)
        row = []
        for mode in MODES:
            F = ref.consensus_from_parts(parts, mode, model.params.eps)
            row.append(f"{mask_iou(F > 0.5, truth):.3f}")
        print(f"| {name} | " + " | ".join(row) + f" | {tb:.1f} |")


if __name__ == "__main__":
    main()
