"""The backend interface: one set of methods, several implementations.

Every backend computes exactly the functions of SPEC.md.  Primitive entry
points (``transition``, ``sheet_field``, ``stack_field``, ``psps_support``,
CSG) exist so the shared fixtures can test each stage; ``evaluate_points``
and ``evaluate_grid`` are what the pipeline uses.

Grid evaluation is chunked here, once for all backends: the grid is cut into
x-slabs (contiguous in C order) no larger than the memory budget, each slab
is evaluated by the backend's ``_grid_block`` and written into the output
(an in-memory array or a memory-mapped ``.npy``).
"""

from __future__ import annotations

import abc
from typing import ClassVar

import numpy as np

from ..errors import NeusogaError
from ..grid import GridSpec, check_output_fits, default_max_memory
from ..memstat import big_empty
from ..model import Model, Sheet, Stack
from ..progress import NullProgress, Progress
from ..reference.consensus import check_consensus
from ..reference.psps import check_tau
from ..reference.transition import check_order

PART_NAMES = ("side", "front", "top", "x", "y", "z", "field")


def _concrete_consensus(mode: str) -> str:
    if mode == "auto":
        raise NeusogaError(
            "this model's consensus is 'auto', not yet chosen against its points: build it with "
            "build_model(..., resolve=True) (the default) or call "
            "neusoga_warp.pipeline.resolve_consensus(model, points), or give hull, intersection "
            "or vote"
        )
    try:
        return check_consensus(mode)
    except ValueError as exc:
        raise NeusogaError(str(exc)) from None


class Backend(abc.ABC):
    """Evaluate NeuSOGA fields; subclasses implement the abstract methods."""

    name: ClassVar[str] = "?"
    #: bytes of working memory per voxel of a slab, beyond the output itself
    working_bytes_per_voxel: ClassVar[int] = 64
    #: ``_grid_block`` takes ``out=`` (a contiguous float32 slab to fill; it returns
    #: that array when it wrote there, else a block `evaluate_grid` copies)
    writes_in_place: ClassVar[bool] = False

    def __init__(self, device: str | None = None):
        self.device = device or "cpu"

    @property
    def label(self) -> str:
        return f"{self.name}:{self.device}"

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.label}>"

    # -- primitives (fixtures test these) ----------------------------------
    @abc.abstractmethod
    def transition(self, s, n: int) -> np.ndarray: ...

    @abc.abstractmethod
    def s_abs(self, d, a: float) -> np.ndarray: ...

    @abc.abstractmethod
    def soft_min(self, A, B, a: float) -> np.ndarray: ...

    @abc.abstractmethod
    def soft_max(self, A, B, a: float) -> np.ndarray: ...

    @abc.abstractmethod
    def soft_median(self, A, B, C, a: float) -> np.ndarray: ...

    @abc.abstractmethod
    def sheet_field(self, sheet: Sheet, uv, *, delta: float, n: int) -> np.ndarray:
        """(p,) field of one sheet at (p, 2) plane points."""

    @abc.abstractmethod
    def stack_field(
        self, stack: Stack, points, *, delta: float, n: int, tau: float, psps_n: int | None = None
    ) -> np.ndarray:
        """(p,) PSPS field of one stack at (p, 3) normalized points (``psps_n``: the order
        of H in the basis, ``None``: ``n``)."""

    @abc.abstractmethod
    def psps_support(self, stack: Stack, w, *, n: int, tau: float) -> np.ndarray:
        """(p, 2) int32: indices (0..K+1) of the non-zero B_i, ascending, -1 padded."""

    # -- model level --------------------------------------------------------
    def prepare(self, model: Model):
        """Backend data for a model (the NumPy reference needs none)."""
        return model

    @abc.abstractmethod
    def _points(self, prepared, model: Model, q: np.ndarray, mode: str, parts: bool):
        """Field (or dict of parts) at (p, 3) normalized points."""

    @abc.abstractmethod
    def _grid_block(self, prepared, model: Model, grid: GridSpec, mode: str, parts: bool):
        """Field (or dict of parts) on one grid block, each an array of grid.shape."""

    def evaluate_points(
        self, model: Model, q, *, consensus: str | None = None, parts: bool = False
    ):
        """Field at (p, 3) *normalized* points; ``parts=True`` returns a dict of PART_NAMES."""
        mode = _concrete_consensus(consensus or model.params.consensus)
        q = np.asarray(q, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(q)):
            raise NeusogaError("evaluation points contain NaN or infinity")
        return self._points(self.prepare(model), model, q, mode, parts)

    def evaluate_grid(
        self,
        model: Model,
        grid: GridSpec,
        *,
        consensus: str | None = None,
        parts: bool = False,
        out: np.ndarray | None = None,
        max_memory: int | None = None,
        progress: Progress | None = None,
    ):
        """Field on a grid as float32 [x, y, z], evaluated in x-slabs within ``max_memory``.

        Parameters
        ----------
        out : (shape) float32 array, optional
            Preallocated or memory-mapped output; written slab by slab.
        parts : bool
            Also return the intermediate volumes (a dict keyed by PART_NAMES).
        """
        mode = _concrete_consensus(consensus or model.params.consensus)
        budget = int(max_memory or default_max_memory())
        prepared = self.prepare(model)
        nx, ny, nz = grid.shape
        plane = ny * nz
        per_row = plane * self.working_bytes_per_voxel * (len(PART_NAMES) if parts else 1)
        rows = int(max(1, min(nx, budget // max(per_row, 1))))
        if out is None:
            check_output_fits(grid, bytes_per_voxel=4 * (len(PART_NAMES) if parts else 1))
            # page-aligned (CPU OpenCL writes a USE_HOST_PTR buffer in place and the
            # float8 kernels store 32-byte vectors; np.empty only aligns to 16 bytes)
            out = big_empty(grid.shape)
        elif out.shape != grid.shape or out.dtype != np.float32:
            raise NeusogaError(f"output array must be float32 of shape {grid.shape}")
        extra = {k: big_empty(grid.shape) for k in PART_NAMES[:-1]} if parts else None
        progress = progress or NullProgress()
        progress.total = max(progress.total, nx) if progress.enabled else nx
        for i0 in range(0, nx, rows):
            i1 = min(nx, i0 + rows)
            slab = grid.slab(i0, i1)
            if parts:
                blk = self._grid_block(prepared, model, slab, mode, parts)
                out[i0:i1] = blk["field"]
                for k in extra:
                    extra[k][i0:i1] = blk[k]
            elif self.writes_in_place and out.flags.c_contiguous:
                # an x-slab of a C-order volume is contiguous: kernels write into it
                dest = out[i0:i1]
                blk = self._grid_block(prepared, model, slab, mode, parts, out=dest)
                if blk is not dest:
                    dest[...] = blk
            else:
                out[i0:i1] = self._grid_block(prepared, model, slab, mode, parts)
            progress.update(i1 - i0)
        if parts:
            extra["field"] = out
            return extra
        return out


class KernelBackend(Backend):
    """The host side every float32 kernel backend shares (Warp, OpenCL).

    All host-side planning is `neusoga_warp.backends.plan`; a subclass only
    uploads the planner's arrays and launches its kernels, through:

    ``_upload_sheets(table)``, ``_pairs(w, K, m0, spacing, h, n)``,
    ``_sheet_points(sheets, uv)``, ``_stack_points(sheets, stacks, axis, pts)``,
    ``_model_points(mp, dev, q, mode, parts, eps)``,
    ``_block(mp, dev, block_plan, mode, parts, eps, out=None)`` (``out``: a contiguous
    float32 array of the block's shape to write the field into, or None),
    ``_max_block_voxels(grid, parts)``
    and ``_csg(op, a, *arrays)`` (op 0 = S_abs, 1 = softMin, 2 = softMax,
    3 = softMedian, the kernels' codes).

    The prepared model is cached under a content digest (`plan.digest`), so
    a model edited in place is planned again; ``eps`` is read from the live
    model at every launch.
    """

    def __init__(self, device: str | None = None):
        super().__init__(device)
        self._prepared: dict[str, tuple] = {}

    def prepare(self, model: Model):
        """(ModelPlan, device data), built once per model content."""
        from .plan import digest, plan_model

        key = digest(model)
        hit = self._prepared.get(key)
        if hit is None:
            mp = plan_model(model)
            hit = (mp, self._upload_model(mp))
            self._prepared = {key: hit}  # keep one model: bounded memory
        return hit

    def _upload_model(self, mp):
        return self._upload_sheets(mp.sheets)

    # -- primitives ------------------------------------------------------------
    def s_abs(self, d, a):
        return self._csg(0, a, d)

    def soft_min(self, A, B, a):
        return self._csg(1, a, A, B)

    def soft_max(self, A, B, a):
        return self._csg(2, a, A, B)

    def soft_median(self, A, B, C, a):
        return self._csg(3, a, A, B, C)

    def sheet_field(self, sheet: Sheet, uv, *, delta: float, n: int) -> np.ndarray:
        from .plan import pack_sheets

        n = check_order(n)
        if not delta > 0:
            raise NeusogaError(f"delta must be > 0, got {delta}")
        table = pack_sheets([sheet], delta, n)
        return self._sheet_points(self._upload_sheets(table), _f32(uv).reshape(-1, 2))

    def stack_field(
        self, stack: Stack, points, *, delta: float, n: int, tau: float, psps_n: int | None = None
    ) -> np.ndarray:
        from .plan import plan_stack

        n, tau = check_order(n), check_tau(tau)
        psps_n = n if psps_n is None else check_order(psps_n)
        if not delta > 0:
            raise NeusogaError(f"delta must be > 0, got {delta}")
        table, stacks = plan_stack(stack, delta=delta, n=n, tau=tau, psps_n=psps_n)
        pts = _f32(points).reshape(-1, 3)
        return self._stack_points(self._upload_sheets(table), stacks, stack.axis, pts)

    def psps_support(self, stack: Stack, w, *, n: int, tau: float) -> np.ndarray:
        from .plan import stack_params, support_from_pairs

        n, tau = check_order(n), check_tau(tau)
        K, m0, spacing, h = stack_params(stack, tau)
        k, wt = self._pairs(_f32(w).reshape(-1), K, m0, spacing, h, n)
        return support_from_pairs(k, wt)

    # -- model level -------------------------------------------------------------
    def _points(self, prepared, model: Model, q, mode, parts):
        mp, dev = prepared
        eps = float(model.params.eps)
        return self._model_points(mp, dev, _f32(q).reshape(-1, 3), mode, parts, eps)

    writes_in_place = True

    def _grid_block(self, prepared, model: Model, grid: GridSpec, mode, parts, out=None):
        from .plan import plan_block, sub_slabs

        mp, dev = prepared
        eps = float(model.params.eps)
        need_stacks = parts or mode != "hull"
        slabs = sub_slabs(grid, self._max_block_voxels(grid, parts))
        if out is not None and len(slabs) == 1 and not parts:
            bp = plan_block(mp, grid, need_stacks, self._pairs)
            return self._block(mp, dev, bp, mode, parts, eps, out=out)
        blocks = [
            self._block(mp, dev, plan_block(mp, g, need_stacks, self._pairs), mode, parts, eps)
            for g in slabs
        ]
        if len(blocks) == 1:
            return blocks[0]
        if parts:
            return {k: np.concatenate([b[k] for b in blocks]) for k in PART_NAMES}
        return np.concatenate(blocks)


def _f32(x) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64), dtype=np.float32)


def writable_volume(a, shape, align: int = 1) -> bool:
    """Can a kernel write a float32 volume of ``shape`` straight into ``a``?  C-order,
    writeable, and its data on an ``align``-byte boundary (PoCL's plain float8
    kernels store aligned 32-byte vectors into a USE_HOST_PTR buffer: an np.empty
    volume, 16-byte aligned, crashes them; Warp and the skipping kernels need none)."""
    return (
        isinstance(a, np.ndarray)
        and a.dtype == np.float32
        and a.shape == tuple(shape)
        and a.flags.c_contiguous
        and a.flags.writeable
        and a.ctypes.data % align == 0
    )
