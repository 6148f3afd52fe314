"""Thin walls at every inclination, outside ../shared/data (issue 14, round 16).

``python bench/thinwall_shapes.py OUT_DIR`` writes them as PLY (exact truths,
made with trimesh and NumPy): a bowl, a lampshade and a vase (shells of
revolution 1.5-2% of their width thick, whose walls meet every stack at
every angle), a tent and a laptop (flat panels tilted against the axes; their
overlapping boxes are not one watertight mesh) and a plate tilted 20, 35 and
50 degrees about an axis near the xy plane, (1, 0.6, 0.2).  Then::

    python bench/quality.py --data OUT_DIR --points 10000 --noise clean --grid 256 \\
        --peers none --no-gallery --out /tmp/thin_quality

Made to measure thin walls at an angle to the stacks (README, "Issue 14,
round 16": at 10^4 points the shells come out porous); no default was tuned
on them.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def _shell(outer: np.ndarray, t: float, sections: int = 96):
    """A solid of revolution about z: the (r, z) polyline ``outer`` (r > 0 inside it)
    thickened inward by ``t`` along its normals, closed at both ends."""
    import trimesh

    d = np.gradient(outer, axis=0)
    n = np.c_[d[:, 1], -d[:, 0]]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    inner = outer - t * n
    prof = np.vstack([outer, inner[::-1], outer[:1]])
    prof[:, 0] = np.maximum(prof[:, 0], 1e-3)
    m = trimesh.creation.revolve(prof, sections=sections)
    if m.volume < 0:
        m.invert()
    return m


def shapes() -> dict:
    import trimesh
    from trimesh.transformations import rotation_matrix as R

    out = {}
    a = np.linspace(0.0, np.pi / 2, 48)
    # bowl: a hemisphere of radius 1 (its rim at z = 0), 1.5% thick
    out["thin_bowl"] = _shell(np.c_[np.sin(a), -np.cos(a)][1:], 0.03)
    # lampshade: a frustum, radius 1 at the bottom, 0.5 at the top, 1 tall
    s = np.linspace(0.0, 1.0, 24)
    out["thin_lampshade"] = _shell(np.c_[1.0 - 0.5 * s, s], 0.03)
    # vase: a profile bulging and narrowing
    z = np.linspace(0.0, 2.0, 64)
    out["thin_vase"] = _shell(np.c_[0.5 + 0.25 * np.sin(2.2 * z) + 0.1 * z, z], 0.04)
    # tent: two 2 x 1.2 panels at +-35 degrees from vertical, meeting at a ridge
    panels = []
    for sgn in (1, -1):
        p = trimesh.creation.box([2.0, 1.2, 0.03])
        p.apply_transform(R(sgn * np.radians(55.0), [1, 0, 0]))
        p.apply_translation([0.0, -sgn * 0.6 * np.cos(np.radians(55.0)), 0.0])
        panels.append(p)
    out["thin_tent"] = trimesh.util.concatenate(panels)
    # laptop: a base 1.4 x 1 x 0.04 and a screen opened 110 degrees
    base = trimesh.creation.box([1.4, 1.0, 0.04])
    screen = trimesh.creation.box([1.4, 1.0, 0.025])
    screen.apply_translation([0.0, 0.5, 0.0])
    screen.apply_transform(R(np.radians(110.0), [1, 0, 0]))
    screen.apply_translation([0.0, -0.5, 0.02])
    out["thin_laptop"] = trimesh.util.concatenate([base, screen])
    # plates tilted about a compound axis
    for deg in (20, 35, 50):
        p = trimesh.creation.box([1.6, 1.0, 0.025])
        p.apply_transform(R(np.radians(deg), [1.0, 0.6, 0.2]))
        out[f"thin_plate{deg}"] = p
    return out


def main(argv=None) -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent))  # (heldout_shapes.py)
    from heldout_shapes import write_plys

    return write_plys(argv, "thinwall_shapes.py", shapes)


if __name__ == "__main__":
    raise SystemExit(main())
