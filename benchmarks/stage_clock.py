"""Seconds per pipeline stage, from the progress reports (shared by the speed benchmarks)."""

from __future__ import annotations

import time


class StageClock:
    """Seconds between the first and last report of each stage; a stage begins when the one
    before it ended (``mark``), so the gaps between stages count with the next one."""

    def __init__(self) -> None:
        self.start: dict[str, float] = {}
        self.end: dict[str, float] = {}
        self.totals: dict[str, int] = {}
        self.mark = time.perf_counter()

    def __call__(self, stage: str, done: int, total: int) -> None:
        now = time.perf_counter()
        if stage not in self.start:
            self.start[stage] = self.mark
        self.end[stage] = self.mark = now
        self.totals[stage] = total

    def seconds(self) -> dict[str, float]:
        return {s: self.end[s] - self.start[s] for s in self.start}
