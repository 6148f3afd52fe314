"""The 10^7-point front end of observation (outlier filter, normalize, rasterize: everything
`observe_cloud` does before the per-image pool), and marching cubes of a saved field,
timed in wall and CPU seconds (issue 15).

Run it once per checkout, alternating, to compare two versions on a shared machine
(CPU seconds move less with the load than wall seconds):

    python bench/front_1e7.py --points 10000000 --save-cloud /tmp/bunny1e7.npy   # once
    PYTHONPATH=/path/to/A python bench/front_1e7.py --cloud /tmp/bunny1e7.npy --tag A
    PYTHONPATH=/path/to/B python bench/front_1e7.py --cloud /tmp/bunny1e7.npy --tag B
    PYTHONPATH=... python bench/front_1e7.py --field /tmp/field1024.npy --tag B  # meshing

``--field`` takes a float32 ``.npy`` volume (e.g. ``np.save`` of a backend's
``evaluate_grid``) and times `neusoga_warp.mesh.mesh_from_field` with VTK.
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np


class _Stop(Exception):
    pass


def front(points: np.ndarray, workers: int) -> dict:
    """Stage seconds of `observe_cloud` up to its pool (the pool is not run)."""
    from neusoga_warp.observe import cloud
    from neusoga_warp.timings import Timings

    def stop(*args, **kwargs):
        raise _Stop

    real, cloud.run_images = cloud.run_images, stop
    tm = Timings()
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        cloud.observe_cloud(points, timings=tm, workers=workers)
    except _Stop:
        pass
    finally:
        cloud.run_images = real
    return {
        "wall_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "stages": dict(tm.stages),
    }


def meshing(path: str) -> dict:
    from neusoga_warp.grid import GridSpec
    from neusoga_warp.mesh import mesh_from_field, signed_volume

    vol = np.load(path)
    grid = GridSpec.cube(vol.shape[0])
    t0, c0 = time.perf_counter(), time.process_time()
    m = mesh_from_field(vol, grid, np.zeros(3), 1.0, method="vtk")
    out = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
    out.update(
        vertices=len(m.vertices),
        faces=len(m.faces),
        volume=signed_volume(m.vertices, m.faces),
        watertight=bool(m.is_watertight),
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cloud", help="(n, 3) .npy cloud")
    ap.add_argument("--points", type=int, default=10_000_000, help="sample this many")
    ap.add_argument("--mesh", default="bunny.ply")
    ap.add_argument("--save-cloud", help="write the sampled cloud here and stop")
    ap.add_argument("--field", help="float32 .npy volume: time the meshing instead")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tag", default="")
    a = ap.parse_args()
    if a.field:
        res = meshing(a.field)
    else:
        if a.cloud:
            pts = np.load(a.cloud)
        else:
            from neusoga_warp.benchmark import sample_cloud

            pts, _ = sample_cloud(a.mesh, a.points, 0)
            if a.save_cloud:
                np.save(a.save_cloud, pts)
                return
        res = front(pts, a.workers)
    res["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"tag": a.tag, **res}, default=float))


if __name__ == "__main__":
    main()
