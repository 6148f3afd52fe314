"""One end-to-end run with its CPU time, for A/B comparisons on a shared machine.

`reconstruct` of ``--points`` points sampled from the bunny at 256^3 (one
untimed warm-up first), printing one JSON line: the wall time, the CPU
seconds of this process and of the pool's workers (``RUSAGE_CHILDREN``: the
workers are joined when the pool closes), the main stages and the mesh (so
two versions can be checked to give the same one).  CPU seconds move far
less than wall time when other jobs share the cores.  Side by side, with an
export of another commit in ``/tmp/base`` (``git archive <commit> | tar -x -C
/tmp/base``)::

    for i in 1 2 3; do
      PYTHONPATH=/tmp/base python bench/e2e_cpu.py --points 10000
      PYTHONPATH=. python bench/e2e_cpu.py --points 10000
    done

(run as a script, not with ``-m``, so that ``PYTHONPATH`` picks the version).
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def cpu() -> tuple[float, float]:
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime, c.ru_utime + c.ru_stime


def main() -> None:
    from neusoga_warp.io import load_points
    from neusoga_warp.pipeline import reconstruct

    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=10_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--mesh", type=Path, default=ROOT.parent / "shared" / "data" / "bunny.ply")
    a = ap.parse_args()
    pts = load_points(a.mesh, sample=a.points, seed=0)
    reconstruct(pts, grid=256, workers=a.workers)  # warm-up: imports, kernel caches
    p0, c0 = cpu()
    t0 = time.perf_counter()
    r = reconstruct(pts, grid=256, workers=a.workers)
    wall = time.perf_counter() - t0
    p1, c1 = cpu()
    st = r.timings.stages

    def s(*prefixes):
        return round(sum(v for k, v in st.items() if k.startswith(prefixes)), 3)

    print(
        json.dumps(
            {
                "total": round(wall, 3),
                "cpu_parent": round(p1 - p0, 2),
                "cpu_workers": round(c1 - c0, 2),
                "pool": s("solidify+trace"),
                "mend_in_parent": s("slices x: mend", "slices y: mend", "slices z: mend"),
                "choice": s("consensus auto", "field vote", "field intersection", "field hull"),
                "field": s("field ("),
                "marching_cubes": s("marching"),
                "faces": len(r.mesh.faces),
                "volume": round(float(r.mesh.volume), 9),
                "consensus": r.model.params.consensus,
            }
        )
    )


if __name__ == "__main__":
    main()
