"""Backend registry: pick an implementation by name at run time.

``get_backend("numpy" | "warp" | "opencl" | "auto", device)``.  Optional
backends are imported only when asked for; a missing dependency or device is
reported as `BackendUnavailable` with an install hint, never at import time.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import BackendUnavailable, NeusogaError
from .base import PART_NAMES, Backend
from .numpy_backend import NumpyBackend

BACKEND_NAMES = ("auto", "numpy", "warp", "opencl")
#: CPU kernel backends in order of preference for ``auto`` (set from bench/
#: measurements on a 2-core machine; see README "Backends").
AUTO_CPU_ORDER = ("opencl", "warp")

__all__ = [
    "AUTO_CPU_ORDER",
    "BACKEND_NAMES",
    "PART_NAMES",
    "Backend",
    "BackendInfo",
    "NumpyBackend",
    "get_backend",
    "list_backends",
]

_cache: dict[tuple[str, str | None], Backend] = {}


@dataclass
class BackendInfo:
    name: str
    device: str
    usable: bool
    detail: str


def _load(name: str):
    if name == "numpy":
        return NumpyBackend
    if name == "warp":
        from .warp_backend import WarpBackend

        return WarpBackend
    if name == "opencl":
        from .opencl_backend import OpenCLBackend

        return OpenCLBackend
    raise NeusogaError(f"unknown backend {name!r}; choose one of {', '.join(BACKEND_NAMES)}")


def get_backend(name: str = "auto", device: str | None = None) -> Backend:
    """A backend instance (cached per name and device).

    ``auto``: Warp on CUDA when present, else the faster CPU kernel backend
    (`AUTO_CPU_ORDER`), else the NumPy reference.  The choice is in
    ``backend.label`` and ``backend.auto_reason``.
    """
    key = (name, device)
    if key in _cache:
        return _cache[key]
    if name == "auto":
        be = _auto(device)
    else:
        be = _load(name)(device)
        if not hasattr(be, "auto_reason"):
            be.auto_reason = None  # a backend's own device="auto" may have set one
    _cache[key] = be
    return be


def _cuda_driver_present() -> bool:
    """Cheap check for an NVIDIA driver, without importing Warp or CUDA."""
    import ctypes.util
    import os

    return (
        os.path.exists("/proc/driver/nvidia/version")
        or ctypes.util.find_library("cuda") is not None
    )


def _auto(device: str | None) -> Backend:
    tried = []
    candidates: list[tuple[str, str | None]] = []
    if device not in (None, "auto"):
        # an explicit device narrows the choice to the backends that can take it
        if device.startswith("opencl"):
            candidates = [("opencl", device)]
        elif device == "cpu":
            candidates = [(n, "cpu") for n in AUTO_CPU_ORDER] + [("numpy", "cpu")]
        else:
            candidates = [("warp", device)]
    else:
        if _cuda_driver_present():
            candidates = [("warp", "cuda")]
        else:
            # don't import Warp just to hear that there is no GPU
            tried.append("warp:cuda (no NVIDIA driver library libcuda found)")
        candidates += [(n, "cpu" if n == "warp" else None) for n in AUTO_CPU_ORDER]
        candidates += [("numpy", "cpu")]
    for name, dev in candidates:
        try:
            be = _load(name)(dev)
        except BackendUnavailable as exc:
            tried.append(f"{name}:{dev or 'default'} ({exc})")
            continue
        be.auto_reason = (
            "auto chose " + be.label + ("; skipped " + "; ".join(tried) if tried else "")
        )
        return be
    raise BackendUnavailable("no backend is usable: " + "; ".join(tried))


def list_backends() -> list[BackendInfo]:
    """Every backend/device this machine could use, and why the others are not usable."""
    infos = [BackendInfo("numpy", "cpu", True, "float64 reference")]
    for name in ("warp", "opencl"):
        try:
            cls = _load(name)
        except BackendUnavailable as exc:
            infos.append(BackendInfo(name, "-", False, str(exc)))
            continue
        infos.extend(cls.probe())
    return infos
