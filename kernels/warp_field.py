"""Warp kernels of the NeuSOGA fields (SPEC sections 1-4 and 7), float32.

Importing this module imports Warp; only `neusoga_warp.backends.warp_backend`
does, and only when a `WarpBackend` is constructed.

The host side (tables, slot tables, PSPS taps) is `neusoga_warp.backends.plan`;
the float32 arithmetic is the same sequence as ``neusoga.cl`` (H from the one
coefficient table `plan.H_COEF`, S_abs as a (x^2 (1 - x/3) + 1/3), the edge
distance from the planner's ``edge_nrm``, knots by floor(x + 0.5)).

Layout (one module, so one compile for every kernel):

* ``@wp.func`` helpers: ``compute_transition`` (H, runtime ``n``),
  ``evaluate_sheet`` (SPEC 2 over the u-bin CSR edge lists),
  ``locate_knot`` / ``compute_knot_offset`` (the at-most-two non-zero PSPS
  basis functions of SPEC 4), ``evaluate_stack``, CSG (SPEC 3);
* primitive kernels the fixtures test one stage at a time;
* `make_mode_kernels`: for each consensus mode, its own per-point, grid and
  parts kernels (the mode is a ``wp.static`` constant, no runtime branch),
  collected in `MODE_KERNELS`;
* the separable grid path: ``sheet_planes_kernel`` evaluates each needed
  sheet once per (u, v) column of a block, ``psps_pairs_kernel`` the knot
  and weights of every w sample, and a mode's grid kernel blends and
  combines them per voxel, writing only the final volume; the direct grid
  kernel fuses everything per voxel without planes (proves the separable
  path).

Every kernel takes a flat ``offset`` so a host can split one launch into
disjoint index ranges (Warp's CPU backend runs one launch on one thread).
Arrays are 1D and flat (C order); outputs come last with an ``out_`` prefix.
"""

# Warp needs ``float(0.0)`` / ``int(0)`` to declare a variable that a loop or a
# branch reassigns (a bare literal is a compile-time constant in a kernel).
# ruff: noqa: UP018, RUF046

from __future__ import annotations

import warp as wp

from neusoga_warp.backends.plan import H_COEF
from neusoga_warp.reference.consensus import CONSENSUS_CODES

# No autodiff here: skipping the adjoint code roughly halves compile time.
wp.set_module_options({"enable_backward": False})

MODE_HULL = CONSENSUS_CODES["hull"]
MODE_INTERSECTION = CONSENSUS_CODES["intersection"]
MODE_VOTE = CONSENSUS_CODES["vote"]

_HMat = wp.types.matrix(shape=H_COEF.shape, dtype=wp.float32)
IH_COEF = wp.constant(_HMat(*[float(c) for c in H_COEF.ravel()]))


@wp.struct
class SheetSet:
    """Packed sheets (`neusoga_warp.backends.plan.SheetTable`), read-only on the device."""

    edges: wp.array(dtype=wp.vec4)  # (E,) x0, y0, x1, y1
    edge_nrm: wp.array(dtype=wp.vec2)  # (E,) (|dx|, sign(dx) dy) / |edge|
    bin_start: wp.array(dtype=wp.int32)  # (S * nbins + 1,)
    bin_edges: wp.array(dtype=wp.int32)  # (B,) global edge indices
    nbins: int
    bin_lo: float
    bin_width: float
    inv_delta: float
    n: int


@wp.struct
class StackSet:
    """The three PSPS stacks: global sheet index of slice 1, K, m_0, Delta, h per axis,
    and the order of H in the PSPS basis (`Params.psps_n`; the sheets' is SheetSet.n)."""

    first: wp.vec3i
    count: wp.vec3i
    m0: wp.vec3
    spacing: wp.vec3
    h: wp.vec3
    n: int


# -- SPEC 1: transition -------------------------------------------------------
@wp.func
def compute_transition(s: float, n: int) -> float:
    """H(s, n) = FF(t, n), t = n (s + 1) / 2, on the short half t' = min(t, n - t).

    FF(t', n) = sum_k IH_COEF[n, k] max(t' - k, 0)^n, k = 0..n/2; terms with
    t' <= k are exactly 0 and skipped (as ``neusoga.cl`` adds them as 0).
    """
    fn = float(n)
    t = wp.min(wp.max(0.5 * fn * (s + 1.0), 0.0), fn)
    tp = wp.min(t, fn - t)
    val = float(0.0)
    k = int(0)
    while k <= n // 2 and float(k) < tp:
        x = tp - float(k)
        p = x
        for _j in range(n - 1):
            p = p * x
        val = val + IH_COEF[n, k] * p
        k = k + 1
    return wp.where(t <= 0.5 * fn, val, 1.0 - val)


# -- SPEC 3: CSG -------------------------------------------------------------
@wp.func
def smooth_abs(d: float, a: float) -> float:
    """S_abs(d, a) = a (x^2 (1 - x/3) + 1/3), x = |d| / a, for |d| < a, else |d|."""
    ad = wp.abs(d)
    x = ad * (1.0 / a)
    return wp.where(ad < a, a * (x * x * (1.0 - x * (1.0 / 3.0)) + 1.0 / 3.0), ad)


@wp.func
def combine_min(x: float, y: float, a: float) -> float:
    return 0.5 * (x + y - smooth_abs(x - y, a))


@wp.func
def combine_max(x: float, y: float, a: float) -> float:
    return 0.5 * (x + y + smooth_abs(x - y, a))


@wp.func
def combine_median(x: float, y: float, z: float, a: float) -> float:
    return combine_max(combine_min(x, y, a), combine_min(combine_max(x, y, a), z, a), a)


# -- SPEC 2: one sheet --------------------------------------------------------
@wp.func
def u_bin(sheets: SheetSet, sheet: int, u: float) -> int:
    b = int(wp.floor((u - sheets.bin_lo) / sheets.bin_width))
    return sheet * sheets.nbins + wp.clamp(b, 0, sheets.nbins - 1)


@wp.func
def edge_window(sheets: SheetSet, ed: wp.vec4, u: float) -> float:
    """W_k(u) = H((u - x1) / delta) - H((u - x0) / delta)."""
    return compute_transition((u - ed[2]) * sheets.inv_delta, sheets.n) - compute_transition(
        (u - ed[0]) * sheets.inv_delta, sheets.n
    )


@wp.func
def edge_height(sheets: SheetSet, ed: wp.vec4, c: wp.vec2, u: float, v: float) -> float:
    """H(d_k(u, v) / delta): d = nrm.x (y0 - v) + nrm.y (u - x0), the distance below the line."""
    d = c[0] * (ed[1] - v) + c[1] * (u - ed[0])
    return compute_transition(d * sheets.inv_delta, sheets.n)


@wp.func
def evaluate_sheet(sheets: SheetSet, sheet: int, u: float, v: float) -> float:
    """F(u, v) of one packed sheet: visits only the edges listed in u's bin."""
    cell = u_bin(sheets, sheet, u)
    acc = float(0.0)
    for i in range(sheets.bin_start[cell], sheets.bin_start[cell + 1]):
        e = sheets.bin_edges[i]
        ed = sheets.edges[e]
        w = edge_window(sheets, ed, u)
        if w == 0.0:
            continue
        acc = acc + w * edge_height(sheets, ed, sheets.edge_nrm[e], u, v)
    return acc


# -- SPEC 4: PSPS --------------------------------------------------------------
@wp.func
def locate_knot(w: float, m0: float, spacing: float, count: int) -> int:
    """Nearest knot k = floor((w - m_0) / Delta + 1/2) in 0..K: B_k and B_{k+1} are non-zero."""
    k = int(wp.floor((w - m0) / spacing + 0.5))
    return wp.clamp(k, 0, count)


@wp.func
def compute_knot_offset(w: float, k: int, m0: float, spacing: float, h: float) -> float:
    """s = (w - m_k) / h: B_{k+1} = H(s), B_k = H(-s) (not 1 - H(s): exact support)."""
    return (w - (m0 + float(k) * spacing)) / h


@wp.func
def plane_u(p: wp.vec3, axis: int) -> float:
    if axis == 0:
        return p[1]
    return p[0]


@wp.func
def plane_v(p: wp.vec3, axis: int) -> float:
    if axis == 2:
        return p[1]
    return p[2]


@wp.func
def evaluate_stack(sheets: SheetSet, stacks: StackSet, axis: int, p: wp.vec3) -> float:
    """F_a(p) = B_k F_k + B_{k+1} F_{k+1}, caps 0 and K+1 empty."""
    w = p[axis]
    count = stacks.count[axis]
    k = locate_knot(w, stacks.m0[axis], stacks.spacing[axis], count)
    s = compute_knot_offset(w, k, stacks.m0[axis], stacks.spacing[axis], stacks.h[axis])
    b_lo = compute_transition(-s, stacks.n)
    b_hi = compute_transition(s, stacks.n)
    u = plane_u(p, axis)
    v = plane_v(p, axis)
    val = float(0.0)
    if b_lo > 0.0 and k >= 1:
        val = val + b_lo * evaluate_sheet(sheets, stacks.first[axis] + k - 1, u, v)
    if b_hi > 0.0 and k + 1 <= count:
        val = val + b_hi * evaluate_sheet(sheets, stacks.first[axis] + k, u, v)
    return val


# -- primitive kernels (fixtures) -------------------------------------------
@wp.kernel
def transition_kernel(s: wp.array(dtype=float), n: int, offset: int, out_h: wp.array(dtype=float)):
    i = wp.tid() + offset
    out_h[i] = compute_transition(s[i], n)


@wp.kernel
def csg_kernel(
    op: int,
    x: wp.array(dtype=float),
    y: wp.array(dtype=float),
    z: wp.array(dtype=float),
    a: float,
    offset: int,
    out_value: wp.array(dtype=float),
):
    """op 0: S_abs(x), 1: softMin(x, y), 2: softMax(x, y), 3: softMedian(x, y, z)."""
    i = wp.tid() + offset
    r = float(0.0)
    if op == 0:
        r = smooth_abs(x[i], a)
    elif op == 1:
        r = combine_min(x[i], y[i], a)
    elif op == 2:
        r = combine_max(x[i], y[i], a)
    else:
        r = combine_median(x[i], y[i], z[i], a)
    out_value[i] = r


@wp.kernel
def sheet_points_kernel(
    sheets: SheetSet,
    sheet: int,
    uv: wp.array(dtype=wp.vec2),
    offset: int,
    out_field: wp.array(dtype=float),
):
    i = wp.tid() + offset
    p = uv[i]
    out_field[i] = evaluate_sheet(sheets, sheet, p[0], p[1])


@wp.kernel
def stack_points_kernel(
    sheets: SheetSet,
    stacks: StackSet,
    axis: int,
    points: wp.array(dtype=wp.vec3),
    offset: int,
    out_field: wp.array(dtype=float),
):
    i = wp.tid() + offset
    out_field[i] = evaluate_stack(sheets, stacks, axis, points[i])


@wp.kernel
def psps_pairs_kernel(
    w: wp.array(dtype=float),
    m0: float,
    spacing: float,
    h: float,
    count: int,
    n: int,
    offset: int,
    out_knot: wp.array(dtype=wp.int32),
    out_weights: wp.array(dtype=wp.vec2),
):
    """Per w sample: knot k and the weights (B_k, B_{k+1}) = (H(-s), H(s))."""
    i = wp.tid() + offset
    k = locate_knot(w[i], m0, spacing, count)
    s = compute_knot_offset(w[i], k, m0, spacing, h)
    out_knot[i] = k
    out_weights[i] = wp.vec2(compute_transition(-s, n), compute_transition(s, n))


# -- the separable grid path ----------------------------------------------------
@wp.kernel
def sheet_planes_kernel(
    sheets: SheetSet,
    slot_sheet: wp.array(dtype=wp.int32),
    us: wp.array(dtype=float),
    vs: wp.array(dtype=float),
    vchunk: int,
    offset: int,
    out_planes: wp.array(dtype=float),
):
    """out_planes[slot, iu, iv] = F_{slot_sheet[slot]}(us[iu], vs[iv]); flat C order.

    One thread per (slot, iu, chunk of ``vchunk`` v samples): the edges of u's
    bin and their W_k(u) are found once per chunk, an edge with W_k(u) = 0
    skips the whole chunk.  Terms are summed in edge order per point, as in
    `evaluate_sheet`.  CPU: ``vchunk = len(vs)``; GPU: 1 (a thread per sample).
    """
    t = wp.tid() + offset
    nu = us.shape[0]
    nv = vs.shape[0]
    nchunk = (nv + vchunk - 1) // vchunk
    c = t % nchunk
    r = t // nchunk
    iu = r % nu
    slot = r // nu
    v0 = c * vchunk
    v1 = wp.min(nv, v0 + vchunk)
    base = (slot * nu + iu) * nv
    for iv in range(v0, v1):
        out_planes[base + iv] = 0.0
    u = us[iu]
    cell = u_bin(sheets, slot_sheet[slot], u)
    for i in range(sheets.bin_start[cell], sheets.bin_start[cell + 1]):
        e = sheets.bin_edges[i]
        ed = sheets.edges[e]
        w = edge_window(sheets, ed, u)
        if w == 0.0:
            continue
        c_e = sheets.edge_nrm[e]
        for iv in range(v0, v1):
            out_planes[base + iv] = out_planes[base + iv] + w * edge_height(
                sheets, ed, c_e, u, vs[iv]
            )


@wp.func
def edge_s(c: wp.vec2, ed: wp.vec4, u: float, v: float, inv_delta: float) -> float:
    """d_k(u, v) / delta, the argument `edge_height` gives H (the same float32 operations)."""
    d = c[0] * (ed[1] - v) + c[1] * (u - ed[0])
    return d * inv_delta


_FILL_SNIPPET = """
#if !defined(__CUDA_ARCH__)
    float* __restrict__ p = out.data + start;
    for (int i = 0; i < count; ++i)
        p[i] = value;
#endif
"""

_ADD_SNIPPET = """
#if !defined(__CUDA_ARCH__)
    float* __restrict__ p = out.data + start;
    for (int i = 0; i < count; ++i)
        p[i] = p[i] + value;
#endif
"""


@wp.func_native(_FILL_SNIPPET)
def fill_run(out: wp.array(dtype=float), start: int, count: int, value: float): ...


@wp.func_native(_ADD_SNIPPET)
def add_run(out: wp.array(dtype=float), start: int, count: int, value: float):
    """out[start + i] = out[start + i] + value, i < count (a float32 add each; CPU only)."""
    ...


@wp.kernel
def sheet_columns_kernel(
    sheets: SheetSet,
    slot_sheet: wp.array(dtype=wp.int32),
    us: wp.array(dtype=float),
    vs: wp.array(dtype=float),
    offset: int,
    out_planes: wp.array(dtype=float),
):
    """`sheet_planes_kernel`'s values (CPU layout: a thread per (slot, iu) column), H only
    where it is not constant.

    Along a column the edges of u's bin and their W_k(u) are fixed.  An edge's
    s(v) = d(v) / delta with d = nrm.x (y0 - v) + nrm.y (u - x0), nrm.x > 0, is
    non-increasing in v in float32 too (each operation rounds monotonically) and
    ``vs`` ascends, so the column splits into three runs found by bisection on
    that same float32 s: s >= 1, where H = 1 exactly and the term is W_k; the
    transition -1 < s < 1, evaluated as `sheet_planes_kernel` does; s <= -1,
    where H = 0 exactly and the term (+-0) leaves the sum as it is (it starts
    at +0 and never becomes -0).  Terms are added in edge order per sample, so
    every value is bit-identical to `sheet_planes_kernel`'s.  The constant
    runs (zeroing, + W_k) are native loops (`fill_run`, `add_run`): CPU only.
    """
    t = wp.tid() + offset
    nu = us.shape[0]
    nv = vs.shape[0]
    iu = t % nu
    slot = t // nu
    base = (slot * nu + iu) * nv
    fill_run(out_planes, base, nv, 0.0)
    u = us[iu]
    inv_delta = sheets.inv_delta
    cell = u_bin(sheets, slot_sheet[slot], u)
    for i in range(sheets.bin_start[cell], sheets.bin_start[cell + 1]):
        e = sheets.bin_edges[i]
        ed = sheets.edges[e]
        w = edge_window(sheets, ed, u)
        if w == 0.0:
            continue
        c_e = sheets.edge_nrm[e]
        lo = int(0)
        hi = int(nv)
        while lo < hi:  # first sample with s < 1
            mid = lo + (hi - lo) // 2
            if edge_s(c_e, ed, u, vs[mid], inv_delta) >= 1.0:
                lo = mid + 1
            else:
                hi = mid
        a = int(lo)
        hi = int(nv)
        while lo < hi:  # first sample with s <= -1
            mid = lo + (hi - lo) // 2
            if edge_s(c_e, ed, u, vs[mid], inv_delta) > -1.0:
                lo = mid + 1
            else:
                hi = mid
        add_run(out_planes, base, a, w)  # the run where H = 1: + W_k
        for iv in range(a, lo):
            out_planes[base + iv] = out_planes[base + iv] + w * compute_transition(
                edge_s(c_e, ed, u, vs[iv], inv_delta), sheets.n
            )


@wp.struct
class GridPlanes:
    """Planes of one block and the PSPS taps of every w sample (`plan.AxisPlan`).

    Axis a's planes: slot 0 its view, then the stack sheets the block's w
    samples use.  Per w sample, the slots of B_k's and B_{k+1}'s planes and the
    two weights; an absent term has slot 0 and weight 0.
    """

    planes_x: wp.array(dtype=float)  # (slots, ny, nz)
    planes_y: wp.array(dtype=float)  # (slots, nx, nz)
    planes_z: wp.array(dtype=float)  # (slots, nx, ny)
    slots_x: wp.array(dtype=wp.vec2i)  # (nx,)
    slots_y: wp.array(dtype=wp.vec2i)  # (ny,)
    slots_z: wp.array(dtype=wp.vec2i)  # (nz,)
    weights_x: wp.array(dtype=wp.vec2)  # (nx,) (B_k, B_{k+1})
    weights_y: wp.array(dtype=wp.vec2)
    weights_z: wp.array(dtype=wp.vec2)
    nx: int
    ny: int
    nz: int
    zchunk: int  # z samples per thread: nz on the CPU (a thread per row), 1 on CUDA


@wp.struct
class Parts:
    side: float
    front: float
    top: float
    fx: float
    fy: float
    fz: float


@wp.struct
class RowTaps:
    """What every voxel of one (i, j) row of a block shares, loaded once per row
    (the compiler cannot hoist loads past the output's stores)."""

    top: float
    at_x: int  # flat offset of (j, 0) in a (ny, nz) plane
    at_y: int  # of (i, 0) in a (nx, nz) plane
    at_z: int  # of (i, j) in a (nx, ny) plane
    x0: int  # offsets of B_k's and B_{k+1}'s x planes at (j, 0)
    x1: int
    y0: int
    y1: int
    bx: wp.vec2
    by: wp.vec2


@wp.func
def row_taps(gp: GridPlanes, i: int, j: int) -> RowTaps:
    r = RowTaps()
    r.at_x = j * gp.nz
    r.at_y = i * gp.nz
    r.at_z = i * gp.ny + j
    r.top = gp.planes_z[r.at_z]
    sx = gp.slots_x[i]
    sy = gp.slots_y[j]
    r.x0 = sx[0] * gp.ny * gp.nz + r.at_x
    r.x1 = sx[1] * gp.ny * gp.nz + r.at_x
    r.y0 = sy[0] * gp.nx * gp.nz + r.at_y
    r.y1 = sy[1] * gp.nx * gp.nz + r.at_y
    r.bx = gp.weights_x[i]
    r.by = gp.weights_y[j]
    return r


@wp.func
def voxel_parts(gp: GridPlanes, rt: RowTaps, l: int, stacks: bool) -> Parts:
    """The six intermediate values at voxel l of a row: views, B_k F_k + B_{k+1} F_{k+1}."""
    r = Parts()
    r.side = gp.planes_x[rt.at_x + l]
    r.front = gp.planes_y[rt.at_y + l]
    r.top = rt.top
    r.fx = float(0.0)
    r.fy = float(0.0)
    r.fz = float(0.0)
    if stacks:
        r.fx = rt.bx[0] * gp.planes_x[rt.x0 + l] + rt.bx[1] * gp.planes_x[rt.x1 + l]
        r.fy = rt.by[0] * gp.planes_y[rt.y0 + l] + rt.by[1] * gp.planes_y[rt.y1 + l]
        sz = gp.slots_z[l]
        bz = gp.weights_z[l]
        nxy = gp.nx * gp.ny
        z0 = gp.planes_z[sz[0] * nxy + rt.at_z]
        r.fz = bz[0] * z0 + bz[1] * gp.planes_z[sz[1] * nxy + rt.at_z]
    return r


@wp.func
def point_parts(sheets: SheetSet, stacks: StackSet, p: wp.vec3, with_stacks: bool) -> Parts:
    r = Parts()
    r.side = evaluate_sheet(sheets, 0, p[1], p[2])
    r.front = evaluate_sheet(sheets, 1, p[0], p[2])
    r.top = evaluate_sheet(sheets, 2, p[0], p[1])
    r.fx = float(0.0)
    r.fy = float(0.0)
    r.fz = float(0.0)
    if with_stacks:
        r.fx = evaluate_stack(sheets, stacks, 0, p)
        r.fy = evaluate_stack(sheets, stacks, 1, p)
        r.fz = evaluate_stack(sheets, stacks, 2, p)
    return r


# -- the CPU voxel rows as native C++ --------------------------------------------
# Warp's array accesses wrap negative indices (a select per access), which keeps
# clang from vectorizing a voxel loop written in Warp; this native function runs
# one (i, j) row of `grid_kernel` over raw pointers, its loop branch-free, so that
# clang vectorizes it.  Every voxel gets the float32 operations of `voxel_parts` +
# `combine`, in the same order (S_abs as a (x^2 (1 - x/3) + 1/3), x = |d| (1/a);
# softMin / softMax as 0.5 ((x + y) -+ S_abs)), and no contraction into FMA
# (the pragma; Warp's own code does not contract either): bit-identical results
# (tests/test_field_skip.py).  CPU only: under CUDA the body is empty (the CUDA
# path uses `grid_kernel`).
_ROW_SNIPPET = """
#if !defined(__CUDA_ARCH__)
{
#pragma clang fp contract(off)
    const float a = eps;
    const float inva = 1.0f / a;
    const float third = 1.0f / 3.0f;
    auto sabs = [&](float d) {
        const float ad = d < 0.0f ? -d : d;
        const float x = ad * inva;
        const float in = a * (x * x * (1.0f - x * third) + third);
        return ad < a ? in : ad;
    };
    auto smin = [&](float x, float y) { return 0.5f * (x + y - sabs(x - y)); };
    auto smax = [&](float x, float y) { return 0.5f * (x + y + sabs(x - y)); };
    const float* __restrict__ side = planes_x.data + at_x;
    const float* __restrict__ front = planes_y.data + at_y;
    const float* __restrict__ px0 = planes_x.data + x0;
    const float* __restrict__ px1 = planes_x.data + x1;
    const float* __restrict__ py0 = planes_y.data + y0;
    const float* __restrict__ py1 = planes_y.data + y1;
    const float* __restrict__ pz = planes_z.data + at_z;
    const int* __restrict__ sz = reinterpret_cast<const int*>(slots_z.data);
    const float* __restrict__ wz = reinterpret_cast<const float*>(weights_z.data);
    float* __restrict__ out = out_field.data + o0;
    float fzb[64];
    for (int c0 = 0; c0 < nz; c0 += 64) {
        const int cn = nz - c0 < 64 ? nz - c0 : 64;
        if (MODE != HULL) {
            for (int k = 0; k < cn; ++k) {
                const int l = c0 + k;
                const float z0 = pz[(long long)sz[2 * l] * nxy];
                const float t0 = wz[2 * l] * z0;
                const float t1 = wz[2 * l + 1] * pz[(long long)sz[2 * l + 1] * nxy];
                fzb[k] = t0 + t1;
            }
        }
        for (int k = 0; k < cn; ++k) {
            const int l = c0 + k;
            float v;
            if (MODE == HULL) {
                v = smin(smin(top, front[l]), side[l]);
            } else {
                const float ax0 = bx0 * px0[l], ax1 = bx1 * px1[l];
                const float fx = ax0 + ax1;
                const float ay0 = by0 * py0[l], ay1 = by1 * py1[l];
                const float fy = ay0 + ay1;
                const float fz = fzb[k];
                if (MODE == INTER) {
                    v = smin(smin(fx, fy), fz);
                } else {
                    const float proto = smin(smin(top, front[l]), side[l]);
                    const float med = smax(smin(fx, fy), smin(smax(fx, fy), fz));
                    v = smin(med, proto);
                }
            }
            out[l] = v;
        }
    }
}
#endif
"""


def _row_native(mode: int):
    """The native row function of one consensus mode (``MODE`` a compile-time constant)."""
    snippet = (
        f"    const int MODE = {int(mode)}, HULL = {MODE_HULL}, INTER = {MODE_INTERSECTION};\n"
        + _ROW_SNIPPET
    )

    def grid_row_native(
        planes_x: wp.array(dtype=float),
        planes_y: wp.array(dtype=float),
        planes_z: wp.array(dtype=float),
        slots_z: wp.array(dtype=wp.vec2i),
        weights_z: wp.array(dtype=wp.vec2),
        at_x: int,
        at_y: int,
        at_z: int,
        x0: int,
        x1: int,
        y0: int,
        y1: int,
        bx0: float,
        bx1: float,
        by0: float,
        by1: float,
        top: float,
        nxy: int,
        nz: int,
        o0: int,
        eps: float,
        out_field: wp.array(dtype=float),
    ): ...

    # one distinct native function per mode
    grid_row_native.__name__ = grid_row_native.__qualname__ = f"grid_row_native_{int(mode)}"
    return wp.func_native(snippet)(grid_row_native)


def make_mode_kernels(mode: int) -> dict:
    """The per-point, grid and parts kernels of one consensus mode (SPEC 7), ``mode`` static."""
    stacks = mode != MODE_HULL

    @wp.func
    def combine(r: Parts, eps: float) -> float:
        if wp.static(mode == MODE_INTERSECTION):
            return combine_min(combine_min(r.fx, r.fy, eps), r.fz, eps)
        proto = combine_min(combine_min(r.top, r.front, eps), r.side, eps)
        if wp.static(mode == MODE_HULL):
            return proto
        return combine_min(combine_median(r.fx, r.fy, r.fz, eps), proto, eps)

    @wp.kernel
    def points_kernel(
        sheets: SheetSet,
        stacks_: StackSet,
        q: wp.array(dtype=wp.vec3),
        offset: int,
        eps: float,
        out_field: wp.array(dtype=float),
    ):
        i = wp.tid() + offset
        out_field[i] = combine(point_parts(sheets, stacks_, q[i], wp.static(stacks)), eps)

    @wp.kernel
    def points_parts_kernel(
        sheets: SheetSet,
        stacks_: StackSet,
        q: wp.array(dtype=wp.vec3),
        offset: int,
        eps: float,
        out_parts: wp.array2d(dtype=float),
    ):
        """out_parts[:, 0..6] = side, front, top, x, y, z, field."""
        i = wp.tid() + offset
        r = point_parts(sheets, stacks_, q[i], True)
        out_parts[i, 0] = r.side
        out_parts[i, 1] = r.front
        out_parts[i, 2] = r.top
        out_parts[i, 3] = r.fx
        out_parts[i, 4] = r.fy
        out_parts[i, 5] = r.fz
        out_parts[i, 6] = combine(r, eps)

    @wp.kernel
    def grid_kernel(gp: GridPlanes, offset: int, eps: float, out_field: wp.array(dtype=float)):
        """The fused per-voxel blend + consensus of a block; writes only the final volume."""
        t = wp.tid() + offset
        nchunk = (gp.nz + gp.zchunk - 1) // gp.zchunk
        c = t % nchunk
        row = t // nchunk
        j = row % gp.ny
        i = row // gp.ny
        l0 = c * gp.zchunk
        rt = row_taps(gp, i, j)
        for l in range(l0, wp.min(gp.nz, l0 + gp.zchunk)):
            out_field[row * gp.nz + l] = combine(voxel_parts(gp, rt, l, wp.static(stacks)), eps)

    row_native = _row_native(mode)

    @wp.kernel
    def grid_rows_kernel(gp: GridPlanes, offset: int, eps: float, out_field: wp.array(dtype=float)):
        """`grid_kernel` on the CPU (a thread per row), the row in native code (above)."""
        row = wp.tid() + offset
        j = row % gp.ny
        i = row // gp.ny
        rt = row_taps(gp, i, j)
        row_native(
            gp.planes_x,
            gp.planes_y,
            gp.planes_z,
            gp.slots_z,
            gp.weights_z,
            rt.at_x,
            rt.at_y,
            rt.at_z,
            rt.x0,
            rt.x1,
            rt.y0,
            rt.y1,
            rt.bx[0],
            rt.bx[1],
            rt.by[0],
            rt.by[1],
            rt.top,
            gp.nx * gp.ny,
            gp.nz,
            row * gp.nz,
            eps,
            out_field,
        )

    @wp.kernel
    def grid_parts_kernel(
        gp: GridPlanes, offset: int, eps: float, out_parts: wp.array2d(dtype=float)
    ):
        """out_parts[0..6, voxel] = side, front, top, x, y, z, field (7 flat volumes)."""
        t = wp.tid() + offset
        nchunk = (gp.nz + gp.zchunk - 1) // gp.zchunk
        c = t % nchunk
        row = t // nchunk
        j = row % gp.ny
        i = row // gp.ny
        l0 = c * gp.zchunk
        rt = row_taps(gp, i, j)
        for l in range(l0, wp.min(gp.nz, l0 + gp.zchunk)):
            r = voxel_parts(gp, rt, l, True)
            v = row * gp.nz + l
            out_parts[0, v] = r.side
            out_parts[1, v] = r.front
            out_parts[2, v] = r.top
            out_parts[3, v] = r.fx
            out_parts[4, v] = r.fy
            out_parts[5, v] = r.fz
            out_parts[6, v] = combine(r, eps)

    @wp.kernel
    def grid_direct_kernel(
        sheets: SheetSet,
        stacks_: StackSet,
        xs: wp.array(dtype=float),
        ys: wp.array(dtype=float),
        zs: wp.array(dtype=float),
        offset: int,
        eps: float,
        out_field: wp.array(dtype=float),
    ):
        """The field fused per voxel, without planes."""
        t = wp.tid() + offset
        nz = zs.shape[0]
        ny = ys.shape[0]
        l = t % nz
        r = t // nz
        p = wp.vec3(xs[r // ny], ys[r % ny], zs[l])
        out_field[t] = combine(point_parts(sheets, stacks_, p, wp.static(stacks)), eps)

    return {
        "points": points_kernel,
        "points_parts": points_parts_kernel,
        "grid": grid_kernel,
        "grid_rows": grid_rows_kernel,
        "grid_parts": grid_parts_kernel,
        "grid_direct": grid_direct_kernel,
    }


#: consensus code -> that mode's kernels
MODE_KERNELS = {code: make_mode_kernels(code) for code in (MODE_HULL, MODE_INTERSECTION, MODE_VOTE)}
