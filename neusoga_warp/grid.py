"""Regular sampling grids (SPEC 8): samples at origin + (i + 0.5) * spacing."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from .errors import NeusogaError


@dataclass(frozen=True)
class GridSpec:
    """An axis-aligned grid in normalized coordinates; arrays are C order [x, y, z]."""

    origin: tuple[float, float, float]
    spacing: tuple[float, float, float]
    shape: tuple[int, int, int]

    def __post_init__(self):
        o = tuple(float(x) for x in self.origin)
        s = tuple(float(x) for x in self.spacing)
        sh = tuple(int(x) for x in self.shape)
        if len(o) != 3 or len(s) != 3 or len(sh) != 3:
            raise NeusogaError("a grid needs 3 origin, 3 spacing and 3 shape values")
        if not all(math.isfinite(x) for x in o + s) or min(s) <= 0:
            raise NeusogaError(f"grid spacing must be finite and > 0, got {s}")
        if min(sh) < 1:
            raise NeusogaError(f"grid shape must be >= 1 on every axis, got {sh}")
        object.__setattr__(self, "origin", o)
        object.__setattr__(self, "spacing", s)
        object.__setattr__(self, "shape", sh)

    @classmethod
    def cube(cls, resolution: int, lo: float = -1.0, hi: float = 1.0) -> GridSpec:
        """The default grid: ``resolution^3`` cells over ``[lo, hi]^3``."""
        if not isinstance(resolution, (int, np.integer)) or resolution < 2:
            raise NeusogaError(f"grid resolution must be an integer >= 2, got {resolution!r}")
        h = (hi - lo) / resolution
        return cls((lo,) * 3, (h,) * 3, (int(resolution),) * 3)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    def axis_coords(self, axis: int) -> np.ndarray:
        """(shape[axis],) float64 sample coordinates along one axis."""
        return self.origin[axis] + (np.arange(self.shape[axis]) + 0.5) * self.spacing[axis]

    def points(self) -> np.ndarray:
        """(size, 3) float64 sample points in C order (small grids only)."""
        xs, ys, zs = (self.axis_coords(a) for a in range(3))
        g = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1)
        return g.reshape(-1, 3)

    def slab(self, i0: int, i1: int) -> GridSpec:
        """The sub-grid of x-indices [i0, i1): contiguous in C order."""
        o = (self.origin[0] + i0 * self.spacing[0], self.origin[1], self.origin[2])
        return GridSpec(o, self.spacing, (i1 - i0, self.shape[1], self.shape[2]))

    def to_dict(self) -> dict:
        return {
            "origin": list(self.origin),
            "spacing": list(self.spacing),
            "shape": list(self.shape),
        }


def available_memory() -> int:
    """Bytes of memory available now (MemAvailable on Linux, else physical / 2)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    except (ValueError, OSError, AttributeError):
        return 4 << 30


def default_max_memory() -> int:
    """Working-set budget for chunked evaluation: a quarter of available memory, 256 MiB..4 GiB."""
    return int(min(max(available_memory() // 4, 256 << 20), 4 << 30))


def parse_memory(text: str) -> int:
    """'512M', '2G', '1.5GiB', '1000000' -> bytes."""
    t = str(text).strip().upper().removesuffix("IB").removesuffix("B")
    mult = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}
    try:
        if t and t[-1] in mult:
            val = float(t[:-1]) * mult[t[-1]]
        else:
            val = float(t)
    except ValueError:
        raise NeusogaError(f"cannot read memory size {text!r} (use e.g. 512M or 2G)") from None
    if not math.isfinite(val) or val < (1 << 20):
        raise NeusogaError(f"memory budget must be at least 1M, got {text!r}")
    return int(val)


def check_output_fits(grid: GridSpec, *, bytes_per_voxel: int = 4, in_memory: bool = True) -> None:
    """Refuse, before allocating, an output volume that cannot fit in memory."""
    need = grid.size * bytes_per_voxel
    if in_memory:
        have = available_memory()
        if need > 0.8 * have:
            raise NeusogaError(
                f"a {grid.shape[0]}x{grid.shape[1]}x{grid.shape[2]} float32 grid needs "
                f"{need / 2**30:.1f} GiB but only {have / 2**30:.1f} GiB is available; "
                "use a smaller --grid or write the volume to a .npy file (memory-mapped)"
            )
