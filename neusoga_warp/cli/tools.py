"""CLI subcommands on saved models (`neusoga_warp.tools`): inspect, explain, export, csg.

``neusoga_warp.cli`` calls `register` on its subparsers and dispatches
``args.func(args)``; handlers return an exit code and raise `NeusogaError`
for user errors (printed on one line by ``cli.main``).  Heavy or optional
imports (trimesh, ezdxf, geomdl) happen inside the handlers.
"""

from __future__ import annotations

import argparse
import json
import sys

from .options import add_backend, add_consensus, add_device, check_output

__all__ = ["register"]


def register(subparsers) -> None:
    """Add ``inspect``, ``explain``, ``export`` and ``csg`` to an argparse subparsers object."""
    p = subparsers.add_parser(
        "inspect",
        help="summarize a symbolic model file",
        description="Parameters, sheets, rings and control points per view "
        "and axis, world bounding box, symbolic compression.",
    )
    p.add_argument("model", help="model JSON written by neusoga")
    p.add_argument("--mesh", help="an output mesh to compare against (vertices, faces, bytes)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=cmd_inspect)

    p = subparsers.add_parser(
        "explain",
        help="explain the field value at world points",
        description="Every term of the field at each --at point: views "
        "and their rings, PSPS weights and slices, consensus "
        "steps. The terms recombine to the field value.",
    )
    p.add_argument("model")
    p.add_argument(
        "--at",
        nargs=3,
        type=float,
        action="append",
        required=True,
        metavar=("X", "Y", "Z"),
        help="a world point (repeat for several)",
    )
    add_consensus(p, auto=False, default=None, help="override the model's consensus mode")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=cmd_explain)

    p = subparsers.add_parser(
        "export",
        help="export sections and views to SVG, DXF, B-splines",
        description="World coordinates (a frame=pca model: 2D drawings in its principal-axes "
        "frame, B-splines in world). --svg DIR writes one file per view "
        "and per axis; --svg FILE.svg one layered file.",
    )
    p.add_argument("model")
    p.add_argument("--svg", metavar="DIR|FILE", help="SVG directory or .svg file")
    p.add_argument("--dxf", metavar="FILE", help="DXF file (closed LWPOLYLINE per ring)")
    p.add_argument("--bspline", metavar="FILE", help="closed B-splines, geomdl JSON")
    p.add_argument("--degree", type=int, default=3, help="B-spline degree (default 3)")
    p.add_argument(
        "--which",
        default="all",
        choices=("all", "views", "slices", "slices-x", "slices-y", "slices-z"),
    )
    p.add_argument(
        "--no-dxf-splines", action="store_true", help="do not add SPLINE entities to the DXF"
    )
    p.set_defaults(func=cmd_export)

    p = subparsers.add_parser(
        "csg",
        help="union / intersection / difference of two models",
        description="Shape-preserving CSG (SPEC 3) of two saved models on "
        "a common world grid, meshed at 0.5.",
    )
    p.add_argument("op", choices=("union", "intersection", "difference"))
    p.add_argument("a", help="model A (JSON)")
    p.add_argument("b", help="model B (JSON); difference is A minus B")
    p.add_argument("-o", "--output", help="output mesh (.ply, .stl, .obj, .off, .glb)")
    p.add_argument("--grid", type=int, default=128, help="cells on the longest side (default 128)")
    p.add_argument("--eps", type=float, help="blending radius (default: model A's eps)")
    p.add_argument("--npy", help="also write the combined volume (float32 [x,y,z]) here")
    add_backend(p, default="numpy", help="field backend (default numpy)")
    add_device(p)
    p.set_defaults(func=cmd_csg)


def _load(path):
    from ..model import load_model

    return load_model(path)


def cmd_inspect(args: argparse.Namespace) -> int:
    from ..tools.summary import format_summary, summarize

    s = summarize(_load(args.model), model_path=args.model, mesh_path=args.mesh)
    if args.json:
        print(json.dumps(s, indent=2, default=str))
    else:
        print(format_summary(s, title=str(args.model)))
    return 0


def cmd_explain(args: argparse.Namespace) -> int:
    from ..tools.explain import explain_points, format_explanation

    model = _load(args.model)
    res = explain_points(model, args.at, consensus=args.consensus)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print("\n\n".join(format_explanation(e) for e in res))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from ..tools.cad import export_all

    model = _load(args.model)
    written = export_all(
        model,
        svg=args.svg,
        dxf=args.dxf,
        bspline=args.bspline,
        degree=args.degree,
        which=args.which,
        dxf_splines=not args.no_dxf_splines,
    )
    for p in written:
        print(f"wrote {p}")
    return 0


def cmd_csg(args: argparse.Namespace) -> int:
    from ..backends import get_backend
    from ..errors import NeusogaError
    from ..tools.csg import csg, save_volume

    if args.output is None and args.npy is None:
        raise NeusogaError("csg: give -o OUT.ply (mesh) and/or --npy OUT.npy (volume)")
    if args.output is not None:
        from ..mesh import MESH_FORMATS

        check_output(args.output, MESH_FORMATS, "mesh")  # before the (long) evaluation
    a, b = _load(args.a), _load(args.b)
    be = get_backend(args.backend, args.device)
    res = csg(
        args.op, a, b, resolution=args.grid, eps=args.eps, backend=be, mesh=args.output is not None
    )
    g = res.grid
    print(
        f"{args.op}: grid {g.shape[0]}x{g.shape[1]}x{g.shape[2]} cell {g.spacing[0]:.6g} "
        f"(world), eps {res.eps:g}, backend {be.label}",
        file=sys.stderr,
    )
    if args.npy is not None:
        p, side = save_volume(
            args.npy, res.volume, g, op=args.op, eps=res.eps, sources=(args.a, args.b)
        )
        print(f"wrote {p} (+ {side.name})")
    if res.mesh is not None:
        from ..mesh import export_mesh

        export_mesh(res.mesh, args.output)
        print(
            f"wrote {args.output}: {len(res.mesh.vertices)} vertices, {len(res.mesh.faces)} faces"
        )
    return 0
