"""A tiny progress bar on stderr: shown only on a terminal and when not quiet."""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress(total, "field") as p: p.update(k)``; silent when disabled."""

    def __init__(self, total: int, desc: str = "", *, enabled: bool | None = None, stream=None):
        self.stream = stream or sys.stderr
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = enabled and total > 0
        self.total = max(int(total), 1)
        self.desc = desc
        self.done = 0
        self.t0 = time.perf_counter()
        self._last = 0.0

    def update(self, k: int = 1) -> None:
        self.done = min(self.done + k, self.total)
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.1 and self.done < self.total:
            return
        self._last = now
        frac = self.done / self.total
        bar = "#" * int(30 * frac)
        el = now - self.t0
        eta = el / frac - el if frac > 0 else 0.0
        self.stream.write(
            f"\r{self.desc:<14} [{bar:<30}] {100 * frac:5.1f}%  {el:6.1f}s  eta {eta:5.1f}s"
        )
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
            self.enabled = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class NullProgress(Progress):
    def __init__(self, *args, **kwargs):
        super().__init__(1, enabled=False)
