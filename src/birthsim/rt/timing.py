"""Fixed-rate scheduling: absolute deadlines, overrun accounting, real-time setup, statistics.

:class:`Ticker` releases tick ``k`` at ``t0 + k T`` (absolute deadlines: sleeping never
accumulates drift).  A tick whose work ends after the next deadline is an *overrun*.
Then, if the next deadline passed less than half a period ago, the next tick starts at
once (late); otherwise the ticker skips to the next deadline still in the future and
counts the deadlines it *missed*.  So a stall never produces a burst of catch-up ticks:
after any stall at most one tick starts late, and the tick index ``k`` (always the index
of the deadline the tick belongs to) keeps time = ``k T``.

:meth:`Ticker.shift` moves the later deadlines by a small amount, and :func:`phase_step` says by
how much to keep a tick at a set phase after another process's (the simulated rig keeps its tick
half a period after the loop's: ``rt/rig_server.py``).

Two clocks: :class:`MonotonicClock` (``time.monotonic``, a system-wide clock on Linux,
with ``time.sleep`` + an optional short spin) and :class:`VirtualClock`, whose sleep
jumps to the deadline: with the in-process simulated rig it runs a loop faster than
real time and bit-reproducibly.
"""
from __future__ import annotations

import ctypes
import gc
import logging
import math
import os
import time

import numpy as np

log = logging.getLogger(__name__)


class MonotonicClock:
    virtual = False

    def __init__(self, spin: float = 0.0):
        self.spin = float(spin)

    @staticmethod
    def now() -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        r = t - self.spin - time.monotonic()
        if r > 0:
            time.sleep(r)
        if self.spin:
            while time.monotonic() < t:
                pass


class VirtualClock:
    """Simulated time: ``sleep_until`` jumps to the deadline."""

    virtual = True

    def __init__(self, t0: float = 0.0):
        self.t = float(t0)

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)

    def advance(self, dt: float) -> None:
        self.t += dt


class Ticker:
    """Absolute-deadline release of ticks; see the module docstring for overruns."""

    def __init__(self, period: float, clock):
        self.T = float(period)
        self.clock = clock
        self.t0 = None
        self.k = -1
        self.overruns = 0          # ticks whose work ended after the next deadline
        self.missed = 0            # deadlines skipped (no tick ran for them)
        self.last_start = None

    def start(self) -> None:
        self.t0 = self.clock.now()
        self.k = -1

    def deadline(self, k: int) -> float:
        return self.t0 + k * self.T

    def shift(self, dt: float) -> None:
        """Move every later deadline by ``dt`` seconds (a phase adjustment; the tick index keeps counting)."""
        self.t0 += float(dt)

    def next(self) -> tuple[int, float, float]:
        """Wait for the next deadline; return (k, deadline, lateness of the start)."""
        if self.t0 is None:
            self.start()
        k = self.k + 1
        d = self.deadline(k)
        now = self.clock.now()
        if self.k >= 0 and now > d:
            self.overruns += 1
            if now - d >= 0.5 * self.T:
                k_new = int(math.floor((now - self.t0) / self.T)) + 1
                self.missed += k_new - k
                k, d = k_new, self.deadline(k_new)
        if now < d:
            self.clock.sleep_until(d)
        start = self.clock.now()
        self.k = k
        self.last_start = start
        return k, d, start - d


def phase_step(d: float, t_ref: float, phase: float, T: float, max_step: float) -> float:
    """The shift of a ticker's deadlines that moves its tick toward ``phase`` seconds after a reference tick.

    ``d`` is this ticker's deadline and ``t_ref`` the reference's tick time (another process's, on the
    same clock); their offset is taken modulo the period ``T`` and its error from ``phase`` wrapped
    into [-T/2, T/2).  The step is that error, of opposite sign, limited to ``max_step``: a bounded
    step per sample tracks the median of the offsets, so a late reference tick moves the phase by
    ``max_step`` at most.

    Returns
    -------
    float
        The shift to apply (s): 0 when on phase, never larger than ``max_step``.
    """
    e = (d - t_ref - phase + 0.5 * T) % T - 0.5 * T
    return -math.copysign(min(max_step, abs(e)), e)


class Stat:
    """Percentiles of a non-negative duration with bounded memory: 1 us bins to 100 ms."""

    BIN = 1e-6          # s, histogram resolution
    N_BINS = 100_000    # bins: 0 .. 100 ms; beyond goes to the last bin (the max is exact)

    def __init__(self):
        self.counts = np.zeros(self.N_BINS, dtype=np.int64)
        self.n = 0
        self.max = 0.0
        self.sum = 0.0

    def add(self, x: float) -> None:
        if not (x >= 0.0):           # NaN or negative (clock quirk): count as 0
            x = 0.0
        i = int(x / self.BIN)
        self.counts[i if i < self.N_BINS else self.N_BINS - 1] += 1
        self.n += 1
        self.sum += x
        if x > self.max:
            self.max = x

    def percentile(self, q: float) -> float:
        if self.n == 0:
            return float("nan")
        c = np.cumsum(self.counts)
        i = int(np.searchsorted(c, q / 100.0 * self.n, side="left"))
        return min((i + 1) * self.BIN, self.max)

    def summary(self, scale: float = 1e6) -> dict:
        """p50, p90, p99, p99.9, max and mean, in microseconds by default."""
        out = {"n": self.n}
        for q in (50, 90, 99, 99.9):
            out[f"p{q:g}"] = round(self.percentile(q) * scale, 1)
        out["max"] = round(self.max * scale, 1)
        out["mean"] = round(self.sum / self.n * scale, 1) if self.n else float("nan")
        return out


_PR_SET_TIMERSLACK = 29
_MCL_CURRENT, _MCL_FUTURE = 1, 2


def setup_realtime(priority: int) -> list[str]:
    """Ask for what the OS allows; return notes on what was granted or refused (also logged).

    - timer slack 1 ns (prctl, unprivileged): sleeps end closer to their deadline;
    - ``SCHED_FIFO`` at ``priority`` (if > 0) and ``mlockall``; refused silently
      (a logged note) where not permitted.
    """
    notes = []
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0:
            notes.append("timer slack 1 ns")
    except (OSError, AttributeError) as exc:
        libc = None
        notes.append(f"timer slack unchanged ({exc})")
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
            notes.append(f"SCHED_FIFO priority {priority}")
        except (AttributeError, PermissionError, OSError) as exc:
            notes.append(f"SCHED_FIFO refused ({exc.__class__.__name__}: {exc}); running under the default scheduler")
        if libc is not None:
            if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
                notes.append("memory locked (mlockall)")
            else:
                notes.append(f"mlockall refused (errno {ctypes.get_errno()})")
    else:
        notes.append("default scheduler (rt_priority = 0)")
    for n in notes:
        log.info("real-time setup: %s", n)
    return notes


class GcPause:
    """Freeze the heap built during setup and keep the cyclic collector out of the ticks.

    The loop allocates only short-lived, acyclic objects (freed by reference counting);
    :meth:`idle` runs a young-generation collection every ``interval`` seconds, at the
    end of a tick, so a pathological cycle cannot grow without bound.
    """

    def __init__(self, interval: float = 1.0):
        self.interval = interval
        self._next = None

    def __enter__(self):
        gc.collect()
        gc.freeze()
        gc.disable()
        return self

    def idle(self, now: float) -> None:
        if self._next is None:
            self._next = now + self.interval
        elif now >= self._next:
            gc.collect(0)
            self._next = now + self.interval

    def __exit__(self, *exc):
        gc.enable()
        gc.unfreeze()
