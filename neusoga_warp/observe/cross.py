"""Gaps in a slice bridged where the other two stacks agree (thin walls seen edge-on).

A thin wall seen edge-on is a dotted line in a slice, and where a sparse
cloud leaves a stretch of it without dots wider than the closing can span,
the slice has a gap there.  The stack that sees the wall face-on closes it
over its area, but ``intersection`` keeps every stack's gaps: a closed
cabinet at 10^4 points came out with some two hundred pores through its
walls (README, issue 14 round 14).  Every slice plane crosses the slice
planes of the other two stacks along lines, so their solids say, pixel by
pixel, what those stacks found there.

`bridge_slice` adds to a slice the connected parts of ``others & ~own``
(``others``: solid in the nearest slice of each of the other two stacks,
`others_agree`) that

* lie within ``reach_px`` of the slice's own solid, every pixel of them (a
  gap along a wall, not a region the slice never saw: a lid over a
  compartment that the other two stacks filled is farther from the walls
  than that, and stays out);
* touch the slice's solid and change its topology the way a gap does:
  join two of its parts, or close a loop of one part around a hole of at
  least `MIN_NEW_HOLE_PX`
  (the last gap of a hollow section).  A sliver along the slice's own
  boundary (the stacks' outlines differ by a pixel or two everywhere)
  does neither and is left out, so a thick smooth solid keeps its own
  sections; so is a part that would close the mouth of a small inlet.

Each pixel the slice gains is one that both other stacks hold solid, so the
slices gain what the ``vote`` consensus would keep there, and only in gaps.
Clouds of more than `CROSS_MAX_POINTS` points are not bridged.
"""

from __future__ import annotations

import numpy as np

from ..model import PLANE_AXES

#: a loop closed by a bridge must enclose at least this many pixels (`bridge_slice`)
MIN_NEW_HOLE_PX = 400
#: only clouds of at most this many points (after the outlier filter) are bridged, as
#: only those lend (`tangent.TANGENT_MAX_POINTS`): at 10^5 points the slabs have few
#: gaps left, and on 5 thin-walled shapes bridging changed 4 by under 0.002 and cost
#: the bathtub F@1% 0.952 -> 0.938 (README, issue 14 round 14)
CROSS_MAX_POINTS = 20_000


def nearest_slices(positions: np.ndarray, spacing: float, R: int) -> np.ndarray:
    """(R,) int: the slice nearest each pixel centre along the stacking axis, within half
    a spacing; -1 where none is (beyond the stack's ends)."""
    c = -1.0 + (np.arange(R) + 0.5) * (2.0 / R)
    pos = np.asarray(positions, dtype=np.float64)
    if not len(pos):
        return np.full(R, -1, np.int64)
    j = np.clip(np.searchsorted(pos, c), 1, max(len(pos) - 1, 1))
    j0 = np.clip(j - 1, 0, len(pos) - 1)
    j1 = np.clip(j, 0, len(pos) - 1)
    pick = np.where(np.abs(pos[j0] - c) <= np.abs(pos[j1] - c), j0, j1)
    ok = np.abs(pos[pick] - c) <= 0.5 * spacing + 1e-12
    return np.where(ok, pick, -1)


def others_agree(
    vols, positions, spacings, R: int, a: int, k: int, box=None, near=None
) -> np.ndarray:
    """Slice ``k`` of stack ``a``: where the nearest slices of both other stacks are solid.

    ``vols[b]``: stack b's solids as a (K_b, R, R) bool array indexed ``[slice,
    i_p, i_q]`` for ``(p, q) = PLANE_AXES[b]``.  ``box``: (i0, i1, j0, j1) of the
    slice's own plane to compute (default: all of it).  ``near``: each stack's
    `nearest_slices` (made here when None).  Returns the (i1 - i0, j1 - j0)
    bool array.

    The slice plane ``q_a = positions[a][k]`` crosses stack b's slices along
    lines: b's solids at the plane's pixel ``s`` along axis a are the plane
    ``P = vols[b][:, s, :]`` (or ``[:, :, s]``), one row per slice of b, and
    pixel (i_u, i_v) of the slice reads row ``near_b`` of its coordinate along
    b, column its coordinate along the third axis.
    """
    from .raster import pixel_index

    u, v = PLANE_AXES[a]
    i0, i1, j0, j1 = box if box is not None else (0, R, 0, R)
    s = int(pixel_index(np.array([positions[a][k]]), R)[0])
    out = np.ones((i1 - i0, j1 - j0), bool)
    for b in (u, v):
        p, _ = PLANE_AXES[b]
        plane = vols[b][:, s, :] if p == a else vols[b][:, :, s]  # (K_b, R): b's slice, r
        if not len(plane):  # a stack without slices holds nothing
            return np.zeros_like(out)
        nb = near[b] if near is not None else nearest_slices(positions[b], spacings[b], R)
        if b == u:  # rows: the coordinate along b; columns: along v
            idx = nb[i0:i1]
            got = plane[np.maximum(idx, 0)][:, j0:j1] & (idx >= 0)[:, None]
        else:  # columns along b, rows along u
            idx = nb[j0:j1]
            got = (plane[np.maximum(idx, 0)][:, i0:i1] & (idx >= 0)[:, None]).T
        out &= got
        if not out.any():
            break
    return out


def bridge_slice(own: np.ndarray, others: np.ndarray, reach_px: float) -> np.ndarray | None:
    """``own`` (a slice's solid, bool) with the gaps ``others`` bridges; None if unchanged.

    See the module docstring for which parts of ``others & ~own`` are added
    (`bridge_slice_reference` adds them one at a time).  The candidate parts
    are 8-connected components, so no pixel pair or 2 x 2 block holds pixels
    of two of them: the change of the Euler number each would make is its own
    (pixels - pairs + blocks that hold one of its pixels), all counted at
    once; only the few that lower it are looked at one by one, in scan order.
    """
    from .solidify import fill_holes, label, sq_edt

    cand = others & ~own
    if not cand.any() or not own.any():
        return None
    lab, n = label(cand, eight=True)
    u = own | cand
    # each pair / block of the union with a candidate pixel, by that candidate's label
    h, v = u[:, :-1] & u[:, 1:], u[:-1] & u[1:]
    lh = np.maximum(lab[:, :-1], lab[:, 1:])
    lv = np.maximum(lab[:-1], lab[1:])
    blk = h[:-1] & h[1:]
    lb = np.maximum(lh[:-1], lh[1:])
    dchi = (
        np.bincount(lab.ravel(), minlength=n + 1)
        - np.bincount(lh[h], minlength=n + 1)
        - np.bincount(lv[v], minlength=n + 1)
        + np.bincount(lb[blk], minlength=n + 1)
    )
    dchi[0] = 0
    lower = dchi < 0
    if not lower.any():
        return None
    # of those, the ones with a pixel beyond reach of the slice's solid stay out
    lab = np.where(lower[lab], lab, 0)
    rows, cols = np.flatnonzero(lab.any(axis=1)), np.flatnonzero(lab.any(axis=0))
    g = int(np.ceil(reach_px)) + 1
    r0, r1 = max(rows[0] - g, 0), min(rows[-1] + g + 1, lab.shape[0])
    c0, c1 = max(cols[0] - g, 0), min(cols[-1] + g + 1, lab.shape[1])
    win = lab[r0:r1, c0:c1]
    near_own = own[r0:r1, c0:c1]
    if not near_own.any():
        return None
    far = win[(win > 0) & (sq_edt(~near_own) > reach_px * reach_px)]
    lower[far] = False
    lab = np.where(lower[lab], lab, 0)
    if not lower.any():
        return None
    parts, n_parts = label(own)  # 4-connected, as the Euler number counts them
    pl = _adjacent_pairs(lab, parts, n_parts)
    root = np.arange(n_parts + 1)  # the parts joined so far (union-find)

    out = own.copy()
    filled = None
    changed = False
    order = _scan_order(lab, n)
    rank = np.empty(n + 1, np.int64)
    rank[order] = np.arange(len(order))
    for j in sorted(np.flatnonzero(lower).tolist(), key=lambda x: rank[x]):
        touched = sorted({_find(root, int(t)) for t in pl[pl[:, 0] == j, 1]})
        comp = lab == j
        if not touched:
            continue  # a part apart from the slice's solid (one with holes of its own)
        if len(touched) < 2:
            if filled is None:
                filled = fill_holes(out)
            trial = out | comp
            if np.count_nonzero(fill_holes(trial) & ~trial & ~filled) < MIN_NEW_HOLE_PX:
                continue
        for t in touched[1:]:
            root[t] = touched[0]
        out |= comp
        filled = None
        changed = True
    return out if changed else None


def _find(root: np.ndarray, x: int) -> int:
    """The representative of ``x`` in the union-find array ``root`` (path halving)."""
    while root[x] != x:
        root[x] = root[root[x]]
        x = root[x]
    return x


def _adjacent_pairs(a: np.ndarray, b: np.ndarray, nb: int) -> np.ndarray:
    """(k, 2) the distinct (label of ``a``, label of ``b``) of 4-adjacent pixels, both > 0
    (``b``'s labels at most ``nb``), sorted."""
    got = []
    for x, y in (
        (a[:, :-1], b[:, 1:]),
        (a[:, 1:], b[:, :-1]),
        (a[:-1], b[1:]),
        (a[1:], b[:-1]),
    ):
        m = (x > 0) & (y > 0)
        got.append(x[m].astype(np.int64) * (nb + 1) + y[m])
    key = np.unique(np.concatenate(got))
    return np.stack([key // (nb + 1), key % (nb + 1)], axis=1)


def _scan_order(lab: np.ndarray, n: int) -> np.ndarray:
    """Labels 1..n ordered by their first pixel in row-major order (whatever numbering
    the labelling gave them)."""
    flat = lab.ravel()
    at = np.flatnonzero(flat)
    first = np.full(n + 1, flat.size, np.int64)
    np.minimum.at(first, flat[at], at)
    return np.argsort(first[1:], kind="stable") + 1


def bridge_slice_reference(
    own: np.ndarray, others: np.ndarray, reach_px: float
) -> np.ndarray | None:
    """`bridge_slice` one part at a time, as the module docstring says it: the reference
    the tests hold the vectorized one to."""
    from scipy import ndimage

    from .solidify import euler4, fill_holes, label, sq_edt

    cand = others & ~own
    if not cand.any() or not own.any():
        return None
    d2 = sq_edt(~own)
    lab, n = label(cand, eight=True)
    far = np.unique(lab[cand & (d2 > reach_px * reach_px)])
    keep = np.ones(n + 1, bool)
    keep[far] = False
    keep[0] = False
    if not keep.any():
        return None
    parts, n_parts = label(own)  # 4-connected, as euler4 counts them
    root = np.arange(n_parts + 1)  # the parts joined so far (union-find)

    out = own.copy()
    filled = None
    H, W = own.shape
    changed = False
    objs = ndimage.find_objects(lab)
    for j in _scan_order(lab, n):
        sl = objs[j - 1]
        if sl is None or not keep[j]:
            continue
        r0, r1 = max(sl[0].start - 1, 0), min(sl[0].stop + 1, H)
        c0, c1 = max(sl[1].start - 1, 0), min(sl[1].stop + 1, W)
        win = (slice(r0, r1), slice(c0, c1))
        comp = lab[win] == j
        before = out[win]
        after = before | comp
        if euler4(after) >= euler4(before):
            continue  # a sliver along the boundary, or it fills a hole
        # the parts of `own` it touches (4-neighbours)
        grown = ndimage.binary_dilation(comp)
        touched = np.unique(parts[win][grown & own[win]])
        touched = sorted({_find(root, int(t)) for t in touched if t > 0})
        if not touched:
            continue  # a part apart from the slice's solid (one with holes of its own)
        if len(touched) < 2:
            # it closes a loop: the hole it makes must be large
            if filled is None:
                filled = fill_holes(out)
            trial = out.copy()
            trial[win] |= comp
            new_hole = fill_holes(trial) & ~trial & ~filled
            if np.count_nonzero(new_hole) < MIN_NEW_HOLE_PX:
                continue
        for t in touched[1:]:
            root[t] = touched[0]
        out[win] |= comp
        filled = None
        changed = True
    return out if changed else None
