"""Options shared by the ``neusoga`` commands, each declared once.

Backend / device / memory, consensus (from `CONSENSUS_MODES`), the SPEC
parameters, and the output-format check every command that writes a file
runs before any work.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields
from pathlib import Path

from ..backends import BACKEND_NAMES
from ..model import Params
from ..reference.consensus import CONSENSUS_MODES

__all__ = [
    "CONSENSUS_MODES",
    "PARAM_CHOICES",
    "PARAM_HELP",
    "add_backend",
    "add_backend_args",
    "add_consensus",
    "add_device",
    "add_param_args",
    "check_output",
    "log",
    "memory",
    "params_from",
]

PARAM_HELP = {
    "n": "smoothness order of H(s, n), 1..8 (C^(n-1))",
    "psps_n": "smoothness order of H in the PSPS blend between slices, 1..8 (1: a linear "
    "loft from slice to slice; n as in SPEC 4 terraces the surface at every slice)",
    "delta_px": "contour smoothing width delta, in raster pixels (0: from the data)",
    "eps": "CSG soft-min blending radius eps (field units)",
    "tau": "PSPS transition fraction tau, in (0, 1]",
    "gamma": "slab overlap gamma (slab half-width = gamma * slice spacing)",
    "raster": "raster resolution R (pixels per side over [-1, 1])",
    "slices": "slices K per 2 units of the normalized domain, on every axis (0: from the "
    "number of points, 64 from 10^4 points on)",
    "consensus": "final field: hull (Phase I), intersection (the paper), vote, "
    "auto (whichever of vote, intersection and hull fits the points best)",
    "simplify_px": "polygon simplification tolerance, pixels (fit=points: at least "
    "one point spacing)",
    "thick_tol_px": "fit=points: the control polygon's coarser tolerance, pixels, on chains "
    "along a thick part of the solid (at most half its local half-thickness and a tenth of "
    "the ring's radius; 0: the fine tolerance everywhere)",
    "fit": "rings fitted to the points as control polygons, or the raster contour",
    "corner_deg": "turning angle (degrees) that keeps a fitted vertex as a sharp corner",
    "fit_spacing": "fit=points: the fit's reach and smoothing follow the point spacing "
    "around each ring sample (local; never below the image's median) or the median (global)",
    "holes": "slices' holes: compartments (nested, and the compartments of a cabinet built "
    "of panels, walled by two faces and divided by shelves, are open), nested (a boundary "
    "inside an enclosed region bounds a hole, even-odd) or fill (everything a boundary "
    "encloses is solid, SPEC 6.4)",
    "borrow_spacings": "a slice's raster also holds the points within this many slice "
    "spacings, moved along their tangent planes onto it (an edge-on wall's dotted line "
    "fills in; 0: off, the slab's own points only)",
    "cross_px": "a slice gains the gaps within this many pixels of its solid that the "
    "crossing slices of both other stacks hold solid, where that joins two of its parts or "
    "closes a large loop (a thin wall seen edge-on; 0: off)",
    "radius": "fixed closing radius in pixels (default: adaptive)",
    "radius_cap": "largest adaptive closing radius, pixels",
    "min_points_px": "points a pixel needs to count as occupied",
    "open_radius_cap": (
        "sparse rings that never filled may close up to this radius, pixels (0: off)"
    ),
    "chord_factor": "fill the closing's scallops with chords between boundary dots up to "
    "this many closing radii long, 0..2 (0: off)",
    "sheet_px": "parts of a slice thinner than 2*sheet_px+1 pixels (a sheet seen edge-on) "
    "grow to that thickness (0: off)",
    "mend_px": "fill a region both neighbouring slices filled and a slice did not, if at "
    "least 2*mend_px+1 pixels wide (a sparse slab's unclosed ring; 0: off)",
    "outlier_k": "neighbours the local outlier filter compares a point with",
    "outlier_ratio": "drop a point whose k-th neighbour is this many times farther than its "
    "neighbours' own (0: off)",
    "frame": "slicing frame: axes (the world axes) or pca (the cloud's principal axes, "
    "for objects not aligned with the axes; the mesh is mapped back to world)",
}
#: choices of the str parameters that have a fixed set of values
PARAM_CHOICES = {
    "frame": ["axes", "pca"],
    "fit": ["points", "raster"],
    "fit_spacing": ["local", "global"],
    "holes": ["compartments", "nested", "fill"],
}


def log(args, msg: str) -> None:
    """A message on stderr unless ``--quiet``."""
    if not getattr(args, "quiet", False):
        print(msg, file=sys.stderr)


def add_backend(
    p: argparse.ArgumentParser,
    default: str = "auto",
    help: str = "compute backend (default: %(default)s = fastest present)",
) -> None:
    """``--backend``: one of `neusoga_warp.backends.BACKEND_NAMES`."""
    p.add_argument("--backend", default=default, choices=list(BACKEND_NAMES), help=help)


def add_device(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--device",
        default=None,
        help="device: cpu, cuda, cuda:0, auto (Warp) or opencl:P:D (OpenCL)",
    )


def add_backend_args(p: argparse.ArgumentParser) -> None:
    """``--backend --device --max-memory --quiet --verbose`` of the field-evaluating commands."""
    add_backend(p)
    add_device(p)
    p.add_argument(
        "--max-memory",
        default=None,
        help="working-memory budget for chunked grid evaluation, e.g. 512M, 2G "
        "(default: a quarter of available memory, 256M..4G)",
    )
    p.add_argument("--quiet", "-q", action="store_true", help="no progress or messages")
    p.add_argument(
        "--verbose", "-v", action="store_true", help="say what was chosen and how long it took"
    )


def add_consensus(p: argparse.ArgumentParser, *, auto: bool, default, help: str) -> None:
    """``--consensus``: one of `CONSENSUS_MODES`, and ``auto`` where the points are at hand."""
    choices = [*CONSENSUS_MODES, "auto"] if auto else list(CONSENSUS_MODES)
    p.add_argument("--consensus", default=default, choices=choices, help=help)


def add_param_args(p: argparse.ArgumentParser) -> None:
    """One option per SPEC parameter of `Params` (but consensus, see `add_consensus`)."""
    g = p.add_argument_group("method parameters (SPEC.md)")
    defaults = Params()
    for f in fields(Params):
        if f.name == "consensus":
            continue
        default = getattr(defaults, f.name)
        typ = type(default) if default is not None else int
        g.add_argument(
            f"--{f.name.replace('_', '-')}",
            dest=f.name,
            type=typ,
            default=default,
            choices=PARAM_CHOICES.get(f.name),
            help=f"{PARAM_HELP.get(f.name, '')} "
            f"(default: {'adaptive' if default is None else default})",
        )


def params_from(args, consensus: str) -> Params:
    kw = {f.name: getattr(args, f.name) for f in fields(Params) if f.name != "consensus"}
    return Params(consensus=consensus, **kw).validate()


def memory(args):
    """``--max-memory`` in bytes, or None."""
    from ..grid import parse_memory

    return parse_memory(args.max_memory) if args.max_memory else None


def check_output(path: Path, allowed: set[str], what: str) -> None:
    """Refuse an output of unknown format or in a missing / unwritable folder, before any work."""
    from ..io import check_output as check

    check(path, allowed, what)
