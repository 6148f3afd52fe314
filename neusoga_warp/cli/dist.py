"""Dataset-scale commands on Dask (the ``[dist]`` extra): ``batch``, ``mesh``, and the
``.zarr`` output of ``evaluate`` (`evaluate_zarr`, called by ``evaluate``).

Every entry point checks the extra first: without dask, distributed and
zarr it fails with one line and the install hint.
"""

from __future__ import annotations

import sys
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

#: exit status of a batch that ran but in which some shapes failed
EXIT_SHAPES_FAILED = 3


def add_cluster_args(p) -> None:
    g = p.add_argument_group("Dask cluster")
    g.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="address of a running Dask scheduler, e.g. tcp://host:8786 (default: "
        "DASK_SCHEDULER_ADDRESS, else an in-process LocalCluster of one process per core)",
    )
    g.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes of the in-process LocalCluster (default: usable cores)",
    )


def register(sub) -> None:
    p = sub.add_parser(
        "batch",
        help="reconstruct many shapes on Dask: meshes, models and a manifest (resumable)",
        description="One reconstruction per input shape, on a Dask cluster. Writes "
        "OUT_DIR/meshes/ID.ply, OUT_DIR/models/ID.json and one row per shape in "
        "OUT_DIR/manifest.jsonl; a rerun skips the shapes already complete. Exit status 0: "
        f"every shape reconstructed; {EXIT_SHAPES_FAILED}: some failed (see the manifest); "
        "2: bad arguments.",
    )
    p.add_argument(
        "inputs",
        nargs="+",
        metavar="INPUT",
        help="point clouds or meshes, folders (searched recursively), globs ('data/**/*.off'), "
        "or manifests (.csv with a 'path' column, .jsonl of paths or {\"path\": ...})",
    )
    p.add_argument("-o", "--output", required=True, metavar="OUT_DIR", help="output folder")
    p.add_argument("--sample", type=int, default=None, help="sample N surface points from meshes")
    p.add_argument("--seed", type=int, default=0, help="seed of --sample (default: 0)")
    p.add_argument("--grid", type=int, default=256, help="grid resolution G (default: 256)")
    p.add_argument(
        "--format", default="ply", choices=["ply", "stl", "obj", "off", "glb"], help="mesh format"
    )
    p.add_argument(
        "--metrics",
        default=None,
        metavar="GT_DIR|self",
        help="score every mesh (F-score, Chamfer-L1) against the ground-truth mesh of the same "
        "file stem in GT_DIR, or against the input mesh itself ('self')",
    )
    p.add_argument(
        "--metric-samples",
        type=int,
        default=100_000,
        help="surface samples per mesh for --metrics (default: 100000)",
    )
    add_consensus(p, auto=True, default=Params().consensus, help="consensus mode")
    add_cluster_args(p)
    add_backend_args(p)
    add_param_args(p)
    # each shape's outputs appear as they finish (the manifest lists them; a rerun
    # resumes): not one all-or-nothing transaction (clisafe.run_command)
    p.set_defaults(func=cmd_batch, transactional=False)

    p = sub.add_parser(
        "mesh",
        help="watertight mesh of a .zarr field (from evaluate -o F.zarr), brick by brick on Dask",
    )
    p.add_argument("field", help="field store written by 'neusoga evaluate MODEL.json -o F.zarr'")
    p.add_argument("-o", "--output", required=True, help="output mesh (.ply .stl .obj .off .glb)")
    p.add_argument(
        "--brick", type=int, default=None, help="cells per brick side (default: the store's chunk)"
    )
    p.add_argument(
        "--local", action="store_true", help="mesh brick after brick in this process (no Dask)"
    )
    add_cluster_args(p)
    p.add_argument("--quiet", "-q", action="store_true", help="no messages")
    p.set_defaults(func=cmd_mesh)


def add_evaluate_args(p) -> None:
    """The options ``evaluate -o F.zarr`` adds (called by the evaluate command's parser)."""
    p.add_argument(
        "--brick",
        type=int,
        default=256,
        help="brick (Zarr chunk) edge of a .zarr output, samples (default: 256)",
    )
    add_cluster_args(p)


def cmd_batch(args) -> int:
    from ..dist.batch import run_batch

    params = params_from(args, args.consensus)
    res = run_batch(
        args.inputs,
        args.output,
        sample=args.sample,
        seed=args.seed,
        params=params,
        grid=args.grid,
        backend=args.backend,
        device=args.device,
        scheduler=args.scheduler,
        workers=args.workers,
        metrics=args.metrics,
        metric_samples=args.metric_samples,
        mesh_format=args.format,
        max_memory=memory(args),
        progress=False if args.quiet else None,
        log=None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True)),
    )
    if not args.quiet:
        print(res.table())
        print(f"manifest: {res.manifest}")
    return EXIT_SHAPES_FAILED if res.summary["failed"] else 0


def evaluate_zarr(args) -> int:
    """``evaluate MODEL.json -o F.zarr``: the field brick by brick on Dask into a Zarr store."""
    from ..dist import require_dist

    require_dist("a .zarr output")
    from ..dist.bricks import BRICK_MEMORY, evaluate_to_zarr
    from ..grid import GridSpec
    from ..model import load_model

    model = load_model(args.model)
    if args.consensus:
        model.params.consensus = args.consensus
        model.params.validate()
    grid = GridSpec.cube(args.grid)
    info = evaluate_to_zarr(
        model,
        grid,
        args.output,
        brick=args.brick,
        backend=args.backend,
        device=args.device,
        max_memory=memory(args) or BRICK_MEMORY,  # per brick
        scheduler=args.scheduler,
        workers=args.workers,
        log=None if args.quiet else (lambda m: log(args, m)),
    )
    log(
        args,
        f"wrote {info['path']}: float32 {grid.shape} [x, y, z] in {info['bricks']} bricks of "
        f"{info['brick']}^3, {info['bytes'] / 2**20:.1f} MiB ({', '.join(info['backends'])}, "
        f"{info['seconds']:.2f} s)",
    )
    return 0


def cmd_mesh(args) -> int:
    from ..dist import require_dist
    from ..dist.bricks import mesh_zarr
    from ..mesh import MESH_FORMATS, export_mesh, mesh_stats

    out = Path(args.output)
    check_output(out, MESH_FORMATS, "mesh")
    require_dist("neusoga mesh")
    if Path(args.field).suffix.lower() != ".zarr":
        raise NeusogaError(f"neusoga mesh reads a .zarr field store, got {args.field}")
    mesh = mesh_zarr(
        args.field,
        brick=args.brick,
        scheduler=args.scheduler,
        workers=args.workers,
        local=args.local,
        log=None if args.quiet else (lambda m: log(args, m)),
    )
    export_mesh(mesh, out)
    st = mesh_stats(mesh)
    log(
        args,
        f"wrote {out}: {st['faces']} faces, watertight={st['watertight']}, "
        f"volume={st['volume']:.6g}",
    )
    return 0
