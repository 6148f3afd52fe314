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

On CPU devices (``skip``, default there) step (1) is ``k_sheet_columns``
(a work-item per column, H only in each edge's transition run) and step (3)
``k_grid_voxels8s_*`` (8-voxel rows whose views / stacks are exactly 0 or 1
read their value from ``k_consensus_table``), writing into the caller's
output slab in place; bit-identical to the plain kernels
(tests/test_field_skip.py).
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from importlib import resources

import numpy as np

from ..errors import BackendUnavailable, NeusogaError
from ..grid import GridSpec
from ..memstat import big_empty
from .base import KernelBackend, writable_volume
from .plan import BlockPlan, ModelPlan, SheetTable, StackTable, opencl_source_prelude, plane_axes

INSTALL_HINT = 'pip install "neusoga-warp[opencl]"'
BASE_OPTIONS = ("-cl-std=CL1.2",)
KERNEL_FILE = "neusoga.cl"
#: points per launch of the per-point kernels (bounds device memory)
POINT_CHUNK = 1 << 20
#: work-group size along the contiguous axis of the grid kernels; None: the
#: implementation chooses for the float8 kernels, SCALAR_LOCAL_SIZE for the
#: scalar ones (measured on PoCL pthread, see the module docstring).
GRID_LOCAL_SIZE: int | None = None
SCALAR_LOCAL_SIZE = 32
#: entries of the constant-case table of the skipping voxel kernels (neusoga.cl)
TABLE_SIZE = 80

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


def kernel_file_text() -> str:
    """``neusoga.cl`` as shipped in the ``neusoga_warp.kernels`` package."""
    try:
        return resources.files("neusoga_warp.kernels").joinpath(KERNEL_FILE).read_text()
    except (ModuleNotFoundError, FileNotFoundError, OSError) as exc:
        raise BackendUnavailable(
            f"OpenCL kernel source {KERNEL_FILE} not found in neusoga_warp.kernels ({exc})"
        ) from None


def kernel_source() -> str:
    """The program text: the planner's H table (`plan.opencl_source_prelude`), then neusoga.cl."""
    return opencl_source_prelude() + kernel_file_text()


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
                raise BackendUnavailable(_build_failure(exc)) from None
            _PROGRAMS[key] = prg
            BUILD_COUNT += 1
        return prg


#: how a build failure that is a platform limit (PoCL's LLVM does not know the CPU)
#: begins; `.ci/run` reads it to tell that case from every other OpenCL failure
UNKNOWN_CPU = "OpenCL cannot compile kernels on this CPU"


def _build_failure(exc) -> str:
    """The one-line reason for a failed program build (a known PoCL limit explained)."""
    msg = " | ".join(m for m in str(exc).strip().splitlines() if m)
    if "unknown target CPU" in msg:
        return (
            UNKNOWN_CPU + ": the PoCL driver's LLVM does not "
            "recognise it and asks clang for target CPU 'generic', which clang refuses "
            "(seen with pocl-binary-distribution 3.0 on AMD family 26, Zen 5); use "
            "--backend warp (the default) or numpy, or a PoCL built with a newer LLVM. "
            "PoCL said: " + msg[:1500]
        )
    return "OpenCL program build failed: " + msg[:2000]


#: a kernel that any working OpenCL C compiler builds (`OpenCLBackend.probe`)
PROBE_SOURCE = "__kernel void neusoga_probe(__global float *a) { a[get_global_id(0)] = 1.0f; }"
_PROBED: dict = {}


def _compiles(cl, pi: int, di: int, dev) -> str | None:
    """None if the device's compiler builds `PROBE_SOURCE`, else why not (once per device;
    in the device's shared context, `_context`)."""
    key = (pi, di)
    if key not in _PROBED:
        try:
            ctx = _context(cl, pi, di, dev)
        except cl.Error as exc:  # a device that lists but will not open
            _PROBED[key] = "OpenCL context creation failed: " + " ".join(str(exc).split())[:500]
            return _PROBED[key]
        try:
            cl.Program(ctx, PROBE_SOURCE).build(options=list(BASE_OPTIONS))
            _PROBED[key] = None
        except cl.Error as exc:
            _PROBED[key] = _build_failure(exc)
    return _PROBED[key]


@dataclass
class _Sheets:
    """Uploaded `plan.SheetTable`: the kernels' SHEET_ARGS, 1 / delta and n."""

    args: tuple
    inv_delta: np.float32
    n: np.int32


class OpenCLBackend(KernelBackend):
    """NeuSOGA fields on an OpenCL device (float32)."""

    name = "opencl"
    #: Memory per voxel of a slab beyond the final output: the block returned to
    #: `Backend.evaluate_grid` (4 B; CPU devices write it in place), a device
    #: copy of it on GPUs (4 B), x-stack planes (<= 2 sheets per x row: 8 B),
    #: y/z-stack planes and views (~4 (K_y + K_z + 3) / N B; <= 16 B down to
    #: N = 32 with K = 64).  Parts mode: Backend multiplies this by 7.
    working_bytes_per_voxel = 32

    def __init__(
        self,
        device: str | None = None,
        *,
        build_options: tuple[str, ...] = (),
        skip: bool | None = None,
    ):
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
        #: alignment (bytes) of a host array the kernels may write in place
        self.host_align = max(128, int(dev.mem_base_addr_align) // 8)
        #: grids: the kernels that skip constant runs and cases (bit-identical to the
        #: plain ones); default on CPU devices (a work-item per plane column)
        self.skip = _type_name(cl, dev) == "cpu" if skip is None else bool(skip)
        self._kernels = {}
        self._tables = {}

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
                # a device whose compiler cannot build a kernel is not usable
                why_not = _compiles(cl, pi, di, dev)
                infos.append(
                    BackendInfo(
                        "opencl",
                        f"opencl:{pi}:{di}",
                        why_not is None,
                        why_not
                        or f"{plat.name.strip()} / {dev.name.strip()} ({_type_name(cl, dev)}, "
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

    def _check_alloc(self, nbytes: int):
        if nbytes > self.max_alloc:
            raise NeusogaError(
                f"OpenCL buffer of {nbytes >> 20} MiB exceeds the device limit "
                f"({self.max_alloc >> 20} MiB)"
            )

    def _out(self, nbytes: int):
        self._check_alloc(nbytes)
        return self._cl.Buffer(self.ctx, self._cl.mem_flags.READ_WRITE, size=max(int(nbytes), 4))

    def _host_out(self, shape, host=None):
        """A host array and a device buffer over it (USE_HOST_PTR: zero-copy on CPU devices);
        ``host``: a contiguous float32 array of ``shape`` to use (else a new aligned one)."""
        cl = self._cl
        if host is None:
            host = big_empty(shape)
        self._check_alloc(host.nbytes)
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

    def _elementwise(self, name, count, *args) -> np.ndarray:
        """A per-item kernel writing one float32 output of ``count``; the host copy."""
        out = self._out(4 * count)
        if count:
            self._run(name, (count,), *args, out)
        return self._read(out, (count,))

    @staticmethod
    def _f32(x):
        return np.ascontiguousarray(np.asarray(x, dtype=np.float64), dtype=np.float32)

    # -- uploads ---------------------------------------------------------------
    def _upload_sheets(self, t: SheetTable) -> _Sheets:
        args = (
            self._buf(t.edges),
            self._buf(t.edge_nrm),
            self._buf(t.bin_start),
            self._buf(t.bin_edges),
            np.int32(t.nbins),
            np.float32(t.bin_lo),
            np.float32(t.bin_width),
        )
        return _Sheets(args, np.float32(t.inv_delta), np.int32(t.n))

    def _stack_bufs(self, st: StackTable):
        stack_i = np.concatenate([st.first, st.count, [st.psps_n]]).astype(np.int32)
        stack_f = np.concatenate([st.m0, st.spacing, st.h]).astype(np.float32)
        return self._buf(stack_i), self._buf(stack_f)

    def _upload_model(self, mp: ModelPlan):
        return self._upload_sheets(mp.sheets), *self._stack_bufs(mp.stacks)

    # -- primitives ----------------------------------------------------------
    def transition(self, s, n):
        from ..reference.transition import check_order

        n = check_order(n)
        s = self._f32(s)
        out = self._elementwise(
            "k_transition", s.size, self._buf(s.ravel()), np.int32(s.size), np.int32(n)
        )
        return out.reshape(s.shape)

    def _csg(self, op, a, *arrays):
        arrs = np.broadcast_arrays(*[np.asarray(x, np.float64) for x in arrays])
        flat = [self._f32(x).ravel() for x in arrs]
        flat += [flat[0]] * (3 - len(flat))
        count = flat[0].size
        bufs = [self._buf(f) for f in flat]
        out = self._elementwise("k_csg", count, *bufs, np.int32(count), np.float32(a), np.int32(op))
        return out.reshape(arrs[0].shape)

    def _sheet_points(self, sh: _Sheets, uv):
        n_pts = len(uv)
        return self._elementwise(
            "k_sheet_points",
            n_pts,
            *sh.args,
            np.int32(0),
            self._buf(uv),
            np.int32(n_pts),
            sh.inv_delta,
            sh.n,
        )

    def _stack_points(self, sh: _Sheets, st: StackTable, axis, pts):
        a = int(axis)
        n_pts = len(pts)
        return self._elementwise(
            "k_stack_points",
            n_pts,
            *sh.args,
            np.int32(st.first[a]),
            np.int32(st.count[a]),
            np.float32(st.m0[a]),
            np.float32(st.spacing[a]),
            np.float32(st.h[a]),
            np.int32(a),
            self._buf(pts),
            np.int32(n_pts),
            sh.inv_delta,
            sh.n,
            np.int32(st.psps_n),
        )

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
        return self._read(ok, (cnt,), np.int32).astype(np.int64), self._read(ow, (cnt, 2))

    # -- model level ----------------------------------------------------------
    def _model_points(self, mp, dev, q, mode, parts, eps):
        sh, stack_i, stack_f = dev
        total = len(q)
        field = np.empty(total, np.float32)
        extra = np.empty((6, total), np.float32) if parts else None
        kname = f"k_model_points_{mode}" + ("_parts" if parts else "")
        for c0 in range(0, total, POINT_CHUNK):
            c = q[c0 : c0 + POINT_CHUNK]
            cnt = len(c)
            out = self._out(4 * cnt)
            outp = self._out(4 * 6 * cnt if parts else 4)
            self._run(
                kname,
                (cnt,),
                *sh.args,
                stack_i,
                stack_f,
                self._buf(c),
                np.int32(cnt),
                sh.inv_delta,
                sh.n,
                np.float32(eps),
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

    def _table(self, mode: str, eps: float):
        """The device buffer of ``k_consensus_table`` for (mode, eps), made once."""
        key = (mode, float(np.float32(eps)))
        buf = self._tables.get(key)
        if buf is None:
            from ..reference.consensus import CONSENSUS_CODES

            buf = self._out(4 * TABLE_SIZE)
            self._run(
                "k_consensus_table",
                (TABLE_SIZE,),
                np.int32(CONSENSUS_CODES[mode]),
                np.float32(eps),
                buf,
            )
            self._tables[key] = buf
        return buf

    def _max_block_voxels(self, grid: GridSpec, parts: bool) -> int:
        """No buffer may exceed CL_DEVICE_MAX_MEM_ALLOC_SIZE (parts: six volumes in one)."""
        return self.max_alloc // (4 * (6 if parts else 1))

    def _lsize(self, gsize, vec: bool):
        L = self.grid_local_size
        if L is None and not vec:
            L = min(SCALAR_LOCAL_SIZE, int(self.cl_device.max_work_group_size))
        if L is None:
            return gsize, None
        return (-(-gsize[0] // L) * L, *gsize[1:]), (L,) + (1,) * (len(gsize) - 1)

    def _block(self, mp, dev, bp: BlockPlan, mode, parts, eps, out=None):
        sh = dev[0]
        nx, ny, nz = bp.grid.shape
        cbufs = [self._buf(c) for c in bp.coords]
        planes, slots, wts = [], [], []
        for a, ap in enumerate(bp.axes):
            ua, va = plane_axes(a)
            nu, nv = bp.grid.shape[ua], bp.grid.shape[va]
            plane = self._out(4 * len(ap.slot_sheet) * nu * nv)
            if self.skip:  # a work-item per column, H only in the transitions
                kname, gs, ls = "k_sheet_columns", (nu, len(ap.slot_sheet)), None
            else:
                vec = self.vectorize and nv % 8 == 0
                gs, ls = self._lsize((nv // 8 if vec else nv, nu, len(ap.slot_sheet)), vec)
                kname = "k_sheet_plane8" if vec else "k_sheet_plane"
            self._run(
                kname,
                gs,
                *sh.args,
                self._buf(ap.slot_sheet),
                cbufs[ua],
                np.int32(nu),
                cbufs[va],
                np.int32(nv),
                sh.inv_delta,
                sh.n,
                plane,
                lsize=ls,
            )
            planes.append(plane)
            slots.append(self._buf(ap.slot))
            wts.append(self._buf(ap.weight))
        # into the caller's slab (skip=False: as before, a copy); the skipping voxel
        # kernels store unaligned vectors, the plain float8 ones aligned
        align = 4 if self.skip and not parts else self.host_align
        dest = (
            out
            if self.skip and out is not None and writable_volume(out, bp.grid.shape, align)
            else None
        )
        field, out = self._host_out(bp.grid.shape, dest)
        extra, outp = self._host_out((6, *bp.grid.shape)) if parts else (None, self._out(4))
        vec = self.vectorize and nz % 8 == 0
        if self.skip and vec and not parts:
            gs, ls = self._lsize((nz // 8, ny, nx), vec)
            self._run(
                "k_grid_voxels8s_" + mode,
                gs,
                *planes,
                *slots,
                *wts,
                np.int32(nx),
                np.int32(ny),
                np.int32(nz),
                np.float32(eps),
                self._table(mode, eps),
                out,
                lsize=ls,
            )
            return self._sync(field, out)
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
            np.float32(eps),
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
