"""Resident-memory readings of this process (Linux /proc, with portable fallbacks)."""

from __future__ import annotations

import mmap

import numpy as np


def status_kib(key: str) -> int | None:
    """A ``/proc/self/status`` field in KiB (``VmRSS``, ``VmHWM``, ``RssAnon``...), or None."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def rss_mib() -> float | None:
    """Current resident memory, MiB (None where unknown)."""
    kib = status_kib("VmRSS")
    if kib is not None:
        return kib / 1024.0
    try:
        import psutil

        return psutil.Process().memory_info().rss / 2**20
    except ImportError:
        return None


def peak_rss_mib() -> float | None:
    """Resident-memory high-water mark, MiB (VmHWM, else getrusage; None where unknown)."""
    kib = status_kib("VmHWM")
    if kib is not None:
        return kib / 1024.0
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    except (ImportError, OSError):
        return None


def reset_peak_rss() -> bool:
    """Reset VmHWM to the current RSS (Linux >= 4.0); False where unsupported."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    return status_kib("VmHWM") is not None


#: volumes from this size on are mapped with transparent huge pages (`big_empty`).
#: 1 GiB: with THP ``defrag`` in ``madvise`` mode (the usual default) a fault in an
#: advised mapping compacts memory synchronously when free 2 MiB runs are short,
#: which a long-running process meets at every size.  A 1024^3 volume (4 GiB) still
#: gains (first write 0.76 s on huge pages against 0.55-9.3 s on 4 KiB pages, this
#: VM, separate processes); at 256^3 the marching-cubes copy (68 MB) stalled instead:
#: the `marching cubes` stage at 10^4 bunny points, five builds in one process,
#: 0.142 s median on huge pages against 0.053 s on small ones (a 64 MiB threshold
#: until round 10)
HUGE_MIN_BYTES = 1 << 30
_HUGE = 2 * 2**20  # the x86-64 / arm64 transparent huge page


def big_empty(shape, dtype=np.float32) -> np.ndarray:
    """An uninitialized C-order array; from `HUGE_MIN_BYTES` on, on huge pages.

    Writing a fresh volume costs its first touch: one page fault per 4 KiB
    page, each zeroing its page.  On this project's 2-core VM (transparent
    huge pages in ``madvise`` mode, as on most distributions) the first write
    of a 1024^3 float32 volume took 1.15-6.0 s in separate processes and the
    second 0.5 s.  Mapped anonymously with ``MADV_HUGEPAGE`` the kernel faults
    2 MiB pages instead, and the same first write took 0.9-1.1 s.  The data
    starts on a 2 MiB boundary, or on a page below the threshold: aligned for
    every kernel (PoCL's float8 stores need 32 bytes).  Where ``madvise`` or
    the flag is missing (not Linux) this is ``np.empty`` aligned to a page.
    The memory is freed with the array (it holds the mapping).
    """
    dtype = np.dtype(dtype)
    shape = tuple(int(s) for s in np.atleast_1d(shape))
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    advice = getattr(mmap, "MADV_HUGEPAGE", None)
    if nbytes < HUGE_MIN_BYTES or advice is None or not hasattr(mmap.mmap, "madvise"):
        return _page_aligned(nbytes, dtype, shape)
    try:
        buf = mmap.mmap(-1, nbytes + _HUGE, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    except (OSError, ValueError, AttributeError):
        return _page_aligned(nbytes, dtype, shape)
    raw = np.frombuffer(buf, dtype=np.uint8)
    off = (-raw.ctypes.data) % _HUGE
    try:
        buf.madvise(advice, off, nbytes)
    except OSError:
        pass  # no THP on this kernel: plain pages, still correct
    return raw[off : off + nbytes].view(dtype).reshape(shape)


def _page_aligned(nbytes: int, dtype: np.dtype, shape: tuple, align: int = 4096) -> np.ndarray:
    raw = np.empty(nbytes + align, dtype=np.uint8)
    off = (-raw.ctypes.data) % align
    return raw[off : off + nbytes].view(dtype).reshape(shape)
