"""Old against new `solidify` on every image of the dev clouds (issue 15).

Each cloud is observed once (`observe_cloud`, one process) to collect its
images (`ImageTask`s: the crops the pool would solidify); every crop is then
solidified by the frozen copy of the module before this round
(``tests/solidify_before.py``) and by the current one, alternating which goes
first, and the masks, radii and tried statistics are compared.  Prints the
images that differ (none is the claim) and the summed seconds of each::

    PYTHONPATH=. python bench/solidify_compare.py --conditions clean outliers \
        --points 10000 3000 --extra-bunny 100000
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests"))


def tasks_of(points, params):
    """The pool's image tasks of one cloud (`observe_cloud` run with the pool captured)."""
    import neusoga_warp.observe.cloud as cloud

    got = []
    orig = cloud.run_images

    def capture(tasks, *args):
        got.extend(tasks)
        return orig(tasks, *args)

    cloud.run_images = capture
    try:
        cloud.observe_cloud(points, params, workers=1)
    finally:
        cloud.run_images = orig
    return [t for t in got if t.crop is not None]


def compare(tasks, old, new, flip: int = 0):
    """(images, differing, seconds old, seconds new)."""
    secs, bad = {"old": 0.0, "new": 0.0}, 0
    for i, t in enumerate(tasks):
        p = t.params
        kw = dict(
            radius=p.radius,
            radius_cap=p.radius_cap,
            open_radius_cap=p.open_radius_cap,
            chord_factor=p.chord_factor,
            sheet_px=p.sheet_px,
        )
        order = [("old", old), ("new", new)]
        if (i + flip) % 2:
            order.reverse()
        res = {}
        for name, mod in order:
            t0 = time.perf_counter()
            res[name] = mod.solidify(t.crop, **kw)
            secs[name] += time.perf_counter() - t0
        a, b = res["old"], res["new"]
        if not (np.array_equal(a.mask, b.mask) and (a.radius, a.tried) == (b.radius, b.tried)):
            bad += 1
    return len(tasks), bad, secs["old"], secs["new"]


def main() -> None:
    import importlib

    from quality import all_shape_names, load_truths, make_points

    from neusoga_warp.model import Params

    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--shapes", nargs="+", default=None)
    ap.add_argument("--points", type=int, nargs="+", default=[10_000])
    ap.add_argument("--conditions", nargs="+", default=["clean"])
    ap.add_argument("--extra-bunny", type=int, default=0, help="also the bunny at N points")
    a = ap.parse_args()
    old = importlib.import_module("solidify_before")
    new = importlib.import_module("neusoga_warp.observe.solidify")
    names = a.shapes or all_shape_names(a.data)
    truths = load_truths(names, a.data)
    runs = [(n, c, k) for c in a.conditions for k in a.points for n in names]
    if a.extra_bunny:
        runs.append(("bunny", "clean", a.extra_bunny))
        truths.setdefault("bunny", load_truths(["bunny"], a.data)["bunny"])
    tot = [0, 0, 0.0, 0.0]
    for i, (name, cond, n) in enumerate(runs):
        pts = make_points(truths[name][0], n, cond, seed=0)
        r = compare(tasks_of(pts, Params()), old, new, flip=i)
        tot = [x + y for x, y in zip(tot, r, strict=True)]
        print(
            f"{name:16s} {cond:9s} {n:7d}: {r[0]:4d} images, {r[1]} differ, "
            f"old {r[2]:.2f} s, new {r[3]:.2f} s",
            flush=True,
        )
    print(
        f"all: {tot[0]} images, {tot[1]} differ, old {tot[2]:.1f} s, new {tot[3]:.1f} s "
        f"({tot[2] / max(tot[3], 1e-9):.2f}x)"
    )


if __name__ == "__main__":
    main()
