"""What a watertight solid can score: the ground truth itself, voxelized and filled.

For each shape: the truth mesh is voxelized (surface voxels at 256 along its
longest side), every enclosed cavity is filled (``ndimage.binary_fill_holes``
in 3D), and marching cubes turns the filled voxels into a watertight mesh,
which is scored like any reconstruction (`neusoga_warp.metrics`).  No points
and no method of ours are involved: it is the ceiling for a solid that has
no internal surfaces, on meshes (ModelNet's) whose panels and overlapping
boxes do.

    python bench/oracle_filled.py [--shapes bathtub_0001 desk_0001 ...] [--res 256]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))


def filled_solid(mesh, res: int = 256):
    import trimesh
    from scipy import ndimage
    from skimage.measure import marching_cubes

    pitch = float(mesh.extents.max()) / res
    vox = mesh.voxelized(pitch)
    solid = ndimage.binary_fill_holes(np.pad(vox.matrix, 1))
    v, f, _, _ = marching_cubes(solid.astype(np.float32), 0.5)
    # voxel (i, j, k) of the padded matrix is centred at transform @ (i-1, j-1, k-1)
    v = trimesh.transform_points(v - 1.0, vox.transform)
    out = trimesh.Trimesh(v, f, process=False)
    if out.volume < 0:
        out.invert()
    return out


def main(argv=None) -> int:
    from quality import all_shape_names, load_truths

    from neusoga_warp.metrics import compare_meshes

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--shapes", nargs="+", default=None, help="default: every shared mesh")
    ap.add_argument("--res", type=int, default=256, help="voxels along the longest side")
    args = ap.parse_args(argv)
    names = args.shapes or [n for n in all_shape_names(args.data) if not n.startswith("syn-")]
    truths = load_truths(names, args.data)
    print(f"| shape | F@0.5% | F@1% | F@2% | watertight | truth watertight |  (res {args.res})")
    print("| --- | --- | --- | --- | --- | --- |")
    for name in names:
        truth = truths[name][0]
        m = filled_solid(truth, args.res)
        r = compare_meshes(m, truth, iou_resolution=None)
        f = r["fscore"]
        print(
            f"| {name} | {f['0.005']:.3f} | {f['0.01']:.3f} | {f['0.02']:.3f} "
            f"| {m.is_watertight} | {truth.is_watertight} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
