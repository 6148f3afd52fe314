"""``consensus = "auto"``: pick the consensus mode whose surface fits the input points best.

The consensus modes fail in different ways (README, "Reconstruction
quality"): ``vote`` leaves surfaces inside thin-walled objects where one
axis's slices fill and the others' do not; ``intersection`` cuts dents
wherever one axis misses part of the solid; ``hull`` (the three views only)
fills every concavity no view sees, but it is the one mode that survives a
cloud too sparse for the slices to close (3k points).  These failures are
visible in the data itself: a wrongly placed surface lies far from every input point,
and a missing part leaves input points far from the surface.  So the
choice is made by the F-score of each candidate's mesh *against the input
points* (never against any ground truth):

* precision: the share of the candidate's surface samples within ``tol`` of
  an input point;
* recall: the share of the input points within ``tol`` of a surface sample;
* ``tol``: 1% of the bounding-box diagonal of the (outlier filtered)
  cloud, the tolerance the quality benchmark reports, or 2.5 median point
  spacings where the cloud is sparser than that (`score_tolerance`).

Candidates are compared on one coarse grid whatever the output grid:
`select_grid`, the raster resolution ``R`` (the resolution the sheets were
observed at), at least 64 and at most `SELECT_GRID` (128, the default
raster's); where ``hull`` wins there for a thin-walled model, once more on a
grid as fine as the raster, up to `THIN_SELECT_GRID` (`recheck_grid`).  The
three axis volumes and views are the same for every mode, so they are
evaluated once (``evaluate_grid(parts=True)``) and combined per
mode (`neusoga_warp.reference.consensus_from_parts`); each candidate is
meshed on that grid and scored; only the winner is evaluated and meshed at
the output grid (`neusoga_warp.pipeline.reconstruct`), so the choice costs
about one eighth of a 256^3 meshing per candidate, not a full one.  Until
issue 15 the candidates were meshed at ``2 R`` (256^3); on the dev set the
coarse choice picks the same mode in all but the cases the README lists
("Consensus choice"), each a near tie.  Candidates within `NEAR_F` of the
best F are a near tie (with 30k surface samples an F is uncertain by
~0.001): among them the F at half the tolerance decides, with distances
measured to the points' local planes (`fit_to_points`), and its ties
(`TIE_FINE`) go to the earlier candidate (`pick`).
The chosen mode is written into the model's parameters, and the scores into
``metadata["consensus_auto"]``, so a saved model re-evaluates the same way
at any resolution, without the points.
"""

from __future__ import annotations

import numpy as np

from .errors import NeusogaError

#: candidate modes, in order of preference on a tie
CANDIDATES = ("vote", "intersection", "hull")
SELECT_GRID = 128
#: the finest grid a thin-walled model's candidates are compared on again (`recheck_grid`)
THIN_SELECT_GRID = 256
#: a thin-walled model whose best candidate's F on the coarse grid is below this is
#: compared again too (`recheck_grid`): its walls broke up there
RECHECK_F = 0.9
#: points `score_points` keeps by default (stride beyond)
MAX_SCORE_POINTS = 200_000
#: surface samples per candidate mesh, and points (stride beyond) each is scored against
#: (issue 15: 100k and 200k before; bench/consensus_choice.py, README "Consensus choice")
SCORE_SAMPLES = 30_000
SCORE_POINTS = 30_000
#: F-scores this close to the best are a tie at ``tol`` (the earliest candidate wins)
TIE_F = 0.002
#: candidates whose F is this close to the best are a near tie at ``tol``: among them the
#: F at ``FINE_TOL * tol`` decides (`pick`)
NEAR_F = 0.005
#: the finer tolerance, as a fraction of ``tol``
FINE_TOL = 0.5
#: fine F-scores this close to the best of the near tie are a tie (the earliest wins):
#: ~3 standard errors of a 30k-sample F there (F ~ 0.98 at half the tolerance)
TIE_FINE = 0.005
#: neighbours of a point whose principal axes give its local plane (`point_normals`)
NORMAL_K = 12


def describe(auto: dict) -> str:
    """One line for ``metadata["consensus_auto"]``: the choice and every candidate's F
    (``F at tol/F at tol / 2`` for the candidates of a near tie, which alone have the
    finer one: `needs_fine`)."""

    def one(m):
        sc = auto[m]
        fine = f"/{sc['fscore_fine']:.3f}" if "fscore_fine" in sc else ""
        return f"{m} F={sc['fscore']:.3f}{fine}"

    tols = f"{auto['tol']:.3g}"
    if any("fscore_fine" in auto[m] for m in auto["candidates"]):
        tols += f"/{FINE_TOL * auto['tol']:.3g}"
    return (
        f"consensus auto: {auto['chosen']} ("
        + ", ".join(one(m) for m in auto["candidates"])
        + f" against the points at {tols})"
    )


def thin_walled(model) -> bool:
    """The model's slices are thin-walled: ``metadata["delta_auto"]["thin_share"]`` (the
    share of their solid area in parts thinner than `fit.THIN_PX`) at least
    ``fit.THIN_SHARE[1]``, where delta's thin-wall cap bottoms out."""
    from .observe.fit import THIN_SHARE

    thin = ((getattr(model, "metadata", None) or {}).get("delta_auto") or {}).get("thin_share")
    return thin is not None and thin >= THIN_SHARE[1]


def pick(scores: dict, candidates=CANDIDATES, *, thin_walled: bool = False) -> str:
    """The chosen candidate: by F at ``tol``, and within a near tie there by F at the
    finer tolerance.

    The candidates within `NEAR_F` of the best F are a near tie: they cover
    the points about equally at ``tol`` (a 30k-sample F near 0.99 is
    uncertain by ~0.001), and what tells them apart is which one is *closer*
    to the points, which the F at ``FINE_TOL * tol`` measures, with the
    distances to the points' local planes (``fscore_fine``, `fit_to_points`).
    Of those, the earliest within `TIE_FINE` of the best fine F wins (the
    order of `CANDIDATES`: vote, the shape-preserving consensus, first).  On
    a thin plate intersection's surface leads by 0.003 at 1% and is ragged
    at 0.5% (against the truth F@0.5% 0.934 against vote's 0.988); under
    Gaussian noise it is the other way round (plate_holes: intersection
    F@0.5% 0.877, vote 0.779), and the fine F sees both.

    ``thin_walled`` (`thin_walled`): where the F at ``tol`` alone picks
    vote (the earliest within `TIE_F`), vote stays.  A thin wall's pores
    (intersection keeps every axis's gaps in it) have points all around
    their rims, so neither F sees them: chair_0001's intersection leads at
    0.5% (0.751 against 0.668 on the points, 0.935 against 0.903 on the
    truth) with its seat and back full of holes (normal consistency 0.899
    -> 0.842).  Scores without ``fscore_fine`` (older metadata) use the F
    at ``tol`` for both.
    """
    f = {m: scores[m]["fscore"] for m in candidates}
    near = needs_fine(scores, candidates, thin_walled=thin_walled)
    if not near:
        top = max(f.values())
        return next(m for m in candidates if f[m] >= top - TIE_F)
    fine = {m: scores[m].get("fscore_fine", f[m]) for m in near}
    top_fine = max(fine.values())
    return next(m for m in near if fine[m] >= top_fine - TIE_FINE)


def needs_fine(scores: dict, candidates=CANDIDATES, *, thin_walled: bool = False) -> list:
    """The candidates whose F at the finer tolerance `pick` reads: the near tie (those
    within `NEAR_F` of the best F), when it holds more than one and the thin-walled
    rule does not keep vote; else none (the F at ``tol`` decides: the earliest
    within `TIE_F` of the best)."""
    f = {m: scores[m]["fscore"] for m in candidates}
    top = max(f.values())
    first = next(m for m in candidates if f[m] >= top - TIE_F)
    near = [m for m in candidates if f[m] >= top - NEAR_F]
    if len(near) < 2 or (thin_walled and first == "vote"):
        return []
    return near


def select_grid(params) -> int:
    """G of the G^3 grid the candidates are compared on: ``clip(R, 64, SELECT_GRID)``."""
    return int(min(SELECT_GRID, max(64, int(params.raster))))


def recheck_grid(model, chosen: str, grid: int, best_f: float | None = None) -> int | None:
    """The finer grid to compare the candidates on again, or None.

    ``hull`` winning on the coarse grid is right for a cloud too sparse for
    the slices to close, and suspect for a thin-walled one: walls 3 px thick
    on the raster (``sheet_px``) are 1.5 voxels on a 128^3 grid from R = 256,
    where the slice modes' walls break up and score as if they had holes
    (an open-top bin at 10^4 points: intersection's recall on the points
    0.67, hull chosen, F@1% against the truth 0.848; compared on 256^3,
    intersection wins, 0.989).  So a model whose slices are thin-walled
    (``metadata["delta_auto"]["thin_share"]`` at least ``fit.THIN_SHARE[1]``)
    and whose coarse winner is ``hull`` is compared again on
    ``clip(R, grid, THIN_SELECT_GRID)``, when that is finer than ``grid``.

    So is one whose coarse winner, whatever it is, covers the points poorly:
    ``best_f`` (its F at ``tol``) below `RECHECK_F`.  With ring samples every
    1.5 px (`fit.STEP_PX`) the same bin's coarse vote edges out hull (F 0.854
    against 0.843) though on 256^3 intersection reaches 0.991; on the dev
    shapes' thin-walled models the coarse winner's F is 0.90-0.99.
    """
    fine = int(min(THIN_SELECT_GRID, int(model.params.raster)))
    if not thin_walled(model) or fine <= grid:
        return None
    if chosen == "hull" or (best_f is not None and best_f < RECHECK_F):
        return fine
    return None


def choose_with_second_look(model, points, evaluate_on, grid, *, mesh_kw=None):
    """`choose_consensus` on ``grid``, and once more where `recheck_grid` asks for it.

    ``evaluate_on(grid, mode)`` returns the model's field on ``grid`` under
    that mode.  Returns ``(grid, mode, scores, fields, meshes)`` of the last
    comparison; after a second look ``scores["coarse"]`` holds the first's.
    """
    from .grid import GridSpec

    def compare(g):
        return choose_consensus(model, points, lambda m: evaluate_on(g, m), g, mesh_kw=mesh_kw)

    mode, scores, fields, meshes = compare(grid)
    fine = recheck_grid(model, mode, grid.shape[0], scores[mode]["fscore"])
    if fine is not None:
        coarse, grid = scores, GridSpec.cube(fine)
        mode, scores, fields, meshes = compare(grid)
        scores["coarse"] = coarse
    return grid, mode, scores, fields, meshes


def score_points(points, max_points: int = MAX_SCORE_POINTS) -> np.ndarray:
    """The cloud the candidates are scored against: every point, or an even stride
    through it down to ``max_points`` (deterministic)."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) > max_points:
        pts = pts[:: -(-len(pts) // max_points)]
    return pts


def surface_samples(mesh, count: int, seed: int = 0, *, normals: bool = False):
    """``trimesh.sample.sample_surface(mesh, count, seed=seed)[0]``, bit for bit, without
    trimesh's cached per-face arrays (cross products of every face computed once, no
    hashing of the mesh, edge vectors only of the faces drawn): a quarter of its time.
    Coordinates are kept axis by axis, as rows of ``(3, n)`` arrays: the same products
    and sums as trimesh's ``(n, 3)`` arithmetic, in the same order, on contiguous rows.

    ``normals``: also the unit normal of each sample's face, ``(count, 3)``
    (``(samples, normals)`` is returned; a degenerate face's normal is 0)."""
    vt = np.ascontiguousarray(np.asarray(mesh.vertices, dtype=np.float64).T)
    ft = np.ascontiguousarray(np.asarray(mesh.faces).T)
    o = vt.take(ft[0], axis=1)
    b, c = vt.take(ft[1], axis=1) - o, vt.take(ft[2], axis=1) - o
    # |b x c|^2: np.cross's arithmetic, summed in ``(cross**2).sum(axis=1)``'s order
    cross = (b[1] * c[2] - b[2] * c[1], b[2] * c[0] - b[0] * c[2], b[0] * c[1] - b[1] * c[0])
    area = np.square(cross[0])
    area += np.square(cross[1])
    area += np.square(cross[2])
    weight_cum = np.cumsum(np.sqrt(area) / 2.0)
    random = np.random.default_rng(seed).random
    draw = random(count) * weight_cum[-1]
    order = np.argsort(draw)  # sorted draws search the cumulative areas in cache order
    face = np.empty(count, np.intp)
    face[order] = np.searchsorted(weight_cum, draw[order])
    lengths = random((count, 2))
    flip = (lengths[:, 0] + lengths[:, 1] > 1.0)[:, None]
    np.subtract(lengths, 1.0, out=lengths, where=flip)
    np.abs(lengths, out=lengths)
    fo = o.take(face, axis=1)
    out = np.empty((count, 3))
    for k in range(3):  # (v1 - o) l1 + (v2 - o) l2 + o
        out[:, k] = (vt[k].take(ft[1].take(face)) - fo[k]) * lengths[:, 0]
        out[:, k] += (vt[k].take(ft[2].take(face)) - fo[k]) * lengths[:, 1]
        out[:, k] += fo[k]
    if not normals:
        return out
    norm = np.sqrt(area.take(face))
    unit = np.stack([cr.take(face) for cr in cross], axis=1)
    unit /= np.where(norm > 0.0, norm, 1.0)[:, None]
    return out, unit


def point_normals(points: np.ndarray, tree=None, k: int = NORMAL_K) -> np.ndarray:
    """Unit normals (unoriented) of the local planes of ``points`` (n, 3): the least
    principal axis of each point's ``k`` nearest neighbours (itself included).

    The covariance's smallest eigenvalue in closed form (`_least_axis`), its
    eigenvector as the longest cross product of two rows of ``C - lambda I``:
    what ``np.linalg.eigh(C)[1][:, :, 0]`` gives (up to sign), in half the time
    at 30k points; rows where the two smaller eigenvalues (nearly) coincide go
    to ``eigh``."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    k = min(k, len(pts))
    if k < 3:
        return np.zeros_like(pts)
    _, j = (cKDTree(pts) if tree is None else tree).query(pts, k=k, workers=-1)
    x, y, z = (pts[:, a].take(j) for a in range(3))  # (n, k) each
    for c in (x, y, z):
        c -= c.mean(axis=1, keepdims=True)
    cov = (
        (x * x).sum(1),
        (y * y).sum(1),
        (z * z).sum(1),
        (x * y).sum(1),
        (x * z).sum(1),
        (y * z).sum(1),
    )
    return _least_axis(*cov)


def _least_axis(a, b, c, d, e, f) -> np.ndarray:
    """Unit eigenvectors of the smallest eigenvalue of the symmetric matrices
    ``[[a, d, e], [d, b, f], [e, f, c]]`` (arrays of n): the eigenvalue by the
    trigonometric formula (O. K. Smith, 1961), the vector as the longest cross
    product of two rows of ``M - lambda I``; ``np.linalg.eigh`` where that is
    ill-conditioned (the two smaller eigenvalues within ~1e-6 of the trace)."""
    q = (a + b + c) / 3.0
    aa, bb, cc = a - q, b - q, c - q
    s = np.sqrt((aa * aa + bb * bb + cc * cc + 2.0 * (d * d + e * e + f * f)) / 6.0)
    safe = np.where(s > 0.0, s, 1.0)
    # det((M - q I) / s) / 2 = cos(3 phi)
    det = aa * (bb * cc - f * f) - d * (d * cc - f * e) + e * (d * f - bb * e)
    phi = np.arccos(np.clip(det / (2.0 * safe**3), -1.0, 1.0)) / 3.0
    lam = q + 2.0 * s * np.cos(phi + 2.0 * np.pi / 3.0)
    r0 = np.stack([a - lam, d, e], axis=1)
    r1 = np.stack([d, b - lam, f], axis=1)
    r2 = np.stack([e, f, c - lam], axis=1)
    cs = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)])  # (3, n, 3)
    n2 = np.einsum("mni,mni->mn", cs, cs)
    best = n2.argmax(axis=0)
    rows = np.arange(len(a))
    out = cs[best, rows]
    top = n2[best, rows]
    scale = (a + b + c) ** 2
    bad = ~(top > (1e-6 * scale) ** 2)
    out /= np.sqrt(np.where(bad, 1.0, top))[:, None]
    if bad.any():
        m = np.empty((int(bad.sum()), 3, 3))
        m[:, 0, 0], m[:, 1, 1], m[:, 2, 2] = a[bad], b[bad], c[bad]
        m[:, 0, 1] = m[:, 1, 0] = d[bad]
        m[:, 0, 2] = m[:, 2, 0] = e[bad]
        m[:, 1, 2] = m[:, 2, 1] = f[bad]
        out[bad] = np.linalg.eigh(m)[1][:, :, 0]
    return out


class CandidateFit:
    """One candidate mesh measured against the scored points: each surface sample's
    nearest point and each point's nearest surface sample, searched within ``tol``
    (`measure_fit`).  `score` gives the F at ``tol``; `fine` the F at
    ``FINE_TOL * tol`` to the local planes, which needs the points' normals and
    is only wanted where candidates nearly tie (`needs_fine`)."""

    def __init__(self, pts, surf, snrm, tol, near_sp, near_ps):
        self.pts, self.surf, self.snrm, self.tol = pts, surf, snrm, tol
        self.d_sp, self.i_sp = near_sp
        self.d_ps, self.i_ps = near_ps

    @staticmethod
    def _f(a, b, t):
        p = float((a <= t).mean())
        r = float((b <= t).mean())
        return p, r, (2 * p * r / (p + r) if p + r > 0 else 0.0)

    def score(self) -> dict:
        """{"precision", "recall", "fscore"} at ``tol``."""
        p, r, f = self._f(self.d_sp, self.d_ps, self.tol)
        return {"precision": p, "recall": r, "fscore": f}

    def fine(self, normals: np.ndarray) -> float:
        """The F at ``FINE_TOL * tol`` of the distances to the local planes (`fit_to_points`);
        ``normals``: `point_normals` of the scored points."""

        def planar(d, i, x, y, n):  # |(x - y[i]) . n[i]| where the nearest y is within tol
            ok = np.isfinite(d)
            out = d.copy()
            j = i[ok]
            out[ok] = np.abs(np.einsum("ij,ij->i", x[ok] - y[j], n[j]))
            return out

        sp = planar(self.d_sp, self.i_sp, self.surf, self.pts, normals)
        ps = planar(self.d_ps, self.i_ps, self.pts, self.surf, self.snrm)
        return self._f(sp, ps, FINE_TOL * self.tol)[2]


def measure_fit(
    mesh, pts: np.ndarray, tol: float, tree, *, samples: int = SCORE_SAMPLES, seed: int = 0
) -> CandidateFit:
    """`CandidateFit` of ``mesh`` against ``pts`` (already `score_points`; ``tree``: their
    cKDTree)."""
    from scipy.spatial import cKDTree

    surf, snrm = surface_samples(mesh, samples, seed=seed, normals=True)
    # only d <= tol matters: searches stop beyond it (a miss comes back as inf)
    ub = float(np.nextafter(tol, np.inf))
    near_sp = tree.query(surf, workers=-1, distance_upper_bound=ub)
    near_ps = cKDTree(surf).query(pts, workers=-1, distance_upper_bound=ub)
    return CandidateFit(pts, surf, snrm, tol, near_sp, near_ps)


def fit_to_points(
    mesh,
    points,
    tol: float,
    *,
    samples: int = SCORE_SAMPLES,
    seed: int = 0,
    tree=None,
    max_points: int = SCORE_POINTS,
    normals: np.ndarray | None = None,
) -> dict:
    """{"precision", "recall", "fscore", "fscore_fine"} of ``mesh`` against the cloud
    ``points`` at ``tol`` (`score_points` of the cloud; ``tree``: a cKDTree of those
    points, to build it once).

    ``fscore_fine``: the F at ``FINE_TOL * tol`` of the distances to the local
    planes: a surface sample's to the plane of its nearest point (``normals``,
    `point_normals` of the scored points, made here when not given), a
    point's to the face of its nearest surface sample; where that nearest
    one is farther than ``tol``, the distance itself.  A surface between
    the points of an evenly sampled cloud is half a spacing from the nearest
    of them however well it fits, which at half the tolerance is most of the
    F (a clean 10k-point bunny: 0.76 point to point, 0.98 point to plane); the
    planes measure how close it lies to the surface the points sample.
    """
    from scipy.spatial import cKDTree

    pts = score_points(points, max_points)
    if tree is None:
        tree = cKDTree(pts)
    if normals is None:
        normals = point_normals(pts, tree)
    fit = measure_fit(mesh, pts, tol, tree, samples=samples, seed=seed)
    return {**fit.score(), "fscore_fine": fit.fine(normals)}


def score_tolerance(
    model, points, tol_frac: float = 0.01, spacing_factor: float = 2.5, *, tree=None
) -> float:
    """``max(tol_frac * diagonal, spacing_factor * median nearest-neighbour distance)``.

    The diagonal is that of the cloud the model was observed from
    (``metadata["bounds_min"/"bounds_max"]``, outliers filtered).  The
    spacing term keeps a sparse cloud from failing every candidate: on a
    surface sampled at random, a share ``1 - 2^(-c^2)`` of it lies within
    ``c`` median spacings of a point, 99% for ``c = 2.5``.
    """
    from scipy.spatial import cKDTree

    p = np.asarray(points, dtype=np.float64)
    md = model.metadata or {}
    lo, hi = md.get("bounds_min"), md.get("bounds_max")
    if lo is None or hi is None:
        lo, hi = p.min(axis=0), p.max(axis=0)
    diag = float(np.linalg.norm(np.asarray(hi) - np.asarray(lo)))
    q = p[:: -(-len(p) // 20000)] if len(p) > 20000 else p
    # p: at most MAX_SCORE_POINTS here; tree: a cKDTree of p, to build it once
    nn = (cKDTree(p) if tree is None else tree).query(q, k=2, workers=-1)[0][:, 1]
    return max(tol_frac * diag, spacing_factor * float(np.median(nn)))


def choose_consensus(
    model,
    points,
    evaluate,
    grid,
    *,
    candidates=CANDIDATES,
    tol_frac=0.01,
    mesh_kw=None,
    samples: int = SCORE_SAMPLES,
    max_points: int = SCORE_POINTS,
):
    """(mode, scores, fields, meshes): the best-fitting candidate, every candidate's
    scores (and ``tol``), field on ``grid`` and mesh (None where it has no surface).

    ``evaluate(mode)`` returns the model's field on ``grid`` under that
    consensus mode (a backend's ``evaluate_grid``, or ``consensus_from_parts``
    of parts already computed).  A candidate whose field meshes to nothing
    scores 0.  ``samples`` surface samples of each candidate are scored against
    ``max_points`` of the points (an even stride), and the tolerance's spacing
    term is measured on those same points: a stride sparser than the cloud
    widens the tolerance with it, so the surface is not faulted for the gaps
    the stride made.
    """
    from concurrent.futures import ThreadPoolExecutor

    from scipy.spatial import cKDTree

    from .mesh import mesh_from_field, resolve_method

    points = score_points(points, max_points)
    tree = cKDTree(points)  # shared by the tolerance and every candidate's score
    tol = score_tolerance(model, points, tol_frac, tree=tree)
    kw = dict(mesh_kw or {})

    def mesh_and_score(field):
        try:
            mesh = mesh_from_field(
                field, grid, model.center, model.scale, rotation=model.rotation, **kw
            )
        except NeusogaError:
            mesh = None
        if mesh is not None and len(mesh.faces) == 0:
            mesh = None
        if mesh is None:
            return None, {"precision": 0.0, "recall": 0.0, "fscore": 0.0, "fscore_fine": 0.0}, None
        fit = measure_fit(mesh, points, tol, tree, samples=samples)
        return mesh, fit.score(), fit

    # each candidate is meshed and scored in a thread while the next one's field is
    # evaluated (here, in this thread): VTK, NumPy and the k-d tree release the GIL.
    # Warp's marching cubes (a CUDA device) stays in this thread.
    threaded = resolve_method(kw.get("method", "auto"), kw.get("device")) != "warp"
    fields, jobs = {}, {}
    with ThreadPoolExecutor(max_workers=len(candidates) if threaded else 1) as ex:
        for mode in candidates:
            fields[mode] = evaluate(mode)
            if threaded:
                jobs[mode] = ex.submit(mesh_and_score, fields[mode])
            else:
                jobs[mode] = _Done(mesh_and_score(fields[mode]))
        done = {mode: jobs[mode].result() for mode in candidates}
    meshes = {mode: done[mode][0] for mode in candidates}
    scores = {mode: done[mode][1] for mode in candidates}
    thin = thin_walled(model)
    # the points' local planes (a third of the choice's time at 10^5 points) only where
    # a near tie is decided by them
    near = needs_fine(scores, candidates, thin_walled=thin)
    if near:
        normals = point_normals(points, tree)
        for mode in near:
            if done[mode][2] is not None:
                scores[mode]["fscore_fine"] = done[mode][2].fine(normals)
    best = pick(scores, candidates, thin_walled=thin)
    return best, {"tol": tol, "grid": list(grid.shape), **scores}, fields, meshes


class _Done:
    """A finished result with a future's ``result()``."""

    def __init__(self, value):
        self.value = value

    def result(self):
        return self.value
