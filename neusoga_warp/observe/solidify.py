"""SPEC 6.4: recover the solid area of a raster mask with an adaptive closing radius.

``solid = erode(fill_holes(dilate(M, D_r)), D_r)`` on the mask padded by
``r + 1``, ``D_r`` the disk of radius ``r`` pixels.  A plain closing reopens
dotted rings; filling between the dilation and the erosion keeps them closed.

Dilation and erosion by a disk are thresholds of Euclidean distance
transforms (``dilate(M, D_r) = {x : dist(x, M) <= r}``, ``erode(X, D_r) =
{x : dist(x, not X) > r}``), which is exact for the disk ``x^2 + y^2 <= r^2``
that scikit-image's ``disk(r)`` uses.  Up to ``SMALL_DISK_PX`` they are a
binary morphology with the disk itself (`_morph`: shifted ORs / ANDs, the
same sets as ndimage's, bit for bit); beyond it one transform of the mask
serves every larger radius.  The transforms are squared distances (`sq_edt`:
the ``edt`` package's, ~2x faster than SciPy's, or SciPy's squared and
rounded), compared with ``r^2``: exact integers, so ``d^2 <= r^2`` is the same
test as ``d <= r`` on SciPy's float distance, bit for bit.  Each radius's
closing is computed once (`solidify` keeps the dilation, fill and result of
every radius it tried).  With OpenCV installed (the ``[fast]`` extra) the
morphology, the labelling and the transform are OpenCV's (`_load_cv2`):
the same sets, components and integers at a fraction of the per-call cost.

The adaptive radius (decision, see README design notes):

* ``r0`` from the projected point spacing: the 90th percentile of the
  nearest-neighbour distance between occupied pixels, halved, rounded up
  (a gap of ``g`` pixels closes under a dilation of radius ``g / 2``);
* grow ``r`` one pixel at a time, up to ``radius_cap``, and keep the last
  radius at which growing still *changed the topology*: the dilated dots
  merged into fewer connected components, or filling jumped (a loop closed,
  so ``fill_holes`` added its inside: more than ``fill_gain`` of the area
  beyond what the dilation itself grew).  Stop after ``patience`` steps in
  a row without such a change, unless the result at the kept radius is
  still an open curve: a thin band (mean thickness ``2 A / P`` below
  ``thin_factor * (r + 1)`` pixels) that filling did not fill.  A solid
  region (one thick piece, nothing to fill) keeps ``r0``, so its concavities
  are not rounded off; a dotted ring grows until its last gap closes.
* components of the result smaller than ``min_area_px`` pixels are dropped
  (a stray point must not become a ring of its own).
* open-band rescue (``open_radius_cap``, issue 6): a sparse slice whose
  dotted ring has gaps wider than ``2 * radius_cap`` never fills, and the
  erosion leaves a few fragments where the section should be; one such
  slice punches a hole through "intersection" and, on two axes at once,
  through "vote" (seen on the L-block at 10k points: 1 slice in 6).  When no
  radius up to the cap filled anything, keep growing up to
  ``open_radius_cap`` and take the first radius at which filling adds at
  least ``open_fill`` of the filled area (the ring closed).  If none does,
  the section is genuinely open and the result is as before.
  When other parts of the image did fill, the thin bands left over get the
  same rescue on their own dots (`rescue_open_parts`).
  ``open_radius_cap <= radius_cap`` turns both rescues off.
* scallop chords (``chord_factor``, issue 6): the closing's edge sags
  between the dots by up to ``r``; chords between neighbouring boundary dots
  fill those scallops (`bridge_chords`).  ``chord_factor = 0`` turns them off.
* sheets seen edge-on (``sheet_px``): a panel cut across is a line of dots
  that the closing keeps 1-2 px wide, and a field of a polygon that thin
  never reaches 0.5, so the panel vanished from the slice.  Parts thinner
  than ``2 sheet_px + 1`` pixels grow to that thickness (`thicken_sheets`);
  ``sheet_px = 0`` turns it off.
* wall ends linked (``link_ends``, slices only, `link_line_ends`): a wall
  seen edge-on whose dotted line has a gap wider than the closing bridges
  falls apart into straight pieces; each piece's open end is joined by a
  line to the nearest other part ahead of it, within `LINK_SPACINGS` point
  spacings and `LINK_MAX_DEG` of its direction (a sparse slice only: closing
  radius at least `LINK_MIN_RADIUS`).
* slices mended from their neighbours (``mend_px``, `mend_between`, run by
  the pipeline once a whole stack is solid): where both neighbouring slices
  filled a region at least ``2 mend_px + 1`` px wide and a slice did not
  (its sparse ring stayed open), the slice gets it too.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass
class SolidifyResult:
    mask: np.ndarray  # (R, R) bool, the recovered solid area
    radius: int  # the closing radius used, pixels
    tried: list[tuple]  # (r, components, dilated area, filled area) per radius tried
    #: (d2, (i0, j0)): squared distance to the nearest dot of every pixel of a frame
    #: whose first pixel is (i0, j0) of the mask (None without a transform), for
    #: `neusoga_warp.observe.nesting.cut_nested_holes`
    dots_d2: tuple | None = None


def sq_edt(mask: np.ndarray) -> np.ndarray:
    """Squared Euclidean distance of every True pixel to the nearest False one (0 on
    False), exact integers; pixels outside the image are not background.

    The ``edt`` package (the ``[fast]`` extra) when installed, else SciPy's
    distance transform squared and rounded (its float distances are square
    roots of exact integers).  An image without a False pixel goes to SciPy
    (``edt`` returns infinity there).
    """
    mask = np.asarray(mask, dtype=bool)
    if _cv2 is not None and max(mask.shape, default=0) <= CV2_EDT_MAX_PX and not mask.all():
        # exact Euclidean transform (Felzenszwalb's) in float32: on sides up to
        # CV2_EDT_MAX_PX its distances square back (float64, rounded) to the exact
        # integers, as float32 like edt's
        d = _cv2.distanceTransform(_u8(mask), _cv2.DIST_L2, _cv2.DIST_MASK_PRECISE)
        d = d.astype(np.float64)
        return np.rint(d * d).astype(np.float32)
    if _edt is not None and not mask.all():
        return _edt.edtsq(mask, black_border=False, parallel=1)
    d = ndimage.distance_transform_edt(mask)
    return np.rint(d * d)


def _load_edt():
    try:
        import edt
    except ImportError:
        return None
    return edt


def _load_cv2():
    """OpenCV (the ``[fast]`` extra), single-threaded, or None (not installed, or
    ``NEUSOGA_OPENCV=0``).  Its morphology, labelling and distance transform give
    the same sets, partitions and integers as the NumPy / SciPy code they replace
    (tests/test_solidify_opencv.py), at a few microseconds a call: the per-image
    work is hundreds of calls on images of ~10^4 pixels, where NumPy's and
    SciPy's overhead per call dominates.  One thread: the images are small, the
    process pool uses the cores, and a forked worker must not inherit a thread
    pool (so this sets ``cv2.setNumThreads(1)`` for the whole process)."""
    if os.environ.get("NEUSOGA_OPENCV", "1").strip().lower() in ("0", "no", "off", "false"):
        return None
    try:
        import cv2
    except ImportError:
        return None
    cv2.setNumThreads(1)
    return cv2


def _u8(mask: np.ndarray) -> np.ndarray:
    """A C-contiguous uint8 view (or copy) of a bool image, for OpenCV."""
    return np.ascontiguousarray(mask).view(np.uint8)


def label(mask: np.ndarray, eight: bool = False) -> tuple[np.ndarray, int]:
    """``ndimage.label`` with the cross (``eight``: the 3x3 square): (labels, count).

    The same components and count; OpenCV's labels number them in another
    order, so callers use labels only as names (which pixels share one).
    """
    if _cv2 is not None and mask.ndim == 2 and mask.size:
        n, lab = _cv2.connectedComponents(
            _u8(mask), connectivity=8 if eight else 4, ltype=_cv2.CV_32S
        )
        return lab, n - 1
    return ndimage.label(mask, structure=SQUARE if eight else CROSS)


_edt = _load_edt()
_cv2 = _load_cv2()
#: `sq_edt` takes OpenCV's transform on images up to this side: squared distances
#: up to 2 x 511^2 = 522,242.  Its float32 distances square back to the exact
#: integers there; beyond ~7.8e5 some do not (OpenCV 5.1: a 2 x 1400 strip is off
#: by one from d^2 = 783,226 on; tests/test_solidify_opencv.py)
CV2_EDT_MAX_PX = 512
#: 4- and 8-connectivity, made once (``ndimage.label``'s default is the cross,
#: which it would otherwise build on every call)
CROSS = ndimage.generate_binary_structure(2, 1)
SQUARE = np.ones((3, 3), bool)
#: up to this radius a disk dilation / erosion is a binary morphology with the
#: disk x^2 + y^2 <= r^2 itself (`_morph`, shifted ORs / ANDs: 3-15x faster than a
#: distance transform at r = 1-8 on 160^2 images), beyond it a threshold of the
#: distance transform; both are the same set
SMALL_DISK_PX = 8
_DISKS: dict[int, np.ndarray] = {}


def disk(r: int) -> np.ndarray:
    """The structuring element ``x^2 + y^2 <= r^2`` (r = 1: the 3x3 cross)."""
    if r not in _DISKS:
        i, j = np.mgrid[-r : r + 1, -r : r + 1]
        _DISKS[r] = i * i + j * j <= r * r
    return _DISKS[r]


def _half_widths(r: int) -> list[int]:
    """Half-width of the disk ``x^2 + y^2 <= r^2`` at each row offset 0..r."""
    return [math.isqrt(r * r - k * k) for k in range(r + 1)]


def _morph(mask: np.ndarray, half: list[int], erode: bool, border: bool = False) -> np.ndarray:
    """Binary dilation (or erosion) by the symmetric set ``{(k, j) : |j| <= half[|k|]}``.

    ``ndimage.binary_dilation`` / ``binary_erosion`` with that structure, bit
    for bit (``border``: the value of pixels outside the image, erosion only),
    as shifted ORs / ANDs: each row's run first (one run per half-width), then
    the runs of the other row offsets, 2 r + 2 max(half) array operations
    instead of one pass per element of the structure (~10x faster).
    """
    m = np.asarray(mask, dtype=bool)
    if _cv2 is not None and m.ndim == 2 and m.size:
        k = _kernel(tuple(half))
        if erode:
            bv = 1 if border else 0
            out = _cv2.erode(_u8(m), k, borderType=_cv2.BORDER_CONSTANT, borderValue=bv)
        else:
            out = _cv2.dilate(_u8(m), k, borderType=_cv2.BORDER_CONSTANT, borderValue=0)
        return out.view(bool)
    runs = {0: m}
    h = m
    for a in range(1, max(half) + 1):
        h = h.copy()
        if erode:
            h[:, a:] &= m[:, :-a]
            h[:, :-a] &= m[:, a:]
            if not border:
                h[:, :a] = False
                h[:, -a:] = False
        else:
            h[:, a:] |= m[:, :-a]
            h[:, :-a] |= m[:, a:]
        runs[a] = h
    out = runs[half[0]].copy()
    for k in range(1, len(half)):
        row = runs[half[k]]
        if erode:
            out[k:] &= row[:-k]
            out[:-k] &= row[k:]
            if not border:
                out[:k] = False
                out[-k:] = False
        else:
            out[k:] |= row[:-k]
            out[:-k] |= row[k:]
    return out


_KERNELS: dict[tuple, np.ndarray] = {}


def _kernel(half: tuple) -> np.ndarray:
    """`_morph`'s structuring element ``{(k, j) : |j| <= half[|k|]}`` as a uint8 image."""
    if half not in _KERNELS:
        K, J = len(half) - 1, max(half)
        i, j = np.mgrid[-K : K + 1, -J : J + 1]
        _KERNELS[half] = (np.abs(j) <= np.asarray(half)[np.abs(i)]).astype(np.uint8)
    return _KERNELS[half]


def dilate_disk(mask: np.ndarray, r: int, d2_out: np.ndarray | None = None) -> np.ndarray:
    """``{x : dist(x, mask) <= r}`` (``d2_out``: `sq_edt` of ``~mask``, if at hand)."""
    if d2_out is not None:
        return d2_out <= r * r
    if r <= SMALL_DISK_PX:
        return _morph(mask, _half_widths(r), erode=False)
    return sq_edt(~mask) <= r * r


def erode_disk(mask: np.ndarray, r: int) -> np.ndarray:
    """``{x : dist(x, ~mask) > r}``; ``mask`` has background within ``r`` of its edge
    pixels (padded) so that the image border plays no part."""
    if r == 1:
        return _morph(mask, _half_widths(1), erode=True)
    if r <= SMALL_DISK_PX:  # outside the image is not background, as for sq_edt
        return _morph(mask, _half_widths(r), erode=True, border=True)
    return sq_edt(mask) > r * r


def point_spacing_px(mask: np.ndarray) -> float:
    """90th percentile nearest-neighbour distance between occupied pixels (pixels).

    The squared distance to the nearest other occupied pixel is an integer:
    it is found by looking at the offsets of each squared distance in turn up
    to ``SPACING_WINDOW_PX^2`` (most pixels have a neighbour within a few px),
    and by a k-d tree of all occupied pixels for the few left; the square
    roots are those the k-d tree computes (correctly rounded), so the
    percentile is the one of a k-d tree query of all of them, bit for bit.
    """
    ij = np.argwhere(mask)
    if len(ij) < 2:
        return 1.0
    if len(ij) > 20000:  # dense image: a deterministic subsample is enough
        ij_q = ij[:: len(ij) // 20000 + 1]
    else:
        ij_q = ij
    k = SPACING_WINDOW_PX
    padded = np.pad(np.asarray(mask, bool), k)
    width = padded.shape[1]
    flat = padded.ravel()
    at = (ij_q[:, 0] + k) * width + (ij_q[:, 1] + k)
    nn2 = np.full(len(ij_q), -1, np.int64)
    todo = np.arange(len(ij_q))
    for d2, offs in _spacing_offsets(k):
        hit = np.zeros(len(todo), bool)
        base = at[todo]
        for di, dj in offs:
            hit |= flat[base + (di * width + dj)]
        nn2[todo[hit]] = d2
        todo = todo[~hit]
        if not len(todo):
            break
    d = np.sqrt(np.maximum(nn2, 0).astype(np.float64))
    if len(todo):
        from scipy.spatial import cKDTree

        d[todo] = cKDTree(ij).query(ij_q[todo], k=2)[0][:, 1]
    return float(np.percentile(d, 90))


#: `point_spacing_px` looks for the nearest occupied pixel within this many pixels
SPACING_WINDOW_PX = 6
_OFFSETS: dict[int, list] = {}


def _spacing_offsets(k: int) -> list[tuple[int, list[tuple[int, int]]]]:
    """[(d2, offsets at squared distance d2)] for 0 < d2 <= k^2, by increasing d2."""
    if k not in _OFFSETS:
        groups: dict[int, list[tuple[int, int]]] = {}
        for di in range(-k, k + 1):
            for dj in range(-k, k + 1):
                d2 = di * di + dj * dj
                if 0 < d2 <= k * k:
                    groups.setdefault(d2, []).append((di, dj))
        _OFFSETS[k] = sorted(groups.items())
    return _OFFSETS[k]


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """``ndimage.binary_fill_holes`` (4-connected background), by one labelling pass
    of the background on the occupied box only (`holes_within`)."""
    box = _box(mask)
    if box is None:
        return mask.copy()
    return _with_holes(mask, box, holes_within(~mask[box])[0])


def holes_within(bg: np.ndarray) -> tuple[np.ndarray | None, int]:
    """The 4-connected components of ``bg`` that touch no edge of it (None: none),
    and how many they are.

    ``bg`` is the background of a mask inside a box ``B``; these are the
    holes ``fill_holes`` fills when every background pixel on ``B``'s edge
    has its outward neighbour in the image's outside (background connected to
    the image border): then a component of ``bg`` touching ``B``'s edge is
    outside, and one that does not cannot leave ``B``, so it is a hole.  That
    holds for ``B`` the mask's occupied box (a pixel beyond it has a straight
    path of background to the border), and for a dilation of dots by a disk
    with ``B`` the dots' box (beyond it, every step outwards moves away from
    every dot).  The labelling runs on ``B`` only, not on the padded frame.
    """
    lab, n = label(bg)
    if n == 0:
        return None, 0
    outside = np.zeros(n + 1, bool)
    for edge in (lab[0], lab[-1], lab[:, 0], lab[:, -1]):
        outside[edge] = True
    outside[0] = True
    count = n + 1 - np.count_nonzero(outside)
    return (~outside[lab] if count else None), count


def _with_holes(mask: np.ndarray, box, holes: np.ndarray | None) -> np.ndarray:
    """A copy of ``mask`` with ``holes`` (pixels of ``mask[box]``) set."""
    out = mask.copy()
    if holes is not None:
        out[box] |= holes
    return out


def euler4(z: np.ndarray) -> int:
    """Euler number of ``z`` with 4-connected foreground (components minus
    8-connected holes): pixels - 4-adjacent pairs + 2x2 blocks (exact)."""
    h = z[:, :-1] & z[:, 1:]
    v = z[:-1] & z[1:]
    return (
        np.count_nonzero(z)
        - np.count_nonzero(h)
        - np.count_nonzero(v)
        + np.count_nonzero(h[:-1] & h[1:])
    )


def dilation_topology(
    dil: np.ndarray,
    box: tuple[slice, slice],
    ring: tuple[slice, slice],
    before: tuple[int, np.ndarray | None] | None = None,
) -> tuple[int, np.ndarray | None]:
    """(4-connected components of ``dil``, `holes_within` its background on ``box``).

    ``dil``: a dilation of dots by a disk; ``box``: the dots' box; ``ring``: a
    window around ``box`` (in ``dil``'s frame) that holds ``dil`` with a
    background pixel to spare on every side.  ``before``: this pair for a
    dilation of the same dots by a smaller disk, if at hand.

    With ``before = (n0, h0)`` no labelling is needed when the topology did
    not change, which is what most steps of a growing radius do.  ``Y = dil |
    h0`` is what the smaller closing filled plus the new dilation; each of its
    components holds one of ``dil``'s, which are at most ``n0`` (components only
    merge as the disk grows), so ``C8(Y) <= n0``.  The background of ``dil``
    is ``h0``'s part (holes still) and ``Y``'s background, whose bounded parts
    are the new holes: ``H4(Y)``.  Euler's relation on the window gives
    ``euler4(~Y) = 1 + H4(Y) - C8(Y) >= 1 - n0``, with equality exactly when
    ``H4(Y) = 0`` and ``C8(Y) = n0``, and then ``dil`` has ``n0`` components
    too (``n0 >= C4(dil) >= C4(Y) >= C8(Y)``) and its holes are ``h0 & ~dil``.

    Otherwise (or without ``before``) the background is labelled on ``box``
    (the holes, ``H4`` of them); the components follow without labelling
    when ``n0 = 1`` (one component stays one) or when no 2x2 window of
    ``dil`` holds just a diagonal pair (`_diagonal`): then 4- and
    8-components coincide, of the dilation and of its background alike, and
    ``euler4(~dil) = 1 + H4 - C4``.
    """
    win = dil[ring]
    if before is not None:
        n0, h0 = before
        y = win.copy()
        if h0 is not None:
            at = tuple(
                slice(b.start - w.start, b.stop - w.start) for b, w in zip(box, ring, strict=True)
            )
            y[at] |= h0
        if euler4(~y) == 1 - n0:
            return n0, None if h0 is None else h0 & ~dil[box]
        if n0 == 1:
            return 1, holes_within(~dil[box])[0]
    holes, nh = holes_within(~dil[box])
    if not _diagonal(win):
        return 1 + nh - euler4(~win), holes
    return label(win)[1], holes


def _diagonal(x: np.ndarray) -> bool:
    """Some 2x2 window of ``x`` holds exactly one diagonal pair of True pixels (where
    4- and 8-connectivity differ, of ``x`` and of ``~x``)."""
    a, d = x[:-1, :-1], x[1:, 1:]
    b, c = x[:-1, 1:], x[1:, :-1]
    return bool(((a == d) & (b == c) & (a != b)).any())


def _perimeter(mask: np.ndarray) -> int:
    """4-connected boundary pixel count (cheap perimeter estimate)."""
    inner = _morph(mask, [1, 0], erode=True)
    return np.count_nonzero(mask) - np.count_nonzero(inner)


def close_fill(mask: np.ndarray, r: int, dist_out: np.ndarray | None = None, filled=None):
    """erode(fill_holes(dilate(M, r)), r) on ``mask`` already padded by >= r + 1.

    ``dist_out``: `sq_edt` of ``~mask`` (squared distances), if at hand;
    ``filled``: ``fill_holes(dilate(M, r))``, if at hand.
    Returns (solid, fill_gain_pixels).
    """
    if r == 0:
        filled = fill_holes(mask)
        return filled, np.count_nonzero(filled) - np.count_nonzero(mask)
    dil = dilate_disk(mask, r, dist_out)
    if filled is None:
        filled = fill_holes(dil)
    gain = np.count_nonzero(filled) - np.count_nonzero(dil)
    return erode_disk(filled, r), gain


class _Radii:
    """The closing of one mask at each radius, each step computed once.

    ``sub``: the mask cropped to its occupied bounding box.  It is padded by
    ``pad`` (enough for radii below ``pad``) and re-padded by ``full_pad``
    the first time a larger radius is asked for (the open-band rescue): every
    closing lies inside the occupied box, so the padding only has to keep the
    image border out of reach (``pad >= r + 1``), and the statistics of a
    radius do not depend on it.  Radii up to ``SMALL_DISK_PX`` dilate with
    the disk itself (`_morph`: a few radii cost less than one transform); a
    larger one makes the distance transform of the frame once.

    The components and holes of each dilation come from `dilation_topology`,
    told those of the largest smaller radius: a step that changes neither
    needs no labelling, and the labellings run on the occupied box (holes)
    and the box widened by ``r + 1`` (components), not on the frame.
    """

    def __init__(self, sub: np.ndarray, pad: int, full_pad: int):
        self.sub, self.full_pad = sub, full_pad
        self._stats: dict[int, tuple[int, int, int]] = {}
        # (components, holes) of each dilation, the holes as pixels of the occupied
        # box: the same in every frame
        self._topo: dict[int, tuple[int, np.ndarray | None]] = {}
        self._frame(pad)

    def _frame(self, pad: int) -> None:
        self.pad = pad
        self.big = np.pad(self.sub, pad)
        self.dist_out = None  # `sq_edt` of ~big, made when a radius beyond SMALL_DISK_PX needs it
        self._dil, self._filled, self._solid = {}, {}, {}

    def _reach(self, r: int) -> None:
        if r + 1 > self.pad:
            self._frame(max(self.full_pad, r + 1))

    def box(self, r: int = 0) -> tuple[slice, slice]:
        """The occupied box widened by ``r`` pixels, in the current frame."""
        h, w = self.sub.shape
        return slice(self.pad - r, self.pad + h + r), slice(self.pad - r, self.pad + w + r)

    def dil(self, r: int) -> np.ndarray:
        self._reach(r)
        if r not in self._dil:
            if self.dist_out is None and r > SMALL_DISK_PX:
                self.dist_out = sq_edt(~self.big)
            self._dil[r] = dilate_disk(self.big, r, self.dist_out)
        return self._dil[r]

    def topology(self, r: int) -> tuple[int, np.ndarray | None]:
        """(components of dil(r), what ``fill_holes`` adds to it on the occupied box)."""
        if r not in self._topo:
            dil = self.dil(r)
            below = [q for q in self._topo if q < r]
            before = self._topo[max(below)] if below else None
            self._topo[r] = dilation_topology(dil, self.box(), self.box(r + 1), before)
        return self._topo[r]

    def filled(self, r: int) -> np.ndarray:
        """``fill_holes(dil(r))``."""
        self._reach(r)
        if r not in self._filled:
            self._filled[r] = _with_holes(self.dil(r), self.box(), self.topology(r)[1])
        return self._filled[r]

    def stats(self, r: int) -> tuple[int, int, int]:
        """(components of dilate(M, r), area of dilate, area of fill_holes(dilate))."""
        if r not in self._stats:
            ncomp, holes = self.topology(r)
            area = np.count_nonzero(self.dil(r))
            gain = 0 if holes is None else np.count_nonzero(holes)
            self._stats[r] = (int(ncomp), area, area + gain)
        return self._stats[r]

    def solid(self, r: int) -> np.ndarray:
        """``close_fill(big, r)[0]`` in the current frame (``self.big``)."""
        self._reach(r)
        if r not in self._solid:
            self._solid[r] = close_fill(self.big, 0)[0] if r == 0 else erode_disk(self.filled(r), r)
        return self._solid[r]


def _box(mask: np.ndarray) -> tuple[slice, slice] | None:
    """The occupied bounding box of ``mask`` as slices (None when empty)."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return None
    return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)


def component_areas(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(labels, areas): 8-connected component labels of ``mask`` and the pixel
    count of each label (``areas[0]``, the background, is set to 0)."""
    lab, _nl = label(mask, eight=True)
    areas = np.bincount(lab.ravel())
    areas[0] = 0
    return lab, areas


def closed_components(solid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`component_areas` of a solid without holes whose border ring is background
    (a closing: ``erode(X, D_r)`` of an ``X`` without holes has none either,
    since from every pixel it dropped a 4-path within the disk leads to
    ``X``'s outside).  Then ``euler4(~solid) = 1 - C8(solid)``: one component
    is the solid itself, and only more are labelled."""
    if euler4(~solid) == 0:
        return solid.astype(np.int32), np.array([0, np.count_nonzero(solid)], np.int64)
    return component_areas(solid)


def drop_small(mask: np.ndarray, min_area: int) -> np.ndarray:
    """Remove 8-connected components smaller than ``min_area`` pixels.

    Every pixel of such a component has at most ``min_area - 1`` pixels of the
    mask in its 3x3 window (itself included): when no pixel has that few,
    there is none, and nothing is labelled.
    """
    if min_area <= 1 or not mask.any():
        return mask
    if min_area <= 9 and not (mask & (_box_sum3(mask) <= min_area - 1)).any():
        return mask
    lab, sizes = component_areas(mask)
    keep = sizes >= min_area
    keep[0] = False
    return keep[lab]


def _box_sum3(mask: np.ndarray) -> np.ndarray:
    """Per pixel, the pixels of ``mask`` in its 3x3 window (uint8, outside the image: 0)."""
    u = np.asarray(mask, bool).astype(np.uint8)
    row = u.copy()
    row[:, 1:] += u[:, :-1]
    row[:, :-1] += u[:, 1:]
    out = row.copy()
    out[1:] += row[:-1]
    out[:-1] += row[1:]
    return out


def solidify(
    mask: np.ndarray,
    *,
    radius: int | None = None,
    radius_cap: int = 6,
    fill_gain: float = 0.02,
    patience: int = 3,
    thin_factor: float = 3.0,
    min_area_px: int = 3,
    open_radius_cap: int = 24,
    open_fill: float = 0.25,
    chord_factor: float = 2.0,
    sheet_px: int = 0,
    link_ends: bool = False,
) -> SolidifyResult:
    """Solid area of a dotted raster mask (see module docstring).

    Parameters
    ----------
    mask : (R, R) bool
    radius : int, optional
        Fixed closing radius in pixels (overrides the adaptive choice).
    radius_cap : int
        Largest adaptive radius.
    fill_gain, patience, thin_factor : float, int, float
        Adaptive growth rule (module docstring).
    min_area_px : int
        Smallest component kept in the result.
    open_radius_cap, open_fill : int, float
        Open-band rescue (module docstring); adaptive radius only.
    chord_factor : float
        Scallop chords between boundary dots up to ``chord_factor * r``
        long (`bridge_chords`); 0 turns them off.
    sheet_px : int
        Minimum half-thickness of a part, pixels (`thicken_sheets`); 0: off.
    link_ends : bool
        Link the open ends of thin straight parts across gaps of up to
        `LINK_SPACINGS` point spacings (`link_line_ends`; a slice's walls
        seen edge-on) when the closing radius is at least `LINK_MIN_RADIUS`.
    """
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return SolidifyResult(mask.copy(), 0, [])
    cap = radius if radius is not None else radius_cap
    rescue = radius is None and open_radius_cap > cap
    # everything up to the chords happens on the occupied box, padded (`_Radii`)
    box = _box(mask)
    radii = _Radii(mask[box], cap + 1, (open_radius_cap if rescue else cap) + 1)
    tried = []
    spacing = None
    if radius is not None:
        best = radius
    else:
        spacing = point_spacing_px(mask)
        r = int(min(cap, max(1, np.ceil(spacing / 2.0))))
        best = r
        cur = radii.stats(r)
        tried.append((r, *cur))
        stable = 0
        open_at: dict[int, bool] = {}

        def still_open(rb: int) -> bool:
            """The result at radius rb is a thin band that filling did not fill."""
            if rb not in open_at:
                _, dil_area, filled_area = radii.stats(rb)
                solid = radii.solid(rb)
                thick = 2.0 * np.count_nonzero(solid) / max(_perimeter(solid), 1)
                unfilled = filled_area - dil_area < fill_gain * filled_area
                open_at[rb] = unfilled and thick < thin_factor * (rb + 1)
            return open_at[rb]

        while r < cap:
            nxt = radii.stats(r + 1)
            tried.append((r + 1, *nxt))
            merged = nxt[0] < cur[0]
            jump = (nxt[2] - cur[2]) - (nxt[1] - cur[1]) > fill_gain * nxt[2]
            if merged or jump:
                best, stable = r + 1, 0
            else:
                stable += 1
            cur, r = nxt, r + 1
            if stable >= patience and not still_open(best):
                break
        if rescue and all(t[3] - t[2] <= fill_gain * t[3] for t in tried):
            # nothing ever filled: an open band, or a ring with gaps > 2 * cap
            for rr in range(r + 1, open_radius_cap + 1):
                nxt = radii.stats(rr)
                tried.append((rr, *nxt))
                if nxt[2] - nxt[1] >= open_fill * nxt[2]:
                    best = rr
                    break
    solid = radii.solid(best)
    big, pad = radii.big, radii.pad
    comps = None
    if rescue and best < open_radius_cap:
        # for the rescue, and the chords if it changes nothing
        comps = closed_components(solid)
        rescued = rescue_open_parts(
            solid, big, best, open_radius_cap, thin_factor, open_fill, components=comps
        )
        if rescued is not solid:
            solid, comps = rescued, None
    # rounded in the frame of the crop padded by (open_radius_cap or cap) + 1
    old_pad = (open_radius_cap if rescue else cap) + 1
    origin = (box[0].start + old_pad - pad, box[1].start + old_pad - pad)
    solid = bridge_chords(solid, big, best, chord_factor, origin=origin, components=comps)
    # the closing, the rescue and the chords stay inside the occupied box
    h, w = radii.sub.shape
    solid = _embed(solid[pad : pad + h, pad : pad + w], box, mask.shape, sheet_px)
    solid = drop_small(solid, min_area_px)
    if link_ends and best >= LINK_MIN_RADIUS:
        sp = spacing if spacing is not None else point_spacing_px(mask)
        solid = link_line_ends(solid, LINK_SPACINGS * sp)
    solid = thicken_sheets(solid, sheet_px)
    out = np.zeros_like(mask)
    out[_grow(box, sheet_px, mask.shape)] = solid
    d2 = None
    if radii.dist_out is not None:
        d2 = (radii.dist_out, (box[0].start - pad, box[1].start - pad))
    return SolidifyResult(out, best, tried, d2)


#: `link_line_ends`: gaps up to this many point spacings (`point_spacing_px`) are linked
LINK_SPACINGS = 3.0
#: ... in a sparse slice only: one whose closing radius is at least this (px).  Where the
#: dots are dense enough for a smaller closing, a gap it left is more often an opening
#: than a gap in the sampling (10^5 bathtub points: F@0.5% 0.661 -> 0.656 linking them)
LINK_MIN_RADIUS = 3
LINK_MAX_DEG = 25.0  # the most a link may turn from the direction of the part it extends
LINK_END_PX = 6.0  # a part's direction at an end: its pixels within this far (along it)
LINK_ASPECT = 3.0  # a part is a line when its length spread is this many times its width's


def link_line_ends(solid: np.ndarray, gap: float) -> np.ndarray:
    """``solid`` with the open ends of its thin straight parts linked across gaps.

    A wall seen edge-on is a dotted line in a sparse slab; where its dots
    leave a gap wider than the closing bridges, the wall falls apart into
    pieces, and every such gap is a hole through the solid once the slices
    are stacked (the bathtub's and the desk's side panels at 10^4 points,
    where two axes see each panel edge-on).  For each 8-connected part whose
    pixels spread along one direction at least `LINK_ASPECT` times as much
    as across it, each end (its extreme pixels along that direction, the
    direction re-measured on the pixels within `LINK_END_PX` of the end) is
    joined by a straight 1 px line to the nearest pixel of another part that
    lies at most ``gap`` px ahead and within `LINK_MAX_DEG` of that
    direction.  Curved or thick parts, and gaps to nothing, are left as
    they are; a slice's true opening in a wall is only linked when it is
    narrower than ``gap`` (a few point spacings: an opening the dots do not
    resolve either).
    """
    if gap < 2.0 or not solid.any():
        return solid
    lab, n = label(solid, eight=True)
    if n < 2:
        return solid
    ij = np.argwhere(solid)
    comp = lab[ij[:, 0], ij[:, 1]]
    # each part's second moments at once: the lines among them, by the eigenvalues
    # of their 2 x 2 covariances (the spread along and across)
    x, y = ij[:, 0].astype(np.float64), ij[:, 1].astype(np.float64)
    cnt = np.bincount(comp, minlength=n + 1)[1:].astype(np.float64)
    m = [
        np.bincount(comp, weights=v, minlength=n + 1)[1:] / np.maximum(cnt, 1)
        for v in (x, y, x * x, y * y, x * y)
    ]
    cxx, cyy, cxy = m[2] - m[0] ** 2, m[3] - m[1] ** 2, m[4] - m[0] * m[1]
    # np.cov's normalisation (n - 1), which the 0.25 px^2 floor on the spread across is in
    ddof = cnt / np.maximum(cnt - 1, 1)
    cxx, cyy, cxy = cxx * ddof, cyy * ddof, cxy * ddof
    half_tr = 0.5 * (cxx + cyy)
    root = np.sqrt(np.maximum(0.25 * (cxx - cyy) ** 2 + cxy**2, 0.0))
    lines = (cnt >= 3) & (half_tr + root >= LINK_ASPECT**2 * np.maximum(half_tr - root, 0.25))
    if not lines.any():
        return solid  # only blobs, curves and corners
    from scipy.spatial import cKDTree

    order = np.argsort(comp, kind="stable")
    bounds = np.searchsorted(comp[order], np.arange(1, n + 2))
    tree = None
    cos_max = math.cos(math.radians(LINK_MAX_DEG))
    segs = []
    for c in np.flatnonzero(lines):
        p = ij[order[bounds[c] : bounds[c + 1]]].astype(np.float64)
        d = _major_axis(cxx[c], cyy[c], cxy[c])  # from the moments above
        t = (p - (m[0][c], m[1][c])) @ d
        for end in (int(np.argmin(t)), int(np.argmax(t))):
            near = p[np.abs(t - t[end]) <= LINK_END_PX]
            if len(near) < 2:
                continue
            q = np.cov(near.T)
            a = _major_axis(q[0, 0], q[1, 1], q[0, 1])
            o = a * (1.0 if (a @ d) * np.sign(t[end]) > 0 else -1.0)
            e = p[end]
            if tree is None:
                tree = cKDTree(ij)
            cand = np.asarray(tree.query_ball_point(e, gap), dtype=np.int64)
            cand = cand[comp[cand] != c + 1]
            if not len(cand):
                continue
            v = ij[cand] - e
            dist = np.hypot(v[:, 0], v[:, 1])
            ahead = (v @ o) >= cos_max * dist
            if not ahead.any():
                continue
            k = cand[ahead][np.argmin(dist[ahead])]
            segs.append((e, ij[k].astype(np.float64)))
    if not segs:
        return solid
    out = solid.copy()
    for a, b in segs:
        steps = int(np.ceil(np.abs(b - a).max() * 2)) + 1
        pts = np.rint(a + np.linspace(0.0, 1.0, steps)[:, None] * (b - a)).astype(np.int64)
        out[pts[:, 0], pts[:, 1]] = True
    return out


def _major_axis(cxx: float, cyy: float, cxy: float) -> np.ndarray:
    """The unit direction of largest spread of a 2 x 2 covariance (either sign)."""
    theta = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)
    return np.array([math.cos(theta), math.sin(theta)])


def _grow(box: tuple[slice, slice], m: int, shape: tuple[int, int]) -> tuple[slice, slice]:
    """``box`` widened by ``m`` pixels on every side, clipped to ``shape``."""
    return tuple(
        slice(max(b.start - m, 0), min(b.stop + m, n)) for b, n in zip(box, shape, strict=True)
    )


def _embed(part: np.ndarray, box, shape, m: int) -> np.ndarray:
    """``part`` (the size of ``box``) inside the frame ``_grow(box, m, shape)``."""
    frame = _grow(box, m, shape)
    out = np.zeros(tuple(f.stop - f.start for f in frame), bool)
    out[
        box[0].start - frame[0].start : box[0].stop - frame[0].start,
        box[1].start - frame[1].start : box[1].stop - frame[1].start,
    ] = part
    return out


def _opening(big: np.ndarray, w: int) -> np.ndarray:
    """Opening of ``big`` by the disk of radius ``w`` (erode, then dilate, as EDT
    thresholds); ``big`` is padded by at least ``w + 1`` background pixels."""
    core = erode_disk(big, w)
    if not core.any():
        return np.zeros_like(big)
    return dilate_disk(core, w)


def open_crop(mask: np.ndarray, w: int) -> np.ndarray:
    """`_opening` of a crop, padded here by ``w + 1`` and cropped back."""
    return _opening(np.pad(mask, w + 1), w)[w + 1 : -(w + 1), w + 1 : -(w + 1)]


def mend_between(prev: np.ndarray, cur: np.ndarray, nxt: np.ndarray, w: int) -> np.ndarray | None:
    """``cur`` with what both neighbouring slices filled and it did not; None if unchanged.

    A sparse slab whose dotted ring has a gap the closing could not bridge
    leaves a slice empty where the slices on both sides are solid, and that
    one slice cuts a crack right through the solid (seen on the bathtub at
    10k points: two cracks across a closed box).  The region
    ``prev & nxt & ~cur``, opened by the disk of radius ``w`` (so slivers
    narrower than ``2 w + 1`` px, where neighbouring outlines differ by a
    pixel or two, are left alone), is added to ``cur``.  A true gap between
    two solids that lies within one slice and is empty there is filled too:
    it is thinner than two slice spacings, which the slabs (each
    ``2 gamma`` spacings thick) cannot resolve anyway.

    Thin walls.  A wall one to three pixels thick seen edge-on is a dotted
    line in a sparse slab (the bathtub's single-panel sides at 10k points);
    where its dots leave a gap in this slice but not in the two beside it,
    the candidate is a strip as thin as the wall, which the opening removes.
    So a component of the candidates that the opening removed is added too
    when it reaches more than ``2 w`` px from ``cur``'s solid: a sliver along
    ``cur``'s own boundary never does, a wall's missing stretch does along
    its middle.  (Bathtub at 10k points: F@1% 0.848 -> 0.862; the other dev
    shapes within 0.001.)
    """
    if w <= 0:
        return None
    add = prev & nxt & ~cur
    rows, cols = np.flatnonzero(add.any(axis=1)), np.flatnonzero(add.any(axis=0))
    if len(rows) == 0:
        return None
    # the opening on the bounding box of the candidates only (slivers are common)
    sl = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    cand = add[sl]
    opened = open_crop(cand, w)
    rest = cand & ~opened
    if rest.any():
        opened |= _far_parts(rest, cur, sl, 2 * w)
    if not opened.any():
        return None
    out = cur.copy()
    out[sl] |= opened
    return out


def _far_parts(parts: np.ndarray, solid: np.ndarray, box, g: int) -> np.ndarray:
    """The 8-connected components of ``parts`` (the pixels ``box`` of ``solid``'s
    frame) that hold a pixel farther than ``g`` px from ``solid``."""
    frame = _grow(box, g, solid.shape)
    near = dilate_disk(solid[frame], g)[
        box[0].start - frame[0].start : box[0].stop - frame[0].start,
        box[1].start - frame[1].start : box[1].stop - frame[1].start,
    ]
    far = parts & ~near
    if not far.any():
        return np.zeros_like(parts)
    lab, n = label(parts, eight=True)
    keep = np.zeros(n + 1, bool)
    keep[lab[far]] = True
    keep[0] = False
    return keep[lab]


def thicken_sheets(solid: np.ndarray, w: int) -> np.ndarray:
    """Grow the parts of ``solid`` thinner than ``2 w + 1`` pixels to that thickness.

    thin = solid minus its opening by the disk of radius ``w``; the result is
    ``solid | dilate(thin, D_w)``.  Parts an opening keeps are unchanged.
    """
    if w <= 0 or not solid.any():
        return solid
    big = np.pad(solid, w + 1)
    thin = big & ~_opening(big, w)
    if not thin.any():
        return solid
    out = big | dilate_disk(thin, w)
    return out[w + 1 : w + 1 + solid.shape[0], w + 1 : w + 1 + solid.shape[1]]


def rescue_open_parts(
    solid: np.ndarray,
    mask: np.ndarray,
    r: int,
    open_radius_cap: int,
    thin_factor: float = 3.0,
    open_fill: float = 0.25,
    components: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Close the open rings of an image whose other parts already filled.

    The components of ``solid`` (the closing at radius ``r``) that are thin
    bands (mean thickness ``2 A / P`` below ``thin_factor * (r + 1)``) are
    pieces of open curves: a ring with gaps wider than ``2 r`` falls apart
    into such pieces, and so does a genuinely open section.  Their dots,
    without the parts that filled, are closed at growing radii up to
    ``open_radius_cap``; at the first radius at which filling adds at least
    ``open_fill`` of the filled area (a ring closed) the result is added to
    ``solid``.  If none does, ``solid`` is returned as it was.

    Seen on the bunny at 100k points: the adaptive radius stays at 1-2 px, a
    small ring beside the head fills, so the whole-image rescue (which needs
    nothing to have filled) never ran, and the head's ring, open where the
    scan has a hole, left surfaces inside the solid.  ``solid`` and ``mask``
    share one frame (any padding); the growing closings run on the thin
    parts' dots cropped to their box and padded by ``open_radius_cap + 1``.
    ``components``: `component_areas` of ``solid``, if at hand.
    """
    lab, area = component_areas(solid) if components is None else components
    n = len(area) - 1
    if n == 0:
        return solid
    # per component: area and 4-connected boundary pixels (`_perimeter` of each
    # component alone: a 4-neighbour in the solid is in the same 8-component)
    edge = solid & ~_morph(solid, [1, 0], erode=True)
    perim = np.bincount(lab[edge], minlength=n + 1)
    thin = 2.0 * area / np.maximum(perim, 1) < thin_factor * (r + 1)
    thin[0] = False
    if not thin.any():
        return solid
    dots = mask & thin[lab]
    box = _box(dots)
    if box is None:
        return solid
    # on the dots' occupied box padded by the largest radius + 1 (what closes
    # stays inside the box; see `_Radii`); each radius on the window that pads
    # the box by rr + 1 only, its holes from `dilation_topology`
    p = open_radius_cap + 1
    dist = sq_edt(~np.pad(dots[box], p))
    H, W = dist.shape
    h, w = H - 2 * p, W - 2 * p
    topo = None
    for rr in range(r + 1, open_radius_cap + 1):
        o, q = open_radius_cap - rr, rr + 1
        dil = dist[o : H - o, o : W - o] <= rr * rr
        inner = (slice(q, q + h), slice(q, q + w))
        topo = dilation_topology(dil, inner, (slice(0, h + 2 * q), slice(0, w + 2 * q)), topo)
        holes = topo[1]
        if holes is None:  # filling adds nothing
            continue
        gain = np.count_nonzero(holes)
        if gain >= open_fill * (np.count_nonzero(dil) + gain):
            dil[inner] |= holes  # filled
            out = solid.copy()
            out[box] |= erode_disk(dil, rr)[inner]
            return out
    return solid


#: `_gabriel` looks at the pixels around each midpoint up to this half-length, px
GABRIEL_WINDOW_PX = 6


def _gabriel(mask: np.ndarray, a: np.ndarray, b: np.ndarray, length: float) -> np.ndarray:
    """Per pair of dots ``a``, ``b`` ((k, 2) pixel indices of ``mask``, at most
    ``length`` apart): no dot of ``mask`` lies strictly inside the circle that
    has ``ab`` as its diameter.

    The test of a k-d tree query (nearest dot to the midpoint at distance
    ``>= |ab| / 2 - 1e-9``) in exact integers: ``|2c - a - b|^2 >= |b - a|^2``
    for every dot ``c`` (both sides are integers; the tree's distances are the
    correctly rounded square roots of a quarter of them, and two distinct
    integers below 2^40 differ by far more than 1e-9 there).  Short chords
    read the pixels strictly inside their circle (`_circle_offsets`: for the
    parity of ``a + b``, a prefix of one list of offsets from the midpoint's
    pixel); longer ones query a tree.
    """
    s2 = a + b  # twice the midpoint
    y = ((b - a) ** 2).sum(axis=1)
    if length > 2 * GABRIEL_WINDOW_PX:
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(np.argwhere(mask)).query(0.5 * s2, k=1)
        return dist >= 0.5 * np.sqrt(y) - 1e-9
    h = GABRIEL_WINDOW_PX + 1
    key, di, dj = _circle_offsets(h)
    parity = (s2[:, 0] % 2) * 2 + s2[:, 1] % 2
    count = np.array([np.searchsorted(key[p], y, side="left") for p in range(4)])
    count = count[parity, np.arange(len(y))]
    c = s2 // 2
    if c.min() < h or (c + h >= mask.shape).any():  # a window beyond the image: pad it
        mask, c = np.pad(mask, h), c + h
    width = mask.shape[1]
    pair = np.repeat(np.arange(len(y)), count)
    j = np.arange(len(pair)) - np.repeat(np.cumsum(count) - count, count)
    p = parity[pair]
    at = (c[pair, 0] + di[p, j]) * width + (c[pair, 1] + dj[p, j])
    hit = np.zeros(len(y), bool)
    hit[pair[np.asarray(mask).ravel()[at]]] = True
    return ~hit


_CIRCLES: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _circle_offsets(h: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(key, di, dj), each (4, (2 h + 1)^2): the offsets of the window of
    half-size ``h`` sorted, for each parity ``p = 2 (s_0 mod 2) + s_1 mod 2`` of
    twice a midpoint ``s``, by ``key = (2 di - s_0 mod 2)^2 + (2 dj - s_1 mod 2)^2``
    = ``|2 x - s|^2`` for the pixel ``x = s // 2 + (di, dj)``.  The pixels strictly
    inside the circle of squared diameter ``y`` are those with ``key < y``."""
    if h not in _CIRCLES:
        d = np.arange(-h, h + 1)
        di, dj = np.repeat(d, len(d)), np.tile(d, len(d))
        rows = []
        for p in range(4):
            key = (2 * di - p // 2) ** 2 + (2 * dj - p % 2) ** 2
            order = np.argsort(key, kind="stable")
            rows.append((key[order], di[order], dj[order]))
        _CIRCLES[h] = tuple(np.stack(x) for x in zip(*rows, strict=True))
    return _CIRCLES[h]


#: `_pairs_within` reads an image of indices up to this distance, px (a tree beyond)
PAIRS_WINDOW_PX = 4


def _pairs_within(ij: np.ndarray, shape: tuple[int, int], dist: float) -> np.ndarray:
    """``cKDTree(ij).query_pairs(dist, output_type="ndarray")`` (as a set of rows) for
    distinct pixels ``ij`` of an image of ``shape`` in row-major order (as
    ``np.argwhere`` lists them): the index pairs ``i < j`` at most ``dist`` apart.

    Up to ``PAIRS_WINDOW_PX`` from the offsets ``(di, dj)`` that follow a pixel
    in that order with ``di^2 + dj^2 <= dist^2`` (the tree's test on squared
    distances, exact for these integers), read from an image of the pixels'
    indices: 2-3x faster than the tree on the dense boundaries of small radii.
    """
    if dist > PAIRS_WINDOW_PX:
        from scipy.spatial import cKDTree

        return cKDTree(ij).query_pairs(dist, output_type="ndarray")
    k = int(dist)
    d = np.arange(-k, k + 1)
    di, dj = np.repeat(d, len(d)), np.tile(d, len(d))
    after = (di > 0) | ((di == 0) & (dj > 0))
    di, dj = (x[after & (di * di + dj * dj <= dist * dist)] for x in (di, dj))
    width = shape[1] + 2 * k
    index = np.full((shape[0] + 2 * k) * width, -1, np.int64)
    at = (ij[:, 0] + k) * width + (ij[:, 1] + k)
    index[at] = np.arange(len(ij))
    other = index[at[:, None] + (di * width + dj)]
    i, m = np.nonzero(other >= 0)
    return np.stack([i, other[i, m]], axis=1)


def bridge_chords(
    solid: np.ndarray,
    mask: np.ndarray,
    r: int,
    factor: float = 2.0,
    min_sag: float = 1.0,
    origin: tuple[int, int] = (0, 0),
    components: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Fill the scallops a radius-``r`` closing leaves between boundary dots.

    The closing's boundary is the path of a disk of radius ``r`` rolled
    around the dots from outside: it touches them and sags into every gap of
    length ``L`` between two of them by ``r - sqrt(r^2 - L^2 / 4)`` (up to
    ``r`` at ``L = 2 r``: 5 px deep where a sparse slice needs ``r = 5``).
    The surface the dots were sampled from runs straight from one to the
    next, not along the disk.  So draw the chord between two boundary dots
    (dots of ``mask`` within 1.5 px of the solid's edge) when

    * they are at most ``factor * r`` apart (``factor <= 2``: no disk of
      radius ``r`` passes between them, the closing joined them already);
    * they are Gabriel neighbours: no other dot lies in the circle that has
      the chord as its diameter, so chords join neighbours along the
      boundary and never cut across a run of dots on a curve;
    * the chord's midpoint is outside the solid, the solid lies on one side
      of it within the sag depth plus 1.5 px (a scallop), and the sag is at
      least ``min_sag`` pixels (shallower scallops are left: under noise the
      boundary dots are the outermost of a thick band, and chords between
      them would push the edge to the band's outer envelope); a chord with
      outside on both sides spans a gap between two parts the closing kept
      apart, and is drawn only when one of its ends is a speck smaller than
      ``pi r^2`` (a thin leg or rod seen as a few dots, which the chords
      hold together so that it is not dropped as stray points).

    Then fill what the chords enclose.  ``factor = 0`` returns ``solid``.
    ``origin``: the coordinates of pixel (0, 0) in which midpoints and chord
    pixels are rounded (``np.rint`` rounds halves to even, so the rounding
    of a frame depends on the parity of its offset; `solidify` passes the
    offset of the frame it used before working on the occupied box, keeping
    its results bit for bit).  ``components``: `component_areas` of ``solid``,
    if at hand.
    """
    if factor <= 0 or r < 1:
        return solid
    # boundary = an outside pixel among the 8 neighbours (within 1.5 px)
    edge = solid & ~_morph(solid, [1, 1], erode=True)  # the 3x3 square
    o = np.asarray(origin, dtype=np.int64)
    ij = np.argwhere(mask & edge)
    dots = ij + o
    if len(dots) < 2:
        return solid
    pairs = _pairs_within(ij, solid.shape, factor * r)
    if len(pairs) == 0:
        return solid
    pa, pb = dots[pairs[:, 0]].astype(np.float64), dots[pairs[:, 1]].astype(np.float64)
    mid, half = 0.5 * (pa + pb), 0.5 * np.linalg.norm(pb - pa, axis=1)
    mi = np.rint(mid).astype(np.int64) - o
    # the cheap tests first, each on the pairs the ones before kept (the same
    # conjunction; most pairs' midpoints lie in the solid), the Gabriel test last
    out_mid = ~solid[mi[:, 0], mi[:, 1]]
    if not out_mid.any():
        return solid
    # the other tests on the pairs left (in their order)
    pairs, pa, pb, mid, half = (x[out_mid] for x in (pairs, pa, pb, mid, half))
    d = pb - pa
    nrm = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.maximum(2 * half, 1e-12)[:, None]
    sag = r - np.sqrt(np.maximum(r * r - half * half, 0.0))
    depth = sag + 1.5
    side = np.zeros(len(pairs), bool)
    for sign in (1.0, -1.0):
        pr = np.rint(mid + sign * depth[:, None] * nrm).astype(np.int64) - o
        ok = (pr[:, 0] >= 0) & (pr[:, 0] < solid.shape[0])
        ok &= (pr[:, 1] >= 0) & (pr[:, 1] < solid.shape[1])
        side[ok] |= solid[pr[ok, 0], pr[ok, 1]]
    scallop = side & (sag >= min_sag)
    rest = ~scallop
    if rest.any():  # a chord across a gap: drawn when one end is a speck
        lab, area = component_areas(solid) if components is None else components
        ia, ib = dots[pairs[rest, 0]] - o, dots[pairs[rest, 1]] - o
        speck = np.minimum(area[lab[ia[:, 0], ia[:, 1]]], area[lab[ib[:, 0], ib[:, 1]]])
        rest[rest] = speck < np.pi * r * r
    keep = scallop | rest
    if not keep.any():
        return solid
    # Gabriel: the two ends are the nearest dots to the midpoint
    keep[keep] = _gabriel(mask, dots[pairs[keep, 0]] - o, dots[pairs[keep, 1]] - o, factor * r)
    if not keep.any():
        return solid
    a, b = pa[keep], pb[keep]
    steps = np.ceil(np.abs(b - a).max(axis=1) * 2).astype(np.int64) + 1
    idx = np.repeat(np.arange(len(a)), steps)
    t = (np.arange(idx.size) - np.repeat(np.cumsum(steps) - steps, steps)) / np.repeat(
        steps - 1, steps
    )
    pts = np.rint(a[idx] + t[:, None] * (b[idx] - a[idx])).astype(np.int64) - o
    out = solid.copy()
    out[pts[:, 0], pts[:, 1]] = True
    return fill_holes(out)
