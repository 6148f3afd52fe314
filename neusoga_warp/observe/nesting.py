"""Holes of a slice by the nesting of its boundaries (even-odd), not by filling everything.

SPEC 6.4 recovers a slice's solid area as ``erode(fill_holes(dilate(M)))``:
every region the dilated boundary dots enclose becomes solid.  That is right
for a section with one boundary, and wrong for a section with a hole: a
z-slice through a torus holds two dotted circles (the outer and the inner
equator), and filling makes the annulus a disc, so the z-stack says "solid"
across the torus' hole (as do a wall's hole, a handle's loop, a tub's inside
when its wall is resolved).  The vote's median of three axes then picks the
larger of the two other stacks there and the surface bulges into the hole.

A point cloud's points lie on the surface, so every dotted boundary in a
slice separates inside from outside.  With the boundaries dilated into bands
(`dilate`), the background regions nest: the region around everything is
outside (depth 0), a region enclosed by one band is inside (depth 1), a
region inside a band that lies inside an inside region is outside again
(depth 2), and so on.  `nested_holes` returns the background regions of
even depth >= 2: the holes that `fill_holes` filled.  Where two boundaries
come closer than the closing radius their bands merge and the region between
them is lost.  A region enclosed by such a merged band is still a hole when
the band holds two faces (`_inside_a_wall`: a closed thin wall sampled on
both faces, a cabinet's sides around its cavity).

Connectivity: bands 8-connected, background 4-connected (the pair that keeps
planar nesting consistent; `fill_holes` labels the background 4-connected).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

_EIGHT = np.ones((3, 3), dtype=bool)
_CROSS = ndimage.generate_binary_structure(2, 1)
MAX_NEST_PX = 24  # the widest radius the nesting is read at (Params.open_radius_cap's default)


def _touching(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unique (label in a, label in b) pairs of 4-neighbouring pixels, both labels > 0."""
    nb = int(b.max()) + 1
    out = []
    for x, y in (
        (a[:, :-1], b[:, 1:]),
        (a[:, 1:], b[:, :-1]),
        (a[:-1, :], b[1:, :]),
        (a[1:, :], b[:-1, :]),
    ):
        t = (x > 0) & (y > 0)
        out.append(x[t].astype(np.int64) * nb + y[t])
    key = np.unique(np.concatenate(out))
    return np.stack([key // nb, key % nb], axis=1)


def _rim(solid: np.ndarray) -> np.ndarray:
    """The pixels of ``solid`` with a 4-neighbour (in the image) outside it."""
    from .solidify import _morph

    return solid & ~_morph(solid, [1, 0], erode=True, border=True)


def _labels_on(lab: np.ndarray, rim: np.ndarray) -> np.ndarray:
    """The labels > 0 of ``lab`` (inside the solid) on its `_rim`, sorted: those
    ``_touching(lab, ~solid)`` pairs with the outside, by one gather."""
    return np.unique(lab[rim & (lab > 0)])


def nested_holes(
    dots: np.ndarray,
    solid: np.ndarray,
    radius: int,
    min_area_px: int = 9,
    *,
    with_grow: bool = False,
    dist2: np.ndarray | None = None,
    seen: dict | None = None,
):
    """The parts of ``solid`` that lie inside a second boundary: even nesting depth >= 2.

    ``dots``: the slice's occupied pixels; ``solid``: its closing (same shape,
    padded so that nothing touches the image border); ``radius``: the closing
    radius.  Inside the solid, the *bands* (pixels within ``radius`` of a
    dot) separate dot-free *regions*.  The outside of the solid has depth 0; a
    region touching the outside directly (across a chord that closed a gap),
    or through one band, has depth 1, and each further band crossed adds one.
    Returns the regions of even depth >= 2 with at least ``min_area_px``
    pixels (bool, same shape), and with ``with_grow`` also whether a wider
    radius could find more: a band away from the outside spans at least
    ``4 radius + 8`` px (a ring whose gap the closing left open).
    ``dist2``: the squared distance of every pixel to the nearest dot, if at
    hand (`solidify.sq_edt` of ``~dots``).  ``seen``: a dict that receives the
    regions (``free``, ``nb``) and the solid's rim (``rim``), for
    `compartment_cells`.
    """
    from .solidify import dilate_disk

    solid = np.asarray(solid, dtype=bool)
    r = max(int(radius), 1)
    near = dilate_disk(None if dist2 is not None else np.asarray(dots, bool), r, dist2)
    band, nf = ndimage.label(solid & near, structure=_EIGHT)
    out = np.zeros(solid.shape, dtype=bool)
    free, nb = ndimage.label(solid & ~near, structure=_CROSS)
    rim = _rim(solid)
    if seen is not None:
        seen.update(free=free, nb=nb, rim=rim)
    if nf < 2 or nb < 2:
        # no band inside a region inside the solid: every region enclosed has depth 1,
        # a hole only inside a thin wall (`_inside_a_wall`)
        if nb >= 1:
            wall = _inside_a_wall(dots, dist2, solid, free, np.ones(nb + 1, int), rim, r)
            if wall.any():
                return (wall[free], True) if with_grow else wall[free]
        if nf < 2:
            return (out, False) if with_grow else out
    bo = _labels_on(band, rim)  # bands touching the outside

    def grow() -> bool:
        # a wider radius helps only if a band away from the outside is large
        # enough to be a ring with a gap (not a few dots inside the solid)
        inner = np.ones(nf + 1, dtype=bool)
        inner[0] = False
        inner[bo] = False
        if not inner.any():
            return False
        span = 4 * r + 8
        return any(
            inner[i + 1] and max(b[0].stop - b[0].start, b[1].stop - b[1].start) >= span
            for i, b in enumerate(ndimage.find_objects(band))
            if b is not None
        )

    if nb < 2:
        return (out, grow()) if with_grow else out
    fb = _touching(free, band)
    fo = _labels_on(free, rim)  # regions touching the outside
    bands_of = [[] for _ in range(nb + 1)]
    regions_of = [[] for _ in range(nf + 1)]
    for g, f in fb:
        bands_of[g].append(f)
        regions_of[f].append(g)
    depth = np.full(nb + 1, -1)
    seen = np.zeros(nf + 1, dtype=bool)
    # depth 1: regions touching the outside, directly or through a band that does
    level = set(fo.tolist())
    for f in bo:
        seen[f] = True
        level.update(regions_of[f])
    d = 1
    while level:
        for g in level:
            depth[g] = d
        nxt = set()
        for g in level:
            for f in bands_of[g]:
                if not seen[f]:
                    seen[f] = True
                    nxt.update(h for h in regions_of[f] if depth[h] < 0)
        level = {h for h in nxt if depth[h] < 0}
        d += 1
    even = (depth >= 2) & (depth % 2 == 0)
    even |= _inside_a_wall(dots, dist2, solid, free, depth, rim, r)
    if even.any():
        area = np.bincount(free.ravel(), minlength=nb + 1)
        even &= area >= min_area_px
        even[0] = False
    if not even.any():
        return (out, grow()) if with_grow else out
    return (even[free], True) if with_grow else even[free]


#: `_inside_a_wall`: a region enclosed by one merged band is a hole when the band
#: holds two boundaries: the region's rim lies at least this far (px) beyond the
#: closing radius from the outside ...
WALL_MIN_PX = 4
#: ... along this share of it (a gap in the outer face lets the outside in) ...
WALL_DEEP_SHARE = 0.6
#: ... touching the outside directly (through gaps in both faces) at most this many
#: px of its rim ...
WALL_LEAK_PX = 8
#: ... of at least this area, px (a face-on slice's dots leave small dot-free pockets
#: between them, some of them as deep) ...
WALL_MIN_AREA_PX = 400
#: ... the dots along the region lie ``W`` px from the outside (their median), and
#: the dots between it and the outside are at most this many per dot along the
#: outside in the middle ``(0.3 W, 0.7 W)`` (two dotted faces: an empty middle;
#: a noisy single boundary, or a slab grazing a sloped surface: dots across)
WALL_MID_SHARE = 0.25
#: ... with at least this many dots along the region and along the outside, and
#: this share of those along the region within ``W / 2`` of ``W`` (one face)
WALL_MIN_DOTS = 8
WALL_FACE_SHARE = 0.6


def _inside_a_wall(dots, dist2, solid, free, depth, rim, r: int) -> np.ndarray:
    """(nb + 1,) bool: the depth-1 regions of ``free`` that lie inside a thin wall
    (``rim``: `_rim` of ``solid``; ``r``: the closing radius).

    A closed thin wall sampled on both faces (a cabinet's sides around its
    cavity, a bin's z-sections) is two dotted boundaries closer than the
    closing bridges: their bands merge, and the region they enclose has depth
    1 (inside).  It is the wall's inside, a hole, when the band around it is
    wider than one boundary's (its rim lies ``r + WALL_MIN_PX`` or more from the
    outside), the dots along it lie at one depth from the outside (one face,
    `WALL_FACE_SHARE`) and the dots across the band form two faces with an
    empty middle (`WALL_MID_SHARE`).
    """
    from .solidify import _morph, sq_edt

    out = np.zeros(len(depth), dtype=bool)
    area = np.bincount(free.ravel(), minlength=len(depth))
    cand = np.flatnonzero((depth == 1) & (area >= WALL_MIN_AREA_PX))
    cand = cand[cand > 0]
    if not len(cand):
        return out
    if dots is None:
        dots = dist2 == 0
    dots = np.asarray(dots, dtype=bool)
    d_out = np.sqrt(sq_edt(solid))  # to the outside of the solid
    leak = np.bincount(free[rim], minlength=len(depth))  # rim pixels on the outside
    for g in cand:
        if leak[g] > WALL_LEAK_PX:
            continue
        reg = free == g
        edge = reg & ~_morph(reg, [1, 0], erode=True, border=True)
        if np.mean(d_out[edge] >= r + WALL_MIN_PX) < WALL_DEEP_SHARE:
            continue
        d_reg = np.sqrt(sq_edt(~reg))  # to the region
        inner = d_out[dots & (d_reg <= r + 2)]
        if len(inner) < WALL_MIN_DOTS:
            continue
        w = float(np.median(inner))
        if w < WALL_MIN_PX:
            continue
        # one face along the region: its dots all about w from the outside (a solid
        # section's own boundary, holes or strays among them, spread from 0 on)
        if np.mean(np.abs(inner - w) <= 0.5 * w) < WALL_FACE_SHARE:
            continue
        across = d_out[dots & (d_reg <= r + w + 4)]
        n_out = np.count_nonzero(across <= 0.3 * w)
        n_mid = np.count_nonzero((across > 0.3 * w) & (across < 0.7 * w))
        if n_out >= WALL_MIN_DOTS and n_mid <= WALL_MID_SHARE * n_out:
            out[g] = True
    return out


def cut_nested_holes(
    crop: np.ndarray,
    solid: np.ndarray,
    radius: int,
    min_area_px: int = 9,
    *,
    dots_d2: tuple | None = None,
    seen: dict | None = None,
) -> np.ndarray:
    """``solid`` (the closing of the dots ``crop`` at ``radius``) with its nested holes open.

    A hole region ``H`` lies farther than ``radius`` from every dot; opening it
    takes out ``dilate(H, radius)``, which reaches back to the dots of the
    boundary around it (as the closing's erosion would have).

    Each radius is read on the solid's occupied box padded by ``radius + 1``:
    the bands and regions are parts of the solid, and every dot within
    ``radius`` of a solid pixel lies in that frame, so the result is the one of
    any larger frame.  ``dots_d2``: ``(d2, (i0, j0))``, the squared distance
    of every pixel of a frame whose first pixel is ``(i0, j0)`` of ``crop`` to
    the nearest dot (`SolidifyResult.dots_d2`), used where it covers the frame.
    ``seen``: a dict that receives, where ``solid`` comes back unchanged, the
    regions and rim read at ``radius`` and their frame (``frame``), so that
    `compartment_cells` does not label them again.
    """
    from .solidify import _box, dilate_disk

    r0 = max(int(radius), 1)
    # a dotted inner boundary can keep a gap wider than the closing closed (the
    # outer one was closed by the chords or the rescue): the nesting is read again
    # at doubling radii up to MAX_NEST_PX (bands closer than twice that merge)
    radii = [r0]
    while radii[-1] < MAX_NEST_PX:
        radii.append(min(2 * radii[-1], MAX_NEST_PX))
    crop = np.asarray(crop, dtype=bool)
    solid = np.asarray(solid, dtype=bool)
    if not crop.any() or not solid.any():
        return solid
    rows, cols = _box(solid)
    for r in radii:
        q = r + 1
        f0, f1 = rows.start - q, cols.start - q  # the frame's first pixel (crop coordinates)
        h, w = rows.stop - rows.start + 2 * q, cols.stop - cols.start + 2 * q
        sol = _window(solid, f0, f1, h, w)
        dist2 = None
        if dots_d2 is not None:
            d2, (i0, j0) = dots_d2
            a, b = f0 - i0, f1 - j0
            if a >= 0 and b >= 0 and a + h <= d2.shape[0] and b + w <= d2.shape[1]:
                dist2 = d2[a : a + h, b : b + w]
        dots = _window(crop, f0, f1, h, w) if dist2 is None else None
        first = seen if r == r0 else None
        holes, grow = nested_holes(
            dots, sol, r, min_area_px, with_grow=True, dist2=dist2, seen=first
        )
        if first is not None:
            first["frame"] = (f0, f1, h, w, r)
        if holes.any():
            if seen is not None:
                seen.clear()  # (read on the solid before its holes opened)
            cut = _window(dilate_disk(holes, r), -f0, -f1, *solid.shape)
            return solid & ~cut
        if not grow:  # no ring inside the solid that a wider radius could close
            break
    return solid


def _window(img: np.ndarray, i0: int, j0: int, h: int, w: int) -> np.ndarray:
    """The (h, w) window of ``img`` whose first pixel is (i0, j0); False outside ``img``."""
    out = np.zeros((h, w), bool)
    a0, b0 = max(i0, 0), max(j0, 0)
    a1, b1 = min(i0 + h, img.shape[0]), min(j0 + w, img.shape[1])
    if a1 > a0 and b1 > b0:
        out[a0 - i0 : a1 - i0, b0 - j0 : b1 - j0] = img[a0:a1, b0:b1]
    return out


# -- compartments: cavities behind thin internal walls -------------------------------
#
# A cabinet built of panels is hollow: each panel is sampled on both faces, and a
# slice across it holds the outer walls as pairs of dotted lines and the shelves as
# dotted lines inside the closed section.  `solidify` fills the section and
# `nested_holes` keeps it filled (its compartments are depth-1 regions: the shelves'
# bands merge with the walls'), so the shelves and the inner faces of every wall
# lie inside the solid.  `compartment_cells` finds the dot-free regions of one slice
# that could be such compartments, and which of them a shelf proves; `carve_cells`
# decides per stack, across the slices, and opens them.

#: a cell: a dot-free region of the solid (farther than the closing radius from every
#: dot) of at least this many px ...
CELL_MIN_AREA_PX = 400
#: ... that touches the outside of the solid along at most this many rim px ...
CELL_LEAK_PX = 8
#: ... and whose own wall holds two faces: of the dots along it (within ``r + 1.5`` px)
#: that have no other region behind them (one of `CELL_OTHER_AREA_PX` or more within
#: ``r + 1.5 + CELL_SEP_PX + 2`` px), those at most ``r + 4`` px inside the solid lie
#: at least this far from its outside (an outer face lies between them and it) ...
CELL_FACE_PX = 2.0
#: ... for at least this share of them (the desk's compartments: 0.39-1.0, most above
#: 0.5; a solid section's single boundary, the teapot's or the wallhole's: 0.0-0.3)
CELL_FACE_SHARE = 0.4
#: ... and at most this share of them lie deeper than ``r + 4`` px.  (A face-on slice,
#: dots scattered across the section: 0.58-0.93 on the bunny's end slices; 0.5 would
#: also drop a fifth of the desk's compartments.  A lone slice is left to `carve_cells`.)
CELL_DEEP_SHARE = 0.8
CELL_OTHER_AREA_PX = 50
#: a shelf: at least this many dots deep inside the solid (``>= r + 4`` px from its
#: outside) that lie within ``r + 1.5`` px of one cell and ``r + 1.5 + CELL_SEP_PX``
#: of another (a line of dots at most a few px thick between two cells)
CELL_SEP_PX = 2.0
CELL_SEP_DOTS = 12
#: ... and a panel's two faces: at least this share of those dots lie 1.5 px or more
#: nearer one cell than the other (a panel 2-3 px thick: 0.2-0.75; a single surface
#: through the solid, as where a tub's basin passes through its step: 0.0-0.15)
CELL_SEP_TWO_SHARE = 0.2
#: ... and each face a crisp line: about two parallel lines, those dots spread at most
#: this much (px rms, `_two_lines_spread`; the desk's panels at 10^4 points: 0.37-0.58,
#: median 0.47; the same desk, and the wallhole, with Gaussian noise of 0.5% of the
#: diagonal: 0.62-0.82, whose noisy single surfaces look like panels otherwise)
CELL_SEP_CRISP_PX = 0.6
#: `cloud.carve_stack` opens a cell grown to ``r - CELL_SKIN_PX`` px, not back to the
#: dots (``r``): a wall 2-3 px thick keeps a pixel more, and stays whole where the
#: three stacks meet (the desk's panels at 10^4 points: NC 0.819 -> 0.842, F@1%
#: 0.917 -> 0.935; 2 px: F@0.5% 0.656 -> 0.594)
CELL_SKIN_PX = 1
#: `carve_cells`: a run of cells across neighbouring slices opens when a shelf proves
#: at least this many of its slices ...
CELL_PROVEN_SLICES = 2
#: ... and this share of them
CELL_PROVEN_SHARE = 0.25


def compartment_cells(crop: np.ndarray, solid: np.ndarray, radius: int, seen: dict | None = None):
    """The cells of one slice: (cells, proven) bool masks in ``solid``'s frame, or None.

    ``crop``: the slice's dots; ``solid``: its solid area (same shape), after
    `cut_nested_holes`; ``radius``: the closing radius.  ``cells``: the regions
    that may be compartments (module notes above: large, closed, walled by two
    faces); ``proven``: those of them that a shelf separates from another
    cell.  None where there is no cell.  ``seen``: what `cut_nested_holes` read on
    the same frame (its ``seen``), else the regions are labelled here.
    """
    from .solidify import _box, dilate_disk, label, sq_edt

    crop = np.asarray(crop, bool)
    solid = np.asarray(solid, bool)
    if not crop.any() or not solid.any():
        return None
    r = max(int(radius), 1)
    rows, cols = _box(solid)
    q = r + 1
    f0, f1 = rows.start - q, cols.start - q
    h, w = rows.stop - rows.start + 2 * q, cols.stop - cols.start + 2 * q
    sol = _window(solid, f0, f1, h, w)
    dots = _window(crop, f0, f1, h, w)
    if seen and seen.get("frame") == (f0, f1, h, w, r):
        free, nb, rim = seen["free"], seen["nb"], seen["rim"]
    else:
        # (OpenCV's labels where installed: they are names only)
        free, nb = label(sol & ~dilate_disk(dots, r))
        rim = _rim(sol)
    if nb < 2:
        return None
    area = np.bincount(free.ravel(), minlength=nb + 1)
    leak = np.bincount(free[rim], minlength=nb + 1)
    cand = np.flatnonzero((area >= CELL_MIN_AREA_PX) & (leak <= CELL_LEAK_PX))
    cand = cand[cand > 0]
    if len(cand) < 2:
        return None
    d_out = np.sqrt(sq_edt(sol))
    deep = dots & (d_out >= r + 4)
    lim = r + 1.5
    reach = lim + CELL_SEP_PX + 2
    dreg = {g: np.sqrt(sq_edt(free != g)) for g in cand}
    adj = {g: dots & (dreg[g] <= lim) for g in cand}
    other_ok = area >= CELL_OTHER_AREA_PX
    other_ok[0] = False
    cells = []
    for g in cand:
        other = other_ok.copy()
        other[g] = False
        own = adj[g] & ~(np.sqrt(sq_edt(~other[free])) <= reach)
        d = d_out[own]
        if len(d):
            wall = d[d < r + 4]
            if len(wall) and np.mean(wall >= CELL_FACE_PX) < CELL_FACE_SHARE:
                continue
            if np.mean(d >= r + 4) > CELL_DEEP_SHARE:
                continue
        cells.append(int(g))
    if not cells:
        return None
    # a shelf between two cells proves both
    proven = set()
    far = lim + CELL_SEP_PX
    for i, a in enumerate(cells):
        for b in cells[i + 1 :]:
            sep = deep & ((adj[a] & (dreg[b] <= far)) | (adj[b] & (dreg[a] <= far)))
            if np.count_nonzero(sep) < CELL_SEP_DOTS:
                continue
            # a panel: its dots lie on two faces, each nearer one of the cells ...
            if np.mean(np.abs(dreg[a][sep] - dreg[b][sep]) >= 1.5) < CELL_SEP_TWO_SHARE:
                continue
            # ... each face a crisp line of dots (noise spreads a surface's dots across)
            if _two_lines_spread(np.argwhere(sep)) <= CELL_SEP_CRISP_PX:
                proven.update((a, b))
    keep = np.zeros(nb + 1, bool)
    keep[cells] = True
    sure = np.zeros(nb + 1, bool)
    sure[sorted(proven)] = True
    back = (-f0, -f1, *solid.shape)
    return _window(keep[free], *back), _window(sure[free], *back)


def _two_lines_spread(ij: np.ndarray) -> float:
    """The spread (px, rms) of points ``ij`` (n, 2) about two parallel lines: their
    offsets across the main direction split in two groups (the best split of the
    sorted offsets), the rms distance of each offset to its group's mean."""
    p = np.asarray(ij, float)
    p = p - p.mean(axis=0)
    _, vec = np.linalg.eigh(p.T @ p)
    o = np.sort(p @ vec[:, 0])
    n = len(o)
    if n < 2:
        return 0.0
    s1, s2 = np.cumsum(o), np.cumsum(o * o)
    k = np.arange(1, n)
    left = s2[:-1] - s1[:-1] ** 2 / k
    right = (s2[-1] - s2[:-1]) - (s1[-1] - s1[:-1]) ** 2 / (n - k)
    return float(np.sqrt(max(float(np.min(left + right)), 0.0) / n))


def carve_cells(cells: np.ndarray, proven: np.ndarray) -> np.ndarray:
    """Which cells of a stack open: bool (K, H, W), from the stack's cells and proven
    cells (bool (K, H, W), slice k in plane k, every slice in one frame).

    The cells of neighbouring slices that overlap form runs (6-connected
    components of the (K, H, W) volume: a compartment seen by each slice it
    crosses).  A run opens in every slice it crosses when a shelf proves its
    cell in at least `CELL_PROVEN_SLICES` of them and `CELL_PROVEN_SHARE` of
    them: a sparse slice that misses one shelf (its two compartments merge, or
    one leaks) still opens its cells, and a lone slice whose dots happen to look
    like a shelf opens nothing.
    """
    out = np.zeros(cells.shape, bool)
    if not cells.any():
        return out
    # on the cells' bounding box: the runs, then per slice the runs it holds
    box = tuple(slice(int(i.min()), int(i.max()) + 1) for i in np.nonzero(cells))
    lab, n = ndimage.label(cells[box], structure=ndimage.generate_binary_structure(3, 1))
    span = np.zeros(n + 1, np.int64)
    got = np.zeros(n + 1, np.int64)
    for k in range(lab.shape[0]):
        here = lab[k]
        span[np.unique(here[here > 0])] += 1
        got[np.unique(here[(here > 0) & proven[box][k]])] += 1
    ok = (got >= CELL_PROVEN_SLICES) & (got >= CELL_PROVEN_SHARE * span)
    ok[0] = False
    out[box] = ok[lab]
    return out
