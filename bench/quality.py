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
(radii 1, 2, 4 x the mean neighbour spacing), the alpha shape (alpha = 4 x
the mean neighbour spacing), meshlib's normal-free local triangulation
(``mrmeshpy.triangulatePointCloud``, default parameters) and MeshLab's screened
Poisson through pymeshlab (depth 8, one thread, on MeshLab's own normals:
``compute_normal_for_point_clouds`` with 10 neighbours, its graph-propagated
orientation, the global sign flipped when most normals point at the centroid).
The peers run in a spawned child process (a crash costs that shape's peer rows).
A missing library -> its peer rows say "not installed" with the install hint.

Metrics: neusoga_warp.metrics (Chamfer-L1 and F-scores in units of the
ground truth's bbox diagonal, 100k samples per mesh; IoU on 64^3 points
where the ground truth is watertight), watertight and positive volume; for
ours also the model's control points (``neusoga inspect``'s count) and the
bytes of the model file against the float32 cloud (12 bytes per point).
Output: ``OUT.md`` (tables), ``OUT.json`` (every row; rewritten after each
shape, so a partial run keeps its results; ``--resume`` goes on from it),
``OUT_meshes/<shape>/`` (the gallery's meshes, PLY, not committed) and
``OUT_gallery/<shape>.png``: shaded renders (``neusoga_warp.render``) of ours,
the best peer by F@1% and the truth, one camera, from two sides
(``--gallery-only`` draws them again from ``OUT_meshes``).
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
PEERS = ("poisson", "poisson_trim", "bpa", "alpha", "meshlib", "pml_poisson")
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


def sdf_mesh(sdf, res=256):
    """The zero level of ``sdf`` (negative inside) over [-1, 1]^3 at ``res``^3 cell
    centres, by marching cubes: an outward, watertight trimesh.  Evaluated plane
    by plane (a 320^3 grid of points at once would take ~800 MB)."""
    import trimesh
    from skimage.measure import marching_cubes

    h = 2.0 / res
    ax = -1 + (np.arange(res) + 0.5) * h
    vol = np.ones((res + 2, res + 2, res + 2))  # padded with outside
    U, V = np.meshgrid(ax, ax, indexing="ij")
    for i, x in enumerate(ax):
        vol[i + 1, 1:-1, 1:-1] = sdf(np.stack([np.full_like(U, x), U, V], axis=-1))
    v, f, _, _ = marching_cubes(vol, 0.0, spacing=(h, h, h))
    m = trimesh.Trimesh(v - 1 - 0.5 * h, f[:, ::-1], process=True)
    if m.volume < 0:
        m.invert()
    return m


def synthetic_truth(name, res=256):
    sdf = synthetic_sdf(name)
    return sdf_mesh(sdf, res), (lambda x: sdf(x) < 0)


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
        # the keep draws come from their own stream: trimesh's sampler draws its
        # faces from default_rng(seed) too, so the same stream's first uniforms
        # *are* the face choices (in cumulative-area order) and `u < 0.1 + 0.9 t`
        # would drop whole stretches of faces instead of thinning the density
        keep_rng = np.random.default_rng([seed, 1])
        keep = keep_rng.uniform(size=len(p)) < (0.1 + 0.9 * t)  # density 1:10 along x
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
    model.metadata["bench_compactness"] = model_compactness(model, len(points))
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
    from neusoga_warp.autoselect import choose_with_second_look, select_grid
    from neusoga_warp.observe.outliers import outlier_mask

    t0 = time.perf_counter()
    p = model.params
    kept = points[~outlier_mask(points, k=p.outlier_k, ratio=p.outlier_ratio)]
    _, mode, scores, _, _ = choose_with_second_look(
        model,
        kept,
        lambda g, m: backend.evaluate_grid(model, g, consensus=m),
        GridSpec.cube(select_grid(p)),
    )
    mesh, t_mode, err = out[mode]
    out["auto"] = (mesh, t_mode + time.perf_counter() - t0, err)
    model.metadata["consensus_auto"] = {"chosen": mode, **scores}
    return out, model


def model_compactness(model, n_points):
    """Control points (``neusoga_warp.tools.summary``'s count: every ring vertex of the
    views and slices) and the size of the model file `save_model` writes, against
    the float32 cloud (12 bytes per point)."""
    import tempfile

    from neusoga_warp.model import save_model
    from neusoga_warp.tools.summary import POINT_BYTES, summarize

    with tempfile.TemporaryDirectory() as d:
        path = save_model(model, Path(d) / "model.json")
        s = summarize(model, model_path=path)["compression"]
    return {
        "control_points": int(s["control_points"]),
        "model_bytes": int(s["model_bytes"]),
        "cloud_bytes": POINT_BYTES * int(n_points),
    }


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


def _meshlib():
    try:
        import meshlib.mrmeshnumpy as mn
        import meshlib.mrmeshpy as mr
    except Exception:
        return None
    return mr, mn


def _pymeshlab():
    try:
        import pymeshlab
    except Exception:
        return None
    return pymeshlab


#: which peers each library provides, and its install hint
PEER_LIBS = {
    "poisson": "open3d",
    "poisson_trim": "open3d",
    "bpa": "open3d",
    "alpha": "open3d",
    "meshlib": "meshlib",
    "pml_poisson": "pymeshlab",
}


def run_open3d(points, names, o3d, spacing):
    """Open3D peers: {peer: (mesh or None, seconds, error)}."""
    out = {}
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


def _peer_mesh(v, f, seconds):
    """A peer's (mesh or None, seconds, error) from its vertices and faces."""
    import trimesh

    if len(f) == 0:
        return None, seconds, "empty mesh"
    return trimesh.Trimesh(v, f, process=True), seconds, None


def run_meshlib(points, lib):
    """meshlib's normal-free local triangulation (``triangulatePointCloud``,
    default TriangulationParameters): not a solid, usually open at thin parts."""

    mr, mn = lib
    t0 = time.perf_counter()
    try:
        m = mr.triangulatePointCloud(mn.pointCloudFromPoints(np.ascontiguousarray(points)))
        v, f = mn.getNumpyVerts(m), mn.getNumpyFaces(m.topology)
    except Exception as exc:
        return None, 0.0, f"{type(exc).__name__}: {exc}"
    return _peer_mesh(v, f, time.perf_counter() - t0)


def run_pml_poisson(points, ml):
    """MeshLab's screened Poisson (depth 8) on MeshLab's own normals:
    ``compute_normal_for_point_clouds`` (PCA over 10 neighbours, orientation
    propagated over the neighbour graph), then one global sign: flipped when
    most normals point towards the centroid (MeshLab's orientation leaves the
    global sign arbitrary; a user would flip an inside-out result)."""

    t0 = time.perf_counter()
    try:
        ms = ml.MeshSet()
        ms.add_mesh(ml.Mesh(vertex_matrix=np.asarray(points, dtype=np.float64)))
        ms.compute_normal_for_point_clouds(k=10)
        n = ms.current_mesh().vertex_normal_matrix()
        outward = np.sum(n * (points - points.mean(axis=0)), axis=1) > 0
        if outward.mean() < 0.5:
            ms = ml.MeshSet()
            ms.add_mesh(ml.Mesh(vertex_matrix=np.asarray(points, np.float64), v_normals_matrix=-n))
        # one thread: on a shared 2-core machine MeshLab's OpenMP threads spun
        # against the other jobs (266 s for the bunny instead of ~15 s)
        ms.generate_surface_reconstruction_screened_poisson(depth=8, threads=1)
        cm = ms.current_mesh()
        v, f = cm.vertex_matrix(), cm.face_matrix()
    except Exception as exc:
        return None, 0.0, f"{type(exc).__name__}: {exc}"
    return _peer_mesh(v, f, time.perf_counter() - t0)


def run_peers(points, names, o3d=None):
    """{peer: (mesh or None, seconds, error)}; a peer whose library is missing
    gets the install hint as its error."""
    from scipy.spatial import cKDTree

    out = {}
    spacing = float(cKDTree(points).query(points, k=2)[0][:, 1].mean())
    o3d_names = [p for p in names if PEER_LIBS.get(p) == "open3d"]
    if o3d_names:
        if o3d is None:
            out.update({p: (None, 0.0, PEER_HINT) for p in o3d_names})
        else:
            out.update(run_open3d(points, o3d_names, o3d, spacing))
    if "meshlib" in names:
        lib = _meshlib()
        out["meshlib"] = (None, 0.0, PEER_HINT) if lib is None else run_meshlib(points, lib)
    if "pml_poisson" in names:
        ml = _pymeshlab()
        out["pml_poisson"] = (None, 0.0, PEER_HINT) if ml is None else run_pml_poisson(points, ml)
    for p in names:
        out.setdefault(p, (None, 0.0, f"unknown peer {p!r}"))
    return out


def _peers_child(points, names):
    """`run_peers` in a child process; meshes travel back as (vertices, faces) arrays."""
    res = run_peers(
        points, names, _o3d() if any(PEER_LIBS.get(p) == "open3d" for p in names) else None
    )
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

    try:
        with cf.ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as ex:
            res = ex.submit(_peers_child, np.asarray(points), list(names)).result()
    except cf.process.BrokenProcessPool:
        return {p: (None, 0.0, "crashed: the peer process died") for p in names}
    return {
        k: (None if vf is None else trimesh.Trimesh(*vf, process=False), t, err)
        for k, (vf, t, err) in res.items()
    }


# -- gallery ------------------------------------------------------------------
def _version(dist):
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def gallery_panels(sel, res, consensus, peer_rows):
    """[(title, mesh)]: ours (the default consensus) and the best peer by F@1%."""
    by = {r["method"]: r for r in sel}

    def title(label, r):
        if r.get("error"):
            return f"{label} (failed)"
        wt = "" if r["watertight"] and r["positive_volume"] else ", not watertight"
        return f"{label}: F@1% {r['fscore']['0.01']:.3f}, NC {r['normal_consistency']:.3f}{wt}"

    label = f"ours ({consensus}" + (
        f" -> {by['auto']['chosen']})" if by.get(consensus, {}).get("chosen") else ")"
    )
    panels = [(title(label, by[consensus]), res[consensus][0])]
    ok = [by[m] for m in peer_rows if m in by and not by[m].get("error")]
    if ok:
        best = max(ok, key=lambda r: r["fscore"]["0.01"])
        panels.append((title(f"best peer: {best['method']}", best), res[best["method"]][0]))
    return panels


def save_panels(folder, panels):
    """The gallery's meshes as PLY files plus their titles, so that
    ``--gallery-only`` can draw the pictures again without re-running."""
    folder.mkdir(parents=True, exist_ok=True)
    index = []
    for i, (title, mesh) in enumerate(panels):
        f = None
        if mesh is not None:
            f = f"panel{i}.ply"
            mesh.export(folder / f)
        index.append({"title": title, "file": f})
    (folder / "panels.json").write_text(json.dumps(index, indent=1))


def load_panels(folder):
    import trimesh

    index = json.loads((folder / "panels.json").read_text())
    return [
        (p["title"], None if p["file"] is None else trimesh.load(folder / p["file"], process=False))
        for p in index
    ]


#: shapes modelled with +y up (the rest: +z), so the gallery shows them upright
SHAPE_UP = {"bunny": "y", "wallhole": "y"}
#: the gallery's two views: front-left from above, and the opposite side
GALLERY_VIEWS = ((-60.0, 25.0), (120.0, 25.0))


def gallery(path, name, panels, truth, size=300):
    """Shaded renders (``neusoga_warp.render``, flat shading) of each (title,
    mesh) panel and the truth from two sides, one camera and scale for all (the
    truth's bounding box).  The truth is drawn two-sided: several shared meshes
    are not consistently wound, and their back faces would show red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from neusoga_warp.render import render_mesh

    up = SHAPE_UP.get(name, "z")
    cols = [*panels, (f"truth ({name}; drawn two-sided)", truth)]
    nv = len(GALLERY_VIEWS)
    dpi = 100
    fig = plt.figure(figsize=(len(cols) * size / dpi, nv * size / dpi + 0.35), dpi=dpi)
    for r, (az, el) in enumerate(GALLERY_VIEWS):
        for c, (title, mesh) in enumerate(cols):
            ax = fig.add_axes(
                (
                    c / len(cols),
                    1 - (r + 1) * size / dpi / fig.get_figheight() - 0.3 / fig.get_figheight(),
                    1 / len(cols),
                    size / dpi / fig.get_figheight(),
                )
            )
            ax.set_axis_off()
            if mesh is None:
                img = np.full((size, size, 3), 255, np.uint8)
                title = title + " (no mesh)"
            else:
                img = render_mesh(
                    mesh,
                    size=size,
                    azim=az,
                    elev=el,
                    box=truth.bounds,
                    up=up,
                    back_color=None if c == len(cols) - 1 else (0.9, 0.35, 0.3),
                )
            ax.imshow(img, interpolation="nearest")
            if r == 0:
                fig.text(
                    (c + 0.5) / len(cols),
                    1 - 0.05 / fig.get_figheight(),
                    title,
                    ha="center",
                    va="top",
                    fontsize=7.5,
                )
    _save_small_png(fig, path, dpi)
    plt.close(fig)


def _save_small_png(fig, path, dpi, colors=128):
    """PNG with an adaptive palette of ``colors`` (shaded greys and the back-face
    reds need few): a third of the RGB file, so the committed gallery stays small."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    img = Image.open(buf).convert("RGB").quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
    img.save(path, optimize=True)


def gallery_from_saved(out, shapes, data_dir):
    """``--gallery-only``: the pictures again from ``OUT_meshes/<shape>/``."""
    folder = Path(str(out) + "_meshes")
    gal = Path(str(out) + "_gallery")
    gal.mkdir(parents=True, exist_ok=True)
    names = [s for s in shapes if (folder / s / "panels.json").is_file()]
    truths = load_truths(names, data_dir)
    for name in names:
        gallery(gal / f"{name}.png", name, load_panels(folder / name), truths[name][0])
        print(f"wrote {gal / (name + '.png')}", flush=True)


# -- tables -------------------------------------------------------------------
def _fmt(x, nd=3):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def median(xs):
    xs = [x for x in xs if x is not None]
    return float(np.median(xs)) if xs else None


def _ratio(r):
    """Bytes of the method's output representation over the float32 cloud's:
    ours = the model file (`save_model`), a peer = its mesh as binary PLY."""
    out = r.get("model_bytes", r.get("output_bytes"))
    cloud = r.get("cloud_bytes") or 12 * r["points"]
    return None if out is None else out / cloud


def _int(x):
    return "-" if x is None else f"{x:,.0f}"


def _summary(sel, methods, title):
    """Markdown summary table (medians over the shapes of ``sel``), one row per method."""
    lines = [
        f"{title}:",
        "",
        "| method | NC | F@0.5% | F@1% | F@2% | lowest F@1% | CD-L1 | IoU | watertight "
        "| wt & vol > 0 | control pts | bytes / cloud | failed | s/shape |",
        "| --- |" + " --- |" * 13,
    ]
    for m in methods:
        rs = [r for r in sel if r["method"] == m]
        ok = [r for r in rs if not r.get("error")]
        if rs and not ok and all("not installed" in (r.get("error") or "") for r in rs):
            lines.append(f"| {m} | {PEER_HINT} |" + " |" * 12)
            continue
        f1 = [r["fscore"]["0.01"] for r in ok]
        ctrl = median([r.get("control_points") for r in ok])
        lines.append(
            f"| {m} | {_fmt(median([r['normal_consistency'] for r in ok]))} "
            f"| {_fmt(median([r['fscore']['0.005'] for r in ok]))} | {_fmt(median(f1))} "
            f"| {_fmt(median([r['fscore']['0.02'] for r in ok]))} "
            f"| {_fmt(min(f1) if f1 else None)} "
            f"| {_fmt(median([r['chamfer_l1'] for r in ok]), 4)} "
            f"| {_fmt(median([r['iou'] for r in ok]))} "
            f"| {sum(bool(r['watertight']) for r in ok)}/{len(rs)} "
            f"| {sum(r['watertight'] and r['positive_volume'] for r in ok)}/{len(rs)} "
            f"| {_int(ctrl)} | {_fmt(median([_ratio(r) for r in ok]), 2)} "
            f"| {len(rs) - len(ok)} | {_fmt(median([r['seconds'] for r in ok]), 1)} |"
        )
    return lines


def _per_shape(sel, methods, title, cell):
    """One table: a row per shape, a column per method, ``cell(row) -> str``."""
    by = {(r["shape"], r["method"]): r for r in sel}
    lines = [
        title,
        "",
        "| shape | " + " | ".join(methods) + " |",
        "| --- |" + " --- |" * len(methods),
    ]
    for s in sorted({r["shape"] for r in sel}):
        cells = []
        for m in methods:
            r = by.get((s, m))
            if r is None:
                cells.append("")
            elif r.get("error"):
                cells.append("not installed" if "not installed" in r["error"] else "fail")
            else:
                cells.append(cell(r))
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _targets(sel, mode="auto", peer="poisson"):
    """Issue 14's targets for our default (``mode``) over the shapes of ``sel``:
    [(target, value, met)], or [] when a needed row is missing."""
    ours = [r for r in sel if r["method"] == mode]
    ref = [r for r in sel if r["method"] == peer and not r.get("error")]
    if not ours or not ref:
        return []
    ok = [r for r in ours if not r.get("error")]
    nc = median([r["normal_consistency"] for r in ok])
    f05 = median([r["fscore"]["0.005"] for r in ok])
    f05p = median([r["fscore"]["0.005"] for r in ref])
    f1 = [r["fscore"]["0.01"] for r in ok]
    solid = sum(r["watertight"] and r["positive_volume"] for r in ok)
    ctrl = median([r.get("control_points") for r in ok])
    ratio = [_ratio(r) for r in ok if "model_bytes" in r]
    out = [
        ("median NC >= 0.95", _fmt(nc), nc is not None and nc >= 0.95),
        (
            f"median F@0.5% >= {peer}'s ({_fmt(f05p)})",
            _fmt(f05),
            f05 is not None and f05p is not None and f05 >= f05p,
        ),
        (  # "not below today's 0.996": at the three decimals the tables show
            "median F@1% >= 0.996 (3 decimals)",
            _fmt(median(f1)),
            bool(f1) and round(median(f1), 3) >= 0.996,
        ),
        ("lowest F@1% >= 0.85", _fmt(min(f1) if f1 else None), bool(f1) and min(f1) >= 0.85),
        ("every output a solid", f"{solid}/{len(ours)}", solid == len(ours)),
        ("median control points <= 2,000", _int(ctrl), ctrl is not None and ctrl <= 2000),
        (
            "model file < float32 cloud (every shape)",
            f"median {_fmt(median(ratio), 2)} x, "
            f"largest {_fmt(max(ratio) if ratio else None, 2)} x",
            bool(ratio) and max(ratio) < 1,
        ),
    ]
    return out


def markdown(rows, methods, default_mode, argv):
    lines = [
        "# Reconstruction quality",
        "",
        f"Regenerate: `python bench/quality.py {' '.join(argv)}`",
        "",
        "Chamfer-L1 (CD) and F-scores in units of the ground truth's bounding-box diagonal "
        "(100k samples per mesh); NC = normal consistency; IoU on 64^3 points where the truth "
        "is watertight; watertight = outputs that are closed 2-manifolds; wt & vol > 0 = "
        "watertight with positive volume (a solid); control pts = the model's ring vertices "
        "(`neusoga inspect`'s count; ours only); bytes / cloud = the output's size over the "
        "float32 input cloud (12 bytes per point): ours = the model file `save_model` writes, "
        "a peer = its mesh as binary PLY (12 bytes per vertex, 13 per triangle). "
        f"Default consensus: `{default_mode}`.",
        "",
    ]
    configs = sorted(
        {(r["condition"], r["points"]) for r in rows}, key=lambda c: (CONDITIONS.index(c[0]), c[1])
    )
    ours = [m for m in methods if m in OURS]
    for cond, n in configs:
        sel = [r for r in rows if r["condition"] == cond and r["points"] == n]

        def f1(r):
            mark = "" if r["watertight"] and r["positive_volume"] else "*"
            chosen = f" ({r['chosen'][0]})" if r.get("chosen") else ""
            return _fmt(r["fscore"]["0.01"]) + mark + chosen

        lines += _per_shape(sel, methods, f"## {cond}, {n} points: F-score@1% per shape", f1)
        lines += ["`*` = output not watertight (or not positive volume)."]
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
                    f"Summary over the {n_shared} shared meshes only ({cond}, {n} points)",
                ),
            ]
        lines.append("")
        tg = _targets(sel)
        if tg:
            lines += [
                f"Issue 14's targets for `auto` ({cond}, {n} points, all shapes):",
                "",
                "| target | value | met |",
                "| --- | --- | --- |",
                *(f"| {t} | {v} | {'yes' if ok else 'no'} |" for t, v, ok in tg),
                "",
            ]
        lines += _per_shape(
            sel,
            methods,
            f"### {cond}, {n} points: normal consistency per shape",
            lambda r: _fmt(r["normal_consistency"]),
        )
        lines += _per_shape(
            sel,
            methods,
            f"### {cond}, {n} points: F-score@0.5% per shape",
            lambda r: _fmt(r["fscore"]["0.005"]),
        )
        if ours and any("control_points" in r for r in sel):
            lines += _per_shape(
                [r for r in sel if r["method"] == ours[0]],
                ["control points", "model bytes", "cloud bytes", "model / cloud"],
                f"### {cond}, {n} points: the model (one per shape, shared by our modes)",
                None,
            )[:4]
            for r in sorted(
                (r for r in sel if r["method"] == ours[0] and "control_points" in r),
                key=lambda r: r["shape"],
            ):
                lines.append(
                    f"| {r['shape']} | {r['control_points']:,} | {r['model_bytes']:,} "
                    f"| {r['cloud_bytes']:,} | {_ratio(r):.2f} |"
                )
            lines.append("")
    return "\n".join(lines) + "\n"


# -- main ---------------------------------------------------------------------
def out_stem(out: Path) -> Path:
    """``--out`` as the stem the results are named from: ``q_delta1.5`` stays itself
    (``with_suffix`` would take ``.5`` for a suffix and write ``q_delta1.md``); a given
    ``.md`` or ``.json`` is dropped."""
    out = Path(out)
    return out.with_suffix("") if out.suffix in (".md", ".json") else out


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
        default=",".join(("poisson", "bpa", "alpha", "meshlib", "pml_poisson")),
        help="comma list of poisson, bpa, alpha (Open3D; poisson adds poisson_trim), meshlib "
        "(mrmeshpy.triangulatePointCloud), pml_poisson (MeshLab screened Poisson), or none",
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
    ap.add_argument(
        "--gallery-only",
        action="store_true",
        help="only draw OUT_gallery/*.png again from the meshes in OUT_meshes/ (no runs)",
    )
    ap.add_argument(
        "--resume",
        action="store_true",
        help="keep the rows OUT.json already has and run only the shapes it lacks",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=ROOT / "bench" / "results" / "quality",
        help="the results' stem: OUT.md, OUT.json, OUT_meshes/, OUT_gallery/ (a name may "
        "hold dots, as q_delta1.5; a trailing .md or .json is dropped)",
    )
    ap.add_argument(
        "--render",
        action="store_true",
        help="only rewrite OUT.md from the rows already in OUT.json (no runs)",
    )
    args = ap.parse_args(argv)
    args.out = out_stem(args.out)
    out_json, out_md = Path(f"{args.out}.json"), Path(f"{args.out}.md")
    if args.render:
        saved = json.loads(out_json.read_text())
        rows = saved["rows"]
        present = {r["method"] for r in rows}
        methods = [m for m in OURS + PEERS if m in present]
        from neusoga_warp.model import Params

        consensus = saved["meta"].get("consensus") or saved["meta"].get("params", {}).get(
            "consensus", Params().consensus
        )
        md = markdown(rows, methods, consensus, saved["meta"]["argv"])
        out_md.write_text(md)
        print(f"wrote {out_md} from its .json", flush=True)
        return 0

    if args.gallery_only:
        gallery_from_saved(args.out, args.shapes or all_shape_names(args.data), args.data)
        return 0

    from neusoga_warp.backends import get_backend
    from neusoga_warp.metrics import compare_meshes, sample_with_normals
    from neusoga_warp.model import Params

    sys.path.insert(0, str(Path(__file__).resolve().parent))  # (param_cost.py)
    from param_cost import param_overrides

    kw = param_overrides(args.param)
    params = Params(**kw).validate()
    peers = [] if args.peers in ("", "none") else [p.strip() for p in args.peers.split(",")]
    peer_rows = []
    for p in peers:
        peer_rows += ["poisson", "poisson_trim"] if p == "poisson" else [p]
    methods = list(OURS) + peer_rows
    o3d = _o3d() if any(PEER_LIBS.get(p) == "open3d" for p in peer_rows) else None
    be = get_backend(args.backend)
    shapes = args.shapes or all_shape_names(args.data)
    truths = load_truths(shapes, args.data)
    configs = []
    for cond in args.noise:
        sizes = args.points if cond == "clean" else [args.noise_points]
        configs += [(cond, n) for n in sizes]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    gal = Path(str(args.out) + "_gallery")
    gal_meshes = Path(str(args.out) + "_meshes")  # the gallery's meshes (PLY), for --gallery-only
    if not args.no_gallery:
        gal.mkdir(parents=True, exist_ok=True)
    rows = []
    if args.resume and out_json.is_file():
        rows = json.loads(out_json.read_text())["rows"]
        have = {(r["shape"], r["condition"], r["points"]) for r in rows}
        done = [s for s in shapes if all((s, c, n) in have for c, n in configs)]
        rows = [r for r in rows if r["shape"] in done]
        shapes = [s for s in shapes if s not in done]
        print(f"resume: {len(done)} shapes from {out_json}", flush=True)
    meta = {
        "backend": be.label,
        "grid": args.grid,
        "params": kw,
        "consensus": params.consensus,
        "samples": args.samples,
        "open3d": getattr(o3d, "__version__", None),
        "meshlib": _version("meshlib") if "meshlib" in peers else None,
        "pymeshlab": _version("pymeshlab") if "pml_poisson" in peers else None,
        "argv": [a for a in argv if a != "--resume"],
    }
    print(
        f"{len(shapes)} shapes x {len(configs)} configs, backend {be.label}, grid {args.grid}, "
        f"open3d {meta['open3d']}",
        flush=True,
    )
    for name in shapes:
        truth, inside = truths[name]
        ts = sample_with_normals(truth, args.samples, seed=0)
        for cond, n in configs:
            pts = make_points(truth, n, cond, seed=0)
            try:
                res, model = run_ours(pts, args.grid, params, be)
                chosen = (model.metadata.get("consensus_auto") or {}).get("chosen")
            except Exception as exc:  # a failed run is a result, not a crash of the bench
                traceback.print_exc()
                res = {m: (None, 0.0, f"{type(exc).__name__}: {exc}") for m in OURS}
                chosen, model = None, None
            res.update(run_peers_isolated(pts, peer_rows, o3d) if peers else {})
            compact = None if model is None else model.metadata.get("bench_compactness")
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
                if m in OURS and compact:
                    row.update(compact)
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
                    row.update(met, faces=len(mesh.faces), vertices=len(mesh.vertices))
                    if m not in OURS:  # the peer's representation is its mesh (binary PLY)
                        row["output_bytes"] = 12 * len(mesh.vertices) + 13 * len(mesh.faces)
                rows.append(row)
                print(
                    f"{name:>16} {cond:>10} {n:>7} {m:>13}: F@1% "
                    f"{row['fscore']['0.01']:.3f}  CD {_fmt(row.get('chamfer_l1'), 4)}  "
                    f"wt {row['watertight']}  {secs:.1f}s {row.get('error') or ''}",
                    flush=True,
                )
            if cond == "clean" and n == max(args.points):
                sel = [
                    r
                    for r in rows
                    if r["shape"] == name and r["condition"] == cond and r["points"] == n
                ]
                try:
                    panels = gallery_panels(sel, res, params.consensus, peer_rows)
                    save_panels(gal_meshes / name, panels)
                    if not args.no_gallery:
                        gallery(gal / f"{name}.png", name, panels, truth)
                except Exception:
                    traceback.print_exc()
        out_json.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
        out_md.write_text(markdown(rows, methods, params.consensus, meta["argv"]))
    print(f"wrote {out_md} and .json", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
