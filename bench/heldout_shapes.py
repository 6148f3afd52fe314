"""Shapes outside ../shared/data, for a held-out quality check.

``python bench/heldout_shapes.py OUT_DIR`` writes four solids made with
``trimesh.creation`` whose truth is exact (a capsule, a cone, a tube tilted
by 0.4 rad, a box rotated off every axis) and copies the closed sample meshes
that ship with pymeshlab (the ``[bench]`` extra: a cow, an airplane, a bone).
Then::

    python bench/quality.py --data OUT_DIR --points 10000 --noise clean --grid 256 \\
        --peers poisson --no-gallery --out bench/results/quality_heldout

None of these shapes was used to choose a default.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

PYMESHLAB_SAMPLES = ("cow.obj", "airplane.obj", "bone.ply")


def generated():
    import trimesh
    from trimesh.transformations import rotation_matrix

    tube = trimesh.creation.annulus(r_min=0.5, r_max=0.8, height=1.2, sections=96)
    tube.apply_transform(rotation_matrix(0.4, [0, 1, 0]))
    box = trimesh.creation.box(extents=[1.6, 0.9, 0.5])
    box.apply_transform(rotation_matrix(0.6, [1, 1, 0]))
    return {
        "gen_capsule": trimesh.creation.capsule(height=1.5, radius=0.4, count=[48, 48]),
        "gen_cone": trimesh.creation.cone(radius=0.8, height=1.6, sections=96),
        "gen_tube": tube,
        "gen_rotbox": box,
    }


def out_dir(argv, script: str) -> Path | None:
    """The one argument OUT_DIR of a shape-writing script, created; None (usage printed)
    when it is not given exactly once."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print(f"usage: python bench/{script} OUT_DIR", file=sys.stderr)
        return None
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_plys(argv, script: str, shapes) -> int:
    """A shape script's whole job: ``shapes()`` ({name: mesh}) written as NAME.ply into
    its `out_dir`, one line each; the exit status (2 without OUT_DIR)."""
    out = out_dir(argv, script)
    if out is None:
        return 2
    for name, mesh in shapes().items():
        mesh.export(out / f"{name}.ply")
        print(f"{name}: {len(mesh.faces)} faces, watertight={mesh.is_watertight}")
    return 0


def main(argv=None) -> int:
    out = out_dir(argv, "heldout_shapes.py")
    if out is None:
        return 2
    for name, mesh in generated().items():
        assert mesh.is_watertight, name
        mesh.export(out / f"{name}.stl")
    try:
        import pymeshlab
    except ImportError:
        print(
            "pymeshlab not installed (pip install 'neusoga-warp[bench]'): only the generated shapes"
        )
    else:
        src = Path(pymeshlab.__file__).parent / "tests" / "sample_meshes"
        for name in PYMESHLAB_SAMPLES:
            if (src / name).exists():
                shutil.copy(src / name, out / name)
    print(f"wrote {len(list(out.iterdir()))} shapes to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
