"""The symbolic model: rings, sheets, stacks, parameters, and its JSON file.

Everything here is plain data.  A model lives in *normalized* coordinates
``q = (rotation @ p - center) / scale`` inside the domain ``[-1, 1]^3``
(SPEC 6.1); ``to_world`` / ``to_normalized`` map between the two.  The
rotation is the identity unless the model was built with
``Params(frame="pca")`` (see `Model`).
"""

from __future__ import annotations

import base64
import json
import math
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from .errors import NeusogaError
from .reference.consensus import check_consensus
from .reference.psps import PLANE_AXES, check_tau
from .reference.sheet import sheet_edges
from .reference.transition import check_order

FORMAT_NAME = "neusoga-model"
FORMAT_VERSION = 2
VIEW_NAMES = ("side", "front", "top")  # views along x, y, z (SPEC 5)
AXIS_NAMES = ("x", "y", "z")
FRAMES = ("axes", "pca")  # Params.frame: the world axes, or the cloud's principal axes
HOLES = ("compartments", "nested", "fill")  # Params.holes (see there)
FITS = ("points", "raster")  # Params.fit: rings fitted to the points, or the raster contour
#: Params.fit_spacing: the fit's reach and smoothing follow the point spacing where each
#: ring sample is ("local", never below the image's median) or that median alone ("global")
FIT_SPACINGS = ("local", "global")
FALLBACK_DELTA_PX = 1.0  # delta of a model assembled without observation (delta_px "auto")
RING_SUBPIXEL = 64  # ring coordinates are stored in units of 1/64 pixel (`ring_unit`)


#: auto slices: K = SLICES_FULL for SLICES_FULL_POINTS points and more, fewer for
#: sparser clouds (each slab keeps enough points to close its rings), never below
#: SLICES_MIN
SLICES_FULL = 64
SLICES_FULL_POINTS = 10_000
SLICES_MIN = 24
SLICES_EXPONENT = 0.4


def auto_slices(n_points: int) -> int:
    """Slices K for a cloud of ``n_points`` (``Params.slices = 0``).

    ``K = 64 (n / 10^4)^0.4``, clipped to [24, 64]: 64 (SPEC 6.3) from 10^4
    points on, 40 at 3,000.  At 3,000 points a slab of K = 64 holds ~80
    points and its rings break up; measured on the 17 dev shapes (3k clean
    points, 256^3, README design notes) K = 40 against 64 gave median F@1%
    0.975 against 0.930.
    """
    k = SLICES_FULL * (max(int(n_points), 1) / SLICES_FULL_POINTS) ** SLICES_EXPONENT
    return int(np.clip(round(k), SLICES_MIN, SLICES_FULL))


def ring_unit(raster: int) -> float:
    """The quantum of stored ring coordinates: ``(2 / R) / RING_SUBPIXEL`` (plane units).

    Observation snaps every fitted vertex to ``-1 + k * ring_unit(R)``
    (integer k), which the file stores as integers: save + load is lossless.
    """
    return (2.0 / raster) / RING_SUBPIXEL


__all__ = [
    "AXIS_NAMES",
    "FORMAT_VERSION",
    "FRAMES",
    "PLANE_AXES",
    "VIEW_NAMES",
    "Model",
    "Params",
    "Sheet",
    "Stack",
    "auto_slices",
    "load_model",
    "save_model",
]


@dataclass
class Params:
    """Every SPEC parameter with its default (SPEC symbols in brackets)."""

    n: int = 2  # smoothness order of H in the sheets (SPEC 2) [n]
    # smoothness order of H in the PSPS basis between slices (SPEC 4 writes n there
    # too): 1 = a linear loft from one slice's contour to the next; n = 2 there makes
    # the surface parallel to the stacking axis at every slice (G' = 0 at the knots'
    # ends) and twice as steep between them, terraces under shading (issue 14).
    # Files written before the key existed load with psps_n = n.
    psps_n: int = 1
    # contour smoothing width in pixels [delta = delta_px * 2 / R]; 0 = auto: derived
    # during observation from the contour displacement between slices
    # (observe.fit.auto_delta_px) and stored resolved in the model
    delta_px: float = 0.0
    eps: float = 0.2  # CSG blending radius [eps]
    tau: float = 1.0  # PSPS transition fraction [tau]
    gamma: float = 0.75  # slab overlap [gamma]
    raster: int = 256  # raster resolution [R]
    # slices per 2 units of domain [K]; 0 = auto: from the number of points
    # (`auto_slices`; SPEC 6.3's K = 64 from 10^4 points on), stored resolved in the model
    slices: int = 0
    consensus: str = (
        "auto"  # hull | intersection | vote | auto (best fit to the points, autoselect)
    )
    simplify_px: float = 0.5  # polygon simplification tolerance, pixels
    # fit="points": the control polygon's tolerance (px) on chains along a thick part
    # of the solid, at most half its local half-thickness and a tenth of the ring's
    # radius, never below the fine one (max(simplify_px, 1 point spacing));
    # 0 = the fine tolerance everywhere (observe.fit._chain_tolerances)
    thick_tol_px: float = 0.0
    radius: int | None = None  # closing radius in pixels; None = adaptive
    radius_cap: int = 6  # largest adaptive closing radius, pixels
    min_points_px: int = 1  # points a pixel needs to count as occupied
    open_radius_cap: int = 24  # sparse rings that never filled may close up to this radius, px
    chord_factor: float = 2.0  # chords between boundary dots up to this many closing radii (0: off)
    outlier_k: int = 8  # neighbours of the local outlier rule [observe.outliers]
    outlier_ratio: float = (
        2.0  # drop points with d_k > ratio * median d_k of their neighbours (0: off)
    )
    sheet_px: int = (
        1  # parts of a slice thinner than 2*sheet_px+1 pixels grow to that thickness (0: off)
    )
    # fill what both neighbouring slices filled and a slice did not, if at least
    # 2*mend_px+1 px wide (0: off)
    mend_px: int = 2
    frame: str = "axes"  # slicing frame: "axes" (world axes) | "pca" (principal axes, `pca_frame`)
    # rings: "points" = contours fitted to the points, stored as control polygons
    # (observe.fit); "raster" = the pixel-lattice contour (format-1 files)
    fit: str = "points"
    # turning angle that makes a fitted vertex a corner (fit="points"); 50 until issue 14
    # round 15 (README design notes, "Corners from 75 degrees")
    corner_deg: float = 75.0
    # the spacing the ring fit reaches and smooths over (fit="points", observe.fit):
    # "local" = the points' spacing around each ring sample (a sparse part of a cloud
    # with uneven density reaches farther), "global" = the image's median spacing
    fit_spacing: str = "local"
    # slices' holes: "nested" = a region inside a boundary inside an enclosed region is a
    # hole (even-odd nesting of the dotted boundaries, observe.nesting); "compartments" =
    # nested, and the compartments a panel-built cabinet's shelves divide it into are
    # open (observe.nesting.compartment_cells, decided across each stack's slices);
    # "fill" = SPEC 6.4 as written, everything enclosed is solid
    holes: str = "compartments"
    # a slice's raster also holds the points within this many slice spacings of it,
    # each moved along its local tangent plane onto the slice plane where that move
    # is at most observe.tangent.TANGENT_SHIFT_PX, or farther where the surface is
    # flat enough (an edge-on wall's dotted line fills in, a face-on wall's sparse
    # band fills out; observe.tangent); 0 = off, the slab's own points only (SPEC 6.3)
    borrow_spacings: float = 2.0
    # a slice gains the gaps (within this many pixels of its solid) that the nearest
    # slices of the other two stacks both hold solid, where they join two of its parts
    # or close a large loop (a thin wall seen edge-on; observe.cross); 0 = off
    cross_px: int = 12

    @property
    def pixel(self) -> float:
        return 2.0 / self.raster

    @property
    def delta(self) -> float:
        return self.delta_px * self.pixel

    def validate(self) -> Params:
        """Raise NeusogaError with one sentence for any impossible value."""
        try:
            check_order(self.n)
            try:
                check_order(self.psps_n)
            except ValueError:
                raise ValueError(
                    "psps_n (PSPS smoothness order) must be an integer in 1..8, "
                    f"got {self.psps_n!r}"
                ) from None
            check_tau(self.tau)
            if self.consensus != "auto":  # auto: chosen against the points (autoselect)
                check_consensus(self.consensus)
        except ValueError as exc:
            raise NeusogaError(str(exc)) from None
        checks = [
            (
                _finite(self.delta_px) and self.delta_px >= 0,
                f"delta_px must be a finite number > 0 (or 0: auto), got {self.delta_px}",
            ),
            (_finite_pos(self.eps), f"eps must be a finite number > 0, got {self.eps}"),
            (
                _finite(self.gamma) and 0.5 <= self.gamma <= 4.0,
                f"gamma (slab overlap) must be in [0.5, 4], got {self.gamma}",
            ),
            (
                isinstance(self.raster, (int, np.integer)) and 16 <= self.raster <= 8192,
                f"raster resolution must be an integer in 16..8192, got {self.raster}",
            ),
            (
                isinstance(self.slices, (int, np.integer)) and 0 <= self.slices <= 4096,
                f"slices must be an integer in 1..4096 (or 0: auto), got {self.slices}",
            ),
            (
                _finite(self.simplify_px) and self.simplify_px >= 0,
                f"simplify_px must be >= 0, got {self.simplify_px}",
            ),
            (
                _finite(self.thick_tol_px) and 0 <= self.thick_tol_px <= 16,
                f"thick_tol_px must be in [0, 16] (0: off), got {self.thick_tol_px}",
            ),
            (
                self.radius is None
                or (isinstance(self.radius, (int, np.integer)) and 0 <= self.radius <= 256),
                f"radius must be an integer in 0..256 or None (adaptive), got {self.radius}",
            ),
            (
                isinstance(self.radius_cap, (int, np.integer)) and 0 <= self.radius_cap <= 256,
                f"radius_cap must be an integer in 0..256, got {self.radius_cap}",
            ),
            (
                isinstance(self.min_points_px, (int, np.integer)) and self.min_points_px >= 1,
                f"min_points_px must be an integer >= 1, got {self.min_points_px}",
            ),
            (
                isinstance(self.open_radius_cap, (int, np.integer))
                and 0 <= self.open_radius_cap <= 256,
                f"open_radius_cap must be an integer in 0..256, got {self.open_radius_cap}",
            ),
            (
                _finite(self.chord_factor) and 0.0 <= self.chord_factor <= 2.0,
                f"chord_factor must be a number in [0, 2] (0: no chords), got {self.chord_factor}",
            ),
            (
                isinstance(self.sheet_px, (int, np.integer)) and 0 <= self.sheet_px <= 8,
                f"sheet_px must be an integer in 0..8 (0: off), got {self.sheet_px}",
            ),
            (
                isinstance(self.cross_px, (int, np.integer)) and 0 <= self.cross_px <= 64,
                f"cross_px must be an integer in 0..64 (0: off), got {self.cross_px}",
            ),
            (
                isinstance(self.mend_px, (int, np.integer)) and 0 <= self.mend_px <= 16,
                f"mend_px must be an integer in 0..16 (0: off), got {self.mend_px}",
            ),
            (
                isinstance(self.outlier_k, (int, np.integer)) and 1 <= self.outlier_k <= 64,
                f"outlier_k must be an integer in 1..64, got {self.outlier_k}",
            ),
            (
                _finite(self.outlier_ratio)
                and (self.outlier_ratio == 0 or self.outlier_ratio >= 1),
                f"outlier_ratio must be 0 (no outlier filter) or a number >= 1, "
                f"got {self.outlier_ratio}",
            ),
            (
                isinstance(self.fit, str) and self.fit in FITS,
                f"fit must be one of {', '.join(FITS)}, got {self.fit!r}",
            ),
            (
                isinstance(self.fit_spacing, str) and self.fit_spacing in FIT_SPACINGS,
                f"fit_spacing must be one of {', '.join(FIT_SPACINGS)}, got {self.fit_spacing!r}",
            ),
            (
                _finite(self.borrow_spacings)
                and (self.borrow_spacings == 0 or self.gamma <= self.borrow_spacings <= 8.0),
                f"borrow_spacings must be 0 (off) or in [gamma, 8] (gamma = {self.gamma}), "
                f"got {self.borrow_spacings}",
            ),
            (
                self.holes in HOLES,
                f"holes must be one of {', '.join(HOLES)}, got {self.holes!r}",
            ),
            (
                _finite(self.corner_deg) and 0 < self.corner_deg <= 180,
                f"corner_deg must be a number in (0, 180], got {self.corner_deg}",
            ),
            (
                isinstance(self.frame, str) and self.frame in FRAMES,
                f"frame must be one of {', '.join(FRAMES)}, got {self.frame!r}",
            ),
        ]
        for ok, msg in checks:
            if not ok:
                raise NeusogaError(msg)
        return self

    def to_dict(self) -> dict:
        """The parameters as written to a model file.

        ``frame`` is left out while it is the default ``"axes"``: files of
        axis-frame models stay byte-identical to those written before the key
        existed, and a file without it loads as ``"axes"``.  Likewise
        ``chord_factor`` is left out when it is 0: files written before the
        scallop chords existed were observed without them, load as
        ``chord_factor = 0`` (`Model.from_dict`) and write back byte-identical.
        The same holds for ``sheet_px`` and for the outlier filter
        (``outlier_ratio``, with ``outlier_k``): left out when 0, and a file
        without them loads with them at 0.  And ``borrow_spacings``: left out
        when 0, a file without it loads as 0 (its slices held their slabs' points);
        ``thick_tol_px`` the same (its rings took one tolerance everywhere).
        """
        d = asdict(self)
        if d.get("frame") == "axes":
            del d["frame"]
        if d.get("chord_factor") == 0:
            del d["chord_factor"]
        if d.get("sheet_px") == 0:
            del d["sheet_px"]
        if d.get("mend_px") == 0:
            del d["mend_px"]
        if d.get("outlier_ratio") == 0:
            del d["outlier_ratio"], d["outlier_k"]
        if d.get("borrow_spacings") == 0:
            del d["borrow_spacings"]
        if d.get("thick_tol_px") == 0:
            del d["thick_tol_px"]
        if d.get("cross_px") == 0:
            del d["cross_px"]
        return d


def _finite(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and math.isfinite(x)


def _finite_pos(x) -> bool:
    return _finite(x) and x > 0


@dataclass
class Sheet:
    """Closed oriented rings in one plane: outer CCW, holes CW (SPEC 2).

    rings : list of (m, 2) float64, closed implicitly.
    """

    rings: list[np.ndarray] = field(default_factory=list)

    def __post_init__(self):
        self.rings = [np.asarray(r, dtype=np.float64).reshape(-1, 2) for r in self.rings]

    def edges(self) -> np.ndarray:
        """(E, 4) non-vertical directed edges."""
        return sheet_edges(self.rings)

    @property
    def n_vertices(self) -> int:
        return int(sum(len(r) for r in self.rings))

    @property
    def empty(self) -> bool:
        return len(self.rings) == 0


@dataclass
class Stack:
    """K slice sheets along one axis at uniform positions (SPEC 4)."""

    axis: int
    positions: np.ndarray
    spacing: float
    sheets: list[Sheet]

    def __post_init__(self):
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1)
        self.spacing = float(self.spacing)
        if self.axis not in (0, 1, 2):
            raise NeusogaError(f"stack axis must be 0, 1 or 2, got {self.axis}")
        if len(self.positions) != len(self.sheets) or len(self.positions) == 0:
            raise NeusogaError(
                f"stack along {AXIS_NAMES[self.axis]} has {len(self.positions)} positions "
                f"but {len(self.sheets)} sheets"
            )
        if not _finite_pos(self.spacing):
            raise NeusogaError(f"stack spacing must be > 0, got {self.spacing}")
        if len(self.positions) > 1:
            d = np.diff(self.positions)
            if not np.allclose(d, self.spacing, rtol=1e-9, atol=1e-12):
                raise NeusogaError("stack positions must be uniformly spaced by `spacing`")

    @property
    def plane_axes(self) -> tuple[int, int]:
        return PLANE_AXES[self.axis]

    @property
    def first_knot(self) -> float:
        return float(self.positions[0] - self.spacing / 2.0)


@dataclass
class Model:
    """The whole symbolic model.

    center : (3,) float, scale : float, rotation : (3, 3) float
        The map between a world point ``p`` and a normalized point ``q``
        (row vectors, as the code writes it)::

            f = p @ rotation.T          # model-frame coordinates of p
            q = (f - center) / scale    # normalized (SPEC 6.1 applied to f)
            p = (center + scale * q) @ rotation

        i.e. with column vectors ``q = (R p - c) / s`` and
        ``p = R^T (c + s q)``.  The rows of ``rotation`` are the frame's axes
        in world coordinates and ``center`` is in *frame* coordinates.  With
        the default identity rotation (``Params.frame == "axes"``) this is
        SPEC 6.1's ``q = (p - c) / s``, computed without any matrix product.
        ``world_transform()`` gives the same map as a 4x4 affine matrix.
        Everything that reads ``center[a] + scale * w`` as "the coordinate
        along axis a" (slice positions in `summary`, `explain`, `cad`, world
        rings in `edit`) is in frame coordinates, which are world coordinates
        only for the identity rotation.
    views : 3 Sheets, the views along x, y, z (side, front, top)
    stacks : 3 Stacks, along x, y, z
    """

    center: np.ndarray
    scale: float
    params: Params
    views: list[Sheet]
    stacks: list[Stack]
    metadata: dict = field(default_factory=dict)
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self):
        self.center = np.asarray(self.center, dtype=np.float64).reshape(3)
        self.scale = float(self.scale)
        rot = np.asarray(
            self.rotation if self.rotation is not None else np.eye(3), dtype=np.float64
        )
        if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
            raise NeusogaError(f"model rotation must be a finite 3x3 matrix, got shape {rot.shape}")
        if not (np.allclose(rot @ rot.T, np.eye(3), atol=1e-9) and np.linalg.det(rot) > 0):
            raise NeusogaError("model rotation must be a proper rotation (orthonormal, det +1)")
        self.rotation = rot.copy()
        if len(self.views) != 3 or len(self.stacks) != 3:
            raise NeusogaError("a model needs exactly 3 views and 3 stacks")
        for a, st in enumerate(self.stacks):
            if st.axis != a:
                raise NeusogaError(f"stack {a} is along axis {st.axis}; expected {a}")
        if self.params.slices == 0:  # a model assembled by hand: SPEC 6.3's default
            from dataclasses import replace

            self.params = replace(self.params, slices=SLICES_FULL)
        if self.params.delta_px == 0:
            # "auto" is resolved by observation (observe.fit.auto_delta_px); a model
            # assembled by hand (tools, tests) gets SPEC 6.6's fixed 1 px
            from dataclasses import replace

            self.params = replace(self.params, delta_px=FALLBACK_DELTA_PX)
        if not (np.all(np.isfinite(self.center)) and _finite_pos(self.scale)):
            raise NeusogaError("model transform must be finite with scale > 0")

    @property
    def rotated(self) -> bool:
        """True when the model frame is not the world axes (rotation != identity)."""
        return not np.array_equal(self.rotation, np.eye(3))

    def to_frame(self, points) -> np.ndarray:
        """World points -> model-frame coordinates ``p @ rotation.T`` (no centring or scaling)."""
        p = np.asarray(points, dtype=np.float64)
        return p @ self.rotation.T if self.rotated else p

    def from_frame(self, f) -> np.ndarray:
        """Model-frame coordinates -> world points ``f @ rotation``."""
        f = np.asarray(f, dtype=np.float64)
        return f @ self.rotation if self.rotated else f

    def to_normalized(self, points) -> np.ndarray:
        return (self.to_frame(points) - self.center) / self.scale

    def to_world(self, q) -> np.ndarray:
        return self.from_frame(self.center + self.scale * np.asarray(q, dtype=np.float64))

    def world_transform(self) -> np.ndarray:
        """(4, 4) affine matrix ``M`` with ``[p, 1] = M @ [q, 1]`` (normalized -> world).

        ``M = [[s R^T, R^T c], [0, 1]]``; its inverse maps world to normalized.
        """
        M = np.eye(4)
        M[:3, :3] = self.scale * self.rotation.T
        M[:3, 3] = self.rotation.T @ self.center
        return M

    def world_box(self, lo, hi) -> tuple[np.ndarray, np.ndarray]:
        """World axis-aligned bounds of the normalized box ``[lo, hi]`` (its 8 corners mapped).

        For the identity rotation: ``(to_world(lo), to_world(hi))`` exactly.
        """
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        if not self.rotated:
            return self.to_world(lo), self.to_world(hi)
        idx = np.array([[i >> k & 1 for k in range(3)] for i in range(8)], dtype=bool)
        corners = self.to_world(np.where(idx, hi, lo))
        return corners.min(axis=0), corners.max(axis=0)

    def all_sheets(self):
        """Yield (kind, axis, index, sheet): kind is 'view' or 'slice'."""
        for a, s in enumerate(self.views):
            yield "view", a, 0, s
        for st in self.stacks:
            for i, s in enumerate(st.sheets):
                yield "slice", st.axis, i, s

    # -- JSON ---------------------------------------------------------------
    def to_dict(self) -> dict:
        """The file form (format 2).

        A ring whose vertices all lie on the grid ``-1 + k * unit`` (every
        ring observation writes, `ring_unit`) is stored as one base64 string of
        the little-endian integers ``k`` (u0, v0, u1, v1, ...); any other ring
        (edited, synthetic) as a list of ``[u, v]`` floats.  ``rings_encoding``
        says how to read the strings.  Both forms load to the same float64
        values: save + load is lossless.
        """
        enc = RingEncoding.for_model(self)
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "transform": self._transform_dict(),
            "params": self.params.to_dict(),
            "rings_encoding": enc.to_dict(),
            "views": [
                {"axis": a, "name": VIEW_NAMES[a], "rings": enc.rings_out(s)}
                for a, s in enumerate(self.views)
            ],
            "stacks": [
                {
                    "axis": st.axis,
                    "name": AXIS_NAMES[st.axis],
                    "positions": st.positions.tolist(),
                    "spacing": st.spacing,
                    "sheets": [{"rings": enc.rings_out(s)} for s in st.sheets],
                }
                for st in self.stacks
            ],
            "metadata": self.metadata,
        }

    def _transform_dict(self) -> dict:
        # "rotation" only when it is not the identity: files of axis-frame
        # models keep exactly the form they had before the key existed
        tr = {"center": self.center.tolist(), "scale": self.scale}
        if self.rotated:
            tr["rotation"] = self.rotation.tolist()
        return tr

    @classmethod
    def from_dict(cls, d: dict, source: str = "model") -> Model:
        if not isinstance(d, dict) or d.get("format") != FORMAT_NAME:
            raise NeusogaError(f"{source}: not a neusoga model file (missing format tag)")
        ver = d.get("version")
        if not isinstance(ver, int):
            raise NeusogaError(f"{source}: model file has no integer version")
        if ver > FORMAT_VERSION:
            raise NeusogaError(
                f"{source}: model format version {ver} is newer than this neusoga-warp "
                f"supports ({FORMAT_VERSION}); upgrade the package"
            )
        if ver not in MIGRATIONS and ver != FORMAT_VERSION:
            raise NeusogaError(f"{source}: unknown model format version {ver}")
        try:
            d = migrate(d)
            enc = RingEncoding.from_dict(d.get("rings_encoding"))
            known = {f.name for f in fields(Params)}
            pd = d["params"]
            unknown = set(pd) - known
            if unknown:
                raise NeusogaError(f"{source}: unknown parameters {sorted(unknown)}")
            # a file without chord_factor predates the scallop chords: its
            # sheets were observed without them (Params.to_dict)
            # likewise a file without outlier_ratio predates the outlier filter
            old = {
                "chord_factor": 0.0,
                "outlier_ratio": 0.0,
                "sheet_px": 0,
                "mend_px": 0,
                "holes": "fill",
                "fit_spacing": "global",  # (its rings were fitted to the median spacing)
                "borrow_spacings": 0.0,  # (its slices held their slabs' points only)
                "thick_tol_px": 0.0,  # (its rings took one tolerance everywhere)
                "cross_px": 0,  # (its slices were not bridged across the stacks)
                "corner_deg": 50.0,  # (the default its rings were fitted with)
            }
            # a file without psps_n blended its slices with the sheets' order n
            old["psps_n"] = pd.get("n", Params.n)
            params = Params(**{**old, **pd}).validate()
            views = [
                Sheet(enc.rings_in(v["rings"])) for v in sorted(d["views"], key=lambda v: v["axis"])
            ]
            stacks = [
                Stack(
                    axis=int(s["axis"]),
                    positions=np.asarray(s["positions"], dtype=np.float64),
                    spacing=float(s["spacing"]),
                    sheets=[Sheet(enc.rings_in(sh["rings"])) for sh in s["sheets"]],
                )
                for s in sorted(d["stacks"], key=lambda s: s["axis"])
            ]
            tr = d["transform"]
            rot = tr.get("rotation")  # optional (absent: identity, older files)
            model = cls(
                center=np.asarray(tr["center"], dtype=np.float64),
                scale=float(tr["scale"]),
                rotation=np.eye(3) if rot is None else np.asarray(rot, dtype=np.float64),
                params=params,
                views=views,
                stacks=stacks,
                metadata=dict(d.get("metadata", {})),
            )
        except NeusogaError:
            raise
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise NeusogaError(
                f"{source}: malformed model file ({type(exc).__name__}: {exc})"
            ) from None
        for kind, axis, i, sheet in model.all_sheets():
            for r in sheet.rings:
                if not np.all(np.isfinite(r)):
                    raise NeusogaError(f"{source}: non-finite vertex in {kind} {axis}/{i}")
        return model


def _migrate_1_to_2(d: dict) -> dict:
    """Format 1 -> 2: rings may be integer strings (`RingEncoding`); ``params.fit`` exists.

    Every format-1 file was observed with the raster contours, so its
    ``fit`` is ``"raster"``; its rings are float lists, which format 2 reads
    as they are.
    """
    d = dict(d)
    d["params"] = {**d["params"], "fit": d["params"].get("fit", "raster")}
    d["version"] = 2
    return d


#: version v -> the function that turns a version-v dict into version v + 1
MIGRATIONS = {1: _migrate_1_to_2}


def migrate(d: dict) -> dict:
    """A model dict of any known version -> the current one, migrations applied in order."""
    ver = d["version"]
    while ver < FORMAT_VERSION:
        d = MIGRATIONS[ver](d)
        if d["version"] != ver + 1:  # a migration must advance by exactly one
            raise AssertionError(f"migration from version {ver} wrote version {d['version']}")
        ver = d["version"]
    return d


@dataclass(frozen=True)
class RingEncoding:
    """Integer ring coordinates of a model file: ``value = origin + k * unit``."""

    unit: float
    origin: float = -1.0
    dtype: str = "<i2"  # "<i2" while every k fits, else "<i4"

    @classmethod
    def for_model(cls, model: Model) -> RingEncoding:
        unit = ring_unit(model.params.raster)
        big = (2.0 / unit) + 2 > np.iinfo(np.int16).max
        return cls(unit=unit, dtype="<i4" if big else "<i2")

    def to_dict(self) -> dict:
        return {"origin": self.origin, "unit": self.unit, "dtype": self.dtype}

    @classmethod
    def from_dict(cls, d) -> RingEncoding | None:
        if d is None:
            return cls(unit=1.0)  # a file without integer rings (format 1 migrated)
        if d.get("dtype") not in ("<i2", "<i4"):
            raise ValueError(f"unknown ring dtype {d.get('dtype')!r}")
        return cls(unit=float(d["unit"]), origin=float(d["origin"]), dtype=d["dtype"])

    def encode(self, ring: np.ndarray):
        """Base64 of the integers k when ``ring`` is exactly on the grid, else a float list."""
        k = np.round((ring - self.origin) / self.unit)
        info = np.iinfo(np.dtype(self.dtype))
        if (
            np.all(self.origin + k * self.unit == ring)
            and k.min() >= info.min
            and k.max() <= info.max
        ):
            return base64.b64encode(k.astype(self.dtype).tobytes()).decode("ascii")
        return ring.tolist()

    def decode(self, r) -> np.ndarray:
        if isinstance(r, str):
            k = np.frombuffer(base64.b64decode(r, validate=True), dtype=self.dtype)
            if len(k) % 2:
                raise ValueError("an integer ring must hold an even count of coordinates")
            a = self.origin + k.astype(np.float64).reshape(-1, 2) * self.unit
        else:
            a = np.asarray(r, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 2 or len(a) < 3:
            raise ValueError("a ring must be a list of at least 3 [u, v] vertices")
        return a

    def rings_out(self, sheet: Sheet) -> list:
        return [self.encode(r) for r in sheet.rings]

    def rings_in(self, rings) -> list[np.ndarray]:
        return [self.decode(r) for r in rings]


def save_model(model: Model, path) -> Path:
    """Write the model as JSON atomically (temporary file, then rename)."""
    from .io import atomic_write_text

    text = json.dumps(model.to_dict(), separators=(",", ":"))
    return atomic_write_text(path, text)


def load_model(path) -> Model:
    """Read a model JSON written by `save_model` (any version <= FORMAT_VERSION)."""
    from .modelcheck import read_model_file

    path = Path(path)
    d = read_model_file(path, format_name=FORMAT_NAME, format_version=FORMAT_VERSION)
    return Model.from_dict(d, source=os.fspath(path))
