"""The simulated rig's tick kept half a period after the loop's (rig_server._sync, timing.phase_step).

On the virtual clock, never a timing: the phase a ticker is moved to, the bound on each move, the
tick index that keeps counting, and the rig that runs free on another clock's timestamps.
"""
import math
import socket

import numpy as np
import pytest

from birthsim.rt import protocol, session
from birthsim.rt.config import RigConfig, override
from birthsim.rt.rig_server import SYNC_CLOCK_MAX, RigServer
from birthsim.rt.rigsim import ForceSchedule
from birthsim.rt.timing import MonotonicClock, Ticker, VirtualClock, phase_step

T = 1e-3


def _wrap(x):
    return (x + 0.5 * T) % T - 0.5 * T


@pytest.mark.parametrize("start", [0.05e-3, 0.3e-3, 0.95e-3])
def test_a_ticker_moves_to_the_phase_by_bounded_steps_and_keeps_counting(start):
    """From any phase (across the wrap too) to half a period after a jittered reference; no step above the bound."""
    clk = VirtualClock(10.0 + start)
    tk = Ticker(T, clk)
    tk.start()
    rng = np.random.default_rng(3)
    steps, ks = [], []
    for _ in range(2000):
        k, d, _late = tk.next()
        ks.append(k)
        ref = 10.0 + math.floor((d - 10.0) / T) * T + rng.exponential(30e-6)    # the loop's tick start, late
        s = phase_step(d, ref, 0.5 * T, T, 2e-6)
        steps.append(s)
        tk.shift(s)
        clk.advance(0.2e-3)                                   # the rig's work
    assert max(abs(s) for s in steps) <= 2e-6 + 1e-15
    assert ks == list(range(2000)) and tk.overruns == 0 and tk.missed == 0
    e = _wrap(tk.deadline(tk.k) - 10.0 - 0.5 * T)             # the deadlines' phase against the reference's grid
    assert abs(e - 30e-6 * math.log(2)) <= 10e-6              # the median of the references' lateness, within 10 us


def test_the_short_way_round():
    assert phase_step(0.95e-3, 0.0, 0.5e-3, T, 1e-5) < 0      # 0.45 T late: earlier, not 0.55 T later
    assert phase_step(0.05e-3, 0.0, 0.5e-3, T, 1e-5) > 0
    assert phase_step(5.0004995, 5.0, 0.5e-3, T, 1e-5) == pytest.approx(0.5e-6)    # a step no larger than the error


@pytest.fixture
def rig(lib, tmp_path):
    made = []

    def make(cfg=None, clock=None):
        srv = RigServer(lib, cfg or RigConfig(), ForceSchedule.parse("none"), 0, session_file=tmp_path / "r.session",
                        clock=clock)
        loop_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        loop_sock.bind(("127.0.0.1", 0))
        key = session.create(tmp_path / "r.session", loop_sock.getsockname(), ("127.0.0.1", srv.port)).key
        srv._session(0.0)
        made.append((srv, loop_sock))
        return srv, loop_sock.getsockname(), key

    yield make
    for srv, s in made:
        s.close()
        srv.sock.close()


def _command(srv, me, key, seq, t_send):
    data = protocol.encode_command(key, seq, t_send, 0, [5.0] * 4, 0, 1)
    assert srv.accept(data, me, 0.0, 0.0)


def test_the_rig_moves_its_deadlines_toward_half_a_period_after_the_loops_tick(rig):
    srv, me, key = rig(clock=MonotonicClock())
    srv._ticker = tk = Ticker(T, srv.clock)
    tk.t0 = 100.0
    _command(srv, me, key, 1, 100.0 - 0.1e-3)                 # the loop ticked 0.1 ms before the rig's deadline
    srv._sync(tk.deadline(0), 0.0)
    assert tk.t0 == pytest.approx(100.0 - 2e-6)               # 0.4 ms too late: earlier, by one step
    _command(srv, me, key, 2, 100.0 - 0.5e-3)                 # on phase
    t0 = tk.t0
    srv._sync(tk.deadline(0), 0.0)
    assert abs(tk.t0 - t0) <= 2e-6 and srv.sync["on"] and srv.sync["steps"] >= 1
    assert srv.report(tk, [], 0)["sync"]["phase"] == 0.5


def test_the_rig_runs_free_on_another_clocks_timestamps_on_the_virtual_clock_and_when_asked(rig):
    srv, me, key = rig(clock=MonotonicClock())
    srv._ticker = tk = Ticker(T, srv.clock)
    tk.t0 = 5000.0
    _command(srv, me, key, 1, 5000.0 - 2 * SYNC_CLOCK_MAX)    # not this machine's CLOCK_MONOTONIC
    srv._sync(tk.deadline(0), 0.0)
    assert tk.t0 == 5000.0 and srv.sync["on"] is False
    _command(srv, me, key, 2, 5000.0 - 0.1e-3)
    srv._sync(tk.deadline(0), 0.0)
    assert tk.t0 == 5000.0                                    # off for the rest of the run
    assert rig(clock=VirtualClock())[0].sync["on"] is False
    assert rig(cfg=override(RigConfig(), ["sync_step=0"]), clock=MonotonicClock())[0].sync["on"] is False
