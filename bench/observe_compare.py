"""Another version's observation pool work against this one's, image by image (issue 15).

Each cloud is observed once by this checkout up to the pool (`observe_cloud`
with `run_images` captured), and its image tasks are written to a file.  A
child process per version (``PYTHONPATH`` = this checkout, or ``--base``: a
package root such as ``git archive <commit> | tar -x -C DIR``) then runs
every task as the pool does with one worker (solidify, nesting, mend, trace,
fit: `run_images`), timing the process's CPU, and returns every image's
rings, radius, thin area and mended flag.  The two versions
alternate, ``--repeat`` times; the script prints the images whose results
differ (none is the claim) and the CPU seconds of each run
(``--solidify-only``: solidify and the nesting of every crop only, their
masks, radii and tried statistics compared)::

    git archive 3660446 | tar -x -C /tmp/base
    PYTHONPATH=. python bench/observe_compare.py --base /tmp/base \\
        --meshes bunny.ply torus.STL --points 10000 100000 --repeat 3
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data"

CHILD = r"""
import pickle, sys, time
from neusoga_warp.observe import cloud

class Quiet:
    total = 0
    def update(self): pass
    def close(self): pass

tasks, groups = pickle.load(open(sys.argv[1], "rb"))
if sys.argv[3] == "solidify":  # solidify and the nesting of every crop, nothing else
    import importlib
    from neusoga_warp.observe.nesting import cut_nested_holes
    solidify = importlib.import_module("neusoga_warp.observe.solidify").solidify
    c0 = time.process_time()
    out = []
    for t in tasks:
        if t.crop is None:
            continue
        p = t.params
        s = solidify(t.crop, radius=p.radius, radius_cap=p.radius_cap,
                     open_radius_cap=p.open_radius_cap, chord_factor=p.chord_factor,
                     sheet_px=p.sheet_px)
        m = cut_nested_holes(t.crop, s.mask, s.radius) if t.is_slice else s.mask
        out.append((m.tobytes(), m.shape, s.radius, s.tried))
    pickle.dump((time.process_time() - c0, out), open(sys.argv[2], "wb"))
    raise SystemExit(0)
c0 = time.process_time()
res = cloud.run_images(tasks, 1, Quiet(), groups)
cpu = time.process_time() - c0
out = []
for r in res:
    rings = [] if r.sheet is None else [x.tobytes() + str(x.shape).encode() for x in r.sheet.rings]
    out.append((rings, r.radius, r.thin, r.mended))
pickle.dump((cpu, out), open(sys.argv[2], "wb"))
"""


def capture(points, path: str) -> int:
    """Write the pool's tasks and slice groups of one cloud to ``path``; their count."""
    import neusoga_warp.observe.cloud as cloud
    from neusoga_warp.model import Params

    got = {}

    def stop(tasks, workers, progress, groups=()):
        got["n"] = len(tasks)
        with open(path, "wb") as f:
            pickle.dump((tasks, list(groups)), f, protocol=5)
        raise StopIteration

    orig = cloud.run_images
    cloud.run_images = stop
    try:
        cloud.observe_cloud(points, Params(), workers=1)
    except StopIteration:
        pass
    finally:
        cloud.run_images = orig
    return got["n"]


def run(root: Path, tasks: str, out: str, what: str = "pool"):
    env = dict(os.environ, PYTHONPATH=str(root), NEUSOGA_WORKERS="1")
    cmd = [sys.executable, "-c", CHILD, tasks, out, what]
    subprocess.run(cmd, env=env, check=True, cwd=root)
    with open(out, "rb") as f:
        return pickle.load(f)


def main(argv=None) -> int:
    from neusoga_warp.io import load_points

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="package root of the other version")
    ap.add_argument("--meshes", nargs="+", default=["bunny.ply", "torus.STL"])
    ap.add_argument("--points", nargs="+", type=int, default=[10000, 100000])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--solidify-only",
        action="store_true",
        help="time and compare solidify + the nesting of every crop, not the whole pool work",
    )
    a = ap.parse_args(argv)
    versions = {"base": a.base.resolve(), "this": ROOT}
    total = {k: [] for k in versions}
    with tempfile.TemporaryDirectory() as tmp:
        for mesh in a.meshes:
            for n in a.points:
                pts = load_points(DATA / mesh, sample=n, strict_sample=True)
                tasks = os.path.join(tmp, "tasks.pkl")
                count = capture(pts, tasks)
                cpu = {k: [] for k in versions}
                results = {}
                for rep in range(a.repeat):
                    order = list(versions) if rep % 2 == 0 else list(versions)[::-1]
                    for k in order:
                        what = "solidify" if a.solidify_only else "pool"
                        c, out = run(versions[k], tasks, os.path.join(tmp, k + ".pkl"), what)
                        cpu[k].append(c)
                        results[k] = out
                differ = [
                    i
                    for i, (x, y) in enumerate(zip(results["base"], results["this"], strict=True))
                    if x != y
                ]
                med = {k: float(np.median(v)) for k, v in cpu.items()}
                for k in versions:
                    total[k].append(med[k])
                print(
                    f"{mesh} {n}: {count} images, {len(differ)} differ {differ[:10]}; "
                    f"CPU s base {' '.join(f'{x:.2f}' for x in cpu['base'])} "
                    f"this {' '.join(f'{x:.2f}' for x in cpu['this'])}; "
                    f"medians {med['base']:.2f} -> {med['this']:.2f} "
                    f"({med['base'] / med['this']:.2f}x)",
                    flush=True,
                )
    b, t = sum(total["base"]), sum(total["this"])
    print(f"all: median CPU summed {b:.2f} -> {t:.2f} s ({b / t:.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
