"""A readable summary of a symbolic model (``neusoga inspect``).

Counts per view and per axis, the bounding box in world coordinates, and the
symbolic compression: how many bytes and control points the model needs
against the point cloud it came from and the mesh it produces.

Named ``summary`` (not ``inspect``) so it never shadows the standard library.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..errors import NeusogaError
from ..model import AXIS_NAMES, VIEW_NAMES, Model, Sheet
from ..reference.psps import PLANE_AXES
from ..rings import signed_area

__all__ = ["format_summary", "model_bounds", "summarize"]

#: bytes per input point for the comparison: x, y, z as float32 (a binary PLY body)
POINT_BYTES = 12
#: bytes per mesh vertex (3 float32) and per triangle (uchar count + 3 int32): binary PLY
MESH_VERTEX_BYTES = 12
MESH_FACE_BYTES = 13
#: bytes per control point of the model as raw binary: (u, v) as float32
CONTROL_POINT_BYTES = 8


def _sheet_box(sheet: Sheet) -> tuple[np.ndarray, np.ndarray] | None:
    if sheet.empty:
        return None
    v = np.concatenate(sheet.rings, axis=0)
    return v.min(axis=0), v.max(axis=0)


def _intersect(ranges) -> tuple[float, float] | None:
    lo = max(r[0] for r in ranges)
    hi = min(r[1] for r in ranges)
    return (lo, hi) if lo <= hi else None


def model_bounds(model: Model, *, consensus: str | None = None, margin: bool = False):
    """Box of the solid in *normalized* coordinates, or None if the model is empty.

    The box of the control geometry that the consensus mode can reach:
    ``hull`` and ``vote`` (never above the visual hull, softMin never
    inflates) use the intersection of the views' extrusions;
    ``intersection`` uses the intersection of the three stacks' extents, a
    stack reaching ``alpha_i +- Delta / 2`` along its axis for its non-empty
    slices.

    ``margin=True`` widens it by the smoothing width: by ``delta`` in the
    planes and to the support ``alpha_i +- (Delta / 2 + h)`` of the PSPS
    weights along a stack axis (SPEC 4).  That is the box the 0.5
    iso-surface can reach: a sheet's field is not exactly 0 right outside
    its rings' box (near steep edges' vertices the windowed terms do not
    cancel, up to ~16 delta away), but it stays below 0.5 there: on the
    shipped fixtures and the torus model F > 0.5 reaches at most 0.08 delta
    beyond the box (tests/test_summary.py checks the 3D field).

    Returns
    -------
    (lo (3,), hi (3,)) float64, or None
    """
    mode = consensus or model.params.consensus
    p = model.params
    pad = p.delta if margin else 0.0
    per_axis: list[list[tuple[float, float]]] = [[], [], []]
    if mode in ("hull", "vote"):
        for a, sheet in enumerate(model.views):
            box = _sheet_box(sheet)
            if box is None:
                return None
            for j, c in enumerate(PLANE_AXES[a]):
                per_axis[c].append((box[0][j] - pad, box[1][j] + pad))
    else:
        for st in model.stacks:
            full = [i for i, s in enumerate(st.sheets) if not s.empty]
            if not full:
                return None
            half = st.spacing / 2.0 + (p.tau * st.spacing / 2.0 if margin else 0.0)
            per_axis[st.axis].append((st.positions[full[0]] - half, st.positions[full[-1]] + half))
            boxes = [_sheet_box(st.sheets[i]) for i in full]
            for j, c in enumerate(PLANE_AXES[st.axis]):
                per_axis[c].append(
                    (min(b[0][j] for b in boxes) - pad, max(b[1][j] for b in boxes) + pad)
                )
    out = [_intersect(r) for r in per_axis]
    if any(r is None for r in out):
        return None
    return np.array([r[0] for r in out]), np.array([r[1] for r in out])


def _sheet_stats(sheet: Sheet) -> dict:
    areas = [signed_area(r) for r in sheet.rings]
    return {
        "rings": len(sheet.rings),
        "outer": sum(1 for a in areas if a > 0),
        "holes": sum(1 for a in areas if a < 0),
        "control_points": sheet.n_vertices,
    }


def _mesh_counts(path) -> dict:
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise NeusogaError(f"cannot read mesh {path}: no such file")
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise NeusogaError(f"cannot read mesh {path}: {type(exc).__name__}: {exc}") from None
    return {
        "vertices": len(mesh.vertices),
        "faces": len(mesh.faces),
        "bytes": path.stat().st_size,
        "bytes_source": "file",
        "path": os.fspath(path),
    }


def summarize(model: Model, *, model_path=None, mesh_path=None) -> dict:
    """Every number ``neusoga inspect`` shows, as a JSON-ready dict.

    Parameters
    ----------
    model_path : path, optional
        The model file: its size is the model's byte count (else the compact
        JSON that `save_model` would write is measured).
    mesh_path : path, optional
        An output mesh to measure (vertices, faces, file bytes); else
        ``metadata["mesh_vertices"] / ["mesh_faces"]`` when present.
    """
    p = model.params
    views = []
    for a, sheet in enumerate(model.views):
        st = _sheet_stats(sheet)
        ua, va = PLANE_AXES[a]
        views.append(
            {"name": VIEW_NAMES[a], "axis": a, "plane": AXIS_NAMES[ua] + AXIS_NAMES[va], **st}
        )
    stacks = []
    for stk in model.stacks:
        per = [_sheet_stats(s) for s in stk.sheets]
        full = [i for i, s in enumerate(stk.sheets) if not s.empty]
        stacks.append(
            {
                "axis": AXIS_NAMES[stk.axis],
                "slices": len(stk.sheets),
                "nonempty": len(full),
                "rings": sum(s["rings"] for s in per),
                "holes": sum(s["holes"] for s in per),
                "control_points": sum(s["control_points"] for s in per),
                "spacing_world": stk.spacing * model.scale,
                "first_world": float(model.center[stk.axis] + model.scale * stk.positions[0]),
                "last_world": float(model.center[stk.axis] + model.scale * stk.positions[-1]),
                "max_rings_per_slice": max((s["rings"] for s in per), default=0),
            }
        )
    n_ctrl = sum(v["control_points"] for v in views) + sum(s["control_points"] for s in stacks)
    n_rings = sum(v["rings"] for v in views) + sum(s["rings"] for s in stacks)

    if model_path is not None and Path(model_path).is_file():
        model_bytes, model_bytes_source = Path(model_path).stat().st_size, "file"
    else:
        text = json.dumps(model.to_dict(), separators=(",", ":"))
        model_bytes, model_bytes_source = len(text.encode()), "compact JSON"
    binary_bytes = CONTROL_POINT_BYTES * n_ctrl

    bounds = {}
    for key, margin in (("box", False), ("support", True)):
        b = model_bounds(model, margin=margin)
        bounds[key] = (
            None
            if b is None
            else {
                # world axis-aligned box (of the rotated box for a frame="pca" model)
                "lo": model.world_box(b[0], b[1])[0].tolist(),
                "hi": model.world_box(b[0], b[1])[1].tolist(),
                "size": ((b[1] - b[0]) * model.scale).tolist(),
            }
        )

    md = model.metadata or {}
    comp: dict = {
        "model_bytes": model_bytes,
        "model_bytes_source": model_bytes_source,
        "model_binary_bytes": binary_bytes,
        "control_points": n_ctrl,
        "rings": n_rings,
    }
    n_points = md.get("n_points")
    if isinstance(n_points, (int, np.integer)) and n_points > 0:
        pb = POINT_BYTES * int(n_points)
        comp["input"] = {
            "points": int(n_points),
            "bytes": pb,
            "bytes_source": f"{POINT_BYTES} bytes/point (float32 xyz)",
            "points_per_control_point": int(n_points) / max(n_ctrl, 1),
            "ratio_bytes": pb / model_bytes,
            "ratio_binary": pb / max(binary_bytes, 1),
        }
    mesh = None
    if mesh_path is not None:
        mesh = _mesh_counts(mesh_path)
    elif isinstance(md.get("mesh_vertices"), (int, np.integer)) and isinstance(
        md.get("mesh_faces"), (int, np.integer)
    ):
        nv, nf = int(md["mesh_vertices"]), int(md["mesh_faces"])
        mesh = {
            "vertices": nv,
            "faces": nf,
            "bytes": MESH_VERTEX_BYTES * nv + MESH_FACE_BYTES * nf,
            "bytes_source": "binary PLY estimate from metadata",
        }
    if mesh is not None:
        mesh["vertices_per_control_point"] = mesh["vertices"] / max(n_ctrl, 1)
        mesh["ratio_bytes"] = mesh["bytes"] / model_bytes
        mesh["ratio_binary"] = mesh["bytes"] / max(binary_bytes, 1)
        comp["mesh"] = mesh

    return {
        "format_version": model.to_dict()["version"],
        "transform": model._transform_dict(),
        "params": {**asdict(p), "delta": p.delta, "pixel": p.pixel},
        "views": views,
        "stacks": stacks,
        "bounds": bounds,
        "compression": comp,
        "metadata": md,
    }


def _fmt_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if abs(n) < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024.0
    return f"{n:.1f} GiB"


def _g(x) -> str:
    return f"{x:.6g}"


def format_summary(s: dict, title: str = "model") -> str:
    """The text report of `summarize`."""
    p = s["params"]
    lines = [f"{title}  (format v{s['format_version']})"]
    c = s["transform"]["center"]
    lines.append(
        f"  transform  center ({', '.join(_g(x) for x in c)})  scale {_g(s['transform']['scale'])}"
    )
    if s["transform"].get("rotation") is not None:
        rows = "; ".join(" ".join(_g(x) for x in r) for r in s["transform"]["rotation"])
        lines.append(
            f"  rotation   [{rows}]  (frame {p.get('frame', 'axes')}: positions, "
            "spacings and sizes are along the frame axes)"
        )
    lines.append(
        f"  params     n={p['n']} delta={_g(p['delta'])} ({_g(p['delta_px'])} px) "
        f"eps={_g(p['eps'])} "
        f"tau={_g(p['tau'])} gamma={_g(p['gamma'])} R={p['raster']} K={p['slices']} "
        f"consensus={p['consensus']}"
    )
    lines.append(
        f"             simplify_px={_g(p['simplify_px'])}"
        + (f" thick_tol_px={_g(p['thick_tol_px'])}" if p.get("thick_tol_px") else "")
        + " radius="
        f"{'adaptive' if p['radius'] is None else p['radius']} radius_cap={p['radius_cap']} "
        f"min_points_px={p['min_points_px']} open_radius_cap={p.get('open_radius_cap')} "
        f"chord_factor={_g(p.get('chord_factor', 0.0))}"
    )
    ratio = p.get("outlier_ratio", 0.0)
    dropped = (s.get("metadata") or {}).get("outliers_dropped")
    lines.append(
        "             outliers: "
        + (
            f"k={p.get('outlier_k')} ratio={_g(ratio)}"
            + (f", {dropped} of the points dropped" if dropped is not None else "")
            if ratio
            else "no filter"
        )
    )
    auto = (s.get("metadata") or {}).get("consensus_auto")
    if auto:
        lines.append(
            f"             consensus auto chose {auto['chosen']}: F against the points at "
            f"{_g(auto['tol'])} ({auto['grid'][0]}^3): "
            + ", ".join(
                f"{m} {auto[m]['fscore']:.3f}" for m in auto.get("candidates", []) if m in auto
            )
        )
    if p.get("sheet_px"):
        lines.append(f"             sheet_px={p['sheet_px']}")
    from ..observe.cross import CROSS_MAX_POINTS

    meta = s.get("metadata") or {}
    for key, value, counts, what, otherwise in (
        (
            "borrow_spacings",
            f"{p.get('borrow_spacings') or 0:g}",
            "points_borrowed",
            "points borrowed along their tangent planes",
            "",
        ),
        ("mend_px", p.get("mend_px"), "slices_mended", "slices mended", ""),
        (
            "holes",
            p.get("holes") if p.get("holes") == "compartments" else None,
            "slices_compartments",
            "slices with compartments opened",
            "",
        ),
        (
            "cross_px",
            p.get("cross_px"),
            "slices_bridged",
            "slices bridged across the stacks",
            f": not bridged (a cloud of more than {CROSS_MAX_POINTS:,} points)",
        ),
    ):
        if not p.get(key):
            continue
        got = meta.get(counts)
        tail = f": {what} " + ", ".join(f"{k} {v}" for k, v in got.items()) if got else otherwise
        lines.append(f"             {key}={value}{tail}")
    lines.append("  views      name   plane  rings (outer/holes)  control points")
    for v in s["views"]:
        lines.append(
            f"             {v['name']:<6} {v['plane']:<6} {v['rings']:>5} "
            f"({v['outer']}/{v['holes']})"
            f"{'':>10}{v['control_points']:>8}"
        )
    lines.append(
        "  stacks     axis  slices  non-empty  rings  holes  control points  "
        "spacing  positions (world)"
    )
    for st in s["stacks"]:
        lines.append(
            f"             {st['axis']:<5} {st['slices']:>6} {st['nonempty']:>10} {st['rings']:>6} "
            f"{st['holes']:>6} {st['control_points']:>15}  {_g(st['spacing_world']):>7}  "
            f"{_g(st['first_world'])} .. {_g(st['last_world'])}"
        )
    for key, label in (("box", "bbox"), ("support", "support")):
        b = s["bounds"][key]
        if b is None:
            lines.append(f"  {label:<10} (empty model)")
        else:
            lines.append(
                f"  {label:<10} ({', '.join(_g(x) for x in b['lo'])}) .. "
                f"({', '.join(_g(x) for x in b['hi'])})  "
                f"size {' x '.join(_g(x) for x in b['size'])}"
            )
    cp = s["compression"]
    lines.append(
        f"  model      {cp['control_points']} control points in {cp['rings']} rings; "
        f"{_fmt_bytes(cp['model_bytes'])} ({cp['model_bytes_source']}), "
        f"{_fmt_bytes(cp['model_binary_bytes'])} as float32 (u, v)"
    )
    if "input" in cp:
        i = cp["input"]
        lines.append(
            f"  input      {i['points']} points, {_fmt_bytes(i['bytes'])} ({i['bytes_source']}): "
            f"{i['points_per_control_point']:.1f} points per control point, "
            f"x{i['ratio_bytes']:.1f} vs model file, x{i['ratio_binary']:.1f} vs float32"
        )
    else:
        lines.append("  input      (point count unknown: metadata has no n_points)")
    if "mesh" in cp:
        m = cp["mesh"]
        lines.append(
            f"  mesh       {m['vertices']} vertices, {m['faces']} faces, {_fmt_bytes(m['bytes'])} "
            f"({m['bytes_source']}): x{m['ratio_bytes']:.1f} vs model file, "
            f"x{m['ratio_binary']:.1f} vs float32"
        )
    else:
        lines.append("  mesh       (unknown: pass --mesh OUT.ply to measure one)")
    md = {
        k: v
        for k, v in s["metadata"].items()
        if k not in ("n_points", "mesh_vertices", "mesh_faces")
    }
    if md:
        text = json.dumps(md, default=str)
        lines.append(f"  metadata   {text if len(text) <= 200 else text[:197] + '...'}")
    return "\n".join(lines)
