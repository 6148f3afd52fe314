"""The Warp backend: float32 kernels on the CPU (all cores) or a CUDA device.

Warp is imported and initialised only when a `WarpBackend` is constructed (or
`WarpBackend.probe` is called), never by importing ``neusoga_warp``.

* Devices: ``"cpu"``, ``"cuda"``, ``"cuda:N"``, ``"auto"`` (CUDA if present,
  else the CPU; the choice and why are in ``auto_reason``).
* The model is packed once (`neusoga_warp.packed.pack_model`) and uploaded.
* Arbitrary points: one fused per-point kernel.
* Regular grids (``grid_path="separable"``, the default): each needed sheet is
  evaluated once per (u, v) column of the block into a plane, the PSPS
  (knot, weight) pair once per w sample, then one per-voxel kernel blends
  and combines them and writes only the final volume.  ``"direct"`` fuses
  everything per voxel without planes (about 3x more sheet work; kept to
  prove the separable path).
* Warp runs one CPU launch on one thread, so CPU launches are split into
  disjoint flat index ranges launched from a thread pool (ctypes releases the
  GIL during the kernel).  Threads: ``threads=`` or ``NEUSOGA_THREADS``, else
  ``os.cpu_count()``.
* The kernel cache honours ``WARP_CACHE_PATH``; if the default (home) cache is
  not writable it falls back to a private folder under the temp directory.
"""

from __future__ import annotations

import itertools
import logging
import os
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ..errors import BackendUnavailable, NeusogaError
from ..grid import GridSpec
from ..model import Model, Sheet, Stack
from ..packed import PackedModel, pack_model, pack_sheets
from ..reference.consensus import CONSENSUS_CODES
from ..reference.psps import check_tau
from ..reference.transition import check_order
from .base import PART_NAMES, Backend, KernelCSG

log = logging.getLogger("neusoga_warp")

INSTALL_HINT = "pip install warp-lang"
#: a CPU launch is split only when every part gets at least this many items
MIN_ITEMS_PER_TASK = 16384
#: parts per thread: ranges are uneven in cost (sheets differ), so over-split a little
TASKS_PER_THREAD = 4
#: voxels of one kernel block at most (flat int32 indices inside the kernels)
MAX_BLOCK_VOXELS = 1 << 30

_init_lock = threading.Lock()
_cache_note: str | None = None  # how the kernel cache folder was chosen (first init wins)


def _import_warp():
    try:
        import warp as wp
    except Exception as exc:  # ImportError, or a broken native library
        raise BackendUnavailable(
            f"warp backend unavailable: cannot import warp ({exc}); {INSTALL_HINT}"
        ) from None
    return wp


def _warp_initialized() -> bool:
    ctx = sys.modules.get("warp._src.context")
    return ctx is not None and getattr(ctx, "runtime", None) is not None


def _writable_dir(path: str) -> bool:
    """Can we create ``path`` and write a file in it (a real try: root ignores mode bits)?"""
    try:
        os.makedirs(path, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".neusoga-probe-", dir=path)
        os.close(fd)
        os.unlink(tmp)
        return True
    except OSError:
        return False


def _default_cache_root(wp) -> str:
    try:
        from warp._src.thirdparty import appdirs

        return appdirs.user_cache_dir(appname="warp", appauthor="NVIDIA", version=wp.config.version)
    except Exception:
        return os.path.join(os.path.expanduser("~"), ".cache", "warp", wp.config.version)


def _configure_cache(wp) -> str:
    """Pick a writable kernel cache before ``wp.init()``; returns a one-line note."""
    if wp.config.kernel_cache_dir:
        chosen, how = wp.config.kernel_cache_dir, "warp.config.kernel_cache_dir"
        root = chosen
    elif os.environ.get("WARP_CACHE_PATH"):
        chosen, how = os.environ["WARP_CACHE_PATH"], "WARP_CACHE_PATH"
        root = os.path.join(os.path.realpath(chosen), wp.config.version)
    else:
        root = _default_cache_root(wp)
        chosen, how = root, "default"
    if _writable_dir(root):
        return f"kernel cache {root} ({how})"
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    fallback = os.path.join(tempfile.gettempdir(), f"neusoga-warp-cache-{uid}", wp.config.version)
    if not _writable_dir(fallback):
        fallback = tempfile.mkdtemp(prefix="neusoga-warp-cache-")
    wp.config.kernel_cache_dir = fallback
    note = f"kernel cache {chosen} ({how}) is not writable; using {fallback}"
    log.warning(note)
    return note


def _ensure_warp(verbose: bool = False):
    """Import, configure and initialise Warp once per process."""
    global _cache_note
    wp = _import_warp()
    with _init_lock:
        if not _warp_initialized():
            _cache_note = _configure_cache(wp)
            if not verbose and wp.config.log_level < wp.LOG_WARNING:
                wp.config.log_level = wp.LOG_WARNING  # no greeting / per-module lines on stdout
            try:
                wp.init()
            except Exception as exc:
                raise BackendUnavailable(
                    f"warp backend unavailable: warp.init() failed ({exc}); {INSTALL_HINT}"
                ) from None
        elif _cache_note is None:
            _cache_note = f"kernel cache {wp.config.kernel_cache_dir} (warp initialised elsewhere)"
    return wp


def _cuda_unavailable_reason(wp) -> str:
    """Why Warp has no CUDA device here, in a few words."""
    rt = sys.modules["warp._src.context"].runtime
    if not getattr(rt, "is_cuda_enabled", True):
        return "this warp-lang build has no CUDA support"
    if getattr(rt, "driver_version", None) is None:
        extra = ""
        if getattr(rt, "nvrtc_supported_archs", None):
            extra = " (Warp can still compile CUDA code with NVRTC, not run it)"
        return "no NVIDIA CUDA driver found" + extra
    if wp.get_cuda_device_count() == 0:
        return "the CUDA driver reports no device"
    return "unknown"


def _resolve_device(wp, device: str | None) -> tuple[str, str | None]:
    """(warp device alias, auto reason or None)."""
    dev = (device or "auto").strip().lower()
    if dev == "auto":
        if wp.is_cuda_available():
            return "cuda:0", "auto chose cuda:0 (CUDA is available)"
        return "cpu", f"auto chose cpu: CUDA is not available ({_cuda_unavailable_reason(wp)})"
    if dev == "cpu":
        return "cpu", None
    if dev == "cuda" or dev.startswith("cuda:"):
        if not wp.is_cuda_available():
            raise BackendUnavailable(
                f"{dev} requested but CUDA is not available: {_cuda_unavailable_reason(wp)}"
            )
        idx = 0 if dev == "cuda" else dev.split(":", 1)[1]
        try:
            idx = int(idx)
        except ValueError:
            raise BackendUnavailable(f"warp device {device!r} is not of the form cuda:N") from None
        count = wp.get_cuda_device_count()
        if not 0 <= idx < count:
            raise BackendUnavailable(f"{dev} requested but only {count} CUDA device(s) exist")
        return f"cuda:{idx}", None
    raise BackendUnavailable(f"warp device {device!r} is not one of cpu, cuda, cuda:N, auto")


def _thread_count(threads: int | None) -> int:
    if threads is None:
        raw = os.environ.get("NEUSOGA_THREADS", "").strip()
        if raw:
            try:
                threads = int(raw)
            except ValueError:
                raise NeusogaError(f"NEUSOGA_THREADS must be an integer, got {raw!r}") from None
    if threads is None:
        threads = os.cpu_count() or 1
    if threads < 1:
        raise NeusogaError(f"thread count must be >= 1, got {threads}")
    return int(threads)


@dataclass
class _Prepared:
    """One model on the device: packed arrays, the kernel structs, host-side stack data."""

    packed: PackedModel
    sheets: object  # warp_field.SheetSet
    stacks: object  # warp_field.StackSet
    nonempty: np.ndarray  # (S,) bool: sheet has edges
    keep: list = field(default_factory=list)  # device arrays kept alive


class WarpBackend(KernelCSG, Backend):
    """Float32 Warp kernels; ``device`` is ``cpu``, ``cuda``, ``cuda:N`` or ``auto``.

    Parameters
    ----------
    threads : int, optional
        CPU threads (default ``NEUSOGA_THREADS`` or ``os.cpu_count()``); ignored on CUDA.
    grid_path : "separable" | "direct"
        Regular-grid strategy (see module docstring).
    verbose : bool
        Print the kernel compile/load time once to stderr (it is always logged
        at INFO level to the ``neusoga_warp`` logger).
    """

    name = "warp"
    # Working set of a slab beyond the output: the block buffer the kernel writes
    # (4 B), the x-stack planes (up to two (y, z) planes per x row: 8 B), the
    # y/z stack planes and the three views (4 K / ny + 4 K / nz + a few B per voxel
    # for K <= 64, ny, nz >= 64), rounded up.
    working_bytes_per_voxel = 24

    def __init__(
        self,
        device: str | None = None,
        *,
        threads: int | None = None,
        grid_path: str = "separable",
        verbose: bool = False,
    ):
        if grid_path not in ("separable", "direct"):
            raise NeusogaError(f"grid_path must be 'separable' or 'direct', got {grid_path!r}")
        wp = _ensure_warp(verbose)
        alias, reason = _resolve_device(wp, device)
        super().__init__(alias)
        self.auto_reason = reason
        self.device_choice = reason or f"{alias} (requested)"
        self.cache_note = _cache_note
        self.cache_dir = wp.config.kernel_cache_dir
        self.verbose = verbose
        self.grid_path = grid_path
        self._wp = wp
        self._dev = wp.get_device(alias)
        self.threads = _thread_count(threads) if self._dev.is_cpu else 1
        self._pool: ThreadPoolExecutor | None = None
        self._load_lock = threading.Lock()
        self.compile_seconds: float | None = None
        self._kernels = None

    # -- introspection ------------------------------------------------------
    @classmethod
    def probe(cls):
        """`BackendInfo` for every Warp device usable here, and why CUDA is not."""
        from . import BackendInfo

        try:
            wp = _ensure_warp()
        except BackendUnavailable as exc:
            return [BackendInfo("warp", "-", False, str(exc))]
        infos = [
            BackendInfo(
                "warp", "cpu", True, f"warp {wp.config.version}, {_thread_count(None)} CPU threads"
            )
        ]
        if wp.is_cuda_available():
            for i in range(wp.get_cuda_device_count()):
                d = wp.get_device(f"cuda:{i}")
                infos.append(BackendInfo("warp", f"cuda:{i}", True, f"{d.name} (sm_{d.arch})"))
        else:
            infos.append(BackendInfo("warp", "cuda", False, _cuda_unavailable_reason(wp)))
        return infos

    @property
    def kernels(self):
        """The `neusoga_warp.kernels.warp_field` module, compiled and loaded on first use."""
        if self._kernels is None:
            with self._load_lock:
                if self._kernels is None:
                    from ..kernels import warp_field

                    t0 = time.perf_counter()
                    self._wp.load_module(warp_field, device=self._dev)
                    self.compile_seconds = time.perf_counter() - t0
                    msg = (
                        f"warp kernels ready on {self.device} in {self.compile_seconds:.2f} s "
                        f"(compile or cache load; {self.cache_note})"
                    )
                    log.info(msg)
                    if self.verbose:
                        print(msg, file=sys.stderr)
                    self._kernels = warp_field
        return self._kernels

    # -- launching ----------------------------------------------------------
    def _ranges(self, total: int, cost: int = 1) -> list[tuple[int, int]]:
        min_items = max(1, MIN_ITEMS_PER_TASK // max(int(cost), 1))
        if self.threads <= 1 or total < 2 * min_items:
            return [(0, total)]
        parts = min(self.threads * TASKS_PER_THREAD, total // min_items)
        bounds = np.linspace(0, total, parts + 1).astype(np.int64)
        return [(int(a), int(b - a)) for a, b in itertools.pairwise(bounds) if b > a]

    def _launch(self, kernel, total: int, inputs_at, outputs, cost: int = 1):
        """Launch ``kernel`` over flat items [0, total): ``inputs_at(offset)`` gives the inputs.

        ``cost``: work of one item in units of a point (a row kernel: the row length).

        On the CPU the range is split into disjoint parts run by a thread pool;
        ``wp.launch`` on the CPU is synchronous, so each part is done when its
        future returns.  On CUDA one launch (asynchronous; readers synchronise).
        """
        if total <= 0:
            return
        wp = self._wp
        ranges = self._ranges(total, cost)
        if len(ranges) == 1:
            wp.launch(kernel, dim=total, inputs=inputs_at(0), outputs=outputs, device=self._dev)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="neusoga-warp")
        futs = [
            self._pool.submit(
                wp.launch, kernel, dim=n, inputs=inputs_at(off), outputs=outputs, device=self._dev
            )
            for off, n in ranges
        ]
        for f in futs:
            f.result()

    def _to_device(self, a: np.ndarray, dtype=None):
        """Upload a contiguous array (aliased on the CPU, copied to CUDA)."""
        wp = self._wp
        a = np.ascontiguousarray(a)
        if self._dev.is_cpu:
            return wp.array(a, dtype=dtype, device=self._dev, copy=False)
        return wp.array(a, dtype=dtype, device=self._dev)

    def _f32(self, x) -> tuple[object, tuple]:
        a = np.ascontiguousarray(np.asarray(x, dtype=np.float32))
        return self._to_device(a.reshape(-1), self._wp.float32), a.shape

    def _out(self, shape):
        """(host array, device array) for a float32 output (same memory on the CPU)."""
        wp = self._wp
        if self._dev.is_cpu:
            host = np.empty(shape, dtype=np.float32)
            return host, wp.array(
                host.reshape(-1) if len(shape) == 1 else host,
                dtype=wp.float32,
                device=self._dev,
                copy=False,
            )
        return None, wp.empty(shape, dtype=wp.float32, device=self._dev)

    @staticmethod
    def _host(host, dev_arr):
        return host if host is not None else dev_arr.numpy()

    # -- packing ------------------------------------------------------------
    def _sheet_set(self, edges, bin_start, bin_edges, nbins, bin_lo, bin_width, delta, n, keep):
        wf = self.kernels
        wp = self._wp
        edges = np.asarray(edges, np.float32).reshape(-1, 4)
        e64 = edges.astype(np.float64)
        dx = e64[:, 2] - e64[:, 0]
        dy = e64[:, 3] - e64[:, 1]
        length = np.sqrt(dx * dx + dy * dy)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(dx != 0.0, np.sign(dx) / (length * float(delta)), 0.0)
        if len(edges) == 0:  # never read (every bin is empty); Warp wants a real buffer
            edges = np.zeros((1, 4), np.float32)
            scale = np.zeros(1)
        be = np.asarray(bin_edges, np.int32)
        if len(be) == 0:
            be = np.zeros(1, np.int32)
        ss = wf.SheetSet()
        arrs = [
            self._to_device(edges, wp.vec4),
            self._to_device(scale.astype(np.float32), wp.float32),
            self._to_device(np.asarray(bin_start, np.int32), wp.int32),
            self._to_device(be, wp.int32),
        ]
        ss.edges, ss.edge_scale, ss.bin_start, ss.bin_edges = arrs
        keep.extend(arrs)
        ss.nbins = int(nbins)
        ss.bin_lo = float(bin_lo)
        ss.bin_width = float(bin_width)
        ss.inv_delta = float(np.float32(1.0 / float(delta)))
        ss.n = int(n)
        return ss

    def _stack_set(self, first, count, m0, spacing, h):
        wf, wp = self.kernels, self._wp
        st = wf.StackSet()
        st.first = wp.vec3i(*[int(x) for x in first])
        st.count = wp.vec3i(*[int(x) for x in count])
        st.m0 = wp.vec3(*[float(np.float32(x)) for x in m0])
        st.spacing = wp.vec3(*[float(np.float32(x)) for x in spacing])
        st.h = wp.vec3(*[float(np.float32(x)) for x in h])
        return st

    def _prepare(self, model: Model) -> _Prepared:
        pk = pack_model(model)
        keep: list = []
        ss = self._sheet_set(
            pk.edges,
            pk.bin_start,
            pk.bin_edges,
            pk.nbins,
            pk.bin_lo,
            pk.bin_width,
            pk.delta,
            pk.n,
            keep,
        )
        st = self._stack_set(
            pk.stack_first, pk.stack_count, pk.stack_m0, pk.stack_spacing, pk.stack_h
        )
        nonempty = np.diff(pk.sheet_edge_start) > 0
        return _Prepared(pk, ss, st, nonempty, keep)

    def _single_stack(self, stack: Stack, delta: float, n: int, tau: float, keep: list):
        edges, _ses, bs, be, width = pack_sheets(stack.sheets, delta)
        from ..packed import DEFAULT_BIN_LO

        nbins = (len(bs) - 1) // max(len(stack.sheets), 1)
        ss = self._sheet_set(edges, bs, be, nbins, DEFAULT_BIN_LO, width, delta, n, keep)
        first, count, m0, spacing, h = [0] * 3, [1] * 3, [0.0] * 3, [1.0] * 3, [0.5] * 3
        a = stack.axis
        count[a] = len(stack.sheets)
        m0[a] = stack.first_knot
        spacing[a] = stack.spacing
        h[a] = tau * stack.spacing / 2.0
        return ss, self._stack_set(first, count, m0, spacing, h)

    # -- primitives ---------------------------------------------------------
    def transition(self, s, n):
        n = check_order(n)
        s_d, shape = self._f32(s)
        host, out = self._out((int(np.prod(shape, dtype=np.int64)),))
        self._launch(self.kernels.transition_kernel, out.shape[0], lambda o: [s_d, n, o], [out])
        return self._host(host, out).reshape(shape)

    def _csg(self, op, a, *arrays):
        arrays = np.broadcast_arrays(*[np.asarray(x, np.float64) for x in arrays])
        shape = arrays[0].shape
        devs = [self._f32(x)[0] for x in arrays]
        while len(devs) < 3:
            devs.append(devs[0])
        host, out = self._out((int(np.prod(shape, dtype=np.int64)),))
        self._launch(
            self.kernels.csg_kernel,
            out.shape[0],
            lambda o: [op, devs[0], devs[1], devs[2], float(a), o],
            [out],
        )
        return self._host(host, out).reshape(shape)

    def sheet_field(self, sheet: Sheet, uv, *, delta, n):
        n = check_order(n)
        if not delta > 0:
            raise NeusogaError(f"delta must be > 0, got {delta}")
        uv = np.asarray(uv, np.float32).reshape(-1, 2)
        keep: list = []
        edges, _ses, bs, be, width = pack_sheets([sheet], delta)
        from ..packed import DEFAULT_BIN_LO

        ss = self._sheet_set(edges, bs, be, len(bs) - 1, DEFAULT_BIN_LO, width, delta, n, keep)
        uv_d = self._to_device(uv, self._wp.vec2)
        host, out = self._out((len(uv),))
        self._launch(self.kernels.sheet_points_kernel, len(uv), lambda o: [ss, 0, uv_d, o], [out])
        return self._host(host, out)

    def stack_field(self, stack: Stack, points, *, delta, n, tau):
        n = check_order(n)
        check_tau(tau)
        pts = np.asarray(points, np.float32).reshape(-1, 3)
        keep: list = []
        ss, st = self._single_stack(stack, delta, n, tau, keep)
        p_d = self._to_device(pts, self._wp.vec3)
        host, out = self._out((len(pts),))
        self._launch(
            self.kernels.stack_points_kernel,
            len(pts),
            lambda o: [ss, st, stack.axis, p_d, o],
            [out],
        )
        return self._host(host, out)

    def psps_support(self, stack: Stack, w, *, n, tau):
        n = check_order(n)
        check_tau(tau)
        wp = self._wp
        w_d, _ = self._f32(w)
        p = w_d.shape[0]
        out = wp.empty(p, dtype=wp.vec2i, device=self._dev)
        m0, spacing, h = (
            float(np.float32(x))
            for x in (stack.first_knot, stack.spacing, tau * stack.spacing / 2.0)
        )
        K = len(stack.sheets)
        self._launch(
            self.kernels.psps_support_kernel,
            p,
            lambda o: [w_d, m0, spacing, h, K, n, o],
            [out],
        )
        return out.numpy().astype(np.int32).reshape(p, 2)

    # -- model level --------------------------------------------------------
    def _points(self, prepared: _Prepared, model: Model, q, mode, parts):
        wf, wp = self.kernels, self._wp
        q32 = np.ascontiguousarray(q, dtype=np.float32).reshape(-1, 3)
        p = len(q32)
        q_d = self._to_device(q32, wp.vec3)
        code = CONSENSUS_CODES[mode]
        eps = float(model.params.eps)
        ss, st = prepared.sheets, prepared.stacks
        if not parts:
            host, out = self._out((p,))
            self._launch(wf.field_points_kernel, p, lambda o: [ss, st, q_d, o, code, eps], [out])
            return self._host(host, out)
        host, out = self._out((p, len(PART_NAMES)))
        self._launch(wf.parts_points_kernel, p, lambda o: [ss, st, q_d, o, code, eps], [out])
        res = self._host(host, out)
        return {k: np.ascontiguousarray(res[:, c]) for c, k in enumerate(PART_NAMES)}

    def _grid_block(self, prepared: _Prepared, model: Model, grid: GridSpec, mode, parts):
        nx, ny, nz = grid.shape
        if nx > 1 and nx * ny * nz > MAX_BLOCK_VOXELS:
            # keep flat kernel indices in int32: evaluate in x sub-slabs
            rows = max(1, MAX_BLOCK_VOXELS // (ny * nz))
            blocks = [
                self._grid_block(prepared, model, grid.slab(i0, min(nx, i0 + rows)), mode, parts)
                for i0 in range(0, nx, rows)
            ]
            if parts:
                return {k: np.concatenate([b[k] for b in blocks]) for k in PART_NAMES}
            return np.concatenate(blocks)
        if self.grid_path == "direct" and not parts:
            return self._grid_direct(prepared, model, grid, mode)
        return self._grid_separable(prepared, model, grid, mode, parts)

    def _grid_direct(self, prepared: _Prepared, model: Model, grid: GridSpec, mode):
        wf = self.kernels
        xs, ys, zs = (self._f32(grid.axis_coords(a))[0] for a in range(3))
        code = CONSENSUS_CODES[mode]
        eps = float(model.params.eps)
        host, out = self._out((grid.size,))
        ss, st = prepared.sheets, prepared.stacks
        self._launch(
            wf.field_grid_direct_kernel,
            grid.size,
            lambda o: [ss, st, xs, ys, zs, o, code, eps],
            [out],
        )
        return self._host(host, out).reshape(grid.shape)

    def _axis_planes(self, prepared: _Prepared, axis: int, coords, need_stacks):
        """Planes of one axis and the PSPS taps of its w samples (see `GridPlanes`).

        Returns (planes, taps, weights) device arrays.
        """
        wf, wp = self.kernels, self._wp
        pk = prepared.packed
        K = int(pk.stack_count[axis])
        ua, va = (a for a in range(3) if a != axis)
        us, vs = coords[ua], coords[va]
        nu, nv, n_w = us.shape[0], vs.shape[0], coords[axis].shape[0]
        plane_size = nu * nv
        slot_sheet = [int(pk.view_sheet[axis]), -1]  # slot 0: the view, slot 1: zeros
        taps = np.ones((n_w, 2), dtype=np.int64)  # every tap on the zero plane
        if need_stacks:
            knot = wp.empty(n_w, dtype=wp.int32, device=self._dev)
            weights = wp.empty(n_w, dtype=wp.vec2, device=self._dev)
            wp.launch(
                wf.psps_pairs_kernel,
                dim=n_w,
                inputs=[
                    coords[axis],
                    float(pk.stack_m0[axis]),
                    float(pk.stack_spacing[axis]),
                    float(pk.stack_h[axis]),
                    K,
                    pk.n,
                    0,
                ],
                outputs=[knot, weights],
                device=self._dev,
            )
            k = knot.numpy().astype(np.int64)
            b = weights.numpy()
            slot_of = np.ones(K + 2, dtype=np.int64)
            used = np.unique(np.concatenate([k[b[:, 0] > 0], k[b[:, 1] > 0] + 1]))
            for i in used:
                if 1 <= i <= K and prepared.nonempty[pk.stack_first[axis] + i - 1]:
                    slot_of[i] = len(slot_sheet)
                    slot_sheet.append(int(pk.stack_first[axis] + i - 1))
            taps[:, 0] = np.where(b[:, 0] > 0, slot_of[k], 1)
            taps[:, 1] = np.where(b[:, 1] > 0, slot_of[k + 1], 1)
        else:
            weights = wp.zeros(n_w, dtype=wp.vec2, device=self._dev)
        if len(slot_sheet) * plane_size >= 1 << 31:
            raise NeusogaError("block too large for int32 plane offsets; lower max_memory")
        taps_d = self._to_device((taps * plane_size).astype(np.int32), wp.vec2i)
        planes = wp.empty(len(slot_sheet) * plane_size, dtype=wp.float32, device=self._dev)
        slots_d = self._to_device(np.asarray(slot_sheet, np.int32), wp.int32)
        vchunk = nv if self._dev.is_cpu else 1
        total = len(slot_sheet) * nu * ((nv + vchunk - 1) // vchunk)
        ss = prepared.sheets
        self._launch(
            wf.sheet_planes_kernel,
            total,
            lambda o: [ss, slots_d, us, vs, vchunk, o],
            [planes],
            cost=vchunk,
        )
        return planes, taps_d, weights

    def _grid_separable(self, prepared: _Prepared, model: Model, grid: GridSpec, mode, parts):
        wf = self.kernels
        coords = [self._f32(grid.axis_coords(a))[0] for a in range(3)]
        need_stacks = parts or mode != "hull"
        gp = wf.GridPlanes()
        gp.planes_x, gp.taps_x, gp.weights_x = self._axis_planes(prepared, 0, coords, need_stacks)
        gp.planes_y, gp.taps_y, gp.weights_y = self._axis_planes(prepared, 1, coords, need_stacks)
        gp.planes_z, gp.taps_z, gp.weights_z = self._axis_planes(prepared, 2, coords, need_stacks)
        nx, ny, nz = grid.shape
        gp.nx, gp.ny, gp.nz = nx, ny, nz
        gp.zchunk = nz if self._dev.is_cpu else 1
        threads = nx * ny * ((nz + gp.zchunk - 1) // gp.zchunk)
        code = CONSENSUS_CODES[mode]
        eps = float(model.params.eps)
        if not parts:
            host, out = self._out((grid.size,))
            self._launch(
                wf.consensus_grid_kernel,
                threads,
                lambda o: [gp, o, code, eps],
                [out],
                cost=gp.zchunk,
            )
            return self._host(host, out).reshape(grid.shape)
        host, out = self._out((len(PART_NAMES), grid.size))
        self._launch(
            wf.parts_grid_kernel, threads, lambda o: [gp, o, code, eps], [out], cost=gp.zchunk
        )
        res = self._host(host, out)
        return {k: res[c].reshape(grid.shape) for c, k in enumerate(PART_NAMES)}

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
