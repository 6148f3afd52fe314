"""How the benchmarks measure: one timing loop, one peak-memory sampler, the machine.

`time_runs` and `PeakMemory` are the only timing loop and memory sampler of
``neusoga bench`` (`neusoga_warp.benchmark`) and of the ``bench/`` scripts.

* `time_runs(fn, repeat=, warmup=, sync=)`: ``warmup`` untimed calls, then
  ``repeat`` timed calls; ``sync`` (e.g. a device synchronisation) runs
  before the clock stops.  `summarize` gives the median and the spread.
* `PeakMemory`: the peak resident memory of a region, from the kernel's
  high-water mark (Linux VmHWM, reset on entry) where it can be reset, else
  a sampling thread; ``split=True`` also samples the anonymous and the
  file-backed RSS (a memory-mapped output is file RSS).
* `machine_info`: CPU, cores, memory, GPUs, load and package versions.
"""

from __future__ import annotations

import os
import platform
import statistics
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from .memstat import reset_peak_rss, rss_mib, status_kib


# -- timing ------------------------------------------------------------------------
@dataclass
class Runs:
    """The seconds of each timed call and what each returned (warm-up calls excluded)."""

    times: list[float] = field(default_factory=list)
    results: list = field(default_factory=list)

    @property
    def median(self) -> float:
        return statistics.median(self.times)


def time_runs(
    fn: Callable[[], object],
    *,
    repeat: int,
    warmup: int = 0,
    sync: Callable[[], object] | None = None,
    keep: Callable[[object], object] | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> Runs:
    """Call ``fn`` ``warmup`` times untimed, then ``repeat`` times timed.

    Each timed call is ``clock()`` before ``fn()``, then ``sync()`` (when
    given: work a device still has queued belongs to the call), then
    ``clock()``.  Functions that return host memory are synchronised already.
    ``keep(result)`` (after the clock stopped) is what `Runs.results` holds of
    each timed call (default: the result itself), so large results can be
    summarised and released run by run.
    """
    if repeat < 1 or warmup < 0:
        raise ValueError(f"repeat must be >= 1 and warmup >= 0, got {repeat}, {warmup}")
    for _ in range(warmup):
        fn()
        if sync is not None:
            sync()
    runs = Runs()
    for _ in range(repeat):
        t0 = clock()
        res = fn()
        if sync is not None:
            sync()
        runs.times.append(clock() - t0)
        runs.results.append(res if keep is None else keep(res))
        del res
    return runs


def summarize(times: list[float]) -> dict:
    """Median and spread (min-max) of a list of seconds."""
    return {
        "times_s": [round(t, 6) for t in times],
        "median_s": statistics.median(times),
        "min_s": min(times),
        "max_s": max(times),
    }


# -- memory ------------------------------------------------------------------------
class PeakMemory:
    """Peak resident memory of a region: ``with PeakMemory() as m: ...; m.peak_mib, m.delta_mib``.

    Uses the kernel's high-water mark (VmHWM, reset on entry) where it can be
    reset, else samples the RSS every ``interval`` seconds in a thread (/proc
    or psutil).  ``split=True`` also samples ``RssAnon`` and ``RssFile`` in
    that thread (``peak_anon_mib``, ``peak_file_mib``; ``anon_before_mib``).
    Memory of child processes (the observation pool) is not included;
    ``children_peak_mib`` is the largest child's peak so far.
    """

    def __init__(self, interval: float = 0.005, *, split: bool = False):
        self.interval = interval
        self.split = split
        self.base_mib = self.peak_mib = self.delta_mib = None
        self.anon_before_mib = self.peak_anon_mib = self.peak_file_mib = None
        self.children_peak_mib = None
        self.method = None
        self._sampled = None
        self._stop = threading.Event()
        self._thread = None

    def __enter__(self):
        self.base_mib = rss_mib()
        if reset_peak_rss():
            self.method = "VmHWM"
        elif self.base_mib is not None:
            self.method = "sampling"
            self._sampled = self.base_mib
        if self.split:
            anon = status_kib("RssAnon")
            self.anon_before_mib = None if anon is None else anon / 1024.0
        if self.method == "sampling" or self.split:
            self._sample_once()
            self._thread = threading.Thread(target=self._sample, daemon=True)
            self._thread.start()
        return self

    def _sample_once(self):
        if self.method == "sampling":
            r = rss_mib()
            if r is not None and r > self._sampled:
                self._sampled = r
        if self.split:
            for key, attr in (("RssAnon", "peak_anon_mib"), ("RssFile", "peak_file_mib")):
                kib = status_kib(key)
                if kib is not None:
                    setattr(self, attr, max(getattr(self, attr) or 0.0, kib / 1024.0))

    def _sample(self):
        while not self._stop.wait(self.interval):
            self._sample_once()

    def __exit__(self, *exc):
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._sample_once()
        if self.method == "VmHWM":
            self.peak_mib = status_kib("VmHWM") / 1024.0
        elif self.method == "sampling":
            self.peak_mib = self._sampled
        if self.peak_mib is not None and self.base_mib is not None:
            self.delta_mib = self.peak_mib - self.base_mib
        try:
            import resource

            self.children_peak_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        except (ImportError, OSError):
            self.children_peak_mib = None
        return False


# -- machine ----------------------------------------------------------------------
def _versions() -> dict:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for dist in (
        "neusoga-warp",
        "numpy",
        "scipy",
        "scikit-image",
        "trimesh",
        "warp-lang",
        "pyopencl",
        "open3d",
        "psutil",
        "matplotlib",
    ):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def _gpus() -> list[dict]:
    """GPUs Warp (CUDA) or OpenCL can see; never initialises anything that is absent."""
    gpus = []
    try:
        from .backends.warp_backend import _ensure_warp

        wp = _ensure_warp()
        for d in wp.get_cuda_devices():
            gpus.append(
                {
                    "api": "cuda",
                    "name": d.name,
                    "alias": d.alias,
                    "memory_gib": round(getattr(d, "total_memory", 0) / 2**30, 1),
                }
            )
    except Exception:  # no Warp, no driver: not a GPU
        pass
    try:
        import pyopencl as cl

        for p in cl.get_platforms():
            for d in p.get_devices():
                if d.type & cl.device_type.GPU:
                    gpus.append(
                        {
                            "api": "opencl",
                            "name": d.name.strip(),
                            "memory_gib": round(d.global_mem_size / 2**30, 1),
                        }
                    )
    except Exception:
        pass
    return gpus


def machine_info() -> dict:
    """CPU model, cores, memory, GPUs, load and package versions."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info = {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform()}
    try:
        info["usable_cores"] = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        info["usable_cores"] = os.cpu_count()
    from .grid import available_memory

    try:
        info["memory_gib"] = round(
            os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1
        )
    except (ValueError, OSError, AttributeError):
        info["memory_gib"] = None
    info["available_gib"] = round(available_memory() / 2**30, 1)
    try:
        info["loadavg"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        info["loadavg"] = None
    info["gpus"] = _gpus()
    info["versions"] = _versions()
    return info
