"""Another version's observation pool against this one's: wall and CPU of `run_images`.

Each cloud (the bunny sampled at ``--points``, seed 0) is built into a model
(`build_model`, default parameters) by a child process per version
(``PYTHONPATH`` = this checkout, or ``--base``: a package root such as
``git archive <commit> | tar -x -C DIR``), ``--workers`` pool workers.  The
child times the `run_images` call of each of ``--runs`` builds after one
untimed warm-up build: wall seconds and the CPU seconds of the main process
and of the workers (``RUSAGE_CHILDREN``: the workers are joined when the
pool closes).  The versions alternate, ``--repeat`` times; the script prints
each run, the medians (and the least wall: on a shared machine the run that
was disturbed least) and whether the two versions' model files are
identical::

    git archive main | tar -x -C /tmp/base
    PYTHONPATH=. python bench/pool_compare.py --base /tmp/base --points 10000 --repeat 3 --runs 3
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data"

CHILD = r"""
import json, resource, sys, time
import numpy as np
from neusoga_warp.observe import cloud
from neusoga_warp.model import Params, save_model
from neusoga_warp.pipeline import build_model

def cpu():
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime, c.ru_utime + c.ru_stime

got = []
real = cloud.run_images

def timed(*args, **kw):
    p0, c0 = cpu()
    t0 = time.perf_counter()
    out = real(*args, **kw)
    wall = time.perf_counter() - t0
    p1, c1 = cpu()
    got.append({"wall": wall, "cpu_main": p1 - p0, "cpu_workers": c1 - c0})
    return out

cloud.run_images = timed
pts = np.load(sys.argv[1])
build_model(pts, Params())  # warm-up: imports, caches
got.clear()
for _ in range(int(sys.argv[3])):
    model = build_model(pts, Params())
save_model(model, sys.argv[2])
print(json.dumps(got))
"""


def run(root: Path, points: str, model: str, workers: int, runs: int) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=str(root), NEUSOGA_WORKERS=str(workers))
    out = subprocess.run(
        [sys.executable, "-c", CHILD, points, model, str(runs)],
        env=env,
        check=True,
        cwd=root,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    from neusoga_warp.io import _read_trimesh, sample_mesh

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="package root of the other version")
    ap.add_argument("--mesh", default="bunny.ply")
    ap.add_argument("--points", nargs="+", type=int, default=[10000, 100000])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=5, help="alternations of the two versions")
    ap.add_argument("--runs", type=int, default=1, help="timed builds per child process")
    ap.add_argument("--log", type=Path, help="append every run to this file, one JSON line each")
    a = ap.parse_args(argv)
    versions = {"base": a.base.resolve(), "this": ROOT}
    mesh = _read_trimesh(DATA / a.mesh)
    with tempfile.TemporaryDirectory() as tmp:
        for n in a.points:
            pts = os.path.join(tmp, "points.npy")
            np.save(pts, sample_mesh(mesh, n, seed=0))
            runs = {k: [] for k in versions}
            for rep in range(a.repeat):
                for k in list(versions) if rep % 2 == 0 else list(versions)[::-1]:
                    got = run(versions[k], pts, os.path.join(tmp, k + ".json"), a.workers, a.runs)
                    runs[k] += got
                    if a.log:
                        with open(a.log, "a") as f:
                            for r in got:
                                f.write(json.dumps({"version": k, "points": n, **r}) + "\n")
            same = Path(tmp, "base.json").read_bytes() == Path(tmp, "this.json").read_bytes()
            med = {
                k: {f: float(np.median([r[f] for r in v])) for f in v[0]} for k, v in runs.items()
            }
            for k in versions:
                walls = " ".join(
                    f"{r['wall']:.2f} ({r['cpu_main'] + r['cpu_workers']:.2f})" for r in runs[k]
                )
                m, least = med[k], min(r["wall"] for r in runs[k])
                print(
                    f"{a.mesh} {n} {k}: run_images wall (CPU) {walls}; "
                    f"medians wall {m['wall']:.2f} s (least {least:.2f}), "
                    f"CPU main {m['cpu_main']:.2f} + workers {m['cpu_workers']:.2f} s"
                )
            ratio = {f: med["base"][f] / med["this"][f] for f in ("wall", "cpu_main")}
            cpu = {k: med[k]["cpu_main"] + med[k]["cpu_workers"] for k in versions}
            print(
                f"{a.mesh} {n}: wall {ratio['wall']:.2f}x, CPU {cpu['base'] / cpu['this']:.2f}x "
                f"(main {ratio['cpu_main']:.2f}x); model files identical: {same}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
