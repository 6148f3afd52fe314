"""Large volumes on huge pages (neusoga_warp.memstat.big_empty)."""

import mmap
import re
from pathlib import Path

import numpy as np
import pytest

from neusoga_warp import memstat
from neusoga_warp.memstat import big_empty

#: the tests of the huge-page path lower the threshold to this (the mechanism, not the
#: default: 1 GiB, which would make each test write a gigabyte)
TEST_HUGE = 64 * 2**20


@pytest.mark.parametrize("shape", [(3, 5, 7), (0, 4), (1,)])
def test_small_arrays_are_page_aligned_writable_c_order(shape):
    a = big_empty(shape, np.float32)
    assert a.shape == shape and a.dtype == np.float32
    assert a.flags.c_contiguous and a.flags.writeable
    assert a.size == 0 or a.ctypes.data % 4096 == 0  # an empty array has no data to align
    a[...] = 7.0
    assert np.all(a == 7.0)


def _thp_mode() -> str | None:
    try:
        text = Path("/sys/kernel/mm/transparent_hugepage/enabled").read_text()
    except OSError:
        return None
    m = re.search(r"\[(\w+)\]", text)
    return m.group(1) if m else None


def _anon_huge_kib(addr: int) -> int:
    """AnonHugePages of the mapping of this process that holds ``addr`` (KiB)."""
    lines = Path("/proc/self/smaps").read_text().splitlines()
    inside = False
    for line in lines:
        m = re.match(r"([0-9a-f]+)-([0-9a-f]+) ", line)
        if m:
            inside = int(m.group(1), 16) <= addr < int(m.group(2), 16)
        elif inside and line.startswith("AnonHugePages:"):
            return int(line.split()[1])
    return 0


def test_large_array_is_on_huge_pages_where_the_kernel_has_them(monkeypatch):
    monkeypatch.setattr(memstat, "HUGE_MIN_BYTES", TEST_HUGE)
    n = TEST_HUGE // 4 + 12345  # float32 elements, a little over the threshold
    a = big_empty((n,), np.float32)
    assert a.shape == (n,) and a.flags.writeable and a.flags.c_contiguous
    assert a.ctypes.data % (2 * 2**20) == 0  # a huge page boundary
    a[:] = np.arange(n, dtype=np.float32)
    assert a[12345] == 12345.0 and a[-1] == np.float32(n - 1)
    if _thp_mode() not in ("madvise", "always") or not hasattr(mmap, "MADV_HUGEPAGE"):
        pytest.skip("no transparent huge pages on this kernel")
    # at least half of the 64 MiB faulted as 2 MiB pages (the kernel may fall back
    # to small pages for a few when memory is fragmented)
    assert _anon_huge_kib(a.ctypes.data) >= TEST_HUGE // 2 // 1024


def _own_mapping(a: np.ndarray) -> bool:
    """``a`` lives in a mapping of big_empty's own (not NumPy's allocator)."""
    base = a
    while base is not None and not isinstance(base, mmap.mmap):
        nxt = "base" if isinstance(base, np.ndarray) else "obj"  # an array, or a memoryview
        base = getattr(base, nxt, None)
    return isinstance(base, mmap.mmap)


@pytest.mark.parametrize("threshold, own", [(TEST_HUGE, True), (None, False)])
def test_the_threshold_decides_the_path(monkeypatch, threshold, own):
    # 64 MiB + a little, the size of a 256^3 float32 volume: NumPy's allocator at
    # the default threshold, big_empty's advised mapping at a lower one
    if threshold is not None:
        monkeypatch.setattr(memstat, "HUGE_MIN_BYTES", threshold)
    assert memstat.HUGE_MIN_BYTES > TEST_HUGE or threshold is not None
    a = big_empty((TEST_HUGE // 4 + 12345,), np.float32)
    assert a.ctypes.data % (2 * 2**20 if own else 4096) == 0 and a.flags.writeable
    a[:] = 1.0
    assert _own_mapping(a) is own and a[-1] == 1.0


def test_grid_output_on_huge_pages_equals_a_preallocated_one(monkeypatch):
    monkeypatch.setattr(memstat, "HUGE_MIN_BYTES", TEST_HUGE)
    from synthetic import sphere

    from neusoga_warp.backends import get_backend
    from neusoga_warp.grid import GridSpec
    from neusoga_warp.model import Params
    from neusoga_warp.pipeline import build_model

    pts, _ = sphere(3000, np.random.default_rng(1))
    model = build_model(pts, Params(slices=16, raster=96, consensus="vote"))
    backend = get_backend("auto")
    g = GridSpec.cube(256)  # 64 MiB of float32: big_empty's huge-page path at TEST_HUGE
    fresh = backend.evaluate_grid(model, g)
    assert fresh.ctypes.data % (2 * 2**20) == 0
    out = np.empty(g.shape, np.float32)
    backend.evaluate_grid(model, g, out=out)
    np.testing.assert_array_equal(fresh, out)
