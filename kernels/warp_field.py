"""Warp kernels of the NeuSOGA fields (SPEC sections 1-4 and 7), float32.

Importing this module imports Warp; only `neusoga_warp.backends.warp_backend`
does, and only when a `WarpBackend` is constructed.

Layout (one module, so one compile for every kernel):

* ``@wp.func`` helpers, verb phrases: ``compute_transition`` (H of SPEC 1,
  runtime ``n``), ``evaluate_sheet`` (SPEC 2 over the packed u-bin CSR edge
  lists of `neusoga_warp.packed`), ``locate_knot`` / ``compute_knot_offset``
  (the at-most-two non-zero PSPS basis functions of SPEC 4 by index
  arithmetic), ``evaluate_stack``, CSG (SPEC 3) and ``combine_consensus``
  (SPEC 7).
* per-point kernels (arbitrary points) and primitive kernels the fixtures
  test one stage at a time;
* the separable grid path: ``sheet_planes_kernel`` evaluates each needed
  sheet once per (u, v) column of a block, ``psps_pairs_kernel`` the
  (knot index, weight) pair of every w sample, and ``consensus_grid_kernel``
  blends and combines them per voxel, writing only the final volume;
* ``field_grid_direct_kernel``: the same field fused per voxel without
  planes (used to prove the separable path, and for tiny blocks).

Every kernel takes a flat ``offset`` so a host can split one launch into
disjoint index ranges (Warp's CPU backend runs one launch on one thread).
Arrays are 1D and flat (C order); outputs come last with an ``out_`` prefix.
"""

# Warp needs ``float(0.0)`` / ``int(0)`` to declare a variable that a loop or a
# branch reassigns (a bare literal is a compile-time constant in a kernel).
# ruff: noqa: UP018, RUF046

from __future__ import annotations

import warp as wp

# No autodiff here: skipping the adjoint code roughly halves compile time.
wp.set_module_options({"enable_backward": False})

MODE_HULL = wp.constant(0)
MODE_INTERSECTION = wp.constant(1)
MODE_VOTE = wp.constant(2)


@wp.struct
class SheetSet:
    """Packed sheets (`neusoga_warp.packed.PackedModel`), read-only on the device."""

    edges: wp.array(dtype=wp.vec4)  # (E,) x0, y0, x1, y1
    edge_scale: wp.array(dtype=float)  # (E,) sign(dx) / (|edge| * delta)
    bin_start: wp.array(dtype=wp.int32)  # (S * nbins + 1,)
    bin_edges: wp.array(dtype=wp.int32)  # (B,) global edge indices
    nbins: int
    bin_lo: float
    bin_width: float
    inv_delta: float
    n: int


@wp.struct
class StackSet:
    """The three PSPS stacks: global sheet index of slice 1, K, m_0, Delta, h per axis."""

    first: wp.vec3i
    count: wp.vec3i
    m0: wp.vec3
    spacing: wp.vec3
    h: wp.vec3


# -- SPEC 1: transition -------------------------------------------------------
@wp.func
def compute_transition(s: float, n: int) -> float:
    """H(s, n): Irwin-Hall CDF at t = n (s + 1) / 2 on the short half t' = min(t, n - t)."""
    fn = float(n)
    t = fn * (s + 1.0) * 0.5
    if t <= 0.0:
        return 0.0
    if t >= fn:
        return 1.0
    lower = t <= 0.5 * fn
    tp = t
    if not lower:
        tp = fn - t
    # FF(t', n) = 1/n! sum_{k < t'} (-1)^k C(n, k) (t' - k)^n, at most n/2 + 1 terms
    acc = float(0.0)
    coef = float(1.0)  # (-1)^k C(n, k)
    k = int(0)
    while float(k) < tp:
        x = tp - float(k)
        p = x
        for _j in range(n - 1):
            p = p * x
        acc = acc + coef * p
        coef = -coef * float(n - k) / float(k + 1)
        k = k + 1
    fact = float(1.0)
    for j in range(2, n + 1):
        fact = fact * float(j)
    val = acc / fact
    if lower:
        return val
    return 1.0 - val


# -- SPEC 3: CSG -------------------------------------------------------------
@wp.func
def smooth_abs(d: float, a: float) -> float:
    """S_abs(d, a): d^2/a - |d|^3/(3 a^2) + a/3 for |d| < a, else |d|; branch free.

    Written a (x^2 (1 - x/3) + 1/3) with x = |d| / a (no division per call; equal to
    |d| at x = 1, so the select is continuous).
    """
    ad = wp.abs(d)
    x = ad * (1.0 / a)  # 1/a is loop invariant: hoisted out of voxel loops
    return wp.where(ad < a, a * (x * x * (1.0 - x * (1.0 / 3.0)) + 1.0 / 3.0), ad)


@wp.func
def combine_min(x: float, y: float, a: float) -> float:
    return (x + y - smooth_abs(x - y, a)) * 0.5


@wp.func
def combine_max(x: float, y: float, a: float) -> float:
    return (x + y + smooth_abs(x - y, a)) * 0.5


@wp.func
def combine_median(x: float, y: float, z: float, a: float) -> float:
    return combine_max(combine_min(x, y, a), combine_min(combine_max(x, y, a), z, a), a)


@wp.func
def combine_consensus(
    side: float, front: float, top: float, fx: float, fy: float, fz: float, mode: int, eps: float
) -> float:
    """SPEC 7: hull | intersection | vote."""
    if mode == MODE_INTERSECTION:
        return combine_min(combine_min(fx, fy, eps), fz, eps)
    proto = combine_min(combine_min(top, front, eps), side, eps)
    if mode == MODE_HULL:
        return proto
    return combine_min(combine_median(fx, fy, fz, eps), proto, eps)


# -- SPEC 2: one sheet --------------------------------------------------------
@wp.func
def evaluate_sheet(sheets: SheetSet, sheet: int, u: float, v: float) -> float:
    """F(u, v) of one packed sheet: visits only the edges listed in u's bin."""
    b = int(wp.floor((u - sheets.bin_lo) / sheets.bin_width))
    b = wp.clamp(b, 0, sheets.nbins - 1)
    cell = sheet * sheets.nbins + b
    acc = float(0.0)
    for i in range(sheets.bin_start[cell], sheets.bin_start[cell + 1]):
        e = sheets.bin_edges[i]
        ed = sheets.edges[e]
        dx = ed[2] - ed[0]
        if dx == 0.0:
            continue
        w = compute_transition((u - ed[2]) * sheets.inv_delta, sheets.n) - compute_transition(
            (u - ed[0]) * sheets.inv_delta, sheets.n
        )
        if w == 0.0:
            continue
        dy = ed[3] - ed[1]
        # stable signed distance below the edge line, already divided by delta
        sd = (dx * (ed[1] - v) + dy * (u - ed[0])) * sheets.edge_scale[e]
        acc = acc + w * compute_transition(sd, sheets.n)
    return acc


# -- SPEC 4: PSPS --------------------------------------------------------------
@wp.func
def locate_knot(w: float, m0: float, spacing: float, count: int) -> int:
    """Nearest knot k in 0..K: the non-zero basis functions are B_k and B_{k+1}."""
    k = int(wp.round((w - m0) / spacing))
    return wp.clamp(k, 0, count)


@wp.func
def compute_knot_offset(w: float, k: int, m0: float, spacing: float, h: float) -> float:
    """s = (w - m_k) / h: B_{k+1} = H(s), B_k = 1 - H(s) = H(-s)."""
    mk = m0 + float(k) * spacing
    return (w - mk) / h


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
    """F_a(p) = (1 - g) F_k + g F_{k+1}, caps 0 and K+1 empty."""
    w = p[axis]
    count = stacks.count[axis]
    k = locate_knot(w, stacks.m0[axis], stacks.spacing[axis], count)
    s = compute_knot_offset(w, k, stacks.m0[axis], stacks.spacing[axis], stacks.h[axis])
    # H(-s), not 1 - H(s): no cancellation, so a tiny weight stays non-zero (exact support)
    b_lo = compute_transition(-s, sheets.n)
    b_hi = compute_transition(s, sheets.n)
    u = plane_u(p, axis)
    v = plane_v(p, axis)
    val = float(0.0)
    if b_lo > 0.0 and k >= 1:
        val = val + b_lo * evaluate_sheet(sheets, stacks.first[axis] + k - 1, u, v)
    if b_hi > 0.0 and k + 1 <= count:
        val = val + b_hi * evaluate_sheet(sheets, stacks.first[axis] + k, u, v)
    return val


@wp.func
def evaluate_field(sheets: SheetSet, stacks: StackSet, p: wp.vec3, mode: int, eps: float) -> float:
    side = evaluate_sheet(sheets, 0, p[1], p[2])
    front = evaluate_sheet(sheets, 1, p[0], p[2])
    top = evaluate_sheet(sheets, 2, p[0], p[1])
    fx = float(0.0)
    fy = float(0.0)
    fz = float(0.0)
    if mode != MODE_HULL:
        fx = evaluate_stack(sheets, stacks, 0, p)
        fy = evaluate_stack(sheets, stacks, 1, p)
        fz = evaluate_stack(sheets, stacks, 2, p)
    return combine_consensus(side, front, top, fx, fy, fz, mode, eps)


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
def psps_support_kernel(
    w: wp.array(dtype=float),
    m0: float,
    spacing: float,
    h: float,
    count: int,
    n: int,
    offset: int,
    out_support: wp.array(dtype=wp.vec2i),
):
    """Indices (0..K+1) of the non-zero B_i, ascending, -1 padded."""
    i = wp.tid() + offset
    k = locate_knot(w[i], m0, spacing, count)
    s = compute_knot_offset(w[i], k, m0, spacing, h)
    b_lo = compute_transition(-s, n)
    b_hi = compute_transition(s, n)
    lo = int(-1)
    hi = int(-1)
    if b_lo > 0.0:
        lo = k
        if b_hi > 0.0:
            hi = k + 1
    elif b_hi > 0.0:
        lo = k + 1
    out_support[i] = wp.vec2i(lo, hi)


# -- model kernels: arbitrary points -------------------------------------------
@wp.kernel
def field_points_kernel(
    sheets: SheetSet,
    stacks: StackSet,
    q: wp.array(dtype=wp.vec3),
    offset: int,
    mode: int,
    eps: float,
    out_field: wp.array(dtype=float),
):
    i = wp.tid() + offset
    out_field[i] = evaluate_field(sheets, stacks, q[i], mode, eps)


@wp.kernel
def parts_points_kernel(
    sheets: SheetSet,
    stacks: StackSet,
    q: wp.array(dtype=wp.vec3),
    offset: int,
    mode: int,
    eps: float,
    out_parts: wp.array2d(dtype=float),
):
    """out_parts[:, 0..6] = side, front, top, x, y, z, field."""
    i = wp.tid() + offset
    p = q[i]
    side = evaluate_sheet(sheets, 0, p[1], p[2])
    front = evaluate_sheet(sheets, 1, p[0], p[2])
    top = evaluate_sheet(sheets, 2, p[0], p[1])
    fx = evaluate_stack(sheets, stacks, 0, p)
    fy = evaluate_stack(sheets, stacks, 1, p)
    fz = evaluate_stack(sheets, stacks, 2, p)
    out_parts[i, 0] = side
    out_parts[i, 1] = front
    out_parts[i, 2] = top
    out_parts[i, 3] = fx
    out_parts[i, 4] = fy
    out_parts[i, 5] = fz
    out_parts[i, 6] = combine_consensus(side, front, top, fx, fy, fz, mode, eps)


# -- model kernels: regular grids, separable ------------------------------------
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
    """out_planes[slot, iu, iv] = F_{slot_sheet[slot]}(us[iu], vs[iv]) (-1: zeros); flat C order.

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
    s = slot_sheet[slot]
    if s >= 0:
        u = us[iu]
        b = int(wp.floor((u - sheets.bin_lo) / sheets.bin_width))
        b = wp.clamp(b, 0, sheets.nbins - 1)
        cell = s * sheets.nbins + b
        for i in range(sheets.bin_start[cell], sheets.bin_start[cell + 1]):
            e = sheets.bin_edges[i]
            ed = sheets.edges[e]
            dx = ed[2] - ed[0]
            if dx == 0.0:
                continue
            w = compute_transition((u - ed[2]) * sheets.inv_delta, sheets.n) - compute_transition(
                (u - ed[0]) * sheets.inv_delta, sheets.n
            )
            if w == 0.0:
                continue
            dy = ed[3] - ed[1]
            scale = sheets.edge_scale[e]
            for iv in range(v0, v1):
                sd = (dx * (ed[1] - vs[iv]) + dy * (u - ed[0])) * scale
                out_planes[base + iv] = out_planes[base + iv] + w * compute_transition(sd, sheets.n)


@wp.struct
class GridPlanes:
    """Planes of one block and the PSPS taps of every w sample.

    Axis a's planes: slot 0 its view, slot 1 zeros (caps, empty or unused
    sheets), then the stack sheets the block's w samples use.  A tap is the
    flat offset (slot * plane size) of B_k's and B_{k+1}'s plane, with the two
    weights; an absent term points at the zero plane.
    """

    planes_x: wp.array(dtype=float)  # (slots, ny, nz)
    planes_y: wp.array(dtype=float)  # (slots, nx, nz)
    planes_z: wp.array(dtype=float)  # (slots, nx, ny)
    taps_x: wp.array(dtype=wp.vec2i)  # (nx,)
    taps_y: wp.array(dtype=wp.vec2i)  # (ny,)
    taps_z: wp.array(dtype=wp.vec2i)  # (nz,)
    weights_x: wp.array(dtype=wp.vec2)  # (nx,) (B_k, B_{k+1})
    weights_y: wp.array(dtype=wp.vec2)
    weights_z: wp.array(dtype=wp.vec2)
    nx: int
    ny: int
    nz: int
    zchunk: int  # z samples per thread: nz on the CPU (a thread per row), 1 on CUDA


@wp.func
def blend_taps(planes: wp.array(dtype=float), tap: wp.vec2i, b: wp.vec2, at: int) -> float:
    return b[0] * planes[tap[0] + at] + b[1] * planes[tap[1] + at]


@wp.kernel
def consensus_grid_kernel(
    gp: GridPlanes, offset: int, mode: int, eps: float, out_field: wp.array(dtype=float)
):
    """The fused per-voxel blend + consensus of a block; writes only the final volume."""
    t = wp.tid() + offset
    nchunk = (gp.nz + gp.zchunk - 1) // gp.zchunk
    c = t % nchunk
    row = t // nchunk
    j = row % gp.ny
    i = row // gp.ny
    l0 = c * gp.zchunk
    l1 = wp.min(gp.nz, l0 + gp.zchunk)
    at_x = j * gp.nz
    at_y = i * gp.nz
    at_z = i * gp.ny + j
    top = gp.planes_z[at_z]
    tx = gp.taps_x[i]
    bx = gp.weights_x[i]
    ty = gp.taps_y[j]
    by = gp.weights_y[j]
    out_row = row * gp.nz
    for l in range(l0, l1):
        side = gp.planes_x[at_x + l]
        front = gp.planes_y[at_y + l]
        fx = float(0.0)
        fy = float(0.0)
        fz = float(0.0)
        if mode != MODE_HULL:
            fx = blend_taps(gp.planes_x, tx, bx, at_x + l)
            fy = blend_taps(gp.planes_y, ty, by, at_y + l)
            fz = blend_taps(gp.planes_z, gp.taps_z[l], gp.weights_z[l], at_z)
        out_field[out_row + l] = combine_consensus(side, front, top, fx, fy, fz, mode, eps)


@wp.kernel
def parts_grid_kernel(
    gp: GridPlanes, offset: int, mode: int, eps: float, out_parts: wp.array2d(dtype=float)
):
    """out_parts[0..6, voxel] = side, front, top, x, y, z, field (7 flat volumes)."""
    t = wp.tid() + offset
    nchunk = (gp.nz + gp.zchunk - 1) // gp.zchunk
    c = t % nchunk
    row = t // nchunk
    j = row % gp.ny
    i = row // gp.ny
    l0 = c * gp.zchunk
    l1 = wp.min(gp.nz, l0 + gp.zchunk)
    at_x = j * gp.nz
    at_y = i * gp.nz
    at_z = i * gp.ny + j
    top = gp.planes_z[at_z]
    for l in range(l0, l1):
        side = gp.planes_x[at_x + l]
        front = gp.planes_y[at_y + l]
        fx = blend_taps(gp.planes_x, gp.taps_x[i], gp.weights_x[i], at_x + l)
        fy = blend_taps(gp.planes_y, gp.taps_y[j], gp.weights_y[j], at_y + l)
        fz = blend_taps(gp.planes_z, gp.taps_z[l], gp.weights_z[l], at_z)
        v = row * gp.nz + l
        out_parts[0, v] = side
        out_parts[1, v] = front
        out_parts[2, v] = top
        out_parts[3, v] = fx
        out_parts[4, v] = fy
        out_parts[5, v] = fz
        out_parts[6, v] = combine_consensus(side, front, top, fx, fy, fz, mode, eps)


# -- model kernel: regular grid, fused per voxel (no planes) --------------------
@wp.kernel
def field_grid_direct_kernel(
    sheets: SheetSet,
    stacks: StackSet,
    xs: wp.array(dtype=float),
    ys: wp.array(dtype=float),
    zs: wp.array(dtype=float),
    offset: int,
    mode: int,
    eps: float,
    out_field: wp.array(dtype=float),
):
    t = wp.tid() + offset
    nz = zs.shape[0]
    ny = ys.shape[0]
    l = t % nz
    r = t // nz
    j = r % ny
    i = r // ny
    p = wp.vec3(xs[i], ys[j], zs[l])
    out_field[t] = evaluate_field(sheets, stacks, p, mode, eps)
