"""Reconstruction quality against a ground-truth mesh (issue 6).

    m = compare_meshes(ours, truth)            # dict of the metrics below
    m["fscore"]["0.01"], m["chamfer_l1"], m["iou"]

Unit of every distance: the **ground truth's bounding-box diagonal** (a
Chamfer-L1 of 0.01 is 1% of the diagonal).  Distances are between surface
*samples* (100,000 per mesh by default, area-uniform, seeded), the usual
protocol of learned-reconstruction benchmarks (Occupancy Networks,
ConvONet): cheap, and exact enough once the samples are dense.  The sampling
floor -- the mean distance from a sample to the nearest *other* sample of the
same surface -- is about ``0.5 / sqrt(n / area)``; for a unit sphere with
100k samples that is 0.0056 radii, i.e. 0.16% of its diagonal, well below
the 0.5% F-score threshold.  The same mesh sampled with the same seed gives
identical samples, so Chamfer 0 and F = 1 exactly.

* ``chamfer_l1 = (mean_a d(a, B) + mean_b d(b, A)) / 2 / diag`` (unsquared);
  ``accuracy`` (ours -> truth) and ``completeness`` (truth -> ours) are the two
  directed means, same unit.
* ``fscore[t]`` at thresholds ``t`` = 0.5%, 1%, 2% of the diagonal:
  ``2 P R / (P + R)`` with precision ``P`` = share of our samples within
  ``t`` of a truth sample and recall ``R`` = share of truth samples within
  ``t`` of ours.
* ``normal_consistency``: mean over both directions of ``|cos|`` between a
  sample's face normal and the face normal of the nearest sample on the other
  surface (orientation-free: |cos|, so an open or flipped truth still scores).
* ``iou``: volumetric IoU on the ``64^3`` = 262,144 cell centres of the
  bounding box of both meshes padded by 5% per side; inside tests by ray parity
  along z, one ray per column (`inside_parity`; trimesh ``contains`` is far
  too slow here).  Only defined when both meshes are watertight (a mesh with
  holes has no inside); ``None`` otherwise.
* ``watertight``, ``positive_volume``: flags of *our* (the predicted) mesh.
"""

from __future__ import annotations

import numpy as np

DEFAULT_SAMPLES = 100_000
DEFAULT_THRESHOLDS = (0.005, 0.01, 0.02)

__all__ = [
    "DEFAULT_SAMPLES",
    "DEFAULT_THRESHOLDS",
    "chamfer_fscore",
    "compare_meshes",
    "diagonal",
    "inside_parity",
    "mask_iou",
    "sample_with_normals",
    "volumetric_iou",
]


def diagonal(mesh) -> float:
    """Length of the axis-aligned bounding-box diagonal of a mesh (or (n, 3) points)."""
    v = np.asarray(getattr(mesh, "vertices", mesh), dtype=np.float64)
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def sample_with_normals(mesh, count: int = DEFAULT_SAMPLES, *, seed: int = 0):
    """``count`` area-uniform surface samples and their unit face normals, seeded.

    Returns
    -------
    points : (count, 3) float64, normals : (count, 3) float64
    """
    import trimesh

    if len(mesh.faces) == 0:
        raise ValueError("cannot sample a mesh with no faces")
    pts, fid = trimesh.sample.sample_surface(mesh, int(count), seed=seed)
    nrm = np.asarray(mesh.face_normals, dtype=np.float64)[fid]
    return np.asarray(pts, dtype=np.float64), nrm


def chamfer_fscore(
    pred_pts,
    true_pts,
    *,
    diag: float,
    thresholds=DEFAULT_THRESHOLDS,
    pred_normals=None,
    true_normals=None,
) -> dict:
    """Chamfer-L1, F-scores and normal consistency between two sample sets.

    Parameters
    ----------
    pred_pts, true_pts : (n, 3), (m, 3) float
    diag : float
        Normalizing length (the truth's bounding-box diagonal); every
        distance in the result is in units of ``diag``.
    thresholds : sequence of float
        F-score thresholds as fractions of ``diag``.
    pred_normals, true_normals : (n, 3), (m, 3) float, optional
        Unit normals; with both, ``normal_consistency`` is computed.
    """
    from scipy.spatial import cKDTree

    if not (np.isfinite(diag) and diag > 0):
        raise ValueError(f"diag must be a finite number > 0, got {diag}")
    P = np.asarray(pred_pts, dtype=np.float64)
    T = np.asarray(true_pts, dtype=np.float64)
    d_pt, i_pt = cKDTree(T).query(P, k=1, workers=-1)  # pred -> truth
    d_tp, i_tp = cKDTree(P).query(T, k=1, workers=-1)  # truth -> pred
    d_pt, d_tp = d_pt / diag, d_tp / diag
    acc, comp = float(d_pt.mean()), float(d_tp.mean())
    out = {
        "chamfer_l1": 0.5 * (acc + comp),
        "accuracy": acc,
        "completeness": comp,
        "fscore": {},
        "precision": {},
        "recall": {},
    }
    for t in thresholds:
        prec = float(np.mean(d_pt <= t))
        rec = float(np.mean(d_tp <= t))
        f = 0.0 if prec + rec == 0 else 2 * prec * rec / (prec + rec)
        key = f"{t:g}"
        out["fscore"][key], out["precision"][key], out["recall"][key] = f, prec, rec
    if pred_normals is not None and true_normals is not None:
        Np = np.asarray(pred_normals, dtype=np.float64)
        Nt = np.asarray(true_normals, dtype=np.float64)
        c1 = np.abs(np.sum(Np * Nt[i_pt], axis=1))
        c2 = np.abs(np.sum(Nt * Np[i_tp], axis=1))
        out["normal_consistency"] = float(0.5 * (np.nanmean(c1) + np.nanmean(c2)))
    return out


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean arrays of the same shape."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 1.0


def inside_parity(mesh, lo, hi, res: int) -> np.ndarray:
    """Inside test of the ``res^3`` cell centres of the box ``[lo, hi]`` by ray parity.

    One ray along +z per (x, y) column of centres: every triangle is crossed
    with the columns inside its xy-projection (a barycentric test), and a
    centre is inside when an odd number of crossings lie below it.  Exact for
    a watertight mesh up to rays grazing an edge, which the column offset of
    1e-7 cells (an irrational fraction) makes measure-zero.  This is trimesh
    ``contains`` done per column instead of per point: trimesh's own took 90 s
    and 20 GB for 20k points on this machine.

    Returns
    -------
    (res, res, res) bool, C order [x, y, z]
    """
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    h = (hi - lo) / res
    jit = np.array([0.3183098861e-7, 0.2718281828e-7])  # keep rays off shared edges
    tri = np.asarray(mesh.vertices, np.float64)[np.asarray(mesh.faces)]  # (F, 3, 3)
    g = (tri[:, :, :2] - lo[:2]) / h[:2] - 0.5 - jit  # column coordinates: centre i at i
    i0 = np.clip(np.ceil(g.min(axis=1)), 0, res).astype(np.int64)
    i1 = np.clip(np.floor(g.max(axis=1)), -1, res - 1).astype(np.int64)
    nx, ny = np.maximum(i1[:, 0] - i0[:, 0] + 1, 0), np.maximum(i1[:, 1] - i0[:, 1] + 1, 0)
    cnt = nx * ny
    t = np.repeat(np.arange(len(tri)), cnt)
    k = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    cx = i0[t, 0] + k // np.maximum(ny[t], 1)
    cy = i0[t, 1] + k % np.maximum(ny[t], 1)
    a, b, c = g[t, 0], g[t, 1], g[t, 2]
    d = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
    ok = np.abs(d) > 1e-300
    d = np.where(ok, d, 1.0)
    w0 = ((b[:, 1] - c[:, 1]) * (cx - c[:, 0]) + (c[:, 0] - b[:, 0]) * (cy - c[:, 1])) / d
    w1 = ((c[:, 1] - a[:, 1]) * (cx - c[:, 0]) + (a[:, 0] - c[:, 0]) * (cy - c[:, 1])) / d
    w2 = 1.0 - w0 - w1
    hit = ok & (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
    z = tri[t, 0, 2] * w0 + tri[t, 1, 2] * w1 + tri[t, 2, 2] * w2
    col = (cx * res + cy)[hit]
    zc = (z[hit] - lo[2]) / h[2] - 0.5  # crossing height in cell-centre units
    order = np.lexsort((zc, col))
    col, zc = col[order], zc[order]
    start = np.searchsorted(col, np.arange(res * res), side="left")
    # for every column and every centre height j: crossings below j
    cols = np.repeat(np.arange(res * res), res)
    j = np.tile(np.arange(res, dtype=np.float64), res * res)
    # search in the combined key column + z / span (columns are ordered, z within)
    span = max(float(np.abs(zc).max(initial=0.0)), float(res)) * 4 + 4
    keys = col + (zc + span / 2) / span
    below = np.searchsorted(keys, cols + (j + span / 2) / span, side="left") - start[cols]
    return (below % 2 == 1).reshape(res, res, res)


def volumetric_iou(pred, truth, *, resolution: int = 64, truth_inside=None) -> float | None:
    """IoU of the insides of two meshes on ``resolution^3`` points (see module docstring).

    The points are the cell centres of the bounding box of both meshes padded
    by 5% per side (64^3 = 262,144 by default); inside tests by `inside_parity`.
    ``truth_inside`` : optional callable ``(k, 3) -> (k,) bool`` replacing
    the truth's test (an analytic solid).  Returns None when a mesh that
    needs a parity test is not watertight (it has no inside).
    """
    if not pred.is_watertight:
        return None
    if truth_inside is None and not truth.is_watertight:
        return None
    lo = np.minimum(truth.bounds[0], pred.bounds[0]).astype(float)
    hi = np.maximum(truth.bounds[1], pred.bounds[1]).astype(float)
    pad = 0.05 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    a = inside_parity(pred, lo, hi, resolution)
    if truth_inside is not None:
        h = (hi - lo) / resolution
        axes = [lo[i] + (np.arange(resolution) + 0.5) * h[i] for i in range(3)]
        x = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        b = np.asarray(truth_inside(x), dtype=bool).reshape(a.shape)
    else:
        b = inside_parity(truth, lo, hi, resolution)
    union = int(np.sum(a | b))
    return float(np.sum(a & b) / union) if union else None


def compare_meshes(
    pred,
    truth,
    *,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    thresholds=DEFAULT_THRESHOLDS,
    iou_resolution: int | None = 64,
    truth_samples=None,
    truth_inside=None,
) -> dict:
    """Every metric of the module docstring for one predicted mesh.

    Parameters
    ----------
    pred, truth : trimesh.Trimesh
    samples : int
        Surface samples per mesh (seeded with ``seed``).
    iou_resolution : int or None
        The IoU uses ``iou_resolution^3`` points; None skips it.
    truth_samples : (points, normals), optional
        Precomputed `sample_with_normals(truth, samples, seed=seed)` (a
        benchmark compares many outputs to one truth).
    truth_inside : callable, optional
        Analytic inside test of the truth (see `volumetric_iou`).

    Returns
    -------
    dict with chamfer_l1, accuracy, completeness, fscore / precision / recall
    (keyed by threshold as ``"0.01"``), normal_consistency, iou, watertight,
    positive_volume, samples, iou_points, unit.
    """
    diag = diagonal(truth)
    if truth_samples is None:
        truth_samples = sample_with_normals(truth, samples, seed=seed)
    T, Tn = truth_samples
    empty = pred is None or len(getattr(pred, "faces", [])) == 0
    if empty:
        return {
            "empty": True,
            "watertight": False,
            "positive_volume": False,
            "chamfer_l1": None,
            "fscore": {f"{t:g}": 0.0 for t in thresholds},
            "normal_consistency": None,
            "iou": None,
            "samples": samples,
            "iou_points": iou_resolution**3 if iou_resolution else 0,
            "unit": "truth bbox diagonal",
        }
    P, Pn = sample_with_normals(pred, samples, seed=seed)
    out = chamfer_fscore(P, T, diag=diag, thresholds=thresholds, pred_normals=Pn, true_normals=Tn)
    watertight = bool(pred.is_watertight)
    out["watertight"] = watertight
    out["positive_volume"] = bool(watertight and pred.volume > 0)
    out["iou"] = (
        volumetric_iou(pred, truth, resolution=iou_resolution, truth_inside=truth_inside)
        if iou_resolution
        else None
    )
    out.update(
        empty=False,
        samples=samples,
        iou_points=iou_resolution**3 if iou_resolution else 0,
        unit="truth bbox diagonal",
    )
    return out
