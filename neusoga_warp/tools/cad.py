"""CAD exports of the symbolic model: SVG, DXF, and closed B-spline curves.

Every export is in *world* coordinates.  A sheet lives in the plane of its
axis (SPEC 5): the side view and the x slices in (y, z), the front view and
the y slices in (x, z), the top view and the z slices in (x, y).  2D
exports (SVG, DXF) write the in-plane world coordinates ``(u, v)`` as the
drawing's (X, Y); the slice position (world coordinate along the axis) is
recorded beside them.  The B-spline export is 3D: a slice ring lies in its
slice plane, a view ring in the plane through the model centre.

A model built with ``Params(frame="pca")`` has its planes along its
principal axes: its 2D exports, slice positions and ``plane_coord`` are in
*frame* coordinates (``p @ model.rotation.T``, see `Model`), and the 3D
B-spline points (`SheetRef.rings3d`) are mapped back to world coordinates.

SVG.  One ``<g>`` per sheet (an Inkscape layer), holding one ``<path>``
whose sub-paths are the sheet's rings, ``fill-rule="evenodd"`` so holes
show.  SVG's y axis points down, so each group carries
``transform="scale(1 -1)"`` and the path data holds the world (u, v)
unchanged.  ``data-*`` attributes name the sheet, plane and position.

DXF (ezdxf).  A closed LWPOLYLINE per ring on one layer per sheet
(``VIEW_SIDE``, ``SLICE_X_003``); the layer description and each entity's
XDATA (application ``NEUSOGA``) record kind, axis, slice index, ring index,
plane and position.  Optionally a periodic SPLINE per ring on
``<layer>_BSPLINE``.

B-splines.  Ring ``P_0 .. P_{m-1}`` becomes the closed periodic B-spline
of degree ``p`` whose control polygon is the ring: the control points are
the ring with its first ``p`` vertices appended again
(``P_0 .. P_{m-1}, P_0 .. P_{p-1}``, m + p points), and the knot vector is
uniform, ``t_j = j / (m + 2p)``, ``j = 0 .. m + 2p``.  The curve is the
part over ``[t_p, t_{m+p}]``; it closes with C^(p-1) continuity, lies in
the convex hull of the ring and does not pass through its vertices (it is
the smooth curve the polygon controls; ``p = 1`` gives the polygon itself).
Written as geomdl's JSON exchange format (``geomdl.exchange.export_json``),
plus a ``name`` per curve and a top-level ``neusoga`` key listing what
each curve is; ``geomdl.exchange.import_json`` reads it back.
"""

from __future__ import annotations

import json
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..errors import NeusogaError
from ..io import atomic_path, atomic_write_text
from ..model import AXIS_NAMES, VIEW_NAMES, Model, Sheet
from ..reference.psps import PLANE_AXES

__all__ = [
    "SheetRef",
    "closed_bspline",
    "export_bspline_json",
    "export_dxf",
    "export_svg",
    "iter_sheets",
    "world_rings",
]

CAD_HINT = "pip install 'neusoga-warp[cad]'"
DXF_APPID = "NEUSOGA"


class SheetRef:
    """One sheet with everything an export records about it."""

    def __init__(self, model: Model, kind: str, axis: int, index: int, sheet: Sheet):
        self.kind, self.axis, self.index, self.sheet = kind, axis, index, sheet
        ua, va = PLANE_AXES[axis]
        self.plane = (AXIS_NAMES[ua], AXIS_NAMES[va])
        if kind == "view":
            self.name = f"view-{VIEW_NAMES[axis]}"
            self.layer = f"VIEW_{VIEW_NAMES[axis].upper()}"
            self.position = None  # a projection: no position along its axis
            self.plane_coord = float(model.center[axis])
            self.label = f"view {VIEW_NAMES[axis]} ({self.plane[0]}, {self.plane[1]})"
        else:
            st = model.stacks[axis]
            self.position = float(model.center[axis] + model.scale * st.positions[index])
            self.plane_coord = self.position
            self.name = f"slice-{AXIS_NAMES[axis]}-{index:03d}"
            self.layer = f"SLICE_{AXIS_NAMES[axis].upper()}_{index:03d}"
            self.label = (
                f"slice {AXIS_NAMES[axis]}[{index}] at {AXIS_NAMES[axis]}="
                f"{self.position:.9g} ({self.plane[0]}, {self.plane[1]})"
            )
        self.rings = world_rings(model, axis, sheet)
        self._model = model

    def rings3d(self) -> list[np.ndarray]:
        """(m, 3) world points of each ring in its 3D plane (views: through the centre)."""
        ua, va = PLANE_AXES[self.axis]
        out = []
        for r in self.rings:
            p = np.empty((len(r), 3))
            p[:, ua], p[:, va] = r[:, 0], r[:, 1]
            p[:, self.axis] = self.plane_coord
            out.append(self._model.from_frame(p))
        return out


def world_rings(model: Model, axis: int, sheet: Sheet) -> list[np.ndarray]:
    """The sheet's rings as (m, 2) in-plane world (for frame="pca": frame) coordinates."""
    c = model.center[list(PLANE_AXES[axis])]
    return [c + model.scale * r for r in sheet.rings]


def iter_sheets(model: Model, which: str = "all", *, skip_empty: bool = True) -> list[SheetRef]:
    """Sheets to export: ``which`` is "all", "views", "slices", or "slices-x|y|z"."""
    if which not in ("all", "views", "slices", "slices-x", "slices-y", "slices-z"):
        raise NeusogaError(f"which must be all, views, slices or slices-x|y|z, got {which!r}")
    refs = []
    for kind, a, i, sheet in model.all_sheets():
        if which == "views" and kind != "view":
            continue
        if which.startswith("slices") and kind != "slice":
            continue
        if which.startswith("slices-") and AXIS_NAMES[a] != which[-1]:
            continue
        if skip_empty and sheet.empty:
            continue
        refs.append(SheetRef(model, kind, a, i, sheet))
    return refs


# -- SVG -----------------------------------------------------------------------
def _num(x: float) -> str:
    return repr(float(x))  # shortest text that reads back to the same float


def _path_data(rings: list[np.ndarray]) -> str:
    parts = []
    for r in rings:
        pts = " L ".join(f"{_num(u)} {_num(v)}" for u, v in r)
        parts.append(f"M {pts} Z")
    return " ".join(parts)


def svg_text(
    refs: list[SheetRef], *, title: str = "neusoga model", hidden: set[str] | None = None
) -> str:
    """An SVG document with one group per sheet (layers), world (u, v) in path data."""
    hidden = hidden or set()
    allv = [r for ref in refs for r in ref.rings]
    if allv:
        pts = np.concatenate(allv)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
    else:
        lo, hi = np.zeros(2), np.ones(2)
    size = float(max(hi[0] - lo[0], hi[1] - lo[1], 1e-9))
    m = 0.05 * size
    vb = (lo[0] - m, -hi[1] - m, hi[0] - lo[0] + 2 * m, hi[1] - lo[1] + 2 * m)
    stroke = 0.002 * size
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<svg xmlns="http://www.w3.org/2000/svg" '
        'xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape" '
        f'viewBox="{" ".join(_num(x) for x in vb)}">',
        f"  <title>{_esc(title)}</title>",
        "  <desc>World coordinates of each sheet's plane; each group is flipped by "
        "scale(1 -1) so +v points up. Outer rings counter-clockwise, holes clockwise.</desc>",
    ]
    for ref in refs:
        attrs = {
            "id": ref.name,
            "class": ref.kind,
            "inkscape:groupmode": "layer",
            "inkscape:label": ref.label,
            "transform": "scale(1 -1)",
            "data-kind": ref.kind,
            "data-axis": AXIS_NAMES[ref.axis],
            "data-plane": " ".join(ref.plane),
        }
        if ref.position is not None:
            attrs["data-index"] = str(ref.index)
            attrs["data-position"] = _num(ref.position)
        if ref.name in hidden:
            attrs["style"] = "display:none"
        out.append("  <g " + " ".join(f"{k}={quoteattr(v)}" for k, v in attrs.items()) + ">")
        out.append(
            f'    <path d="{_path_data(ref.rings)}" fill-rule="evenodd" fill="#8ab4d8" '
            f'fill-opacity="0.5" stroke="#1f4e79" stroke-width="{_num(stroke)}"/>'
        )
        out.append("  </g>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _esc(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def export_svg(model: Model, path, *, which: str = "all") -> list[Path]:
    """Write SVG: a file (all sheets; slice layers hidden) or a directory of files.

    A directory (existing, or a path without ``.svg`` suffix: created) gets
    ``view_side.svg``, ``view_front.svg``, ``view_top.svg`` and
    ``sections_x.svg`` / ``_y`` / ``_z`` (every slice of one axis, each its
    own group, all visible: the contour stack).

    Returns
    -------
    list of Path written
    """
    path = Path(path)
    refs = iter_sheets(model, which)
    if path.suffix.lower() == ".svg" and not path.is_dir():
        hidden = {r.name for r in refs if r.kind == "slice"} if which == "all" else set()
        atomic_write_text(path, svg_text(refs, title=f"neusoga model ({which})", hidden=hidden))
        return [path]
    if path.exists() and not path.is_dir():
        raise NeusogaError(f"--svg {path}: not a directory and not a .svg file")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise NeusogaError(f"cannot create directory {path}: {exc.strerror or exc}") from None
    written = []
    for a, vname in enumerate(VIEW_NAMES):
        sel = [r for r in refs if r.kind == "view" and r.axis == a]
        if sel:
            written.append(
                atomic_write_text(path / f"view_{vname}.svg", svg_text(sel, title=f"view {vname}"))
            )
    for a, aname in enumerate(AXIS_NAMES):
        sel = [r for r in refs if r.kind == "slice" and r.axis == a]
        if sel:
            written.append(
                atomic_write_text(
                    path / f"sections_{aname}.svg", svg_text(sel, title=f"sections along {aname}")
                )
            )
    return written


# -- B-splines -------------------------------------------------------------------
def closed_bspline(ring: np.ndarray, degree: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Control points and knots of the periodic B-spline whose control polygon is ``ring``.

    Parameters
    ----------
    ring : (m, d) float, m >= 3, implicitly closed

    Returns
    -------
    ctrl : (m + degree, d) float64, the ring with its first ``degree`` points appended
    knots : (m + 2 degree + 1,) float64, uniform on [0, 1]
    """
    r = np.asarray(ring, dtype=np.float64)
    if not isinstance(degree, (int, np.integer)) or not 1 <= degree <= 11:
        raise NeusogaError(f"B-spline degree must be an integer in 1..11, got {degree!r}")
    if len(r) < 3:
        raise NeusogaError("a ring needs at least 3 vertices for a closed B-spline")
    ctrl = np.concatenate([r, r[np.arange(degree) % len(r)]])
    n_knots = len(ctrl) + degree + 1
    knots = np.arange(n_knots, dtype=np.float64) / (n_knots - 1)
    return ctrl, knots


def _need(module: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise NeusogaError(f"{module.split('.')[0]} is not installed: {CAD_HINT}") from None


def export_bspline_json(model: Model, path, *, degree: int = 3, which: str = "all") -> Path:
    """Every ring as a closed periodic B-spline in 3D world coordinates (geomdl JSON)."""
    BSpline = _need("geomdl.BSpline")
    multi = _need("geomdl.multi")
    exchange = _need("geomdl.exchange")
    curves, meta = [], []
    for ref in iter_sheets(model, which):
        for k, r3 in enumerate(ref.rings3d()):
            ctrl, knots = closed_bspline(r3, degree)
            crv = BSpline.Curve()
            crv.degree = int(degree)
            crv.ctrlpts = ctrl.tolist()
            crv.knotvector = knots.tolist()
            curves.append(crv)
            meta.append(
                {
                    "name": f"{ref.name}-r{k}",
                    "kind": ref.kind,
                    "axis": AXIS_NAMES[ref.axis],
                    "index": ref.index if ref.kind == "slice" else None,
                    "ring": k,
                    "position": ref.position,
                    "plane_coordinate": ref.plane_coord,
                    "ring_vertices": len(r3),
                }
            )
    if not curves:
        raise NeusogaError("the model has no rings to export")
    path = Path(path)
    with atomic_path(path, suffix=".json") as tmp:
        exchange.export_json(multi.CurveContainer(curves), tmp)
        data = json.loads(Path(tmp).read_text())
        for d, m in zip(data["shape"]["data"], meta, strict=True):
            d["name"] = m["name"]
        data["neusoga"] = {
            "description": "closed periodic B-splines: control points = ring + first `degree` "
            "vertices again, uniform knots; curve domain [t_degree, t_(m+degree)]",
            "degree": int(degree),
            "units": "world",
            "curves": meta,
        }
        Path(tmp).write_text(json.dumps(data))
    return path


# -- DXF -----------------------------------------------------------------------
def export_dxf(
    model: Model, path, *, which: str = "all", splines: bool = False, degree: int = 3
) -> Path:
    """Closed LWPOLYLINEs (one layer per sheet) in in-plane world coordinates."""
    ezdxf = _need("ezdxf")
    doc = ezdxf.new("R2010", setup=False)
    doc.appids.add(DXF_APPID)
    msp = doc.modelspace()
    refs = iter_sheets(model, which)
    for ref in refs:
        desc = ref.label + ("" if ref.position is None else f"; position {ref.position!r}")
        layer = doc.layers.add(ref.layer)
        layer.description = desc
        if splines:
            doc.layers.add(ref.layer + "_BSPLINE").description = desc + "; periodic B-spline"
        for k, r in enumerate(ref.rings):
            xdata = [
                (1000, ref.kind),
                (1000, AXIS_NAMES[ref.axis]),
                (1000, "".join(ref.plane)),
                (1071, ref.index if ref.kind == "slice" else -1),
                (1071, k),
                (1040, ref.position if ref.position is not None else ref.plane_coord),
            ]
            pl = msp.add_lwpolyline(
                r.tolist(), format="xy", close=True, dxfattribs={"layer": ref.layer}
            )
            pl.set_xdata(DXF_APPID, xdata)
            if splines:
                sp = msp.add_spline(dxfattribs={"layer": ref.layer + "_BSPLINE"})
                sp.set_closed([(u, v, 0.0) for u, v in r], degree=int(degree))
                sp.set_xdata(DXF_APPID, xdata)
    path = Path(path)
    with atomic_path(path, suffix=".dxf") as tmp:
        doc.saveas(tmp)
    return path


def export_all(
    model: Model,
    *,
    svg=None,
    dxf=None,
    bspline=None,
    degree: int = 3,
    which: str = "all",
    dxf_splines: bool = True,
) -> list[Path]:
    """The CLI's ``neusoga export``: any subset of SVG, DXF, B-spline JSON."""
    if svg is None and dxf is None and bspline is None:
        raise NeusogaError("nothing to export: give --svg, --dxf and/or --bspline")
    out: list[Path] = []
    if svg is not None:
        out += export_svg(model, svg, which=which)
    if dxf is not None:
        out.append(export_dxf(model, dxf, which=which, splines=dxf_splines, degree=degree))
    if bspline is not None:
        out.append(export_bspline_json(model, bspline, degree=degree, which=which))
    return out
