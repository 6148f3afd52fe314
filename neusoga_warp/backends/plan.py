"""The one host-side planner of the kernel backends (Warp, OpenCL).

Everything a kernel backend computes on the host lives here, in NumPy, in one
encoding; `neusoga_warp.backends.warp_backend` and `opencl_backend` only
upload these arrays and launch their kernels.

Model tables (`plan_model`, built once per model):

* sheets are numbered globally: 0, 1, 2 are the views along x, y, z; then
  the slices of the x stack, the y stack, the z stack.
* ``edges`` (E, 4) float32 ``(x0, y0, x1, y1)``: the non-vertical directed
  edges of all sheets, sheet after sheet (an edge vertical once rounded to
  float32 is dropped: W_k = 0 exactly there).
* ``edge_nrm`` (E, 2) float32 ``(|dx|, sign(dx) dy) / |p1 - p0|``, computed
  in float64 from the float32 edges: the kernels' signed distance below an
  edge's line is ``d = nrm.x * (y0 - v) + nrm.y * (u - x0)`` (SPEC 2's
  ``(y0 + m (u - x0) - v) / sqrt(1 + m^2)`` without dividing by dx).
* exact u-pruning (SPEC 2) as CSR bins: every sheet has ``nbins`` bins of
  width ``bin_width`` from ``bin_lo``.  An edge is listed in every bin its
  widened span ``[min(x0, x1) - delta, max(x0, x1) + delta]`` touches (bin
  indices clamped), so a point visits only the edges of its (clamped) bin and
  an edge not listed there has W_k = 0 at that point.  Exact for any delta
  (a delta of several bins lists an edge in more bins).
  ``bin_start[s * nbins + b] .. bin_start[s * nbins + b + 1]`` index
  ``bin_edges`` (global edge indices).
* stacks: ``first[a]`` global sheet index of slice 1 of axis a, ``count[a]``
  K_a, ``m0[a]`` the first knot, ``spacing[a]`` Delta_a, ``h[a]`` = tau Delta_a / 2.

Block plans (`plan_block`, per x-slab of a grid): the float32 coordinates of
the three axes and, per axis, the sheets whose planes the block needs
(``slot_sheet``: slot 0 the view, then the stack sheets some w sample of the
block uses) and, per w sample, the two plane slots and weights of
B_k F_k + B_{k+1} F_{k+1}.  An absent term (a cap, an empty sheet, a zero
weight) has slot 0 and weight 0.0, so a kernel blends with two
unconditional loads.  The PSPS pairs (k, B_k, B_{k+1}) themselves come from
the backend's own kernel (``pairs``), so the float32 weights the plan uses
are exactly the device's.

`H_COEF` is the one coefficient table of H (SPEC 1) both kernel languages
use; `opencl_source_prelude` writes it as OpenCL C.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from math import comb, factorial

import numpy as np

from ..grid import GridSpec
from ..model import Model, Sheet, Stack
from ..reference.psps import PLANE_AXES
from ..reference.transition import MAX_ORDER

DEFAULT_NBINS = 128
DEFAULT_BIN_LO = -1.0
DEFAULT_BIN_HI = 1.0


def _h_coefficients() -> np.ndarray:
    """(MAX_ORDER + 1, 5) float32: (-1)^k C(n, k) / n! for k <= n / 2 (0 beyond).

    Each entry is a float32 division of two exact float32 integers, i.e. the
    correctly rounded quotient, as an OpenCL compiler folds ``3.0f / 6.0f``.
    """
    out = np.zeros((MAX_ORDER + 1, 5), dtype=np.float32)
    for n in range(MAX_ORDER + 1):
        for k in range(n // 2 + 1):
            out[n, k] = np.float32((-1) ** k * comb(n, k)) / np.float32(factorial(n))
    return out


#: the Irwin-Hall coefficients of H, read by the Warp and the OpenCL kernels
H_COEF = _h_coefficients()


def opencl_source_prelude() -> str:
    """`H_COEF` as an OpenCL C constant table (exact hex float literals)."""
    rows = ",\n".join(
        "    {" + ", ".join(f"{float(c).hex()}f" for c in row) + "}" for row in H_COEF
    )
    return (
        f"#define NEU_MAX_ORDER {MAX_ORDER}\n"
        "/* (-1)^k C(n, k) / n!, written by neusoga_warp.backends.plan.H_COEF */\n"
        f"__constant float IH_COEF[NEU_MAX_ORDER + 1][5] = {{\n{rows}\n}};\n"
    )


# -- model tables -----------------------------------------------------------------
@dataclass
class SheetTable:
    """Packed sheets (see module docstring), float32 / int32, ready to upload."""

    edges: np.ndarray  # (E, 4) float32
    edge_nrm: np.ndarray  # (E, 2) float32
    sheet_edge_start: np.ndarray  # (S + 1,) int32
    nbins: int
    bin_lo: float
    bin_width: float
    bin_start: np.ndarray  # (S * nbins + 1,) int32
    bin_edges: np.ndarray  # (B,) int32
    inv_delta: float  # float32 value of 1 / delta
    n: int

    @property
    def n_sheets(self) -> int:
        return len(self.sheet_edge_start) - 1

    @property
    def nonempty(self) -> np.ndarray:
        return np.diff(self.sheet_edge_start) > 0

    def mean_edges_per_bin(self) -> float:
        """Average length of a bin's edge list over non-empty sheets (cost of one sheet eval)."""
        counts = np.diff(self.bin_start).reshape(self.n_sheets, self.nbins)
        nonempty = counts.sum(axis=1) > 0
        return float(counts[nonempty].mean()) if nonempty.any() else 0.0

    def nbytes(self) -> int:
        return int(
            self.edges.nbytes + self.edge_nrm.nbytes + self.bin_start.nbytes + self.bin_edges.nbytes
        )


@dataclass
class StackTable:
    """The three PSPS stacks (module docstring): int32 / float32 (3,) arrays."""

    first: np.ndarray
    count: np.ndarray
    m0: np.ndarray
    spacing: np.ndarray
    h: np.ndarray
    #: order of H in the PSPS basis (`Params.psps_n`; the sheets' order is SheetTable.n)
    psps_n: int = 2


@dataclass
class ModelPlan:
    sheets: SheetTable
    stacks: StackTable
    n: int
    delta: float
    tau: float
    psps_n: int = 2

    # the figures bench/ reports
    @property
    def edges(self) -> np.ndarray:
        return self.sheets.edges

    @property
    def bin_width(self) -> float:
        return self.sheets.bin_width

    def mean_edges_per_bin(self) -> float:
        return self.sheets.mean_edges_per_bin()


def edge_normals(edges: np.ndarray) -> np.ndarray:
    """(E, 2) float32 (|dx|, sign(dx) dy) / |p1 - p0| of float32 edges, computed in float64."""
    e = np.asarray(edges, dtype=np.float64).reshape(-1, 4)
    dx = e[:, 2] - e[:, 0]
    dy = e[:, 3] - e[:, 1]
    ln = np.hypot(dx, dy)
    ln = np.where(ln > 0, ln, 1.0)
    return np.ascontiguousarray(
        np.stack([np.abs(dx) / ln, np.sign(dx) * dy / ln], axis=1), dtype=np.float32
    )


def pack_sheets(
    sheets: Sequence[Sheet],
    delta: float,
    n: int,
    *,
    nbins: int = DEFAULT_NBINS,
    lo: float = DEFAULT_BIN_LO,
    hi: float = DEFAULT_BIN_HI,
) -> SheetTable:
    """Edges, their normals and the u-bin CSR lists of a list of sheets."""
    width = (hi - lo) / nbins
    edge_parts, starts = [], [0]
    pairs = []
    for s, sheet in enumerate(sheets):
        e = sheet.edges().astype(np.float32)
        e = e[e[:, 0] != e[:, 2]]  # vertical in float32: W_k = 0 exactly (and no 0 / 0)
        base = starts[-1]
        edge_parts.append(e)
        starts.append(base + len(e))
        if len(e) == 0:
            continue
        e64 = e.astype(np.float64)
        a = np.floor((np.minimum(e64[:, 0], e64[:, 2]) - delta - lo) / width).astype(np.int64)
        b = np.floor((np.maximum(e64[:, 0], e64[:, 2]) + delta - lo) / width).astype(np.int64)
        a = np.clip(a, 0, nbins - 1)
        b = np.clip(b, 0, nbins - 1)
        lens = b - a + 1
        eidx = np.repeat(np.arange(len(e)), lens)
        offs = np.arange(lens.sum()) - np.repeat(np.cumsum(lens) - lens, lens)
        pairs.append(np.stack([s * nbins + np.repeat(a, lens) + offs, base + eidx], axis=1))
    edges = np.concatenate(edge_parts) if edge_parts else np.zeros((0, 4), np.float32)
    pairs = np.concatenate(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]  # by bin, then edge: deterministic
    counts = np.bincount(pairs[:, 0], minlength=len(sheets) * nbins)
    bin_start = np.zeros(len(sheets) * nbins + 1, dtype=np.int64)
    bin_start[1:] = np.cumsum(counts)
    edges = np.ascontiguousarray(edges, dtype=np.float32).reshape(-1, 4)
    return SheetTable(
        edges=edges,
        edge_nrm=edge_normals(edges),
        sheet_edge_start=np.asarray(starts, dtype=np.int32),
        nbins=int(nbins),
        bin_lo=float(lo),
        bin_width=float(width),
        bin_start=bin_start.astype(np.int32),
        bin_edges=np.ascontiguousarray(pairs[:, 1], dtype=np.int32),
        inv_delta=float(np.float32(1.0 / float(delta))),
        n=int(n),
    )


def _stack_table(first, count, m0, spacing, h, psps_n: int) -> StackTable:
    return StackTable(
        first=np.asarray(first, np.int32),
        count=np.asarray(count, np.int32),
        m0=np.asarray(m0, np.float32),
        spacing=np.asarray(spacing, np.float32),
        h=np.asarray(h, np.float32),
        psps_n=int(psps_n),
    )


def plan_model(model: Model, *, nbins: int = DEFAULT_NBINS) -> ModelPlan:
    """A model's tables (deterministic; see module docstring)."""
    p = model.params
    sheets = list(model.views)
    first, count, m0, spacing = [], [], [], []
    for st in model.stacks:
        first.append(len(sheets))
        count.append(len(st.sheets))
        m0.append(st.first_knot)
        spacing.append(st.spacing)
        sheets.extend(st.sheets)
    spacing = np.asarray(spacing, dtype=np.float64)
    return ModelPlan(
        sheets=pack_sheets(sheets, p.delta, int(p.n), nbins=nbins),
        stacks=_stack_table(first, count, m0, spacing, p.tau * spacing / 2.0, int(p.psps_n)),
        n=int(p.n),
        delta=float(p.delta),
        tau=float(p.tau),
        psps_n=int(p.psps_n),
    )


#: a packed model
pack_model = plan_model


def plan_stack(
    stack: Stack, *, delta: float, n: int, tau: float, psps_n: int | None = None
) -> tuple[SheetTable, StackTable]:
    """Tables of one stack alone (primitive calls): its sheets are global sheets 0..K-1
    (``psps_n``: the order of the PSPS basis, ``None``: ``n``)."""
    table = pack_sheets(stack.sheets, delta, n)
    a = stack.axis
    first, count, m0, spacing, h = [0] * 3, [0] * 3, [0.0] * 3, [1.0] * 3, [0.5] * 3
    count[a] = len(stack.sheets)
    m0[a] = stack.first_knot
    spacing[a] = stack.spacing
    h[a] = tau * stack.spacing / 2.0
    return table, _stack_table(first, count, m0, spacing, h, n if psps_n is None else psps_n)


def stack_params(stack: Stack, tau: float) -> tuple[int, float, float, float]:
    """(K, m_0, Delta, h) of one stack; the last three rounded to float32, as kernels read them."""
    return (
        len(stack.sheets),
        float(np.float32(stack.first_knot)),
        float(np.float32(stack.spacing)),
        float(np.float32(tau * stack.spacing / 2.0)),
    )


def support_from_pairs(k: np.ndarray, wt: np.ndarray) -> np.ndarray:
    """(p, 2) int32 indices (0..K+1) of the non-zero B_i, ascending, -1 padded."""
    k = np.asarray(k, np.int32).reshape(-1)
    nz = np.asarray(wt).reshape(-1, 2) > 0.0
    out = np.full((len(k), 2), -1, dtype=np.int32)
    out[:, 0] = np.where(nz[:, 0], k, np.where(nz[:, 1], k + 1, -1))
    out[:, 1] = np.where(nz[:, 0] & nz[:, 1], k + 1, -1)
    return out


def digest(model: Model) -> str:
    """A content digest of everything a backend reads from a model.

    Rings, stack positions and spacing, and the parameters: a model edited in
    place (`neusoga_warp.tools.edit` or by hand) gets a new digest, so a backend's
    cached tables cannot go stale.  About 2 ms for a model of ~500 sheets.
    """
    h = hashlib.blake2b(digest_size=16)
    p = model.params
    sheets = [*model.views, *(s for st in model.stacks for s in st.sheets)]
    rings = [r for s in sheets for r in s.rings]
    h.update(repr((p.n, p.delta, p.tau, p.eps, p.psps_n)).encode())
    for st in model.stacks:
        h.update(repr((st.axis, st.spacing, len(st.sheets))).encode())
        h.update(np.ascontiguousarray(st.positions, dtype=np.float64).tobytes())
    # the structure (rings per sheet, vertices per ring), then every vertex in one buffer
    h.update(np.array([len(s.rings) for s in sheets], np.int64).tobytes())
    h.update(np.array([len(r) for r in rings], np.int64).tobytes())
    if rings:
        h.update(np.concatenate(rings, axis=0).astype(np.float64, copy=False).tobytes())
    return h.hexdigest()


# -- block plans --------------------------------------------------------------------
@dataclass
class AxisPlan:
    """The planes and PSPS taps of one axis of a block (module docstring)."""

    slot_sheet: np.ndarray  # (S,) int32 global sheet ids; slot 0: the view
    slot: np.ndarray  # (n_w, 2) int32 plane slots of B_k F_k and B_{k+1} F_{k+1}
    weight: np.ndarray  # (n_w, 2) float32 B_k, B_{k+1} (0 for an absent term)


@dataclass
class BlockPlan:
    grid: GridSpec
    coords: list  # 3 float32 (n_a,) arrays
    axes: list  # 3 AxisPlan


#: ``pairs(w, K, m0, spacing, h, n) -> (k (n_w,) int, weights (n_w, 2) float32)``
PairsFn = Callable[[np.ndarray, int, float, float, float, int], tuple[np.ndarray, np.ndarray]]


def plan_axis(
    mp: ModelPlan, axis: int, w: np.ndarray, need_stacks: bool, pairs: PairsFn
) -> AxisPlan:
    n_w = len(w)
    slot = np.zeros((n_w, 2), dtype=np.int32)
    weight = np.zeros((n_w, 2), dtype=np.float32)
    used = np.zeros(0, dtype=np.int64)
    st = mp.stacks
    K = int(st.count[axis])
    if need_stacks and K > 0 and n_w:
        k, wt = pairs(
            w, K, float(st.m0[axis]), float(st.spacing[axis]), float(st.h[axis]), mp.psps_n
        )
        idx = np.asarray(k, np.int64).reshape(-1, 1) + np.array([0, 1])  # PSPS index 0..K+1
        wt = np.asarray(wt, np.float32).reshape(-1, 2)
        gid = int(st.first[axis]) + idx - 1
        ok = (wt > 0.0) & (idx >= 1) & (idx <= K)
        ok[ok] &= mp.sheets.nonempty[gid[ok]]
        used = np.unique(gid[ok])  # sorted: deterministic slot order
        slot[ok] = 1 + np.searchsorted(used, gid[ok])
        weight[ok] = wt[ok]
    slot_sheet = np.concatenate([[axis], used]).astype(np.int32)  # views are sheets 0, 1, 2
    return AxisPlan(slot_sheet, slot, weight)


def plan_block(mp: ModelPlan, grid: GridSpec, need_stacks: bool, pairs: PairsFn) -> BlockPlan:
    """The planes and taps of one grid block (``need_stacks``: not hull, or parts)."""
    coords = [np.ascontiguousarray(grid.axis_coords(a), dtype=np.float32) for a in range(3)]
    axes = [plan_axis(mp, a, coords[a], need_stacks, pairs) for a in range(3)]
    return BlockPlan(grid, coords, axes)


def plane_axes(axis: int) -> tuple[int, int]:
    return PLANE_AXES[axis]


def sub_slabs(grid: GridSpec, max_voxels: int) -> list[GridSpec]:
    """The x sub-slabs of a block with at most ``max_voxels`` voxels each (>= 1 row)."""
    nx, ny, nz = grid.shape
    rows = int(max(1, min(nx, max_voxels // max(ny * nz, 1))))
    if rows >= nx:
        return [grid]
    return [grid.slab(i, min(nx, i + rows)) for i in range(0, nx, rows)]
