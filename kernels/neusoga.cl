/* neusoga.cl -- NeuSOGA fields in OpenCL C 1.2, float32 (SPEC.md sections 1-7).
 *
 * Host wrapper: neusoga_warp/backends/opencl_backend.py; every host-side
 * array is made by the shared planner neusoga_warp/backends/plan.py (edges,
 * u-bin CSR lists, slot tables), including the per-edge `edge_nrm` =
 * (|dx|, sign(dx) dy) / |p1 - p0| (float64 on the host), so that the signed
 * distance below an edge's line is
 *
 *     d = sign(dx) (dx (y0 - v) + dy (u - x0)) / sqrt(dx^2 + dy^2)
 *       = edge_nrm.x * (y0 - v) + edge_nrm.y * (u - x0)
 *
 * (no division by dx, so steep edges stay accurate; SPEC 2's m form is
 * algebraically the same).
 *
 * Layout of the kernels (device helpers first, then kernels by stage):
 *   H()                transition function, closed-form Irwin-Hall sum (SPEC 1)
 *   sheet_eval()       implicit spline of one sheet at (u, v) (SPEC 2)
 *   psps_pair()        the <= 2 non-zero PSPS basis functions (SPEC 4)
 *   stack_eval()       PSPS stack at a 3D point
 *   s_abs/soft_*       CSG (SPEC 3), consensus() (SPEC 7)
 *   k_transition, k_csg, k_sheet_points, k_psps_pairs, k_stack_points,
 *   k_model_points     per-point paths (arbitrary points)
 *   k_sheet_plane      grid path 1: every needed sheet once per (u, v) column
 *   k_grid_voxels      grid path 2: per-voxel PSPS blend + consensus (fused)
 *   k_sheet_columns, k_consensus_table, k_grid_voxels8s
 *                      the same two steps skipping constant work (CPU devices;
 *                      bit-identical to the two above)
 *
 * The float32 sequences are those of kernels/warp_field.py (H from the one
 * table IH_COEF = plan.H_COEF, which the host prepends to this source as
 * exact hex literals with NEU_MAX_ORDER; S_abs as a (x^2 (1 - x/3) + 1/3);
 * knots by floor(x + 0.5)); consensus modes are compile-time constants of
 * separate kernels (k_model_points_<mode>, k_grid_voxels*_<mode>).
 *
 * Conventions: outputs last with an out_ prefix; global id 0 is the fastest
 * varying (contiguous) array index, so work-items of one work-group touch
 * consecutive memory.  Grid kernels take padded global sizes and guard.
 */

/* PoCL (3.0) marks its built-ins (fmin, clamp, floor, round, ...) and, at
 * its default settings, user helpers as not inlinable: every call stays a
 * call and blocks vectorization of the work-item loop.  So the helpers are
 * forced inline and the few built-ins needed are spelled out below. */
#define NEU_INLINE inline __attribute__((always_inline))

/* No a * b + c -> fma contraction: Warp's CPU code does not contract, and
 * with it off the two kernel languages give bit-identical primitives
 * (H, CSG, sheets, stacks on tests/test_primitives_large.py's inputs). */
#ifndef NEU_ALLOW_CONTRACT /* experiments: build_options=("-DNEU_ALLOW_CONTRACT",) */
#pragma OPENCL FP_CONTRACT OFF
#endif

/* Type-generic (float or float8) min / max / abs: vector ternaries select
 * per component. */
#define NEU_MIN(a, b) ((a) < (b) ? (a) : (b))
#define NEU_MAX(a, b) ((a) > (b) ? (a) : (b))
#define NEU_ABS(x) ((x) < 0.0f ? -(x) : (x))

NEU_INLINE int neu_clampi(int x, int lo, int hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* floor(x) as an int, for |x| < 2^31 (bin and knot indices). */
NEU_INLINE int neu_floor_int(float x)
{
    const int i = (int)x; /* truncates toward zero */
    return ((float)i > x) ? i - 1 : i;
}

/* H(s, n) = FF(n (s + 1) / 2, n), FF the Irwin-Hall CDF (SPEC 1).
 * Evaluated on the lower half t' = min(t, n - t) <= n/2 and mirrored, so the
 * alternating sum has at most n/2 + 1 terms of size <= (n/2)^n / n!.
 * Branch-free in s (trip counts depend on n only).  Defined for T = float
 * (H) and T = float8 (H8, 8 lanes of the explicitly vectorized grid kernels;
 * the same operations lane by lane). */
#define NEU_DEFINE_H(T, NAME)                                                  \
    NEU_INLINE T NAME(T s, int n)                                              \
    {                                                                          \
        const float fn = (float)n;                                             \
        const T t = NEU_MIN(NEU_MAX(0.5f * fn * (s + 1.0f), (T)(0.0f)), (T)(fn)); \
        const T tp = NEU_MIN(t, fn - t);                                       \
        T val = (T)(0.0f);                                                     \
        for (int k = 0; k <= (n >> 1); ++k) {                                  \
            const T x = NEU_MAX(tp - (float)k, (T)(0.0f));                     \
            T p = x;                                                           \
            for (int j = 1; j < n; ++j)                                        \
                p *= x;                                                        \
            val += IH_COEF[n][k] * p;                                          \
        }                                                                      \
        return (t <= 0.5f * fn) ? val : 1.0f - val;                            \
    }

NEU_DEFINE_H(float, H)
NEU_DEFINE_H(float8, H8)

/* ---- sheets (SPEC 2) ---------------------------------------------------- */

/* The packed arrays of a set of sheets, as they are passed to every kernel. */
#define SHEET_PARAMS                                                            \
    __global const float4 *edges, __global const float2 *edge_nrm,              \
        __global const int *bin_start, __global const int *bin_edges,           \
        const int nbins, const float bin_lo, const float bin_width
#define SHEET_ARGS edges, edge_nrm, bin_start, bin_edges, nbins, bin_lo, bin_width

NEU_INLINE int u_bin(float u, int nbins, float bin_lo, float bin_width)
{
    return neu_clampi(neu_floor_int((u - bin_lo) / bin_width), 0, nbins - 1);
}

/* F(u, v) = sum_k W_k(u) H(d_k / delta, n) over the edges of u's bin only:
 * every other edge has W_k(u) = 0 exactly (packed.py bins by the edge's
 * u-span widened by delta).  sheet_eval8: 8 points sharing u (one bin, one
 * edge loop, W_k computed once), v a float8. */
#define NEU_DEFINE_SHEET_EVAL(T, NAME, HT)                                     \
    NEU_INLINE T NAME(SHEET_PARAMS, int sheet, float u, T v, float inv_delta, int n) \
    {                                                                          \
        const int b = sheet * nbins + u_bin(u, nbins, bin_lo, bin_width);     \
        const int j1 = bin_start[b + 1];                                       \
        T acc = (T)(0.0f);                                                     \
        for (int j = bin_start[b]; j < j1; ++j) {                              \
            const int e = bin_edges[j];                                        \
            const float4 p = edges[e]; /* x0, y0, x1, y1 */                    \
            const float W = H((u - p.z) * inv_delta, n) - H((u - p.x) * inv_delta, n); \
            if (W == 0.0f)                                                     \
                continue;                                                      \
            const float2 c = edge_nrm[e];                                      \
            const T d = c.x * (p.y - v) + c.y * (u - p.x);                     \
            acc += W * HT(d * inv_delta, n);                                   \
        }                                                                      \
        return acc;                                                            \
    }

NEU_DEFINE_SHEET_EVAL(float, sheet_eval, H)
NEU_DEFINE_SHEET_EVAL(float8, sheet_eval8, H8)

/* ---- PSPS (SPEC 4) ------------------------------------------------------ */

/* The at most two non-zero basis functions at w: indices k and k + 1 with
 * weights B_k = 1 - G_k = H(-s) and B_{k+1} = G_k = H(s), s = (w - m_k) / h,
 * k = clamp(round((w - m_0) / Delta), 0, K) (the nearest knot; a tie is a
 * slice position, where both choices give the same weights).  H(-s), not 1 - H(s),
 * keeps a tiny weight tiny (not rounded to 0), so the support is exact. */
NEU_INLINE int psps_pair(float w, int K, float m0, float spacing, float h, int n, float2 *wt)
{
    const int k = neu_clampi(neu_floor_int((w - m0) / spacing + 0.5f), 0, K);
    const float s = (w - (m0 + (float)k * spacing)) / h;
    *wt = (float2)(H(-s, n), H(s, n));
    return k;
}

/* F_a at a 3D point; sheet i (1..K) of the stack is global sheet first + i - 1;
 * n the sheets' order of H, pn the PSPS basis's (Params.psps_n). */
NEU_INLINE float stack_eval(SHEET_PARAMS, int first, int K, float m0, float spacing, float h,
                        float w, float u, float v, float inv_delta, int n, int pn)
{
    float2 wt;
    const int k = psps_pair(w, K, m0, spacing, h, pn, &wt);
    float acc = 0.0f;
    if (wt.x > 0.0f && k >= 1)
        acc += wt.x * sheet_eval(SHEET_ARGS, first + k - 1, u, v, inv_delta, n);
    if (wt.y > 0.0f && k + 1 <= K)
        acc += wt.y * sheet_eval(SHEET_ARGS, first + k, u, v, inv_delta, n);
    return acc;
}

/* ---- CSG and consensus (SPEC 3, 7) -------------------------------------- */

#define MODE_HULL 0
#define MODE_INTERSECTION 1
#define MODE_VOTE 2

/* For T = float (no suffix) and T = float8 (suffix 8). */
#define NEU_DEFINE_CSG(T, SFX)                                                 \
    NEU_INLINE T s_abs##SFX(T d, float a)                                      \
    {                                                                          \
        const T ad = NEU_ABS(d);                                               \
        const T x = ad * (1.0f / a);                                           \
        const T in = a * (x * x * (1.0f - x * (1.0f / 3.0f)) + 1.0f / 3.0f);   \
        return (ad < a) ? in : ad;                                             \
    }                                                                          \
    NEU_INLINE T soft_min##SFX(T A, T B, float a)                              \
    {                                                                          \
        return 0.5f * (A + B - s_abs##SFX(A - B, a));                          \
    }                                                                          \
    NEU_INLINE T soft_max##SFX(T A, T B, float a)                              \
    {                                                                          \
        return 0.5f * (A + B + s_abs##SFX(A - B, a));                          \
    }                                                                          \
    NEU_INLINE T soft_median##SFX(T A, T B, T C, float a)                      \
    {                                                                          \
        return soft_max##SFX(soft_min##SFX(A, B, a),                           \
                             soft_min##SFX(soft_max##SFX(A, B, a), C, a), a);  \
    }                                                                          \
    NEU_INLINE T consensus##SFX(T side, T front, T top, T fx, T fy, T fz, int mode, \
                                float eps)                                     \
    {                                                                          \
        if (mode == MODE_INTERSECTION)                                         \
            return soft_min##SFX(soft_min##SFX(fx, fy, eps), fz, eps);         \
        const T proto = soft_min##SFX(soft_min##SFX(top, front, eps), side, eps); \
        if (mode == MODE_HULL)                                                 \
            return proto;                                                      \
        return soft_min##SFX(soft_median##SFX(fx, fy, fz, eps), proto, eps);   \
    }

NEU_DEFINE_CSG(float, )
NEU_DEFINE_CSG(float8, 8)

/* ---- per-point kernels -------------------------------------------------- */

__kernel void k_transition(__global const float *s, const int count, const int n,
                           __global float *out_h)
{
    const int i = get_global_id(0);
    if (i < count)
        out_h[i] = H(s[i], n);
}

/* op 0: s_abs(A, a)  1: softMin(A, B)  2: softMax(A, B)  3: softMedian(A, B, C) */
__kernel void k_csg(__global const float *A, __global const float *B, __global const float *C,
                    const int count, const float a, const int op, __global float *out_f)
{
    const int i = get_global_id(0);
    if (i >= count)
        return;
    float r;
    if (op == 0)
        r = s_abs(A[i], a);
    else if (op == 1)
        r = soft_min(A[i], B[i], a);
    else if (op == 2)
        r = soft_max(A[i], B[i], a);
    else
        r = soft_median(A[i], B[i], C[i], a);
    out_f[i] = r;
}

__kernel void k_sheet_points(SHEET_PARAMS, const int sheet, __global const float2 *uv,
                             const int count, const float inv_delta, const int n,
                             __global float *out_f)
{
    const int i = get_global_id(0);
    if (i < count)
        out_f[i] = sheet_eval(SHEET_ARGS, sheet, uv[i].x, uv[i].y, inv_delta, n);
}

/* Per w: the lower index k (0..K) and the weights (B_k, B_{k+1}). */
__kernel void k_psps_pairs(__global const float *w, const int count, const int K,
                           const float m0, const float spacing, const float h, const int n,
                           __global int *out_k, __global float2 *out_w)
{
    const int i = get_global_id(0);
    if (i >= count)
        return;
    float2 wt;
    out_k[i] = psps_pair(w[i], K, m0, spacing, h, n, &wt);
    out_w[i] = wt;
}

/* One stack at (count, 3) points; (ua, va) the plane axes of `axis` (SPEC 5). */
__kernel void k_stack_points(SHEET_PARAMS, const int first, const int K, const float m0,
                             const float spacing, const float h, const int axis,
                             __global const float *pts, const int count, const float inv_delta,
                             const int n, const int pn, __global float *out_f)
{
    const int i = get_global_id(0);
    if (i >= count)
        return;
    const float x = pts[3 * i], y = pts[3 * i + 1], z = pts[3 * i + 2];
    const float w = axis == 0 ? x : (axis == 1 ? y : z);
    const float u = axis == 0 ? y : x;
    const float v = axis == 2 ? y : z;
    out_f[i] = stack_eval(SHEET_ARGS, first, K, m0, spacing, h, w, u, v, inv_delta, n, pn);
}

/* The whole model at (count, 3) normalized points.
 * stack_i = [first_x, first_y, first_z, K_x, K_y, K_z, psps_n]
 * stack_f = [m0_x, m0_y, m0_z, Delta_x, Delta_y, Delta_z, h_x, h_y, h_z]
 * PARTS: out_parts[j * count + i], j = side, front, top, x, y, z.
 * MODE and PARTS are compile-time constants of each k_model_points_* kernel. */
NEU_INLINE void model_point(SHEET_PARAMS, __global const int *stack_i,
                            __global const float *stack_f, __global const float *pts,
                            const int count, const float inv_delta, const int n,
                            const float eps, const int mode, const int parts,
                            __global float *out_f, __global float *out_parts)
{
    const int i = get_global_id(0);
    if (i >= count)
        return;
    const float x = pts[3 * i], y = pts[3 * i + 1], z = pts[3 * i + 2];
    const float side = sheet_eval(SHEET_ARGS, 0, y, z, inv_delta, n);
    const float front = sheet_eval(SHEET_ARGS, 1, x, z, inv_delta, n);
    const float top = sheet_eval(SHEET_ARGS, 2, x, y, inv_delta, n);
    float fx = 0.0f, fy = 0.0f, fz = 0.0f;
    if (parts || mode != MODE_HULL) {
        fx = stack_eval(SHEET_ARGS, stack_i[0], stack_i[3], stack_f[0], stack_f[3], stack_f[6],
                        x, y, z, inv_delta, n, stack_i[6]);
        fy = stack_eval(SHEET_ARGS, stack_i[1], stack_i[4], stack_f[1], stack_f[4], stack_f[7],
                        y, x, z, inv_delta, n, stack_i[6]);
        fz = stack_eval(SHEET_ARGS, stack_i[2], stack_i[5], stack_f[2], stack_f[5], stack_f[8],
                        z, x, y, inv_delta, n, stack_i[6]);
    }
    out_f[i] = consensus(side, front, top, fx, fy, fz, mode, eps);
    if (parts) {
        out_parts[i] = side;
        out_parts[count + i] = front;
        out_parts[2 * count + i] = top;
        out_parts[3 * count + i] = fx;
        out_parts[4 * count + i] = fy;
        out_parts[5 * count + i] = fz;
    }
}

#define MODEL_POINTS_KERNEL(NAME, MODE, PARTS)                                                \
    __kernel void NAME(SHEET_PARAMS, __global const int *stack_i,                             \
                       __global const float *stack_f, __global const float *pts,              \
                       const int count, const float inv_delta, const int n, const float eps,  \
                       __global float *out_f, __global float *out_parts)                      \
    {                                                                                         \
        model_point(SHEET_ARGS, stack_i, stack_f, pts, count, inv_delta, n, eps, MODE, PARTS, \
                    out_f, out_parts);                                                        \
    }

MODEL_POINTS_KERNEL(k_model_points_hull, MODE_HULL, 0)
MODEL_POINTS_KERNEL(k_model_points_intersection, MODE_INTERSECTION, 0)
MODEL_POINTS_KERNEL(k_model_points_vote, MODE_VOTE, 0)
MODEL_POINTS_KERNEL(k_model_points_hull_parts, MODE_HULL, 1)
MODEL_POINTS_KERNEL(k_model_points_intersection_parts, MODE_INTERSECTION, 1)
MODEL_POINTS_KERNEL(k_model_points_vote_parts, MODE_VOTE, 1)

/* ---- grid kernels (separable evaluation) -------------------------------- */

/* out_plane[(j * nu + iu) * nv + iv] = F_{sheet_ids[j]}(u[iu], v[iv]).
 * Global size (>= nv, nu, n_sheets); a work-group runs along v, so all its
 * work-items share u, hence the bin and the edge loop (uniform control). */
__kernel void k_sheet_plane(SHEET_PARAMS, __global const int *sheet_ids,
                            __global const float *u, const int nu, __global const float *v,
                            const int nv, const float inv_delta, const int n,
                            __global float *out_plane)
{
    const int iv = get_global_id(0);
    const int iu = get_global_id(1);
    const int j = get_global_id(2);
    if (iv >= nv)
        return;
    out_plane[((size_t)j * nu + iu) * nv + iv] =
        sheet_eval(SHEET_ARGS, sheet_ids[j], u[iu], v[iv], inv_delta, n);
}

/* B_k F_k + B_{k+1} F_{k+1} from the planes of one axis.  slot[2 i + j] is
 * the plane slot of the term with weight wt[2 i + j]; the planner gives an
 * absent term (cap, empty sheet, zero weight) slot 0 and weight 0, so the
 * loads are unconditional and the work-item loop vectorizes.  The selects on
 * a negative slot never fire with the planner's tables, but this form is the
 * one PoCL 3 compiles best: the plain w0 * a + w1 * b took the 256^3 vote
 * voxel kernel from 0.24 s to 0.33-0.5 s (kernel profiling, bunny model).
 * (Scalar int/float arrays, not int2/float2: LLVM's loop vectorizer rejects
 * loops that already contain vector-typed values.) */
NEU_INLINE float blend(__global const float *plane, __global const int *slot,
                       __global const float *wt, int i, size_t stride, size_t off)
{
    const int s0 = slot[2 * i], s1 = slot[2 * i + 1];
    const float w0 = s0 >= 0 ? wt[2 * i] : 0.0f;
    const float w1 = s1 >= 0 ? wt[2 * i + 1] : 0.0f;
    float acc = 0.0f;
    acc += w0 * plane[(size_t)(s0 < 0 ? 0 : s0) * stride + off];
    acc += w1 * plane[(size_t)(s1 < 0 ? 0 : s1) * stride + off];
    return acc;
}

/* Per voxel of an [nx, ny, nz] block: views from plane slot 0 of each axis,
 * F_a blended from the planes of axis a (slot tables from k_psps_pairs, made
 * on the host), then the consensus.  Writes only the final field, plus the
 * six intermediate volumes when PARTS.  MODE and PARTS are compile-time
 * constants of each k_grid_voxels_* kernel below, so the body has no
 * data-independent branches left. */
NEU_INLINE void grid_voxel(__global const float *plane_x, __global const float *plane_y,
                           __global const float *plane_z, __global const int *slot_x,
                           __global const int *slot_y, __global const int *slot_z,
                           __global const float *wt_x, __global const float *wt_y,
                           __global const float *wt_z, const int nx, const int ny,
                           const int nz, const float eps, const int mode, const int parts,
                           __global float *out_f, __global float *out_parts)
{
    const int iz = get_global_id(0);
    const int iy = get_global_id(1);
    const int ix = get_global_id(2);
    if (iz >= nz)
        return;
    const size_t sx = (size_t)ny * nz, sy = (size_t)nx * nz, sz = (size_t)nx * ny;
    const size_t ox = (size_t)iy * nz + iz, oy = (size_t)ix * nz + iz, oz = (size_t)ix * ny + iy;
    const float side = plane_x[ox];
    const float front = plane_y[oy];
    const float top = plane_z[oz];
    float fx = 0.0f, fy = 0.0f, fz = 0.0f;
    if (parts || mode != MODE_HULL) {
        fx = blend(plane_x, slot_x, wt_x, ix, sx, ox);
        fy = blend(plane_y, slot_y, wt_y, iy, sy, oy);
        fz = blend(plane_z, slot_z, wt_z, iz, sz, oz);
    }
    const size_t o = ((size_t)ix * ny + iy) * nz + iz;
    out_f[o] = consensus(side, front, top, fx, fy, fz, mode, eps);
    if (parts) {
        const size_t vol = (size_t)nx * ny * nz;
        out_parts[o] = side;
        out_parts[vol + o] = front;
        out_parts[2 * vol + o] = top;
        out_parts[3 * vol + o] = fx;
        out_parts[4 * vol + o] = fy;
        out_parts[5 * vol + o] = fz;
    }
}

/* The same voxels, 8 consecutive z per work-item (nz % 8 == 0, buffers
 * 32-byte aligned): explicit float8 SIMD.  PoCL's implicit work-item-loop
 * vectorization gives up on the scalar kernel (its SLP pass first pairs the
 * independent soft_min chains into <2 x float>, which the loop vectorizer
 * then refuses), so on CPUs this is the fast path; lane l computes exactly
 * what the scalar kernel computes for voxel iz + l. */
#define NEU_LD8(ptr) (*(__global const float8 *)(ptr))
#define NEU_ST8(ptr, x) (*(__global float8 *)(ptr) = (x))

NEU_INLINE float8 blend_row8(__global const float *plane, __global const int *slot,
                             __global const float *wt, int i, size_t stride, size_t off)
{
    const int s0 = slot[2 * i], s1 = slot[2 * i + 1];
    const float w0 = s0 >= 0 ? wt[2 * i] : 0.0f;
    const float w1 = s1 >= 0 ? wt[2 * i + 1] : 0.0f;
    float8 acc = (float8)(0.0f);
    acc += w0 * NEU_LD8(plane + (size_t)(s0 < 0 ? 0 : s0) * stride + off);
    acc += w1 * NEU_LD8(plane + (size_t)(s1 < 0 ? 0 : s1) * stride + off);
    return acc;
}

/* F_z at 8 consecutive z of one (x, y) column: each lane has its own PSPS taps. */
NEU_INLINE float8 blend_z8(__global const float *plane, __global const int *slot,
                           __global const float *wt, int iz, size_t stride, size_t off)
{
    return (float8)(blend(plane, slot, wt, iz, stride, off),
                    blend(plane, slot, wt, iz + 1, stride, off),
                    blend(plane, slot, wt, iz + 2, stride, off),
                    blend(plane, slot, wt, iz + 3, stride, off),
                    blend(plane, slot, wt, iz + 4, stride, off),
                    blend(plane, slot, wt, iz + 5, stride, off),
                    blend(plane, slot, wt, iz + 6, stride, off),
                    blend(plane, slot, wt, iz + 7, stride, off));
}

NEU_INLINE void grid_voxel8(__global const float *plane_x, __global const float *plane_y,
                            __global const float *plane_z, __global const int *slot_x,
                            __global const int *slot_y, __global const int *slot_z,
                            __global const float *wt_x, __global const float *wt_y,
                            __global const float *wt_z, const int nx, const int ny,
                            const int nz, const float eps, const int mode, const int parts,
                            __global float *out_f, __global float *out_parts)
{
    const int iz = 8 * get_global_id(0);
    const int iy = get_global_id(1);
    const int ix = get_global_id(2);
    if (iz >= nz)
        return;
    const size_t sx = (size_t)ny * nz, sy = (size_t)nx * nz, sz = (size_t)nx * ny;
    const size_t ox = (size_t)iy * nz + iz, oy = (size_t)ix * nz + iz, oz = (size_t)ix * ny + iy;
    const float8 side = NEU_LD8(plane_x + ox);
    const float8 front = NEU_LD8(plane_y + oy);
    const float8 top = (float8)(plane_z[oz]);
    float8 fx = (float8)(0.0f), fy = (float8)(0.0f), fz = (float8)(0.0f);
    if (parts || mode != MODE_HULL) {
        fx = blend_row8(plane_x, slot_x, wt_x, ix, sx, ox);
        fy = blend_row8(plane_y, slot_y, wt_y, iy, sy, oy);
        fz = blend_z8(plane_z, slot_z, wt_z, iz, sz, oz);
    }
    const size_t o = ((size_t)ix * ny + iy) * nz + iz;
    NEU_ST8(out_f + o, consensus8(side, front, top, fx, fy, fz, mode, eps));
    if (parts) {
        const size_t vol = (size_t)nx * ny * nz;
        NEU_ST8(out_parts + o, side);
        NEU_ST8(out_parts + vol + o, front);
        NEU_ST8(out_parts + 2 * vol + o, top);
        NEU_ST8(out_parts + 3 * vol + o, fx);
        NEU_ST8(out_parts + 4 * vol + o, fy);
        NEU_ST8(out_parts + 5 * vol + o, fz);
    }
}

/* k_sheet_plane for nv % 8 == 0: 8 consecutive v per work-item. */
__kernel void k_sheet_plane8(SHEET_PARAMS, __global const int *sheet_ids,
                             __global const float *u, const int nu, __global const float *v,
                             const int nv, const float inv_delta, const int n,
                             __global float *out_plane)
{
    const int iv = 8 * get_global_id(0);
    const int iu = get_global_id(1);
    const int j = get_global_id(2);
    if (iv >= nv)
        return;
    NEU_ST8(out_plane + ((size_t)j * nu + iu) * nv + iv,
            sheet_eval8(SHEET_ARGS, sheet_ids[j], u[iu], NEU_LD8(v + iv), inv_delta, n));
}

/* k_sheet_plane's values, one work-item per (u, sheet) column, evaluating H
 * only where it is not a constant.  Along a column u is fixed, so are the
 * edges of u's bin and their W_k (computed as in sheet_eval); an edge's
 * argument s(v) = d(v) / delta, with d = c.x (y0 - v) + c.y (u - x0) and
 * c.x > 0, is non-increasing in v in float32 too (every operation rounds
 * monotonically), and v[] ascends.  So the samples split into three runs:
 * s >= 1, where H(s) = 1 exactly and the term W_k H = W_k; -1 < s < 1, the
 * transition, evaluated as sheet_eval does; s <= -1, where H = 0 exactly and
 * the term (+-0) leaves the sum unchanged (it starts at +0 and never becomes
 * -0).  The column is accumulated in place, edge after edge in bin order, so
 * every sample gets the same float32 sum as sheet_eval: bit-identical.  The
 * run bounds are found by bisection with the same float32 s. */
NEU_INLINE float edge_s(float2 c, float4 p, float u, float v, float inv_delta)
{
    const float d = c.x * (p.y - v) + c.y * (u - p.x);
    return d * inv_delta;
}

/* first index i in [lo, hi) with s(v[i]) < thr (or hi): s is non-increasing */
NEU_INLINE int first_below(float2 c, float4 p, float u, __global const float *v, int lo, int hi,
                           float thr, float inv_delta)
{
    while (lo < hi) {
        const int mid = lo + ((hi - lo) >> 1);
        if (edge_s(c, p, u, v[mid], inv_delta) >= thr)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

__kernel void k_sheet_columns(SHEET_PARAMS, __global const int *sheet_ids,
                              __global const float *u, const int nu, __global const float *v,
                              const int nv, const float inv_delta, const int n,
                              __global float *out_plane)
{
    const int iu = get_global_id(0);
    const int j = get_global_id(1);
    if (iu >= nu)
        return;
    __global float *col = out_plane + ((size_t)j * nu + iu) * nv;
    for (int i = 0; i < nv; ++i)
        col[i] = 0.0f;
    const float uu = u[iu];
    const int b = sheet_ids[j] * nbins + u_bin(uu, nbins, bin_lo, bin_width);
    const int j1 = bin_start[b + 1];
    for (int jj = bin_start[b]; jj < j1; ++jj) {
        const int e = bin_edges[jj];
        const float4 p = edges[e];
        const float W = H((uu - p.z) * inv_delta, n) - H((uu - p.x) * inv_delta, n);
        if (W == 0.0f)
            continue;
        const float2 c = edge_nrm[e];
        /* s >= 1 on [0, a); -1 < s < 1 on [a, z); s <= -1 on [z, nv) */
        const int a = first_below(c, p, uu, v, 0, nv, 1.0f, inv_delta);
        int lo = a, hi = nv;
        while (lo < hi) {
            const int mid = lo + ((hi - lo) >> 1);
            if (edge_s(c, p, uu, v[mid], inv_delta) > -1.0f)
                lo = mid + 1;
            else
                hi = mid;
        }
        for (int i = 0; i < a; ++i)
            col[i] += W;
        for (int i = a; i < lo; ++i)
            col[i] += W * H(edge_s(c, p, uu, v[i], inv_delta), n);
    }
}

/* ---- grid voxels with the constant cases tabulated ----------------------
 * Where a voxel's three views are each exactly 0 or 1 the proto field is one
 * of 8 values; where its three stack fields are, the median (vote) or the
 * intersection chain is one of 8; where both are, the field is one of 64.
 * k_consensus_table computes these values with the very functions the voxel
 * kernels use (consensus8 and its parts, on lane-splatted inputs), and
 * k_grid_voxels8s_* looks them up for 8-voxel rows whose inputs are
 * lane-uniform and binary, computing the rest as grid_voxel8 does: the same
 * float32 values bit for bit.  Table layout: [0, 64) the field for pattern
 * (stack bits) * 8 + (view bits); [64, 72) proto by view bits; [72, 80) the
 * stack part by stack bits; bits: side/x = 1, front/y = 2, top/z = 4. */
#define NEU_TABLE_SIZE 80

NEU_INLINE float8 neu_bit8(int bits, int b) { return (float8)((bits >> b) & 1 ? 1.0f : 0.0f); }

NEU_INLINE float8 proto8(float8 side, float8 front, float8 top, float eps)
{
    return soft_min8(soft_min8(top, front, eps), side, eps);
}

NEU_INLINE float8 stackpart8(float8 fx, float8 fy, float8 fz, int mode, float eps)
{
    if (mode == MODE_INTERSECTION)
        return soft_min8(soft_min8(fx, fy, eps), fz, eps);
    return soft_median8(fx, fy, fz, eps);
}

/* global size 80: entry i of the table of `mode` */
__kernel void k_consensus_table(const int mode, const float eps, __global float *out_table)
{
    const int i = get_global_id(0);
    if (i >= NEU_TABLE_SIZE)
        return;
    float8 r;
    if (i < 64) {
        const int pv = i & 7, ps = i >> 3;
        r = consensus8(neu_bit8(pv, 0), neu_bit8(pv, 1), neu_bit8(pv, 2), neu_bit8(ps, 0),
                       neu_bit8(ps, 1), neu_bit8(ps, 2), mode, eps);
    } else if (i < 72) {
        const int pv = i - 64;
        r = proto8(neu_bit8(pv, 0), neu_bit8(pv, 1), neu_bit8(pv, 2), eps);
    } else {
        const int ps = i - 72;
        r = stackpart8(neu_bit8(ps, 0), neu_bit8(ps, 1), neu_bit8(ps, 2), mode, eps);
    }
    out_table[i] = r.s0;
}

/* bit b of the pattern when all 8 lanes of x are the same 0 or 1, else -1 (as -8) */
NEU_INLINE int neu_and8(int8 m) /* and of the lanes; not all(): built-ins stay calls in PoCL */
{
    const int4 a = m.lo & m.hi;
    const int2 c = a.lo & a.hi;
    return c.x & c.y;
}

NEU_INLINE int neu_bin8(float8 x, int b)
{
    if (neu_and8(x == (float8)(0.0f)))
        return 0;
    if (neu_and8(x == (float8)(1.0f)))
        return 1 << b;
    return -8;
}

/* the output may be any caller's float32 volume, written in place (USE_HOST_PTR):
 * store 8 floats with 4-byte alignment only (vstore8 would stay a call in PoCL) */
typedef float8 __attribute__((aligned(4))) neu_ufloat8;
#define NEU_ST8U(ptr, x) (*(__global neu_ufloat8 *)(ptr) = (x))

NEU_INLINE void grid_voxel8s(__global const float *plane_x, __global const float *plane_y,
                             __global const float *plane_z, __global const int *slot_x,
                             __global const int *slot_y, __global const int *slot_z,
                             __global const float *wt_x, __global const float *wt_y,
                             __global const float *wt_z, const int nx, const int ny,
                             const int nz, const float eps, const int mode,
                             __global const float *table, __global float *out_f)
{
    const int iz = 8 * get_global_id(0);
    const int iy = get_global_id(1);
    const int ix = get_global_id(2);
    if (iz >= nz)
        return;
    const size_t sx = (size_t)ny * nz, sy = (size_t)nx * nz, sz = (size_t)nx * ny;
    const size_t ox = (size_t)iy * nz + iz, oy = (size_t)ix * nz + iz, oz = (size_t)ix * ny + iy;
    const size_t o = ((size_t)ix * ny + iy) * nz + iz;
    int pv = -1, ps = -1;
    float8 side, front, top, fx, fy, fz;
    if (mode != MODE_INTERSECTION) {
        side = NEU_LD8(plane_x + ox);
        front = NEU_LD8(plane_y + oy);
        top = (float8)(plane_z[oz]);
        pv = neu_bin8(side, 0) + neu_bin8(front, 1) + neu_bin8(top, 2);
    }
    if (mode != MODE_HULL) {
        fx = blend_row8(plane_x, slot_x, wt_x, ix, sx, ox);
        fy = blend_row8(plane_y, slot_y, wt_y, iy, sy, oy);
        fz = blend_z8(plane_z, slot_z, wt_z, iz, sz, oz);
        ps = neu_bin8(fx, 0) + neu_bin8(fy, 1) + neu_bin8(fz, 2);
    }
    if (mode == MODE_HULL) {
        if (pv >= 0)
            NEU_ST8U(out_f + o, (float8)(table[64 + pv]));
        else
            NEU_ST8U(out_f + o, proto8(side, front, top, eps));
    } else if (mode == MODE_INTERSECTION) {
        if (ps >= 0)
            NEU_ST8U(out_f + o, (float8)(table[72 + ps]));
        else
            NEU_ST8U(out_f + o, stackpart8(fx, fy, fz, mode, eps));
    } else if (pv >= 0 && ps >= 0) {
        NEU_ST8U(out_f + o, (float8)(table[ps * 8 + pv]));
    } else if (pv >= 0) {
        NEU_ST8U(out_f + o, soft_min8(stackpart8(fx, fy, fz, mode, eps), (float8)(table[64 + pv]), eps));
    } else if (ps >= 0) {
        NEU_ST8U(out_f + o, soft_min8((float8)(table[72 + ps]), proto8(side, front, top, eps), eps));
    } else {
        NEU_ST8U(out_f + o, soft_min8(stackpart8(fx, fy, fz, mode, eps), proto8(side, front, top, eps), eps));
    }
}

#define GRID_VOXELS_SKIP_KERNEL(NAME, MODE)                                                   \
    __kernel void NAME(__global const float *plane_x, __global const float *plane_y,          \
                       __global const float *plane_z, __global const int *slot_x,             \
                       __global const int *slot_y, __global const int *slot_z,                \
                       __global const float *wt_x, __global const float *wt_y,                \
                       __global const float *wt_z, const int nx, const int ny, const int nz,  \
                       const float eps, __global const float *table, __global float *out_f)   \
    {                                                                                         \
        grid_voxel8s(plane_x, plane_y, plane_z, slot_x, slot_y, slot_z, wt_x, wt_y, wt_z, nx, \
                     ny, nz, eps, MODE, table, out_f);                                        \
    }

GRID_VOXELS_SKIP_KERNEL(k_grid_voxels8s_hull, MODE_HULL)
GRID_VOXELS_SKIP_KERNEL(k_grid_voxels8s_intersection, MODE_INTERSECTION)
GRID_VOXELS_SKIP_KERNEL(k_grid_voxels8s_vote, MODE_VOTE)

#define GRID_VOXELS_KERNEL(NAME, BODY, MODE, PARTS)                                       \
    __kernel void NAME(__global const float *plane_x, __global const float *plane_y,      \
                       __global const float *plane_z, __global const int *slot_x,         \
                       __global const int *slot_y, __global const int *slot_z,            \
                       __global const float *wt_x, __global const float *wt_y,            \
                       __global const float *wt_z, const int nx, const int ny,            \
                       const int nz, const float eps, __global float *out_f,              \
                       __global float *out_parts)                                         \
    {                                                                                     \
        BODY(plane_x, plane_y, plane_z, slot_x, slot_y, slot_z, wt_x, wt_y, wt_z, nx, ny, \
             nz, eps, MODE, PARTS, out_f, out_parts);                                     \
    }

GRID_VOXELS_KERNEL(k_grid_voxels_hull, grid_voxel, MODE_HULL, 0)
GRID_VOXELS_KERNEL(k_grid_voxels_intersection, grid_voxel, MODE_INTERSECTION, 0)
GRID_VOXELS_KERNEL(k_grid_voxels_vote, grid_voxel, MODE_VOTE, 0)
GRID_VOXELS_KERNEL(k_grid_voxels_hull_parts, grid_voxel, MODE_HULL, 1)
GRID_VOXELS_KERNEL(k_grid_voxels_intersection_parts, grid_voxel, MODE_INTERSECTION, 1)
GRID_VOXELS_KERNEL(k_grid_voxels_vote_parts, grid_voxel, MODE_VOTE, 1)
GRID_VOXELS_KERNEL(k_grid_voxels8_hull, grid_voxel8, MODE_HULL, 0)
GRID_VOXELS_KERNEL(k_grid_voxels8_intersection, grid_voxel8, MODE_INTERSECTION, 0)
GRID_VOXELS_KERNEL(k_grid_voxels8_vote, grid_voxel8, MODE_VOTE, 0)
GRID_VOXELS_KERNEL(k_grid_voxels8_hull_parts, grid_voxel8, MODE_HULL, 1)
GRID_VOXELS_KERNEL(k_grid_voxels8_intersection_parts, grid_voxel8, MODE_INTERSECTION, 1)
GRID_VOXELS_KERNEL(k_grid_voxels8_vote_parts, grid_voxel8, MODE_VOTE, 1)
