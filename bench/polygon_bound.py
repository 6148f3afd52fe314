"""How few control points a model's sections could have if each were a circle.

``python bench/polygon_bound.py MODEL.json [MODEL.json ...]`` reads a saved
model and, for every slice ring, takes the circle of the same area (radius
``r`` in raster pixels).  A closed polygon whose edges straddle that circle
within ``+-e`` pixels (chords balanced about the arc, as `observe.fit` places
them: vertices ``e`` outside, chord midpoints ``e`` inside) needs at least
``ceil(pi / acos((r - e) / (r + e)))`` vertices.  Summed over the
rings this is a lower bound on the control points any SPEC 2 polygon sheet
stack needs at that error, for a shape whose sections are circles (a sphere,
a torus, a cylinder); real sections with detail need more.  It prints the
model's own count beside the bound at e = 0.25, 0.5, 1 and 1.5 px.

The error is in pixels of the raster R (2 / R plane units); F@0.5% of the
diagonal is ~2 px at R = 256 for a shape that fills the domain.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

ERRORS_PX = (0.25, 0.5, 1.0, 1.5)


def circle_bound(radii_px: np.ndarray, err_px: float) -> int:
    """Fewest vertices of polygons within ``+-err_px`` of circles of ``radii_px``."""
    r = np.asarray(radii_px, dtype=np.float64)
    c = np.clip((r - err_px) / np.maximum(r + err_px, 1e-9), -1.0, 1.0)
    n = np.ceil(np.pi / np.maximum(np.arccos(c), 1e-12))
    return int(np.maximum(n, 3).sum())


def main(argv=None) -> int:
    from neusoga_warp import load_model
    from neusoga_warp.rings import signed_area

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("models", nargs="+", type=Path)
    args = ap.parse_args(argv)
    for path in args.models:
        m = load_model(path)
        px = 2.0 / m.params.raster
        rings = [np.asarray(r) / px for st in m.stacks for sh in st.sheets for r in sh.rings]
        radii = np.array([math.sqrt(abs(signed_area(r)) / math.pi) for r in rings])
        own = sum(len(r) for r in rings)
        bounds = ", ".join(f"+-{e:g} px: {circle_bound(radii, e):,}" for e in ERRORS_PX)
        print(f"{path.name}: {len(rings)} slice rings, {own:,} control points; circles {bounds}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
