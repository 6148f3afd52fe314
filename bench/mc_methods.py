"""Marching cubes side by side on one real field (issue 15): `mesh_from_field` per method.

    PYTHONPATH=. python bench/mc_methods.py --field field_256.npy [--repeat 3]

The field: any (G, G, G) float32 ``.npy`` of a model (e.g. ``np.save`` of
``get_backend("opencl").evaluate_grid(model, GridSpec.cube(G))``).  The
methods run alternating, ``--repeat`` rounds; the median of each is printed
with the mesh's faces, watertightness and enclosed volume.  ``vtk-2t``: VTK
with its STDThread SMP backend on 2 threads (the wheel defaults to Sequential).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from neusoga_warp.grid import GridSpec
from neusoga_warp.mesh import mesh_from_field, vtk_available


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--field", required=True)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--methods", nargs="+", default=["skimage", "vtk", "vtk-2t"])
    a = ap.parse_args()
    vol = np.load(a.field)
    grid = GridSpec.cube(vol.shape[0])
    methods = [m for m in a.methods if not m.startswith("vtk") or vtk_available()]
    times = {m: [] for m in methods}
    info = {}
    for _ in range(a.repeat):
        for m in methods:
            if m.startswith("vtk"):
                from vtkmodules.vtkCommonCore import vtkSMPTools

                threads = 2 if m == "vtk-2t" else 1
                vtkSMPTools.SetBackend("STDThread" if threads > 1 else "Sequential")
                vtkSMPTools.Initialize(threads)
            t0 = time.perf_counter()
            mesh = mesh_from_field(vol, grid, np.zeros(3), 1.0, method=m.split("-")[0])
            times[m].append(time.perf_counter() - t0)
            info[m] = (len(mesh.faces), mesh.is_watertight, mesh.volume)
    print(f"{'method':<10}{'median s':>10}{'min s':>8}{'faces':>10}  watertight  volume")
    for m in methods:
        f, w, v = info[m]
        print(
            f"{m:<10}{np.median(times[m]):>10.3f}{min(times[m]):>8.3f}{f:>10}  {w!s:<10}  {v:.6g}"
        )


if __name__ == "__main__":
    main()
