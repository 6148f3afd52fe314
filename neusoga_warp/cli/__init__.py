"""The ``neusoga`` command line.

One module per command group (`reconstruct`: reconstruct, evaluate,
backends; `tools`: inspect, explain, export, csg; `report`; `bench`), their
shared options in `options`.  Heavy imports (scikit-image, trimesh, Warp,
PyOpenCL) happen inside the command handlers.  Every user error ends as one
line on stderr and exit status 2 (1 for an unexpected internal error, which
keeps its traceback).
"""

from __future__ import annotations

import argparse
import sys

from .. import __version__
from ..errors import NeusogaError
from . import bench, reconstruct, report, tools
from .options import CONSENSUS_MODES

__all__ = ["CONSENSUS_MODES", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="neusoga",
        description="NeuSOGA3D: point clouds to watertight solids and explainable symbolic models.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ap.add_argument("--version", action="version", version=f"neusoga-warp {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    for group in (reconstruct, tools, report, bench):
        group.register(sub)
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if not getattr(args, "func", None):
        ap.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except NeusogaError as exc:
        print(f"neusoga: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # output piped into e.g. `head`: not an error of ours; silence the
        # interpreter's flush of the closed pipe at exit
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("neusoga: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        print(
            "neusoga: error: out of memory; use a smaller --grid or --max-memory", file=sys.stderr
        )
        return 2
