"""OpenCL backend: the kernels of ``kernels/neusoga.cl`` run through PyOpenCL.

A second, independent kernel implementation of SPEC.md (float32), for any
OpenCL 1.2 device: PoCL on CPUs (``pip install "neusoga-warp[opencl]"``
brings PoCL's CPU platform), vendor GPU drivers elsewhere.

Device selection (``OpenCLBackend(device)``; never prompts):

* ``"opencl:P:D"`` platform ``P``, device ``D`` (indices as listed by
  `OpenCLBackend.probe`, i.e. ``neusoga backends``); ``"opencl:P"`` is
  device 0 of platform ``P``.
* ``None``, ``"auto"`` or ``"opencl"``: ``PYOPENCL_CTX`` when it is set
  (``"P"``, ``"P:D"``, or name fragments, as PyOpenCL reads it), else the
  first GPU of any platform, else the first CPU device.
* ``"gpu"`` / ``"cpu"``: the first device of that type.

Build options: ``-cl-std=CL1.2`` only, by default.  Not
``-cl-fast-relaxed-math``: it lets the compiler reassociate the Irwin-Hall
alternating sum and assume no NaN/Inf; on PoCL 3.0 (2 cores) it changed
the 256^3 fused grid by at most 2.4e-7 and its time not at all (0.067 s vs
0.066 s), so the strict default stays.  ``build_options=(...)`` adds options
for experiments.  Programs are built once per (context, options) in this
process (`get_program`); PyOpenCL and PoCL also keep on-disk binary caches.

Work-group sizes: the grid kernels come in two forms.  When the contiguous
axis is a multiple of 8 (and buffers are 32-byte aligned), float8 kernels do
8 samples per work-item with explicit SIMD; PoCL's own work-item-loop
vectorizer does not vectorize the scalar kernels (its SLP pass first pairs
independent soft-min chains into 2-vectors, which the loop vectorizer then
rejects; see POCL_VECTORIZER_REMARKS=1).  For the float8 kernels the local
size makes no measurable difference on PoCL (None, 8..128 all 0.11 s at
256^3), so the implementation chooses; the scalar fallback runs 1.9x faster
with an explicit local size of 32 along the contiguous axis than with
PoCL's choice (0.24 s vs 0.45 s), so it uses 32 (`SCALAR_LOCAL_SIZE`).

Grid evaluation is separable, like the NumPy backend: per x-slab, (1) each
needed sheet is evaluated once per (u, v) column (``k_sheet_plane``), (2) the
PSPS (index, weight) pairs are computed once per w sample
(``k_psps_pairs``), (3) one fused per-voxel kernel blends the stacks and
applies the consensus, writing only the final float32 volume
(``k_grid_voxels``; the six intermediate volumes too in parts mode).
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import BackendUnavailable, NeusogaError
from ..grid import GridSpec
from ..model import Model, Sheet, Stack
from ..packed import DEFAULT_BIN_LO, PackedModel, pack_model, pack_sheets
from ..reference.consensus import CONSENSUS_CODES
from ..reference.psps import PLANE_AXES, check_tau
from ..reference.transition import check_order
from .base import Backend, KernelCSG

INSTALL_HINT = 'pip install "neusoga-warp[opencl]"'
BASE_OPTIONS = ("-cl-std=CL1.2",)
KERNEL_FILE = "neusoga.cl"
#: u-bins of the sheets packed for primitive calls (pack_model's default)
PRIMITIVE_NBINS = 128
#: points per launch of the per-point kernels (bounds device memory)
POINT_CHUNK = 1 << 20
#: work-group size along the contiguous axis of the grid kernels; None: the
#: implementation chooses for the float8 kernels, SCALAR_LOCAL_SIZE for the
#: scalar ones (measured on PoCL pthread, see the module docstring).
GRID_LOCAL_SIZE: int | None = None
SCALAR_LOCAL_SIZE = 32

_LOCK = threading.Lock()
_CONTEXTS: dict[tuple[int, int], object] = {}
_PROGRAMS: dict[tuple[object, tuple[str, ...]], object] = {}
#: number of real builds (the cache's hit count is what tests look at)
BUILD_COUNT = 0


def _import_cl():
    """pyopencl, or BackendUnavailable with the install command (one line)."""
    try:
        import pyopencl as cl
    except ImportError as exc:
        raise BackendUnavailable(
            f"the opencl backend needs PyOpenCL ({exc}); install it with: {INSTALL_HINT}"
        ) from None
    return cl


def _platforms(cl):
    try:
        plats = cl.get_platforms()
    except cl.Error as exc:  # e.g. PLATFORM_NOT_FOUND_KHR: no ICD installed
        raise BackendUnavailable(
            f"no OpenCL platform found ({str(exc).strip()}); "
            f"for the PoCL CPU platform: {INSTALL_HINT}"
        ) from None
    if not plats:
        raise BackendUnavailable(
            f"no OpenCL platform found; for the PoCL CPU platform: {INSTALL_HINT}"
        )
    return plats


def _devices(cl, plat):
    try:
        return plat.get_devices()
    except cl.Error:
        return []


def kernel_source() -> str:
    """The OpenCL C source: package data of ``neusoga_warp.kernels``, else the repo's kernels/."""
    try:
        return resources.files("neusoga_warp.kernels").joinpath(KERNEL_FILE).read_text()
    except (ModuleNotFoundError, FileNotFoundError, OSError):
        path = Path(__file__).resolve().parents[2] / "kernels" / KERNEL_FILE
        try:
            return path.read_text()
        except OSError:
            raise BackendUnavailable(
                f"OpenCL kernel source {KERNEL_FILE} not found in neusoga_warp.kernels or {path}"
            ) from None


def _type_name(cl, dev) -> str:
    t = dev.type
    if t & cl.device_type.GPU:
        return "gpu"
    if t & cl.device_type.CPU:
        return "cpu"
    if t & cl.device_type.ACCELERATOR:
        return "accelerator"
    return "other"


def _match(items, token: str, what: str, names):
    """Index of `token` in items: an integer index or a case-insensitive name fragment."""
    token = token.strip()
    if token.lstrip("-").isdigit():
        i = int(token)
        if 0 <= i < len(items):
            return i
        raise BackendUnavailable(
            f"OpenCL {what} index {i} out of range (have {len(items)}: {', '.join(names)})"
        )
    hits = [i for i, nm in enumerate(names) if token.lower() in nm.lower()]
    if not hits:
        raise BackendUnavailable(
            f"no OpenCL {what} matches {token!r} (have: {', '.join(names) or 'none'})"
        )
    return hits[0]


def parse_device(device: str | None) -> tuple[str, tuple[str, str] | None]:
    """Split a device string into (kind, (platform, device) tokens).

    kind is ``"default"`` (None/auto/opencl), ``"gpu"``, ``"cpu"`` or ``"index"``;
    raises `NeusogaError` (one line) for anything else.
    """
    if device is None:
        return "default", None
    d = str(device).strip().lower()
    if d in ("", "auto", "opencl"):
        return "default", None
    if d in ("gpu", "cpu", "opencl:gpu", "opencl:cpu"):
        return d.removeprefix("opencl:"), None
    parts = d.split(":")
    if parts[0] == "opencl":
        parts = parts[1:]
    if 1 <= len(parts) <= 2 and all(p.isdigit() for p in parts):
        return "index", (parts[0], parts[1] if len(parts) == 2 else "0")
    raise NeusogaError(
        f"bad OpenCL device {device!r}: use 'opencl:P:D' (platform P, device D), "
        "'opencl', 'cpu' or 'gpu'"
    )


def _select(cl, device: str | None):
    """(platform index, device index, cl.Device) for a device string; never prompts."""
    kind, idx = parse_device(device)
    plats = _platforms(cl)
    pnames = [p.name for p in plats]
    if kind == "default" and os.environ.get("PYOPENCL_CTX", "").strip():
        toks = os.environ["PYOPENCL_CTX"].strip().split(":")
        env = os.environ["PYOPENCL_CTX"]
        if len(toks) > 2:
            raise BackendUnavailable(f"cannot read PYOPENCL_CTX={env!r} (use 'P' or 'P:D')")
        try:
            pi = _match(plats, toks[0], "platform", pnames)
            devs = _devices(cl, plats[pi])
            if not devs:
                raise BackendUnavailable(f"OpenCL platform {pnames[pi]!r} has no devices")
            di = 0
            if len(toks) > 1 and toks[1].strip():
                di = _match(devs, toks[1], "device", [x.name for x in devs])
        except BackendUnavailable as exc:
            raise BackendUnavailable(f"PYOPENCL_CTX={env!r}: {exc}") from None
        return pi, di, devs[di]
    if kind == "index":
        pi = _match(plats, idx[0], "platform", pnames)
        devs = _devices(cl, plats[pi])
        di = _match(devs, idx[1], "device", [x.name for x in devs])
        return pi, di, devs[di]
    wanted = ("gpu", "cpu") if kind == "default" else (kind,)
    for want in wanted:
        for pi, plat in enumerate(plats):
            for di, dev in enumerate(_devices(cl, plat)):
                if _type_name(cl, dev) == want:
                    return pi, di, dev
    if kind == "default":
        for pi, plat in enumerate(plats):
            devs = _devices(cl, plat)
            if devs:
                return pi, 0, devs[0]
        raise BackendUnavailable(f"no OpenCL device on platforms {', '.join(pnames)}")
    raise BackendUnavailable(f"no OpenCL {kind} device on platforms {', '.join(pnames)}")


def _context(cl, pi: int, di: int, dev):
    with _LOCK:
        ctx = _CONTEXTS.get((pi, di))
        if ctx is None:
            ctx = cl.Context([dev])
            _CONTEXTS[(pi, di)] = ctx
        return ctx


def get_program(cl, ctx, options: tuple[str, ...] = BASE_OPTIONS):
    """The built program for (context, options), built once per process."""
    global BUILD_COUNT
    key = (ctx, tuple(options))
    with _LOCK:
        prg = _PROGRAMS.get(key)
        if prg is None:
            try:
                prg = cl.Program(ctx, kernel_source()).build(options=list(options))
            except cl.RuntimeError as exc:
                msg = str(exc).strip().splitlines()
                raise BackendUnavailable(
                    "OpenCL program build failed: " + " | ".join(m for m in msg if m)[:2000]
                ) from None
            _PROGRAMS[key] = prg
            BUILD_COUNT += 1
        return prg


@dataclass
class _Sheets:
    """Device copies of packed sheet arrays (one model or one primitive call)."""

    bufs: tuple  # edges, edge_nrm, bin_start, bin_edges
    nbins: int
    bin_lo: float
    bin_width: float
    edge_counts: np.ndarray  # (S,) edges per sheet (0 = empty sheet)

    def args(self):
        return (
            *self.bufs,
            np.int32(self.nbins),
            np.float32(self.bin_lo),
            np.float32(self.bin_width),
        )


@dataclass
class _Prepared:
    packed: PackedModel
    sheets: _Sheets
    stack_i: object
    stack_f: object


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


def aligned_empty(shape, dtype=np.float32, align: int = 4096) -> np.ndarray:
    """An uninitialized C-order array whose data starts on an ``align``-byte boundary.

    A `_host_out` buffer is used in place by CPU OpenCL devices (USE_HOST_PTR),
    and the float8 kernels store 32-byte vectors into it: np.empty only
    guarantees 16-byte alignment.
    """
    dtype = np.dtype(dtype)
    n = int(np.prod(shape, dtype=np.int64))
    raw = np.empty(n * dtype.itemsize + align, dtype=np.uint8)
    off = (-raw.ctypes.data) % align
    return raw[off : off + n * dtype.itemsize].view(dtype).reshape(shape)


class OpenCLBackend(KernelCSG, Backend):
    """NeuSOGA fields on an OpenCL device (float32)."""

    name = "opencl"
    #: Memory per voxel of a slab beyond the final output: the block returned to
    #: `Backend.evaluate_grid` (4 B; CPU devices write it in place), a device
    #: copy of it on GPUs (4 B), x-stack planes (<= 2 sheets per x row: 8 B),
    #: y/z-stack planes and views (~4 (K_y + K_z + 3) / N B; <= 16 B down to
    #: N = 32 with K = 64).  Parts mode: Backend multiplies this by 7.
    working_bytes_per_voxel = 32

    def __init__(self, device: str | None = None, *, build_options: tuple[str, ...] = ()):
        cl = _import_cl()
        self._cl = cl
        pi, di, dev = _select(cl, device)
        super().__init__(f"opencl:{pi}:{di}")
        self.cl_device = dev
        self.device_name = f"{dev.platform.name.strip()} / {dev.name.strip()}"
        self.ctx = _context(cl, pi, di, dev)
        self.queue = cl.CommandQueue(self.ctx)
        self.options = tuple(BASE_OPTIONS) + tuple(build_options)
        self.program = get_program(cl, self.ctx, self.options)
        self.max_alloc = int(dev.max_mem_alloc_size)
        self.grid_local_size = GRID_LOCAL_SIZE
        # the float8 grid kernels cast pointers to float8: need 32-byte aligned buffers
        self.vectorize = int(dev.mem_base_addr_align) >= 256
        self._kernels = {}

    @property
    def label(self) -> str:
        return self.device

    @classmethod
    def probe(cls):
        """One `BackendInfo` per OpenCL device, or one saying why there is none."""
        from . import BackendInfo

        try:
            cl = _import_cl()
            plats = _platforms(cl)
        except BackendUnavailable as exc:
            return [BackendInfo("opencl", "-", False, str(exc))]
        infos = []
        for pi, plat in enumerate(plats):
            devs = _devices(cl, plat)
            if not devs:
                infos.append(
                    BackendInfo(
                        "opencl",
                        f"opencl:{pi}",
                        False,
                        f"platform {plat.name.strip()!r} has no devices",
                    )
                )
            for di, dev in enumerate(devs):
                infos.append(
                    BackendInfo(
                        "opencl",
                        f"opencl:{pi}:{di}",
                        True,
                        f"{plat.name.strip()} / {dev.name.strip()} ({_type_name(cl, dev)}, "
                        f"{dev.max_compute_units} compute units, "
                        f"max buffer {dev.max_mem_alloc_size >> 20} MiB)",
                    )
                )
        return infos

    # -- small helpers -------------------------------------------------------
    def _kernel(self, name):
        k = self._kernels.get(name)
        if k is None:
            # cl.Kernel, not getattr(program, name): the program is shared by every
            # backend instance on this device, and pyopencl warns when getattr
            # retrieves the same kernel twice
            k = self._kernels[name] = self._cl.Kernel(self.program, name)
        return k

    def _buf(self, host: np.ndarray):
        cl = self._cl
        host = np.ascontiguousarray(host)
        if host.nbytes == 0:
            host = np.zeros(1, dtype=host.dtype)
        return cl.Buffer(
            self.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=host
        )

    def _out(self, nbytes: int):
        cl = self._cl
        if nbytes > self.max_alloc:
            raise NeusogaError(
                f"OpenCL buffer of {nbytes >> 20} MiB exceeds the device limit "
                f"({self.max_alloc >> 20} MiB)"
            )
        return cl.Buffer(self.ctx, cl.mem_flags.READ_WRITE, size=max(int(nbytes), 4))

    def _host_out(self, shape):
        """A host array and a device buffer over it (USE_HOST_PTR: zero-copy on CPU devices)."""
        cl = self._cl
        host = aligned_empty(shape)
        if host.nbytes > self.max_alloc:
            raise NeusogaError(
                f"OpenCL buffer of {host.nbytes >> 20} MiB exceeds the device limit "
                f"({self.max_alloc >> 20} MiB)"
            )
        if host.size == 0:
            return host, self._out(4)
        return host, cl.Buffer(
            self.ctx, cl.mem_flags.WRITE_ONLY | cl.mem_flags.USE_HOST_PTR, hostbuf=host
        )

    def _sync(self, host, buf):
        """Make the kernels' writes to a `_host_out` buffer visible in ``host`` (blocking)."""
        if host.size:
            cl = self._cl
            mapped, _ = cl.enqueue_map_buffer(
                self.queue, buf, cl.map_flags.READ, 0, host.shape, host.dtype, is_blocking=True
            )
            if mapped.__array_interface__["data"][0] != host.__array_interface__["data"][0]:
                host[...] = mapped  # the implementation kept its own copy (e.g. a GPU)
            mapped.base.release(self.queue)
        return host

    def _read(self, buf, shape, dtype=np.float32):
        out = np.empty(shape, dtype=dtype)
        if out.size:
            self._cl.enqueue_copy(self.queue, out, buf)  # blocking: waits for the kernels
        return out

    def _run(self, name, gsize, *args, lsize=None):
        self._kernel(name)(self.queue, gsize, lsize, *args)

    def _sheets(self, edges, ses, bin_start, bin_edges, nbins, bin_lo, width) -> _Sheets:
        bufs = (
            self._buf(np.asarray(edges, np.float32).reshape(-1, 4)),
            self._buf(edge_normals(edges)),
            self._buf(np.asarray(bin_start, np.int32)),
            self._buf(np.asarray(bin_edges, np.int32)),
        )
        return _Sheets(bufs, int(nbins), float(bin_lo), float(width), np.diff(ses))

    def _pack_sheets(self, sheets, delta) -> _Sheets:
        """Pack sheets of a primitive call exactly as `pack_model` packs a model's."""
        edges, ses, bs, be, width = pack_sheets(list(sheets), delta, nbins=PRIMITIVE_NBINS)
        return self._sheets(edges, ses, bs, be, PRIMITIVE_NBINS, DEFAULT_BIN_LO, width)

    @staticmethod
    def _f32(x):
        return np.ascontiguousarray(np.asarray(x, dtype=np.float64), dtype=np.float32)

    def _elementwise(self, name, count, *args):
        out = self._out(4 * count)
        for_args = (*args, out)
        if count:
            self._run(name, (count,), *for_args)
        return out

    # -- primitives ----------------------------------------------------------
    def transition(self, s, n):
        n = check_order(n)
        s = self._f32(s)
        out = self._elementwise(
            "k_transition", s.size, self._buf(s.ravel()), np.int32(s.size), np.int32(n)
        )
        return self._read(out, s.shape)

    def _csg(self, op, a, *arrays):
        arrs = np.broadcast_arrays(*[np.asarray(x, np.float64) for x in arrays])
        shape = arrs[0].shape
        flat = [self._f32(x).ravel() for x in arrs]
        while len(flat) < 3:
            flat.append(flat[0])
        count = flat[0].size
        out = self._elementwise(
            "k_csg",
            count,
            *(self._buf(f) for f in flat),
            np.int32(count),
            np.float32(a),
            np.int32(op),
        )
        return self._read(out, shape)

    def sheet_field(self, sheet: Sheet, uv, *, delta, n):
        n = check_order(n)
        if not delta > 0:
            raise NeusogaError(f"delta must be > 0, got {delta}")
        uv = self._f32(uv).reshape(-1, 2)
        sh = self._pack_sheets([sheet], delta)
        out = self._elementwise(
            "k_sheet_points",
            len(uv),
            *sh.args(),
            np.int32(0),
            self._buf(uv),
            np.int32(len(uv)),
            np.float32(1.0 / delta),
            np.int32(n),
        )
        return self._read(out, (len(uv),))

    def _pairs(self, w, K, m0, spacing, h, n):
        """(k, (B_k, B_{k+1})) at each w, on the device."""
        w = self._f32(w).ravel()
        cnt = len(w)
        ok, ow = self._out(4 * cnt), self._out(8 * cnt)
        if cnt:
            self._run(
                "k_psps_pairs",
                (cnt,),
                self._buf(w),
                np.int32(cnt),
                np.int32(K),
                np.float32(m0),
                np.float32(spacing),
                np.float32(h),
                np.int32(n),
                ok,
                ow,
            )
        return self._read(ok, (cnt,), np.int32), self._read(ow, (cnt, 2))

    def psps_support(self, stack: Stack, w, *, n, tau):
        n, tau = check_order(n), check_tau(tau)
        K = len(stack.sheets)
        k, wt = self._pairs(w, K, stack.first_knot, stack.spacing, tau * stack.spacing / 2, n)
        idx = np.stack([k, k + 1], axis=1).astype(np.int32)
        nz = wt > 0.0
        out = np.full(idx.shape, -1, dtype=np.int32)
        first = np.where(nz[:, 0], idx[:, 0], np.where(nz[:, 1], idx[:, 1], -1))
        second = np.where(nz[:, 0] & nz[:, 1], idx[:, 1], -1)
        out[:, 0], out[:, 1] = first, second
        return out

    def stack_field(self, stack: Stack, points, *, delta, n, tau):
        n, tau = check_order(n), check_tau(tau)
        pts = self._f32(points).reshape(-1, 3)
        sh = self._pack_sheets(stack.sheets, delta)
        K = len(stack.sheets)
        out = self._elementwise(
            "k_stack_points",
            len(pts),
            *sh.args(),
            np.int32(0),
            np.int32(K),
            np.float32(stack.first_knot),
            np.float32(stack.spacing),
            np.float32(tau * stack.spacing / 2),
            np.int32(stack.axis),
            self._buf(pts),
            np.int32(len(pts)),
            np.float32(1.0 / delta),
            np.int32(n),
        )
        return self._read(out, (len(pts),))

    # -- model level ----------------------------------------------------------
    def _prepare(self, model: Model) -> _Prepared:
        pk = pack_model(model)
        sheets = self._sheets(
            pk.edges,
            pk.sheet_edge_start,
            pk.bin_start,
            pk.bin_edges,
            pk.nbins,
            pk.bin_lo,
            pk.bin_width,
        )
        stack_i = np.concatenate([pk.stack_first, pk.stack_count]).astype(np.int32)
        stack_f = np.concatenate([pk.stack_m0, pk.stack_spacing, pk.stack_h]).astype(np.float32)
        return _Prepared(pk, sheets, self._buf(stack_i), self._buf(stack_f))

    def _points(self, prepared: _Prepared, model: Model, q, mode, parts):
        pk = prepared.packed
        q32 = self._f32(q).reshape(-1, 3)
        total = len(q32)
        field = np.empty(total, np.float32)
        extra = np.empty((6, total), np.float32) if parts else None
        for c0 in range(0, total, POINT_CHUNK):
            c = q32[c0 : c0 + POINT_CHUNK]
            cnt = len(c)
            out = self._out(4 * cnt)
            outp = self._out(4 * 6 * cnt if parts else 4)
            self._run(
                "k_model_points",
                (cnt,),
                *prepared.sheets.args(),
                prepared.stack_i,
                prepared.stack_f,
                self._buf(c),
                np.int32(cnt),
                np.float32(1.0 / pk.delta),
                np.int32(pk.n),
                np.float32(pk.eps),
                np.int32(CONSENSUS_CODES[mode]),
                np.int32(bool(parts)),
                out,
                outp,
            )
            field[c0 : c0 + cnt] = self._read(out, (cnt,))
            if parts:
                extra[:, c0 : c0 + cnt] = self._read(outp, (6, cnt))
        if not parts:
            return field
        d = dict(zip(("side", "front", "top", "x", "y", "z"), extra, strict=True))
        d["field"] = field
        return d

    def _grid_rows(self, grid: GridSpec, parts: bool) -> int:
        """x rows per device block so that no buffer exceeds CL_DEVICE_MAX_MEM_ALLOC_SIZE."""
        nx, ny, nz = grid.shape
        per_row = 4 * ny * nz * (6 if parts else 1)
        return int(max(1, min(nx, self.max_alloc // max(per_row, 1))))

    def _grid_block(self, prepared: _Prepared, model: Model, grid: GridSpec, mode, parts):
        rows = self._grid_rows(grid, parts)
        if rows >= grid.shape[0]:
            return self._grid_device_block(prepared, grid, mode, parts)
        blocks = [
            self._grid_device_block(
                prepared, grid.slab(i, min(i + rows, grid.shape[0])), mode, parts
            )
            for i in range(0, grid.shape[0], rows)
        ]
        if parts:
            return {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
        return np.concatenate(blocks)

    def _lsize(self, gsize, vec: bool):
        L = self.grid_local_size
        if L is None and not vec:
            L = min(SCALAR_LOCAL_SIZE, int(self.cl_device.max_work_group_size))
        if L is None:
            return gsize, None
        return (-(-gsize[0] // L) * L, *gsize[1:]), (L,) + (1,) * (len(gsize) - 1)

    def _grid_device_block(self, prepared: _Prepared, grid: GridSpec, mode, parts):
        pk = prepared.packed
        sh = prepared.sheets
        nx, ny, nz = grid.shape
        coords = [self._f32(grid.axis_coords(a)) for a in range(3)]
        cbufs = [self._buf(c) for c in coords]
        need_vols = parts or mode != "hull"
        planes, slots, wts = [], [], []
        for a in range(3):
            ua, va = PLANE_AXES[a]
            ids = [int(pk.view_sheet[a])]
            slot = np.full((grid.shape[a], 2), -1, np.int32)
            wt = np.zeros((grid.shape[a], 2), np.float32)
            if need_vols:
                K = int(pk.stack_count[a])
                first = int(pk.stack_first[a])
                k, wt = self._pairs(
                    coords[a], K, pk.stack_m0[a], pk.stack_spacing[a], pk.stack_h[a], pk.n
                )
                where = {}
                for j in range(2):
                    i = k + j  # PSPS index 0..K+1; sheets are 1..K
                    gid = first + i - 1
                    ok = (wt[:, j] > 0) & (i >= 1) & (i <= K)
                    ok[ok] &= sh.edge_counts[gid[ok]] > 0
                    for r in np.flatnonzero(ok):
                        g = int(gid[r])
                        if g not in where:
                            where[g] = len(ids)
                            ids.append(g)
                        slot[r, j] = where[g]
            nu, nv = grid.shape[ua], grid.shape[va]
            plane = self._out(4 * len(ids) * nu * nv)
            vec = self.vectorize and nv % 8 == 0
            gs, ls = self._lsize((nv // 8 if vec else nv, nu, len(ids)), vec)
            self._run(
                "k_sheet_plane8" if vec else "k_sheet_plane",
                gs,
                *sh.args(),
                self._buf(np.asarray(ids, np.int32)),
                cbufs[ua],
                np.int32(nu),
                cbufs[va],
                np.int32(nv),
                np.float32(1.0 / pk.delta),
                np.int32(pk.n),
                plane,
                lsize=ls,
            )
            planes.append(plane)
            slots.append(self._buf(slot))
            wts.append(self._buf(np.ascontiguousarray(wt, np.float32)))
        field, out = self._host_out(grid.shape)
        extra, outp = self._host_out((6, *grid.shape)) if parts else (None, self._out(4))
        vec = self.vectorize and nz % 8 == 0
        gs, ls = self._lsize((nz // 8 if vec else nz, ny, nx), vec)
        kname = ("k_grid_voxels8_" if vec else "k_grid_voxels_") + mode
        kname += "_parts" if parts else ""
        self._run(
            kname,
            gs,
            *planes,
            *slots,
            *wts,
            np.int32(nx),
            np.int32(ny),
            np.int32(nz),
            np.float32(pk.eps),
            out,
            outp,
            lsize=ls,
        )
        self._sync(field, out)
        if not parts:
            return field
        self._sync(extra, outp)
        d = dict(zip(("side", "front", "top", "x", "y", "z"), extra, strict=True))
        d["field"] = field
        return d
