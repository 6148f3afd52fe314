"""Seconds and peak memory per pipeline stage (``neusoga reconstruct --profile``)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from .memstat import peak_rss_mib

__all__ = ["Timings", "stage"]


@dataclass
class Timings:
    """Seconds per stage, in the order they ran, and peak resident memory.

    ``stages`` holds wall-clock seconds and sums to the run time.  Stages run
    by a worker pool are also in ``worker`` (seconds summed over the tasks,
    i.e. CPU-side work; their wall time is the pool stage in ``stages``).
    ``peak_rss_mib``: the process's resident-memory high-water mark (MiB)
    when each stage ended, so the stage that raised it is visible.
    """

    stages: dict[str, float] = field(default_factory=dict)
    worker: dict[str, float] = field(default_factory=dict)
    peak_rss_mib: dict[str, float] = field(default_factory=dict)
    workers: int = 1  # processes of the observation pool

    def add(self, name: str, seconds: float) -> None:
        self.stages[name] = self.stages.get(name, 0.0) + seconds
        peak = peak_rss_mib()
        if peak is not None:
            self.peak_rss_mib[name] = peak

    def add_worker(self, name: str, seconds: float) -> None:
        self.worker[name] = self.worker.get(name, 0.0) + seconds

    def table(self) -> str:
        total = sum(self.stages.values())
        lines = [f"{'stage':<36}{'seconds':>10}{'share':>8}{'peak MiB':>10}"]
        for k, v in self.stages.items():
            pk = self.peak_rss_mib.get(k)
            lines.append(
                f"{k:<36}{v:>10.3f}{100 * v / max(total, 1e-12):>7.1f}%"
                f"{'' if pk is None else f'{pk:>10.0f}'}"
            )
        lines.append(f"{'total':<36}{total:>10.3f}")
        if self.worker:
            lines.append(
                f"work inside the pool ({self.workers} processes; seconds summed over tasks):"
            )
            for k, v in self.worker.items():
                lines.append(f"  {k:<34}{v:>10.3f}")
        return "\n".join(lines)


class stage:
    """``with stage(timings, "name"):`` adds the block's seconds to ``timings`` (None: no-op)."""

    def __init__(self, timings: Timings | None, name: str):
        self.t, self.name = timings, name

    def __enter__(self):
        self.t0 = time.perf_counter()

    def __exit__(self, *exc):
        if self.t is not None:
            self.t.add(self.name, time.perf_counter() - self.t0)
        return False
