"""Resident-memory readings of this process (Linux /proc, with portable fallbacks)."""

from __future__ import annotations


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
