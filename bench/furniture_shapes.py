"""Thin-walled solids like ModelNet40's furniture, outside ../shared/data (issue 14).

``python bench/furniture_shapes.py OUT_DIR`` writes eight watertight PLY
meshes, each the zero level of a signed distance built from boxes (unions,
and a shell's outside minus its inside), meshed by marching cubes at 320^3:
a table, a chair, a bookshelf, an open bin, a hollow cabinet (walls with a
cavity: its inside faces are sampled too, like a ModelNet desk's), a
monitor on a stand, and the bin and the bookshelf turned 20 degrees about
z (walls at no axis).  Walls are 0.03-0.05 of the [-1, 1] domain thick, 4-6
pixels of the default raster.  Then::

    python bench/quality.py --data OUT_DIR --points 10000 --noise clean --grid 256 \\
        --peers none --no-gallery --out /tmp/furniture_quality

None of them was used to choose a default before issue 14's round 11.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from quality import _box_sdf, sdf_mesh  # (the same box distance and mesher)

RES = 320  # marching-cubes resolution of the truths


def _union(x, boxes):
    return np.min([_box_sdf(x, lo, hi) for lo, hi in boxes], axis=0)


def _turn(f, deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))

    def g(x):
        y = x.copy()
        y[..., 0] = c * x[..., 0] + s * x[..., 1]
        y[..., 1] = -s * x[..., 0] + c * x[..., 1]
        return f(y)

    return g


def sdfs() -> dict:
    t = 0.04
    table = [((-0.8, -0.5, 0.30), (0.8, 0.5, 0.35))] + [
        ((sx * 0.72 - 0.03, sy * 0.42 - 0.03, -0.6), (sx * 0.72 + 0.03, sy * 0.42 + 0.03, 0.31))
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    chair = [
        ((-0.4, -0.4, -0.05), (0.4, 0.4, 0.0)),
        ((-0.4, 0.36, 0.0), (0.4, 0.4, 0.8)),
    ] + [
        ((sx * 0.36 - 0.03, sy * 0.36 - 0.03, -0.7), (sx * 0.36 + 0.03, sy * 0.36 + 0.03, -0.04))
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    shelf = [
        ((-0.6, -0.25, -0.8), (-0.6 + t, 0.25, 0.8)),
        ((0.6 - t, -0.25, -0.8), (0.6, 0.25, 0.8)),
        ((-0.6, 0.25 - t, -0.8), (0.6, 0.25, 0.8)),
    ] + [((-0.6, -0.25, z), (0.6, 0.25, z + t)) for z in (-0.8, -0.3, 0.2, 0.8 - t)]
    bin_ = [
        ((-0.6, -0.4, -0.5), (0.6, 0.4, -0.5 + t)),
        ((-0.6, -0.4, -0.5), (-0.6 + t, 0.4, 0.5)),
        ((0.6 - t, -0.4, -0.5), (0.6, 0.4, 0.5)),
        ((-0.6, -0.4, -0.5), (0.6, -0.4 + t, 0.5)),
        ((-0.6, 0.4 - t, -0.5), (0.6, 0.4, 0.5)),
    ]
    monitor = [
        ((-0.7, -0.03, -0.1), (0.7, 0.03, 0.7)),
        ((-0.05, -0.04, -0.6), (0.05, 0.04, -0.1)),
        ((-0.35, -0.25, -0.65), (0.35, 0.25, -0.6)),
    ]

    def cabinet(x):
        outer = _box_sdf(x, (-0.5, -0.4, -0.7), (0.5, 0.4, 0.7))
        inner = _box_sdf(x, (-0.5 + t, -0.4 + t, -0.7 + t), (0.5 - t, 0.4 - t, 0.7 - t))
        return np.maximum(outer, -inner)

    return {
        "fur_table": lambda x: _union(x, table),
        "fur_chair": lambda x: _union(x, chair),
        "fur_shelf": lambda x: _union(x, shelf),
        "fur_bin": lambda x: _union(x, bin_),
        "fur_cabinet": cabinet,
        "fur_monitor": lambda x: _union(x, monitor),
        "fur_bin_turned": _turn(lambda x: _union(x, bin_), 20.0),
        "fur_shelf_turned": _turn(lambda x: _union(x, shelf), 20.0),
    }


def main(argv=None) -> int:
    from heldout_shapes import out_dir

    out = out_dir(argv, "furniture_shapes.py")
    if out is None:
        return 2
    for name, sdf in sdfs().items():
        m = sdf_mesh(sdf, RES)
        assert m.is_watertight, name
        m.export(out / f"{name}.ply")
        print(f"{name}: {len(m.faces)} faces, volume {m.volume:.4f}")
    print(f"wrote {len(sdfs())} shapes to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
