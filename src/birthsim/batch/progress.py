"""The sweep's progress bar: plain text on stderr.

On a terminal, one line redrawn in place; elsewhere (a log file, a pipe, CI) a new line
every :data:`EVERY_RUNS` runs, or after :data:`EVERY_S` seconds without one, and at the end.
"""
from __future__ import annotations

import sys
import time

# Not on a terminal: a line every EVERY_RUNS finished runs (make sweep's 300 runs: 6 lines in its 15 s on
# 2 cores), and at the latest EVERY_S seconds after the last line when a run finishes (slow runs)  [own]
EVERY_RUNS = 50
EVERY_S = 30.0


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Progress:
    def __init__(self, label: str, total: int, done_before: int = 0, enabled: bool = True, stream=None,
                 every: float = EVERY_S, every_runs: int = EVERY_RUNS):
        self.stream = stream or sys.stderr
        self.label, self.total, self.before = label, total, done_before
        self.enabled = enabled
        self.tty = self.stream.isatty()
        self.every, self.every_runs = every, every_runs
        self.done = 0
        self.failed = 0
        self.t0 = time.perf_counter()
        self._last = self.t0
        if self.enabled and not self.tty and total:
            earlier = f" ({done_before} recorded earlier)" if done_before else ""
            self.stream.write(f"{label}: {total} runs to do{earlier}; a line every {every_runs} runs\n")
            self.stream.flush()

    def update(self, row: dict) -> None:
        self.done += 1
        self.failed += row.get("status") != "ok"
        now = time.perf_counter()
        due = self.done % self.every_runs == 0 or now - self._last >= self.every or self.done >= self.total
        if not self.enabled or (not self.tty and not due):
            return
        self._last = now
        self.stream.write(("\r" if self.tty else "") + self.line(now) + ("" if self.tty else "\n"))
        self.stream.flush()

    def line(self, now: float | None = None) -> str:
        now = time.perf_counter() if now is None else now
        el = now - self.t0
        frac = self.done / max(self.total, 1)
        bar = "#" * int(30 * frac)
        eta = el / self.done * (self.total - self.done) if self.done else 0.0
        extra = f", {self.failed} not ok" if self.failed else ""
        earlier = f" (+{self.before} earlier)" if self.before else ""
        return (f"{self.label} [{bar:30s}] {self.done}/{self.total} runs{earlier}{extra}, "
                f"{_hms(el)} elapsed, {_hms(eta)} left")

    def close(self) -> None:
        if self.enabled and self.tty and self.done:
            self.stream.write("\n")
            self.stream.flush()
