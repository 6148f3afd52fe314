"""The Warp backend: float32 kernels on the CPU (all cores) or a CUDA device.

Warp is imported and initialised only when a `WarpBackend` is constructed (or
`WarpBackend.probe` is called), never by importing ``neusoga_warp``.

* Devices: ``"cpu"``, ``"cuda"``, ``"cuda:N"``, ``"auto"`` (CUDA if present,
  else the CPU; the choice and why are in ``auto_reason``).
* The host side is `neusoga_warp.backends.plan` (shared with OpenCL); this
  module uploads the planner's arrays and launches the kernels.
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

import numpy as np

from ..errors import BackendUnavailable, NeusogaError
from ..grid import GridSpec
from ..reference.consensus import CONSENSUS_CODES
from .base import PART_NAMES, KernelBackend, writable_volume
from .plan import BlockPlan, ModelPlan, SheetTable, StackTable, plane_axes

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


class WarpBackend(KernelBackend):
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
        skip: bool = True,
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
        #: grids on the CPU: plane columns that skip H's constant runs and voxel rows in
        #: native code (bit-identical; False: the plain kernels)
        self.skip = bool(skip)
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
    def kernels_loaded(self) -> bool:
        """Whether the kernels have been compiled or loaded yet (`kernels`: on first use)."""
        return self._kernels is not None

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
        """Upload a contiguous array (aliased on the CPU, copied to CUDA); never empty."""
        wp = self._wp
        a = np.ascontiguousarray(a)
        if a.size == 0:  # never read; Warp wants a real buffer
            a = np.zeros((1, *a.shape[1:]), dtype=a.dtype)
        if self._dev.is_cpu:
            return wp.array(a, dtype=dtype, device=self._dev, copy=False)
        return wp.array(a, dtype=dtype, device=self._dev)

    def _out(self, shape, host=None):
        """(host array, device array) for a float32 output (same memory on the CPU);
        ``host``: a contiguous float32 array of ``shape`` to write into (CPU)."""
        wp = self._wp
        if self._dev.is_cpu:
            if host is None:
                host = np.empty(shape, dtype=np.float32)
            dev_arr = wp.array(host.reshape(shape), dtype=wp.float32, device=self._dev, copy=False)
            return host, dev_arr
        return None, wp.empty(shape, dtype=wp.float32, device=self._dev)

    @staticmethod
    def _host(host, dev_arr):
        return host if host is not None else dev_arr.numpy()

    def _run(self, kernel, total: int, inputs_at, shape, cost: int = 1, host=None) -> np.ndarray:
        """Launch a kernel writing one float32 output of ``shape``; the host copy
        (``host``, when given and on the CPU: written in place)."""
        host, out = self._out(shape, host)
        self._launch(kernel, total, inputs_at, [out], cost=cost)
        return self._host(host, out)

    # -- uploads -------------------------------------------------------------
    def _upload_sheets(self, table: SheetTable):
        wp = self._wp
        ss = self.kernels.SheetSet()
        ss.edges = self._to_device(table.edges, wp.vec4)
        ss.edge_nrm = self._to_device(table.edge_nrm, wp.vec2)
        ss.bin_start = self._to_device(table.bin_start, wp.int32)
        ss.bin_edges = self._to_device(table.bin_edges, wp.int32)
        ss.nbins = table.nbins
        ss.bin_lo = table.bin_lo
        ss.bin_width = table.bin_width
        ss.inv_delta = table.inv_delta
        ss.n = table.n
        return ss

    def _stack_set(self, st: StackTable):
        wp = self._wp
        s = self.kernels.StackSet()
        s.first = wp.vec3i(*[int(x) for x in st.first])
        s.count = wp.vec3i(*[int(x) for x in st.count])
        s.m0 = wp.vec3(*[float(x) for x in st.m0])
        s.spacing = wp.vec3(*[float(x) for x in st.spacing])
        s.h = wp.vec3(*[float(x) for x in st.h])
        s.n = int(st.psps_n)
        return s

    def _upload_model(self, mp: ModelPlan):
        return self._upload_sheets(mp.sheets), self._stack_set(mp.stacks)

    # -- primitives ---------------------------------------------------------
    def transition(self, s, n):
        from ..reference.transition import check_order

        n = check_order(n)
        s32 = np.ascontiguousarray(s, dtype=np.float32)
        s_d = self._to_device(s32.reshape(-1), self._wp.float32)
        k = self.kernels.transition_kernel
        return self._run(k, s32.size, lambda o: [s_d, n, o], (s32.size,)).reshape(s32.shape)

    def _csg(self, op, a, *arrays):
        arrays = np.broadcast_arrays(*[np.asarray(x, np.float64) for x in arrays])
        shape = arrays[0].shape
        devs = [
            self._to_device(np.ascontiguousarray(x, np.float32).reshape(-1), self._wp.float32)
            for x in arrays
        ]
        devs += [devs[0]] * (3 - len(devs))
        size = int(np.prod(shape, dtype=np.int64))
        k = self.kernels.csg_kernel
        return self._run(k, size, lambda o: [op, *devs, float(a), o], (size,)).reshape(shape)

    def _sheet_points(self, ss, uv):
        uv_d = self._to_device(uv, self._wp.vec2)
        k = self.kernels.sheet_points_kernel
        return self._run(k, len(uv), lambda o: [ss, 0, uv_d, o], (len(uv),))

    def _stack_points(self, ss, st: StackTable, axis, pts):
        p_d = self._to_device(pts, self._wp.vec3)
        stacks = self._stack_set(st)
        k = self.kernels.stack_points_kernel
        return self._run(k, len(pts), lambda o: [ss, stacks, axis, p_d, o], (len(pts),))

    def _pairs(self, w, K, m0, spacing, h, n):
        wp = self._wp
        w_d = self._to_device(np.ascontiguousarray(w, np.float32), wp.float32)
        cnt = len(w)
        knot = wp.empty(max(cnt, 1), dtype=wp.int32, device=self._dev)
        weights = wp.empty(max(cnt, 1), dtype=wp.vec2, device=self._dev)
        self._launch(
            self.kernels.psps_pairs_kernel,
            cnt,
            lambda o: [w_d, float(m0), float(spacing), float(h), int(K), int(n), o],
            [knot, weights],
        )
        return knot.numpy()[:cnt].astype(np.int64), weights.numpy()[:cnt]

    # -- model level --------------------------------------------------------
    def _model_points(self, mp, dev, q, mode, parts, eps):
        ss, st = dev
        q_d = self._to_device(q, self._wp.vec3)
        ks = self.kernels.MODE_KERNELS[CONSENSUS_CODES[mode]]
        p = len(q)
        if not parts:
            return self._run(ks["points"], p, lambda o: [ss, st, q_d, o, eps], (p,))
        res = self._run(ks["points_parts"], p, lambda o: [ss, st, q_d, o, eps], (p, 7))
        return {k: np.ascontiguousarray(res[:, c]) for c, k in enumerate(PART_NAMES)}

    def _max_block_voxels(self, grid: GridSpec, parts: bool) -> int:
        return MAX_BLOCK_VOXELS  # flat kernel indices stay int32

    def _grid_block(self, prepared, model, grid: GridSpec, mode, parts, out=None):
        if self.grid_path == "direct" and not parts:
            return self._grid_direct(prepared, grid, mode, float(model.params.eps))
        return super()._grid_block(prepared, model, grid, mode, parts, out=out)

    def _grid_direct(self, prepared, grid: GridSpec, mode, eps):
        _mp, (ss, st) = prepared
        xs, ys, zs = (
            self._to_device(np.asarray(grid.axis_coords(a), np.float32), self._wp.float32)
            for a in range(3)
        )
        k = self.kernels.MODE_KERNELS[CONSENSUS_CODES[mode]]["grid_direct"]
        res = self._run(k, grid.size, lambda o: [ss, st, xs, ys, zs, o, eps], (grid.size,))
        return res.reshape(grid.shape)

    def _planes(self, ss, bp: BlockPlan, axis: int, coords):
        """(planes, slots, weights) device arrays of one axis of a block plan."""
        wf, wp = self.kernels, self._wp
        ap = bp.axes[axis]
        ua, va = plane_axes(axis)
        nu, nv = len(bp.coords[ua]), len(bp.coords[va])
        if len(ap.slot_sheet) * nu * nv >= 1 << 31:
            raise NeusogaError("block too large for int32 plane offsets; lower max_memory")
        planes = wp.empty(len(ap.slot_sheet) * nu * nv, dtype=wp.float32, device=self._dev)
        slots_d = self._to_device(ap.slot_sheet, wp.int32)
        vchunk = nv if self._dev.is_cpu else 1
        total = len(ap.slot_sheet) * nu * ((nv + vchunk - 1) // vchunk)
        us, vs = coords[ua], coords[va]
        if self._dev.is_cpu and self.skip:  # a thread per column, H only in the transitions
            self._launch(
                wf.sheet_columns_kernel,
                total,
                lambda o: [ss, slots_d, us, vs, o],
                [planes],
                cost=max(1, nv // 8),
            )
            return planes, self._to_device(ap.slot, wp.vec2i), self._to_device(ap.weight, wp.vec2)
        self._launch(
            wf.sheet_planes_kernel,
            total,
            lambda o: [ss, slots_d, us, vs, vchunk, o],
            [planes],
            cost=vchunk,
        )
        return planes, self._to_device(ap.slot, wp.vec2i), self._to_device(ap.weight, wp.vec2)

    def _block(self, mp, dev, bp: BlockPlan, mode, parts, eps, out=None):
        wf, wp = self.kernels, self._wp
        ss, _st = dev
        coords = [self._to_device(c, wp.float32) for c in bp.coords]
        gp = wf.GridPlanes()
        gp.planes_x, gp.slots_x, gp.weights_x = self._planes(ss, bp, 0, coords)
        gp.planes_y, gp.slots_y, gp.weights_y = self._planes(ss, bp, 1, coords)
        gp.planes_z, gp.slots_z, gp.weights_z = self._planes(ss, bp, 2, coords)
        nx, ny, nz = bp.grid.shape
        gp.nx, gp.ny, gp.nz = nx, ny, nz
        gp.zchunk = nz if self._dev.is_cpu else 1
        threads = nx * ny * ((nz + gp.zchunk - 1) // gp.zchunk)
        ks = wf.MODE_KERNELS[CONSENSUS_CODES[mode]]
        size = bp.grid.size
        host = None  # write straight into the caller's slab (skip=False: as before, a copy)
        if (
            out is not None
            and self._dev.is_cpu
            and self.skip
            and writable_volume(out, bp.grid.shape)
        ):
            host = out
        if not parts and self._dev.is_cpu and self.skip:  # rows in native code
            res = self._run(ks["grid_rows"], nx * ny, lambda o: [gp, o, eps], (size,), nz, host)
            return host if host is not None else res.reshape(bp.grid.shape)
        if not parts:
            res = self._run(ks["grid"], threads, lambda o: [gp, o, eps], (size,), gp.zchunk, host)
            return host if host is not None else res.reshape(bp.grid.shape)
        res = self._run(ks["grid_parts"], threads, lambda o: [gp, o, eps], (7, size), gp.zchunk)
        return {k: res[c].reshape(bp.grid.shape) for c, k in enumerate(PART_NAMES)}

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
