"""Reconstruction quality of NeuSOGA3D against the methods users would pick instead.

    python bench/quality.py                                   # everything (long)
    python bench/quality.py --shapes torus sphere --points 10000 --grid 128 \\
        --noise clean --peers poisson --out bench/results/quality

Shapes: every mesh in ../shared/data (or ``--data``) plus the synthetic solids
of tests/synthetic.py (ground-truth mesh = marching cubes of the analytic
signed distance at 256^3; IoU against the analytic inside).  Point clouds are
sampled on the ground-truth mesh (seeded), under these conditions:

* ``clean``       at every ``--points`` size (default 3k, 10k, 100k);
* ``gauss``       Gaussian noise, sigma = 0.5% of the bbox diagonal per axis;
* ``outliers``    5% of the points replaced by uniform points in the bbox
                  padded by 5% per side;
* ``nonuniform``  density varying 1:10 along x (rejection sampling);

the last three at ``--noise-points`` (default 10k).

Methods, one row each: our three consensus modes (one observation, one
``evaluate_grid(parts=True)``, combined with ``reference.consensus``), ``auto``
(whichever of vote, intersection and hull `neusoga_warp.autoselect` picks against
the input points, on its coarse grid; its time includes that choice) and the
peers: Open3D screened Poisson (depth 8, normals estimated from 30 neighbours
and oriented with ``orient_normals_consistent_tangent_plane(15)``), the same
with the vertices of the lowest 5% Poisson density removed, ball pivoting
(radii 1, 2, 4 x the mean neighbour spacing) and the alpha shape (alpha = 4 x
the mean neighbour spacing).  Missing Open3D -> the peer rows say
"not installed" with the install hint.

Metrics: neusoga_warp.metrics (Chamfer-L1 and F-scores in units of the
ground truth's bbox diagonal, 100k samples per mesh; IoU on 64^3 points
where the ground truth is watertight).  Output: ``OUT.md`` (tables),
``OUT.json`` (every row; rewritten after each shape, so a partial run keeps
its results) and ``OUT_gallery/<shape>.png`` (input, ours, best peer).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import traceback
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

OURS = ("hull", "intersection", "vote", "auto")
PEERS = ("poisson", "poisson_trim", "bpa", "alpha")
PEER_HINT = 'not installed: pip install "neusoga-warp[bench]"'
CONDITIONS = ("clean", "gauss", "outliers", "nonuniform")
#: synthetic solids (tests/synthetic.py), prefixed so they never clash with a
#: shared mesh of the same name (the shared data has a torus too)
SYNTHETIC = ("syn-sphere", "syn-box", "syn-torus", "syn-l_block", "syn-two_boxes")


# -- ground truths ----------------------------------------------------------
def _box_sdf(x, lo, hi):
    c, h = (np.asarray(lo) + hi) / 2, (np.asarray(hi) - lo) / 2
    q = np.abs(x - c) - h
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)


def synthetic_sdf(name):
    """Signed distance (negative inside) of the tests/synthetic.py solid ``name``."""
    from synthetic import SHAPES  # noqa: F401  (same parameters as below)

    name = name.removeprefix("syn-")
    if name == "sphere":
        return lambda x: np.linalg.norm(x, axis=-1) - 0.8
    if name == "torus":
        return lambda x: np.hypot(np.hypot(x[..., 0], x[..., 1]) - 0.7, x[..., 2]) - 0.25
    boxes = {
        "box": [((-0.6, -0.4, -0.3), (0.6, 0.4, 0.3))],
        "l_block": [((-0.6, -0.6, -0.3), (0.6, 0.0, 0.3)), ((-0.6, -0.6, -0.3), (0.0, 0.6, 0.3))],
        "two_boxes": [((-0.7, -0.3, -0.3), (-0.1, 0.3, 0.3)), ((0.2, -0.2, -0.5), (0.7, 0.4, 0.1))],
    }[name]
    return lambda x: np.min([_box_sdf(x, lo, hi) for lo, hi in boxes], axis=0)


def synthetic_truth(name, res=256):
    import trimesh
    from skimage.measure import marching_cubes

    sdf = synthetic_sdf(name)
    h = 2.0 / res
    ax = -1 + (np.arange(res) + 0.5) * h
    X = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1)
    vol = np.pad(sdf(X), 1, constant_values=1.0)
    v, f, _, _ = marching_cubes(vol, 0.0, spacing=(h, h, h))
    m = trimesh.Trimesh(v - 1 - 0.5 * h, f[:, ::-1], process=True)
    if m.volume < 0:
        m.invert()
    return m, (lambda x: sdf(x) < 0)


def load_truths(names, data_dir: Path):
    import trimesh

    from neusoga_warp.io import _read_trimesh

    out = {}
    files = {
        p.stem: p
        for p in sorted(data_dir.glob("*"))
        if p.suffix.lower() in {".off", ".obj", ".stl", ".ply", ".glb"}
    }
    for name in names:
        if name in SYNTHETIC:
            out[name] = synthetic_truth(name)
        elif name in files:
            m = _read_trimesh(files[name])
            m = trimesh.Trimesh(m.vertices, m.faces, process=True)
            out[name] = (m, None)
        else:
            raise SystemExit(f"unknown shape {name!r}; have {sorted(files) + list(SYNTHETIC)}")
    return out


def all_shape_names(data_dir: Path):
    return sorted(
        p.stem
        for p in data_dir.glob("*")
        if p.suffix.lower() in {".off", ".obj", ".stl", ".ply", ".glb"}
    ) + list(SYNTHETIC)


# -- inputs -------------------------------------------------------------------
def make_points(mesh, n, condition, seed=0):
    from neusoga_warp.io import sample_mesh
    from neusoga_warp.metrics import diagonal

    rng = np.random.default_rng(seed)
    diag = diagonal(mesh)
    if condition == "nonuniform":
        p = sample_mesh(mesh, 12 * n, seed=seed)
        lo, hi = mesh.bounds
        t = (p[:, 0] - lo[0]) / max(hi[0] - lo[0], 1e-12)
        keep = rng.uniform(size=len(p)) < (0.1 + 0.9 * t)  # density 1:10 along x
        p = p[keep]
        return p[rng.permutation(len(p))[:n]]
    p = sample_mesh(mesh, n, seed=seed)
    if condition == "gauss":
        p = p + rng.normal(0.0, 0.005 * diag, p.shape)
    elif condition == "outliers":
        k = round(0.05 * n)
        lo, hi = mesh.bounds
        pad = 0.05 * (hi - lo)
        idx = rng.choice(n, k, replace=False)
        p[idx] = rng.uniform(lo - pad, hi + pad, (k, 3))
    return p


# -- methods ------------------------------------------------------------------
def run_ours(points, grid, params, backend):
    """{mode: (mesh or None, seconds, error)} and the model; one evaluation for all modes."""
    from neusoga_warp import reference as ref
    from neusoga_warp.errors import NeusogaError
    from neusoga_warp.grid import GridSpec
    from neusoga_warp.mesh import mesh_from_field
    from neusoga_warp.pipeline import build_model

    t0 = time.perf_counter()
    model = build_model(points, params, resolve=False)  # auto is chosen below, on the parts
    t_obs = time.perf_counter() - t0
    g = GridSpec.cube(grid)
    t0 = time.perf_counter()
    parts = backend.evaluate_grid(model, g, consensus="vote", parts=True)
    t_field = time.perf_counter() - t0
    out = {}
    for mode in OURS[:-1]:
        t0 = time.perf_counter()
        F = ref.consensus_from_parts(parts, mode, model.params.eps)
        try:
            mesh, err = (
                mesh_from_field(F, g, model.center, model.scale, rotation=model.rotation),
                None,
            )
            if len(mesh.faces) == 0:
                mesh, err = None, "empty mesh"
        except NeusogaError as exc:
            mesh, err = None, str(exc)
        out[mode] = (mesh, t_obs + t_field + time.perf_counter() - t0, err)
    # auto (neusoga_warp.autoselect): the library's choice against the points the
    # outlier filter kept (as build_model makes it), on the coarse select_grid as
    # resolve_consensus makes it; the winner's mesh on this grid is the one above.
    # Its time: the coarse fields, meshes and scores, plus the winner's own meshing
    from neusoga_warp.autoselect import choose_consensus, select_grid
    from neusoga_warp.observe.outliers import outlier_mask

    t0 = time.perf_counter()
    p = model.params
    kept = points[~outlier_mask(points, k=p.outlier_k, ratio=p.outlier_ratio)]
    gc = GridSpec.cube(select_grid(p))
    mode, scores, _, _ = choose_consensus(
        model, kept, lambda m: backend.evaluate_grid(model, gc, consensus=m), gc
    )
    mesh, t_mode, err = out[mode]
    out["auto"] = (mesh, t_mode + time.perf_counter() - t0, err)
    model.metadata["consensus_auto"] = {"chosen": mode, **scores}
    return out, model


def _o3d():
    try:
        import open3d as o3d
    except Exception:  # ImportError, or a missing system library (libusb, libGL)
        return None
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    return o3d


def _to_trimesh(m):
    import trimesh

    v, f = np.asarray(m.vertices), np.asarray(m.triangles)
    if len(f) == 0:
        return None
    return trimesh.Trimesh(v, f, process=True)


def run_peers(points, names, o3d):
    """{peer: (mesh or None, seconds, error)}."""
    from scipy.spatial import cKDTree

    out = {}
    if o3d is None:
        return {p: (None, 0.0, PEER_HINT) for p in names}
    spacing = float(cKDTree(points).query(points, k=2)[0][:, 1].mean())
    t0 = time.perf_counter()
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(30))
    try:
        pcd.orient_normals_consistent_tangent_plane(15)
    except RuntimeError:
        pass  # keep the unoriented estimate; Poisson then shows it
    t_normals = time.perf_counter() - t0
    if "poisson" in names or "poisson_trim" in names:
        t0 = time.perf_counter()
        try:
            m, dens = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pcd, depth=8)
            t = t_normals + time.perf_counter() - t0
            dens = np.asarray(dens)
            if "poisson" in names:
                out["poisson"] = (_to_trimesh(m), t, None)
            if "poisson_trim" in names:
                t1 = time.perf_counter()
                m.remove_vertices_by_mask(dens < np.quantile(dens, 0.05))
                out["poisson_trim"] = (_to_trimesh(m), t + time.perf_counter() - t1, None)
        except Exception as exc:
            for k in ("poisson", "poisson_trim"):
                if k in names:
                    out[k] = (None, 0.0, f"{type(exc).__name__}: {exc}")
    if "bpa" in names:
        t0 = time.perf_counter()
        try:
            radii = o3d.utility.DoubleVector([spacing, 2 * spacing, 4 * spacing])
            m = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(pcd, radii)
            out["bpa"] = (_to_trimesh(m), t_normals + time.perf_counter() - t0, None)
        except Exception as exc:
            out["bpa"] = (None, 0.0, f"{type(exc).__name__}: {exc}")
    if "alpha" in names:
        t0 = time.perf_counter()
        try:
            m = o3d.geometry.TriangleMesh.create_from_point_cloud_alpha_shape(pcd, 4 * spacing)
            out["alpha"] = (_to_trimesh(m), time.perf_counter() - t0, None)
        except Exception as exc:
            out["alpha"] = (None, 0.0, f"{type(exc).__name__}: {exc}")
    return out


def _peers_child(points, names):
    """`run_peers` in a child process; meshes travel back as (vertices, faces) arrays."""
    res = run_peers(points, names, _o3d())
    return {
        k: (None if m is None else (np.asarray(m.vertices), np.asarray(m.faces)), t, err)
        for k, (m, t, err) in res.items()
    }


def run_peers_isolated(points, names, o3d):
    """`run_peers` in a spawned process, so that a crash inside Open3D (a
    segfault was seen once in 33 noisy runs) costs that shape's peer rows, not
    the whole benchmark."""
    import concurrent.futures as cf
    import multiprocessing as mp

    import trimesh

    if o3d is None:
        return run_peers(points, names, None)
    try:
        with cf.ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as ex:
            res = ex.submit(_peers_child, np.asarray(points), list(names)).result()
    except cf.process.BrokenProcessPool:
        return {p: (None, 0.0, "crashed: the Open3D process died") for p in names}
    return {
        k: (None if vf is None else trimesh.Trimesh(*vf, process=False), t, err)
        for k, (vf, t, err) in res.items()
    }


# -- gallery ------------------------------------------------------------------
def _shade(ax, pts, nrm, title, lo, hi):
    light = np.array([0.4, -0.5, 0.77])
    light /= np.linalg.norm(light)
    c = 0.25 + 0.75 * np.abs(nrm @ light)
    ax.scatter(
        pts[:, 0],
        pts[:, 1],
        pts[:, 2],
        s=0.6,
        c=c,
        cmap="gray",
        vmin=0,
        vmax=1,
        depthshade=False,
        linewidths=0,
    )
    _frame(ax, title, lo, hi)


def _frame(ax, title, lo, hi):
    ctr, r = (lo + hi) / 2, (hi - lo).max() / 2
    for i, setl in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        setl(ctr[i] - r, ctr[i] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=25, azim=-60)
    ax.set_axis_off()
    ax.set_title(title, fontsize=9)


def gallery(path, name, points, panels, lo, hi):
    """Input points | each (title, mesh) panel, as shaded surface samples."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from neusoga_warp.metrics import sample_with_normals

    fig = plt.figure(figsize=(4 * (1 + len(panels)), 4.2))
    ax = fig.add_subplot(1, 1 + len(panels), 1, projection="3d")
    sub = points[np.random.default_rng(0).permutation(len(points))[:8000]]
    ax.scatter(sub[:, 0], sub[:, 1], sub[:, 2], s=0.5, c=sub[:, 2], cmap="viridis", linewidths=0)
    _frame(ax, f"{name}: input ({len(points)} points)", lo, hi)
    for i, (title, mesh) in enumerate(panels):
        ax = fig.add_subplot(1, 1 + len(panels), 2 + i, projection="3d")
        if mesh is None:
            _frame(ax, title + " (no mesh)", lo, hi)
            continue
        p, n = sample_with_normals(mesh, 25000, seed=0)
        _shade(ax, p, n, title, lo, hi)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -- tables -------------------------------------------------------------------
def _fmt(x, nd=3):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def median(xs):
    xs = [x for x in xs if x is not None]
    return float(np.median(xs)) if xs else None


def _summary(sel, methods, title):
    """Markdown summary table (medians over the shapes of ``sel``), one row per method."""
    lines = [
        f"{title}:",
        "",
        "| method | F@0.5% | F@1% | F@2% | min F@1% | CD-L1 | NC | IoU | wt | failed | s/shape |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for m in methods:
        rs = [r for r in sel if r["method"] == m]
        ok = [r for r in rs if not r.get("error")]
        if rs and not ok and all("not installed" in (r.get("error") or "") for r in rs):
            lines.append(f"| {m} | {PEER_HINT} |" + " |" * 9)
            continue
        f1 = [r["fscore"]["0.01"] for r in ok]
        lines.append(
            f"| {m} | {_fmt(median([r['fscore']['0.005'] for r in ok]))} | {_fmt(median(f1))} "
            f"| {_fmt(median([r['fscore']['0.02'] for r in ok]))} "
            f"| {_fmt(min(f1) if f1 else None)} "
            f"| {_fmt(median([r['chamfer_l1'] for r in ok]), 4)} "
            f"| {_fmt(median([r['normal_consistency'] for r in ok]))} "
            f"| {_fmt(median([r['iou'] for r in ok]))} "
            f"| {sum(r['watertight'] and r['positive_volume'] for r in ok)}/{len(rs)} "
            f"| {len(rs) - len(ok)} | {_fmt(median([r['seconds'] for r in ok]), 1)} |"
        )
    return lines


def markdown(rows, methods, default_mode, argv):
    lines = [
        "# Reconstruction quality",
        "",
        f"Regenerate: `python bench/quality.py {' '.join(argv)}`",
        "",
        "Chamfer-L1 (CD) and F-scores in units of the ground truth's bounding-box diagonal "
        "(100k samples per mesh); NC = normal consistency; IoU on 64^3 points where the truth "
        "is watertight; wt = share of outputs that are watertight with positive volume. "
        f"Default consensus: `{default_mode}`.",
        "",
    ]
    configs = sorted(
        {(r["condition"], r["points"]) for r in rows}, key=lambda c: (CONDITIONS.index(c[0]), c[1])
    )
    for cond, n in configs:
        sel = [r for r in rows if r["condition"] == cond and r["points"] == n]
        shapes = sorted({r["shape"] for r in sel})
        lines += [
            f"## {cond}, {n} points: F-score@1% per shape",
            "",
            "| shape | " + " | ".join(methods) + " |",
            "| --- |" + " --- |" * len(methods),
        ]
        by = {(r["shape"], r["method"]): r for r in sel}
        for s in shapes:
            cells = []
            for m in methods:
                r = by.get((s, m))
                if r is None:
                    cells.append("")
                elif r.get("error"):
                    cells.append("not installed" if "not installed" in r["error"] else "fail")
                else:
                    mark = "" if r["watertight"] and r["positive_volume"] else "*"
                    chosen = f" ({r['chosen'][0]})" if r.get("chosen") else ""
                    cells.append(_fmt(r["fscore"]["0.01"]) + mark + chosen)
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        lines += ["", "`*` = output not watertight (or not positive volume)."]
        if "auto" in methods:
            lines.append(
                "`auto` = whichever of vote (v), intersection (i) and hull (h) fits the input "
                "points best (`neusoga_warp.autoselect`; no ground truth involved)."
            )
        lines.append("")
        lines += _summary(sel, methods, f"Summary ({cond}, {n} points; medians over shapes)")
        shared = [r for r in sel if r["shape"] not in SYNTHETIC]
        if shared and len(shared) < len(sel):
            n_shared = len({r["shape"] for r in shared})
            lines += [
                "",
                *_summary(
                    shared,
                    methods,
                    f"Summary over the {n_shared} shared meshes only ({cond}, {n} points; "
                    "the issue's targets are stated on these)",
                ),
            ]
        lines.append("")
    return "\n".join(lines) + "\n"


# -- main ---------------------------------------------------------------------
def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--shapes", nargs="+", default=None, help="default: every shape")
    ap.add_argument(
        "--points",
        nargs="+",
        type=int,
        default=[3000, 10000, 100000],
        help="sizes of the clean clouds",
    )
    ap.add_argument(
        "--noise",
        nargs="+",
        default=list(CONDITIONS),
        choices=CONDITIONS,
        help="conditions (clean runs at every --points size, the rest at --noise-points)",
    )
    ap.add_argument("--noise-points", type=int, default=10000)
    ap.add_argument("--grid", type=int, default=256)
    ap.add_argument(
        "--peers",
        default=",".join(("poisson", "bpa", "alpha")),
        help="comma list of poisson, bpa, alpha (poisson adds poisson_trim), or none",
    )
    ap.add_argument("--samples", type=int, default=100_000, help="metric samples per mesh")
    ap.add_argument("--backend", default="auto")
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a Params field for our runs (repeatable)",
    )
    ap.add_argument("--no-gallery", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "quality")
    ap.add_argument(
        "--render",
        action="store_true",
        help="only rewrite OUT.md from the rows already in OUT.json (no runs)",
    )
    args = ap.parse_args(argv)
    if args.render:
        saved = json.loads(args.out.with_suffix(".json").read_text())
        rows = saved["rows"]
        present = {r["method"] for r in rows}
        methods = [m for m in OURS + PEERS if m in present]
        consensus = saved["meta"].get("params", {}).get("consensus", "vote")
        md = markdown(rows, methods, consensus, saved["meta"]["argv"])
        args.out.with_suffix(".md").write_text(md)
        print(f"wrote {args.out.with_suffix('.md')} from its .json", flush=True)
        return 0

    from dataclasses import fields

    from neusoga_warp.backends import get_backend
    from neusoga_warp.metrics import compare_meshes, sample_with_normals
    from neusoga_warp.model import Params

    kw = {}
    types = {f.name: f.type for f in fields(Params)}
    for item in args.param:
        k, _, v = item.partition("=")
        if k not in types:
            raise SystemExit(f"unknown parameter {k!r}")
        d = getattr(Params(), k)
        kw[k] = None if v == "None" else (type(d)(v) if d is not None else int(v))
    params = Params(**kw).validate()
    peers = [] if args.peers in ("", "none") else [p.strip() for p in args.peers.split(",")]
    peer_rows = []
    for p in peers:
        peer_rows += ["poisson", "poisson_trim"] if p == "poisson" else [p]
    methods = list(OURS) + peer_rows
    o3d = _o3d() if peers else None
    be = get_backend(args.backend)
    shapes = args.shapes or all_shape_names(args.data)
    truths = load_truths(shapes, args.data)
    configs = []
    for cond in args.noise:
        sizes = args.points if cond == "clean" else [args.noise_points]
        configs += [(cond, n) for n in sizes]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    gal = Path(str(args.out) + "_gallery")
    if not args.no_gallery:
        gal.mkdir(parents=True, exist_ok=True)
    rows = []
    meta = {
        "backend": be.label,
        "grid": args.grid,
        "params": kw,
        "samples": args.samples,
        "open3d": getattr(o3d, "__version__", None),
        "argv": argv,
    }
    print(
        f"{len(shapes)} shapes x {len(configs)} configs, backend {be.label}, grid {args.grid}, "
        f"open3d {meta['open3d']}",
        flush=True,
    )
    for name in shapes:
        truth, inside = truths[name]
        ts = sample_with_normals(truth, args.samples, seed=0)
        lo, hi = truth.bounds
        for cond, n in configs:
            pts = make_points(truth, n, cond, seed=0)
            try:
                res, model = run_ours(pts, args.grid, params, be)
                chosen = (model.metadata.get("consensus_auto") or {}).get("chosen")
            except Exception as exc:  # a failed run is a result, not a crash of the bench
                traceback.print_exc()
                res = {m: (None, 0.0, f"{type(exc).__name__}: {exc}") for m in OURS}
                chosen = None
            res.update(run_peers_isolated(pts, peer_rows, o3d) if peers else {})
            for m in methods:
                mesh, secs, err = res.get(m, (None, 0.0, "not run"))
                row = {
                    "shape": name,
                    "condition": cond,
                    "points": n,
                    "method": m,
                    "seconds": secs,
                    "truth_watertight": bool(truth.is_watertight),
                }
                if m == "auto" and chosen:
                    row["chosen"] = chosen
                if err is not None and mesh is None:
                    row.update(
                        error=err,
                        watertight=False,
                        positive_volume=False,
                        fscore={"0.005": 0.0, "0.01": 0.0, "0.02": 0.0},
                    )
                else:
                    met = compare_meshes(
                        mesh, truth, samples=args.samples, truth_samples=ts, truth_inside=inside
                    )
                    row.update(met, faces=len(mesh.faces))
                rows.append(row)
                print(
                    f"{name:>16} {cond:>10} {n:>7} {m:>13}: F@1% "
                    f"{row['fscore']['0.01']:.3f}  CD {_fmt(row.get('chamfer_l1'), 4)}  "
                    f"wt {row['watertight']}  {secs:.1f}s {row.get('error') or ''}",
                    flush=True,
                )
            if not args.no_gallery and cond == "clean" and n == max(args.points):
                ok = [
                    r
                    for r in rows
                    if r["shape"] == name
                    and r["condition"] == cond
                    and r["points"] == n
                    and r["method"] in peer_rows
                    and not r.get("error")
                ]
                panels = [(f"ours ({params.consensus})", res[params.consensus][0])]
                if ok:
                    best = max(ok, key=lambda r: r["fscore"]["0.01"])
                    panels.append(
                        (
                            f"best peer: {best['method']} (F@1% {best['fscore']['0.01']:.3f})",
                            res[best["method"]][0],
                        )
                    )
                mine = next(
                    r
                    for r in rows
                    if r["shape"] == name
                    and r["condition"] == cond
                    and r["points"] == n
                    and r["method"] == params.consensus
                )
                panels[0] = (panels[0][0] + f" F@1% {mine['fscore']['0.01']:.3f}", panels[0][1])
                try:
                    gallery(gal / f"{name}.png", name, pts, panels, lo, hi)
                except Exception:
                    traceback.print_exc()
        args.out.with_suffix(".json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
        args.out.with_suffix(".md").write_text(markdown(rows, methods, params.consensus, argv))
    print(f"wrote {args.out.with_suffix('.md')} and .json", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
