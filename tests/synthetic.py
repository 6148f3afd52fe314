"""Synthetic solids with analytic insides, sampled on their surfaces (seeded)."""

from __future__ import annotations

import numpy as np


def sphere(n, rng, r=0.8):
    p = rng.normal(size=(n, 3))
    pts = r * p / np.linalg.norm(p, axis=1, keepdims=True)
    return pts, lambda x: np.linalg.norm(x, axis=1) < r


def torus(n, rng, R=0.7, r=0.25):
    # uniform by area: rejection on the (R + r cos v) area element
    out = []
    while sum(len(o) for o in out) < n:
        u = rng.uniform(0, 2 * np.pi, 2 * n)
        v = rng.uniform(0, 2 * np.pi, 2 * n)
        keep = rng.uniform(0, R + r, 2 * n) < R + r * np.cos(v)
        u, v = u[keep], v[keep]
        out.append(
            np.stack(
                [(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)],
                axis=1,
            )
        )
    pts = np.concatenate(out)[:n]

    def inside(x):
        q = np.sqrt(x[:, 0] ** 2 + x[:, 1] ** 2) - R
        return q * q + x[:, 2] ** 2 < r * r

    return pts, inside


def _box_surface(n, rng, lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    ext = hi - lo
    areas = np.array([ext[1] * ext[2], ext[0] * ext[2], ext[0] * ext[1]] * 2)
    face = rng.choice(6, size=n, p=areas / areas.sum())
    p = lo + rng.uniform(size=(n, 3)) * ext
    axis = face % 3
    side = face // 3
    p[np.arange(n), axis] = np.where(side == 0, lo[axis], hi[axis])
    return p


def boxes(n, rng, boxes_):
    """Surface of a union of axis-aligned boxes (points inside another box dropped)."""
    areas = []
    for lo, hi in boxes_:
        e = np.subtract(hi, lo)
        areas.append(2 * (e[0] * e[1] + e[1] * e[2] + e[0] * e[2]))
    areas = np.array(areas) / sum(areas)

    def in_box(x, lo, hi, strict=True):
        return np.all((x > lo) & (x < hi), axis=1)

    out = []
    while sum(len(o) for o in out) < n:
        for (lo, hi), a in zip(boxes_, areas, strict=False):
            p = _box_surface(int(2 * n * a) + 1, rng, lo, hi)
            for lo2, hi2 in boxes_:
                if (lo2, hi2) != (lo, hi):
                    p = p[~in_box(p, np.asarray(lo2) + 1e-12, np.asarray(hi2) - 1e-12)]
            out.append(p)
    pts = np.concatenate(out)
    pts = pts[rng.permutation(len(pts))[:n]]

    def inside(x):
        return np.any([in_box(x, lo, hi) for lo, hi in boxes_], axis=0)

    return pts, inside


def box(n, rng):
    return boxes(n, rng, [((-0.6, -0.4, -0.3), (0.6, 0.4, 0.3))])


def l_block(n, rng):
    # an L-shaped block: its concavity is invisible in no view but the top one
    return boxes(
        n, rng, [((-0.6, -0.6, -0.3), (0.6, 0.0, 0.3)), ((-0.6, -0.6, -0.3), (0.0, 0.6, 0.3))]
    )


def two_boxes(n, rng):
    return boxes(
        n, rng, [((-0.7, -0.3, -0.3), (-0.1, 0.3, 0.3)), ((0.2, -0.2, -0.5), (0.7, 0.4, 0.1))]
    )


SHAPES = {"sphere": sphere, "box": box, "torus": torus, "l_block": l_block, "two_boxes": two_boxes}
