"""The one timing loop and the one peak-memory sampler of the benchmarks (neusoga_warp.measure)."""

import mmap

import pytest

from neusoga_warp import measure
from neusoga_warp.measure import PeakMemory, summarize, time_runs


class FakeClock:
    """A clock that advances by the next of the given steps on every reading; logs readings."""

    def __init__(self, steps, log):
        self.steps = list(steps)
        self.now = 0.0
        self.log = log

    def __call__(self):
        self.log.append("clock")
        self.now += self.steps.pop(0)
        return self.now


def test_time_runs_warmup_untimed_repeat_and_median():
    log = []
    calls = []

    def fn():
        calls.append(len(calls))
        log.append("fn")
        return len(calls)

    # readings: start, stop of each timed call; the steps between start and stop are the times
    clock = FakeClock([10.0, 3.0, 1.0, 5.0, 1.0, 2.0], log)
    runs = time_runs(fn, repeat=3, warmup=2, clock=clock)
    assert len(calls) == 5  # 2 warm-up + 3 timed
    # warm-up calls are not timed: the clock is first read after the two of them
    assert log[:3] == ["fn", "fn", "clock"]
    assert log.count("clock") == 6
    assert runs.times == [3.0, 5.0, 2.0]  # exact: differences of the fake readings
    assert runs.median == 3.0
    assert runs.results == [3, 4, 5]  # the timed calls' results only


def test_time_runs_syncs_before_the_clock_stops_and_keep_runs_outside():
    log = []
    clock = FakeClock([1.0] * 4, log)
    runs = time_runs(
        lambda: log.append("fn") or "big result",
        repeat=2,
        warmup=1,
        sync=lambda: log.append("sync"),
        keep=lambda r: log.append("keep") or len(r),
        clock=clock,
    )
    assert log == ["fn", "sync"] + ["clock", "fn", "sync", "clock", "keep"] * 2
    assert runs.results == [10, 10]


def test_time_runs_rejects_no_repeat():
    with pytest.raises(ValueError, match="repeat"):
        time_runs(lambda: None, repeat=0)


def test_summarize_median_and_spread():
    s = summarize([3.0, 1.0, 2.0, 10.0])
    assert (s["median_s"], s["min_s"], s["max_s"]) == (2.5, 1.0, 10.0)
    assert s["times_s"] == [3.0, 1.0, 2.0, 10.0]


def _touch_fresh_pages(mib: int) -> mmap.mmap:
    # fresh anonymous pages, touched: a numpy buffer could come from memory an
    # allocator kept resident after an earlier test (then RSS does not grow);
    # private, so Linux counts them as RssAnon (a shared mapping is RssShmem)
    flags = getattr(mmap, "MAP_PRIVATE", 0) | getattr(mmap, "MAP_ANONYMOUS", 0)
    a = mmap.mmap(-1, mib << 20, flags=flags) if flags else mmap.mmap(-1, mib << 20)
    for i in range(0, len(a), 4096):
        a[i] = 1
    return a


@pytest.mark.parametrize("method", ["VmHWM", "sampling"])
def test_peak_memory_sees_an_allocation(method, monkeypatch):
    if method == "sampling":
        monkeypatch.setattr(measure, "reset_peak_rss", lambda: False)
    with PeakMemory(split=True) as m:
        a = _touch_fresh_pages(64)
    a.close()
    if m.peak_mib is None:
        pytest.skip("no RSS measurement on this platform")
    if method == "VmHWM" and m.method != "VmHWM":
        pytest.skip("VmHWM cannot be reset here")
    assert m.method == method
    # the peak includes the 64 MiB mapping (20% for pages another thread may free meanwhile)
    assert m.delta_mib >= 64 * 0.8
    if m.peak_anon_mib is not None:  # Linux: the mapping is anonymous memory
        assert m.peak_anon_mib - m.anon_before_mib >= 64 * 0.8
