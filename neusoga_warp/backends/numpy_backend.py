"""The float64 NumPy reference as a backend.

Per-point evaluation calls the reference functions directly.  Grid blocks
use the one structural fact every backend may use, separability: a sheet
depends on two coordinates, so it is evaluated once per (u, v) column of the
block and broadcast along the third axis; PSPS weights are evaluated once
per w sample.
"""

from __future__ import annotations

import numpy as np

from .. import reference as ref
from ..errors import BackendUnavailable
from ..grid import GridSpec
from ..model import Model, Sheet, Stack
from ..reference.psps import PLANE_AXES
from .base import Backend


def _plane_grid(grid: GridSpec, axis: int) -> np.ndarray:
    ua, va = PLANE_AXES[axis]
    u = grid.axis_coords(ua)
    v = grid.axis_coords(va)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


def _expand(field2d: np.ndarray, axis: int) -> np.ndarray:
    """Broadcastable [x, y, z] view of a plane field of axis ``axis``."""
    if axis == 0:
        return field2d[None, :, :]
    if axis == 1:
        return field2d[:, None, :]
    return field2d[:, :, None]


def _blend_shape(B_col: np.ndarray, axis: int) -> np.ndarray:
    shape = [1, 1, 1]
    shape[axis] = -1
    return B_col.reshape(shape)


class NumpyBackend(Backend):
    name = "numpy"
    working_bytes_per_voxel = 8 * 10  # float64 temporaries of the consensus

    def __init__(self, device: str | None = None):
        super().__init__("cpu" if device in (None, "auto") else device)
        if self.device != "cpu":
            raise BackendUnavailable(
                f"the numpy backend runs on 'cpu' only, not {device!r}; "
                "for a GPU use --backend warp (or auto)"
            )

    def transition(self, s, n):
        return ref.H(s, n)

    def s_abs(self, d, a):
        return ref.s_abs(d, a)

    def soft_min(self, A, B, a):
        return ref.soft_min(A, B, a)

    def soft_max(self, A, B, a):
        return ref.soft_max(A, B, a)

    def soft_median(self, A, B, C, a):
        return ref.soft_median(A, B, C, a)

    def sheet_field(self, sheet: Sheet, uv, *, delta, n):
        return ref.sheet_field(sheet.rings, uv, delta=delta, n=n)

    def stack_field(self, stack: Stack, points, *, delta, n, tau, psps_n=None):
        return ref.stack_field(stack, points, delta=delta, n=n, tau=tau, psps_n=psps_n)

    def psps_support(self, stack: Stack, w, *, n, tau):
        return ref.psps_support(w, stack.positions, stack.spacing, tau=tau, n=n)

    # -- model level --------------------------------------------------------
    @staticmethod
    def _finish(views, vols, mode, eps, parts):
        field = ref.consensus(views, vols, mode, eps)
        if not parts:
            return field
        names = ("side", "front", "top", "x", "y", "z")
        d = dict(zip(names, [*views, *vols], strict=False))
        d["field"] = field
        return d

    def _points(self, prepared, model: Model, q, mode, parts):
        p = model.params
        views = [
            ref.sheet_field(model.views[a].rings, q[:, list(PLANE_AXES[a])], delta=p.delta, n=p.n)
            for a in range(3)
        ]
        need_vols = parts or mode != "hull"
        vols = [
            ref.stack_field(st, q, delta=p.delta, n=p.n, tau=p.tau, psps_n=p.psps_n)
            if need_vols
            else None
            for st in model.stacks
        ]
        return self._finish(views, vols, mode, p.eps, parts)

    def _sheet_on_plane(self, sheet: Sheet, grid: GridSpec, axis: int, delta, n) -> np.ndarray:
        ua, va = PLANE_AXES[axis]
        f = ref.sheet_field(sheet.rings, _plane_grid(grid, axis), delta=delta, n=n)
        return f.reshape(grid.shape[ua], grid.shape[va])

    def _grid_block(self, prepared, model: Model, grid: GridSpec, mode, parts):
        p = model.params
        views = [
            np.broadcast_to(
                _expand(self._sheet_on_plane(model.views[a], grid, a, p.delta, p.n), a), grid.shape
            )
            for a in range(3)
        ]
        vols = [None, None, None]
        if parts or mode != "hull":
            for st in model.stacks:
                a = st.axis
                B = ref.psps_weights(
                    grid.axis_coords(a), st.positions, st.spacing, tau=p.tau, n=p.psps_n
                )
                vol = np.zeros(grid.shape)
                for i, sheet in enumerate(st.sheets, start=1):
                    if not np.any(B[:, i] > 0.0) or sheet.empty:
                        continue
                    f2 = self._sheet_on_plane(sheet, grid, a, p.delta, p.n)
                    vol += _blend_shape(B[:, i], a) * _expand(f2, a)
                vols[a] = vol
        res = self._finish(views, vols, mode, p.eps, parts)
        if parts:
            return {k: np.asarray(v, dtype=np.float32) for k, v in res.items()}
        return res
