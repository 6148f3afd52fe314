"""``neusoga reconstruct``, ``evaluate`` and ``backends``: the pipeline and the field."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ..errors import NeusogaError
from ..model import Params
from .options import (
    add_backend_args,
    add_consensus,
    add_param_args,
    check_output,
    log,
    memory,
    params_from,
)

__all__ = ["cmd_backends", "cmd_evaluate", "cmd_reconstruct", "register"]


def register(sub) -> None:
    """Add ``reconstruct``, ``evaluate`` and ``backends`` to an argparse subparsers object."""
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
    add_consensus(
        p,
        auto=True,
        default=Params().consensus,
        help=f"consensus mode (default: {Params().consensus})",
    )
    p.add_argument(
        "--sample", type=int, default=None, help="sample N surface points from a mesh input"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of --sample (default: 0)")
    p.add_argument("--profile", action="store_true", help="print the time of every stage")
    add_backend_args(p)
    add_param_args(p)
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
    add_consensus(p, auto=False, default=None, help="override the model's consensus mode")
    add_backend_args(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "backends", help="list the backends and devices usable here, and why others are not"
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_backends)


def cmd_reconstruct(args) -> int:
    from ..backends import get_backend
    from ..io import load_points
    from ..mesh import MESH_FORMATS, export_mesh, mesh_stats
    from ..model import save_model
    from ..pipeline import reconstruct

    out = Path(args.output)
    check_output(out, MESH_FORMATS, "mesh")
    if args.model:
        check_output(Path(args.model), {".json"}, "model")
    if args.grid < 2:
        raise NeusogaError(f"--grid must be >= 2, got {args.grid}")
    params = params_from(args, args.consensus)
    t0 = time.perf_counter()
    points = load_points(args.input, sample=args.sample, seed=args.seed)
    t_load = time.perf_counter() - t0
    log(args, f"read {len(points)} points from {args.input}")
    be = get_backend(args.backend, args.device)
    if args.verbose and getattr(be, "auto_reason", None):
        log(args, be.auto_reason)
    show = False if args.quiet else None
    res = reconstruct(
        points,
        params,
        grid=args.grid,
        backend=args.backend,
        device=args.device,
        max_memory=memory(args),
        show_progress=show,
    )
    res.timings.stages = {"load": t_load, **res.timings.stages}
    auto = res.model.metadata.get("consensus_auto")
    if auto:
        from ..autoselect import describe

        log(args, describe(auto))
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
    log(
        args,
        f"wrote {out}: {st['faces']} faces, watertight={st['watertight']}, "
        f"volume={st['volume']:.6g} ({res.backend}, {sum(res.timings.stages.values()):.2f} s)",
    )
    if args.model:
        log(args, f"wrote {args.model}")
    if args.profile:
        print(res.timings.table(), file=sys.stderr)
    return 0


def cmd_evaluate(args) -> int:
    import numpy as np

    from ..backends import get_backend
    from ..grid import GridSpec, check_output_fits
    from ..io import atomic_path
    from ..mesh import MESH_FORMATS, export_mesh, mesh_from_field, mesh_stats
    from ..model import load_model
    from ..progress import Progress

    out = Path(args.output)
    check_output(out, MESH_FORMATS | {".npy"}, "output")
    model = load_model(args.model)
    if args.consensus:
        model.params.consensus = args.consensus
        model.params.validate()
    grid = GridSpec.cube(args.grid)
    be = get_backend(args.backend, args.device)
    if args.verbose and getattr(be, "auto_reason", None):
        log(args, be.auto_reason)
    t0 = time.perf_counter()
    prog = Progress(grid.shape[0], "field", enabled=False if args.quiet else None)
    if out.suffix.lower() == ".npy":
        # memory-mapped output: the volume never has to fit in memory
        with atomic_path(out) as tmp:
            vol = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float32, shape=grid.shape)
            be.evaluate_grid(model, grid, out=vol, max_memory=memory(args), progress=prog)
            vol.flush()
            del vol
        prog.close()
        log(
            args,
            f"wrote {out}: float32 {grid.shape} [x, y, z] over [-1, 1]^3 normalized "
            f"({be.label}, {time.perf_counter() - t0:.2f} s)",
        )
        return 0
    check_output_fits(grid, bytes_per_voxel=4 * 3)
    vol = be.evaluate_grid(model, grid, max_memory=memory(args), progress=prog)
    prog.close()
    t_field = time.perf_counter() - t0
    mesh = mesh_from_field(vol, grid, model.center, model.scale, rotation=model.rotation)
    export_mesh(mesh, out)
    st = mesh_stats(mesh)
    log(
        args,
        f"wrote {out}: {st['faces']} faces, watertight={st['watertight']} "
        f"(field {t_field:.2f} s on {be.label}, total {time.perf_counter() - t0:.2f} s)",
    )
    return 0


def cmd_backends(args) -> int:
    from ..backends import get_backend, list_backends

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
