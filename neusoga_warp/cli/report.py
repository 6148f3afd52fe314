"""``neusoga report``: the one-page figure of a reconstruction (`neusoga_warp.tools.report`)."""

from __future__ import annotations

from .options import add_backend, add_consensus


def register(sub) -> None:
    p = sub.add_parser(
        "report", help="one-page figure: points, view and slice contours, hull, mesh"
    )
    p.add_argument("input", help="point cloud, or a mesh with --sample")
    p.add_argument("-o", "--output", required=True, help="figure (.png .pdf .svg)")
    p.add_argument(
        "--sample", type=int, default=None, help="sample N surface points from a mesh input"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of --sample (default: 0)")
    p.add_argument("--grid", type=int, default=96, help="grid of the drawn meshes (default: 96)")
    add_consensus(
        p,
        auto=True,
        default=None,
        help="consensus of the final mesh (default: auto, the best fit to the points)",
    )
    p.add_argument("--slices", type=int, default=4, help="slices drawn per axis (default: 4)")
    add_backend(p)
    p.set_defaults(func=cmd_report)


def cmd_report(args) -> int:
    from pathlib import Path

    from ..errors import NeusogaError
    from ..io import load_points
    from ..model import Params
    from ..tools.report import _pyplot, make_report

    out = Path(args.output)
    if out.suffix.lower() not in {".png", ".pdf", ".svg"}:
        raise NeusogaError(f"cannot write report {out}: use .png, .pdf or .svg")
    if args.grid < 8:
        raise NeusogaError(f"--grid must be >= 8, got {args.grid}")
    _pyplot()  # fail with the install hint before any work
    pts = load_points(args.input, sample=args.sample, seed=args.seed)
    params = Params() if args.consensus is None else Params(consensus=args.consensus)
    info = make_report(
        pts,
        out,
        params=params,
        grid=args.grid,
        backend=args.backend,
        slices_per_axis=args.slices,
        title=f"{Path(args.input).name}: {len(pts)} points",
    )
    print(
        f"wrote {info['output']} ({info['mode']}, {info['faces']} faces, "
        f"{'watertight' if info['watertight'] else 'not watertight'})"
    )
    return 0
