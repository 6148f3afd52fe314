"""The ``neusoga`` command line.

One module per command group (`reconstruct`: reconstruct, evaluate,
backends; `tools`: inspect, explain, export, csg; `report`; `bench`; `dist`:
batch, mesh and evaluate's .zarr output, on Dask), their
shared options in `options`.  Heavy imports (scikit-image, trimesh, Warp,
PyOpenCL) happen inside the command handlers.  Every user error ends as one
line on stderr and exit status 2 (1 for an unexpected internal error, which
keeps its traceback).
"""

from __future__ import annotations

import argparse

from .. import __version__
from . import bench, dist, reconstruct, report, tools
from .options import CONSENSUS_MODES

__all__ = ["CONSENSUS_MODES", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    from ..clisafe import OneLineParser

    ap = OneLineParser(
        prog="neusoga",
        description="NeuSOGA3D: point clouds to watertight solids and explainable symbolic models.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ap.add_argument("--version", action="version", version=f"neusoga-warp {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    for group in (reconstruct, tools, report, bench, dist):
        group.register(sub)
    return ap


def main(argv=None) -> int:
    from ..clisafe import quiet_warp_init, run_command

    ap = build_parser()
    args = ap.parse_args(argv)
    if not getattr(args, "func", None):
        ap.print_help()
        return 2
    if getattr(args, "backend", None) in ("auto", "warp") or args.command == "backends":
        quiet_warp_init(verbose=bool(getattr(args, "verbose", False)))
    # one line on stderr for every failure; all outputs or none; SIGTERM cleans up
    return run_command(args.func, args)
