"""The ``neusoga`` command line.

Heavy imports (scikit-image, trimesh, Warp, PyOpenCL) happen inside the
command handlers.  Every user error ends as one line on stderr and exit
status 2 (1 for an unexpected internal error, which keeps its traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import fields
from pathlib import Path

from . import __version__
from .errors import NeusogaError
from .model import Params

PARAM_HELP = {
    "n": "smoothness order of H(s, n), 1..8 (C^(n-1))",
    "delta_px": "contour smoothing width delta, in raster pixels (0: from the data)",
    "eps": "CSG soft-min blending radius eps (field units)",
    "tau": "PSPS transition fraction tau, in (0, 1]",
    "gamma": "slab overlap gamma (slab half-width = gamma * slice spacing)",
    "raster": "raster resolution R (pixels per side over [-1, 1])",
    "slices": "slices K per 2 units of the normalized domain, on every axis",
    "consensus": "final field: hull (Phase I), intersection (the paper), vote, "
    "auto (whichever of vote, intersection and hull fits the points best)",
    "simplify_px": "polygon simplification tolerance, pixels",
    "fit": "rings fitted to the points as control polygons, or the raster contour",
    "corner_deg": "turning angle (degrees) that keeps a fitted vertex as a sharp corner",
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
PARAM_CHOICES = {"frame": ["axes", "pca"], "fit": ["points", "raster"]}


def _log(args, msg: str) -> None:
    if not getattr(args, "quiet", False):
        print(msg, file=sys.stderr)


def _add_backend_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--backend",
        default="auto",
        choices=["auto", "numpy", "warp", "opencl"],
        help="compute backend (default: %(default)s = fastest present)",
    )
    p.add_argument(
        "--device",
        default=None,
        help="device: cpu, cuda, cuda:0, auto (Warp) or opencl:P:D (OpenCL)",
    )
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


def _add_param_args(p: argparse.ArgumentParser) -> None:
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


def _params_from(args, consensus: str) -> Params:
    kw = {f.name: getattr(args, f.name) for f in fields(Params) if f.name != "consensus"}
    return Params(consensus=consensus, **kw).validate()


def _memory(args):
    from .grid import parse_memory

    return parse_memory(args.max_memory) if args.max_memory else None


def _check_output(path: Path, allowed: set[str], what: str) -> None:
    from .io import atomic_path

    if path.suffix.lower() not in allowed:
        raise NeusogaError(
            f"cannot write {what} {path}: unknown format {path.suffix or '(none)'}; use one of "
            + ", ".join(sorted(allowed))
        )
    atomic_path(path)  # checks the directory is there and writable, creates nothing


def cmd_reconstruct(args) -> int:
    from .backends import get_backend
    from .io import load_points
    from .mesh import MESH_FORMATS, export_mesh, mesh_stats
    from .model import save_model
    from .pipeline import reconstruct

    out = Path(args.output)
    _check_output(out, MESH_FORMATS, "mesh")
    if args.model:
        _check_output(Path(args.model), {".json"}, "model")
    if args.grid < 2:
        raise NeusogaError(f"--grid must be >= 2, got {args.grid}")
    params = _params_from(args, args.consensus)
    t0 = time.perf_counter()
    points = load_points(args.input, sample=args.sample, seed=args.seed)
    t_load = time.perf_counter() - t0
    _log(args, f"read {len(points)} points from {args.input}")
    be = get_backend(args.backend, args.device)
    if args.verbose and getattr(be, "auto_reason", None):
        _log(args, be.auto_reason)
    show = False if args.quiet else None
    res = reconstruct(
        points,
        params,
        grid=args.grid,
        backend=args.backend,
        device=args.device,
        max_memory=_memory(args),
        show_progress=show,
    )
    res.timings.stages = {"load": t_load, **res.timings.stages}
    auto = res.model.metadata.get("consensus_auto")
    if auto:
        from .autoselect import describe

        _log(args, describe(auto))
    t1 = time.perf_counter()
    export_mesh(res.mesh, out)
    res.model.metadata.update(
        {
            "mesh_vertices": len(res.mesh.vertices),
            "mesh_faces": len(res.mesh.faces),
            "grid": args.grid,
        }
    )
    if args.model:
        save_model(res.model, args.model)
    res.timings.add("export", time.perf_counter() - t1)
    st = mesh_stats(res.mesh)
    _log(
        args,
        f"wrote {out}: {st['faces']} faces, watertight={st['watertight']}, "
        f"volume={st['volume']:.6g} ({res.backend}, {sum(res.timings.stages.values()):.2f} s)",
    )
    if args.model:
        _log(args, f"wrote {args.model}")
    if args.profile:
        print(res.timings.table(), file=sys.stderr)
    return 0


def cmd_evaluate(args) -> int:
    import numpy as np

    from .backends import get_backend
    from .grid import GridSpec, check_output_fits
    from .io import atomic_path
    from .mesh import MESH_FORMATS, export_mesh, mesh_from_field, mesh_stats
    from .model import load_model
    from .progress import Progress

    out = Path(args.output)
    _check_output(out, MESH_FORMATS | {".npy"}, "output")
    model = load_model(args.model)
    if args.consensus:
        model.params.consensus = args.consensus
        model.params.validate()
    grid = GridSpec.cube(args.grid)
    be = get_backend(args.backend, args.device)
    if args.verbose and getattr(be, "auto_reason", None):
        _log(args, be.auto_reason)
    t0 = time.perf_counter()
    prog = Progress(grid.shape[0], "field", enabled=False if args.quiet else None)
    if out.suffix.lower() == ".npy":
        # memory-mapped output: the volume never has to fit in memory
        with atomic_path(out) as tmp:
            vol = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float32, shape=grid.shape)
            be.evaluate_grid(model, grid, out=vol, max_memory=_memory(args), progress=prog)
            vol.flush()
            del vol
        prog.close()
        _log(
            args,
            f"wrote {out}: float32 {grid.shape} [x, y, z] over [-1, 1]^3 normalized "
            f"({be.label}, {time.perf_counter() - t0:.2f} s)",
        )
        return 0
    check_output_fits(grid, bytes_per_voxel=4 * 3)
    vol = be.evaluate_grid(model, grid, max_memory=_memory(args), progress=prog)
    prog.close()
    t_field = time.perf_counter() - t0
    mesh = mesh_from_field(vol, grid, model.center, model.scale, rotation=model.rotation)
    export_mesh(mesh, out)
    st = mesh_stats(mesh)
    _log(
        args,
        f"wrote {out}: {st['faces']} faces, watertight={st['watertight']} "
        f"(field {t_field:.2f} s on {be.label}, total {time.perf_counter() - t0:.2f} s)",
    )
    return 0


def cmd_backends(args) -> int:
    from .backends import get_backend, list_backends

    infos = list_backends()
    if args.json:
        print(json.dumps([i.__dict__ for i in infos], indent=2))
        return 0
    print(f"{'backend':<8} {'device':<22} {'usable':<7} detail")
    for i in infos:
        print(f"{i.name:<8} {i.device:<22} {'yes' if i.usable else 'no':<7} {i.detail}")
    try:
        be = get_backend("auto")
        print(f"\nauto -> {be.label}")
    except NeusogaError as exc:
        print(f"\nauto -> none ({exc})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="neusoga",
        description="NeuSOGA3D: point clouds to watertight solids and explainable symbolic models.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ap.add_argument("--version", action="version", version=f"neusoga-warp {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "reconstruct",
        help="points (or a sampled mesh) -> watertight mesh + model JSON",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "input",
        help="point cloud (.ply .xyz .txt .csv .pts .npy) "
        "or mesh (.obj .stl .off .ply .glb) with --sample",
    )
    p.add_argument("-o", "--output", required=True, help="output mesh (.ply .stl .obj .off .glb)")
    p.add_argument("--model", help="also write the symbolic model here (.json)")
    p.add_argument(
        "--grid",
        type=int,
        default=256,
        help="grid resolution G (G^3 over the domain) (default: 256)",
    )
    p.add_argument(
        "--consensus",
        default=Params().consensus,
        choices=["vote", "intersection", "hull", "auto"],
        help=f"consensus mode (default: {Params().consensus})",
    )
    p.add_argument(
        "--sample", type=int, default=None, help="sample N surface points from a mesh input"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of --sample (default: 0)")
    p.add_argument("--profile", action="store_true", help="print the time of every stage")
    _add_backend_args(p)
    _add_param_args(p)
    p.set_defaults(func=cmd_reconstruct)

    p = sub.add_parser(
        "evaluate", help="re-evaluate a saved model at any resolution (no points needed)"
    )
    p.add_argument("model", help="model JSON written by reconstruct --model")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        help="mesh (.ply .stl .obj .off .glb) "
        "or field volume (.npy, float32 [x, y, z], memory-mapped)",
    )
    p.add_argument("--grid", type=int, default=256, help="grid resolution G (default: 256)")
    p.add_argument(
        "--consensus",
        default=None,
        choices=["vote", "intersection", "hull"],
        help="override the model's consensus mode",
    )
    _add_backend_args(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "backends", help="list the backends and devices usable here, and why others are not"
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_backends)

    for modname in ("cli_model", "cli_extra", "cli_bench"):
        try:
            mod = __import__(f"neusoga_warp.{modname}", fromlist=["register"])
        except ImportError as exc:
            if f"neusoga_warp.{modname}" in str(exc) or modname in str(exc):
                continue
            raise
        mod.register(sub)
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


if __name__ == "__main__":
    raise SystemExit(main())
