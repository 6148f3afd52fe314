"""Would cubic B-spline control polygons make the model smaller than Douglas-Peucker's?

``PYTHONPATH=. python bench/spline_chains.py --mesh ../shared/data/bunny.ply --points 10000``
samples the mesh (seed 0), observes it in this process (default parameters)
and records every chain the ring fit hands to Douglas-Peucker
(`observe.fit.fit_rings`: the fitted curve between two corners, in pixels,
with that chain's tolerance).  For each chain it counts the control points
of:

* Douglas-Peucker's polygon (what the model stores: its vertices, the
  shared end counted once);
* the fewest-point clamped cubic B-spline within the same tolerance of
  every sample (`fewest_spline_points`: least squares on uniform knots,
  parameters corrected to the nearest curve point, the ends interpolated;
  more points until it fits, at most Douglas-Peucker's count, else that
  count).

A chain whose curve is smooth at the scale of its tolerance needs far fewer
spline than polygon points (a half circle of 100 px at 0.5 px: 5 against
16); a chain with detail at that scale does not.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _design(t: np.ndarray, n: int) -> np.ndarray:
    """(len(t), n) basis of the clamped cubic B-spline with n control points on [0, 1]."""
    from scipy.interpolate import BSpline

    inner = np.linspace(0.0, 1.0, n - 2)
    knots = np.concatenate(([0.0] * 3, inner, [1.0] * 3))
    return BSpline.design_matrix(np.clip(t, 0.0, 1.0 - 1e-9), knots, 3).toarray()


def spline_fits(chain: np.ndarray, n: int, tol: float, passes: int = 3) -> bool:
    """Whether a clamped cubic B-spline of ``n`` control points, ends interpolated,
    comes within ``tol`` of every sample of ``chain`` ((m, 2))."""
    from scipy.spatial import cKDTree

    d = np.hypot(*np.diff(chain, axis=0).T)
    t = np.concatenate(([0.0], np.cumsum(d))) / max(d.sum(), 1e-12)
    w = np.ones(len(chain))
    w[[0, -1]] = 1e3  # the ends (corners, or the ring's cut) stay where they are
    grid = np.linspace(0.0, 1.0 - 1e-9, 40 * n + 200)
    for _ in range(passes):
        B = _design(t, n)
        ctrl, *_ = np.linalg.lstsq(B * w[:, None], chain * w[:, None], rcond=None)
        curve = _design(grid, n) @ ctrl
        dist, near = cKDTree(curve).query(chain)
        t = grid[near]
    return bool(dist.max() <= tol)


def fewest_spline_points(chain: np.ndarray, tol: float, most: int) -> int:
    """Control points (the shared end counted once) of the fewest-point spline within
    ``tol`` of ``chain``; ``most`` when none with at most ``most`` fits."""
    if len(chain) < 6 or most <= 2:
        return most
    n = 4
    while n - 1 < most:
        if spline_fits(chain, n, tol):
            return n - 1
        n = max(n + 1, int(n * 1.12))
    return most


def main(argv=None) -> int:
    sys.path.insert(0, str(ROOT / "bench"))
    from quality import load_truths, make_points

    import neusoga_warp.observe.fit as fit
    from neusoga_warp.pipeline import build_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mesh", type=Path, required=True)
    ap.add_argument("--points", type=int, default=10000)
    args = ap.parse_args(argv)
    truth = load_truths([args.mesh.stem], args.mesh.parent)[args.mesh.stem][0]
    pts = make_points(truth, args.points, "clean")

    chains = []
    keep = fit.polygon_keep

    def recording(cs, tol):
        out = keep(cs, tol)
        tols = np.broadcast_to(np.asarray(tol, dtype=np.float64), (len(cs),))
        chains.extend(
            (np.array(c, dtype=np.float64), float(t), int(k.sum()))
            for c, t, k in zip(cs, tols, out, strict=True)
        )
        return out

    fit.polygon_keep = recording
    try:
        build_model(pts, workers=1, resolve=False)  # this process: the recorder sees every chain
    finally:
        fit.polygon_keep = keep
    dp = sp = more = 0
    for chain, tol, kept in chains:
        n_dp = kept - 1
        n_sp = fewest_spline_points(chain, tol, n_dp)
        dp, sp, more = dp + n_dp, sp + n_sp, more + (n_sp >= n_dp)
    tols = np.array([t for _, t, _ in chains])
    print(
        f"{args.mesh.name} at {args.points} points: {len(chains)} chains (median tolerance "
        f"{np.median(tols):.2f} px); Douglas-Peucker {dp:,} control points, cubic B-spline "
        f"{sp:,} ({sp / max(dp, 1):.2f}x); {more} chains need as many spline points or more"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
