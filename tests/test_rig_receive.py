"""The rig's receive path before and during a session (issue 22 item 6): a bounded read per tick,
``rx_error`` events throttled like ``rx_dropped``.

An in-process :class:`~birthsim.rt.rig_server.RigServer` on an ephemeral loopback port, with
a virtual clock (the throttle's second is the clock's, not the machine's); datagrams are sent
from a plain socket and each ``_drain`` is one tick's read.  Outcomes only: how many were
read, counted and logged.
"""
import json
import socket

import numpy as np
import pytest

from birthsim.rt import protocol, rig_server, session
from birthsim.rt.config import RIG_RX_PER_TICK, RigConfig
from birthsim.rt.rigsim import ForceSchedule
from birthsim.rt.timing import VirtualClock


@pytest.fixture
def srv(lib, tmp_path):
    s = rig_server.RigServer(lib, RigConfig(), ForceSchedule.parse("none"), 0, log_base=tmp_path / "rig",
                             session_file=tmp_path / "none.session", clock=VirtualClock())
    s._open_log()
    yield s
    s.writer.close()
    s.sock.close()


@pytest.fixture
def tx():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        yield s


def _send(tx, srv, n, data=b"x" * 8):
    for _ in range(n):
        tx.sendto(data, ("127.0.0.1", srv.port))     # loopback: queued at the receiver when sendto returns


def _events(srv, tmp_path, kind):
    srv.writer.flush()
    return [e for e in map(json.loads, open(tmp_path / "rig.events.jsonl")) if e.get("event") == kind]


def test_a_tick_reads_at_most_the_cap_and_the_rest_waits(srv, tx):
    n = 3 * RIG_RX_PER_TICK + 5
    _send(tx, srv, n)
    srv._drain(0.0, 0.0, False)
    assert srv.n_rx == RIG_RX_PER_TICK and srv.rx_capped_ticks == 1       # one tick: the cap, no more
    ticks = 1
    while srv.n_rx < n:
        srv._drain(0.0, 0.0, False)
        ticks += 1
        assert srv.n_rx <= ticks * RIG_RX_PER_TICK
    assert ticks == 4 and srv.rx_capped_ticks == 3                          # nothing lost: all read, in 4 ticks
    assert srv.rx_errors["short"] == n
    srv._drain(0.0, 0.0, False)                                             # an empty queue is not a capped tick
    assert srv.rx_capped_ticks == 3
    rep = srv.report(rig_server.Ticker(srv.cfg.period, srv.clock), [], None)
    assert rep["rx_per_tick"] == RIG_RX_PER_TICK and rep["rx_capped_ticks"] == 3 and rep["rx"] == n


def test_rx_error_events_are_one_per_kind_a_second_with_the_count(srv, tx, tmp_path):
    clock = srv.clock
    for _ in range(5):                                  # 5 ticks in one second of the rig's clock
        _send(tx, srv, 20)
        srv._drain(clock.now(), 0.0, False)
        _send(tx, srv, 3, b"ZZ" + b"\0" * 60)           # a header's size, bad magic
        srv._drain(clock.now(), 0.0, False)
        clock.advance(0.1)
    ev = _events(srv, tmp_path, "rx_error")
    assert [(e["kind"], e["count"]) for e in ev] == [("short", 1), ("magic", 1)]      # the first of each, at once
    clock.advance(1.0)
    _send(tx, srv, 1)
    srv._drain(clock.now(), 0.0, False)
    ev = _events(srv, tmp_path, "rx_error")
    short = [e for e in ev if e["kind"] == "short"]
    assert len(short) == 2 and sum(e["count"] for e in short) == srv.rx_errors["short"] == 101
    assert "shorter than" in short[-1]["cause"]
    assert srv.rx_errors["magic"] == 15


def test_the_throttle_keeps_rx_dropped_and_rx_error_apart(srv, tx, tmp_path):
    """A flood of one kind does not silence the other: each has its own second."""
    full = protocol.encode_command(bytes(session.KEY_BYTES), 1, 0.0, 0, np.full(4, 5.0), 0, 0)  # no session: auth
    _send(tx, srv, 10, full)
    _send(tx, srv, 10)
    srv._drain(srv.clock.now(), 0.0, False)
    assert srv.dropped["auth"] == 10 and srv.rx_errors["short"] == 10
    assert len(_events(srv, tmp_path, "rx_dropped")) == 1 and len(_events(srv, tmp_path, "rx_error")) == 1
