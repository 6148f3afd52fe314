"""What a parameter costs end to end: the defaults against ``--param KEY=VALUE``, alternating.

    python bench/param_cost.py --mesh ../shared/data/bunny.ply --points 10000 100000 \\
        --param corner_deg=50 --repeat 6 [--json OUT.json]

For each cloud size: one warm-up of both settings, then ``--repeat`` rounds of
`neusoga_warp.pipeline.reconstruct` (points -> mesh at ``--grid``, the
defaults otherwise: ``auto`` consensus, the default backend), the two settings
one after the other in every round, in one process.  Prints the median,
spread and observation pool seconds of both and the difference of the
medians.  On a noisy machine only such side-by-side medians compare two
settings; a figure from another run does not.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

POOL = "solidify+trace+mend (pool)"


def param_overrides(items: list[str]) -> dict:
    """``KEY=VALUE`` strings -> {field: value}, each value of its `Params` field's type."""
    from dataclasses import fields

    from neusoga_warp.model import Params

    names = {f.name for f in fields(Params)}
    kw = {}
    for item in items:
        k, sep, v = item.partition("=")
        if not sep or k not in names:
            raise SystemExit(
                f"unknown parameter {item!r}: --param wants KEY=VALUE with a Params field as KEY"
            )
        d = getattr(Params(), k)
        kw[k] = None if v == "None" else (type(d)(v) if d is not None else int(v))
    return kw


def parse_params(items: list[str]):
    """``KEY=VALUE`` strings -> a validated `Params` (the defaults otherwise)."""
    from neusoga_warp.model import Params

    return Params(**param_overrides(items)).validate()


def alternate(run, settings: dict, repeat: int) -> tuple[dict, dict]:
    """``run(params)`` for every setting, one warm-up each, then ``repeat`` rounds of all of
    them in turn: ({name: seconds per round}, {name: what run returned, per round}).
    ``run`` returns only what is kept (a figure, not a whole reconstruction)."""
    for p in settings.values():  # warm-up
        run(p)
    secs = {k: [] for k in settings}
    out = {k: [] for k in settings}
    for _ in range(repeat):
        for k, p in settings.items():
            t0 = time.perf_counter()
            out[k].append(run(p))
            secs[k].append(time.perf_counter() - t0)
    return secs, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", required=True, help="a mesh to sample the clouds from")
    ap.add_argument("--points", type=int, nargs="+", default=[10000])
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE", required=True)
    ap.add_argument("--grid", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=6)
    ap.add_argument("--json", type=Path, default=None, help="write the runs' seconds here")
    args = ap.parse_args(argv)

    from neusoga_warp.io import load_points
    from neusoga_warp.model import Params
    from neusoga_warp.pipeline import reconstruct

    other = parse_params(args.param)
    label = " ".join(args.param)
    settings = {"defaults": Params(), label: other}
    out = {"mesh": str(args.mesh), "grid": args.grid, "repeat": args.repeat, "rows": []}
    for n in args.points:
        pts = np.asarray(load_points(args.mesh, sample=n), np.float32)
        secs, pool = alternate(
            lambda p, pts=pts: reconstruct(
                pts, p, grid=args.grid, show_progress=False
            ).timings.stages.get(POOL, 0.0),
            settings,
            args.repeat,
        )
        med = {k: statistics.median(v) for k, v in secs.items()}
        print(f"{args.mesh}, {len(pts)} points, {args.grid}^3, {args.repeat} rounds:")
        for k, v in secs.items():
            print(
                f"  {k:<24} {med[k]:.3f} s  ({min(v):.3f}-{max(v):.3f})  "
                f"pool {statistics.median(pool[k]):.3f} s"
            )
        print(f"  difference (defaults - other) {med['defaults'] - med[label]:+.3f} s")
        out["rows"].append({"points": len(pts), "seconds": secs, "pool_s": pool})
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
