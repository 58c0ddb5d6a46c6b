"""Issue 22, item 2: requests without the token cost the owner nothing, on both engines.

A datagram without the loop's token (none, another one, malformed or not) is read and dropped
unparsed, at most ``CMD_DROP_PER_TICK`` a tick, with no reply and none of the owner's
one-request budget; it is counted (``commands["unauthorized"]``, ``status``, the report) and
reported by a ``command_dropped`` event at most once a second.  The owner's requests are
served in order; ``status`` is counted apart, not among the ``accepted`` commands.

Outcomes only (answered, dropped, counted, logged, safe), never timings.  The Python loop runs
in process on the virtual clock with its real command socket: a flood is queued on loopback
before the tick that reads it (the kernel queues a local datagram within ``sendto``), so what
each tick reads is known.  The C engine runs in real time against the simulated rig; there the
flood comes in bursts the socket's queue holds, each followed by an owner's ``status`` whose
reply proves the burst was read.
"""
import json
import socket
import subprocess

import numpy as np
import pytest

import birthsim
from birthsim.rt import command, ticklog
from birthsim.rt.config import CMD_DROP_PER_TICK, CMD_PER_TICK, LoopConfig, RigConfig
from birthsim.rt.control_loop import ControlLoop
from birthsim.rt.rig_io import SimRig
from birthsim.rt.rigsim import ForceSchedule
from birthsim.rt.timing import Ticker, VirtualClock

from test_loop_rig import _stderr, _wait_file, loop_cmd, start_rig, stop

BURST = 50          # datagrams queued at once: well within the kernel's default receive queue (about 200)
# what a stall of the shared machine may cause on a real-time run; never what a flood of the channel causes
STALL_FAULTS = {"timeout", "delayed", "tracker_stale"}


@pytest.fixture(scope="module")
def lib():
    return birthsim.load()


def _sock():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def _nothing_received(s, timeout=0.2) -> bool:
    s.settimeout(timeout)
    try:
        s.recvfrom(65536)
    except TimeoutError:
        return True
    return False


def _tokenless(i: int) -> bytes:
    """The flood's datagrams, in turn: no token, another token, a malformed one, a token of the wrong type."""
    return (json.dumps({"cmd": "set", "K_clx": 2250.0, "id": i}).encode(),
            json.dumps({"cmd": "stop", "token": "0" * 32, "id": i}).encode(),
            b"{not json" + b"[" * (i % 40),
            json.dumps({"cmd": "safe", "token": i}).encode())[i % 4]


# --------------------------------------------------------------------------- the Python loop, in process
@pytest.fixture
def loop(lib):
    cfg = LoopConfig()
    lp = ControlLoop(lib, cfg, SimRig(cfg, lib, RigConfig(), ForceSchedule.parse("none")), VirtualClock(),
                     command_port=0)
    lp.ticker = Ticker(lp.T, lp.clock)
    lp.events = []
    lp._event = lambda **f: lp.events.append(f)
    yield lp
    lp.cmd.close()


def test_a_tick_drops_at_most_the_cap_and_the_owner_is_served_behind_it(loop):
    """100 datagrams without the token, then the owner's status: CMD_DROP_PER_TICK dropped a tick, no reply to the
    flooder, the owner answered once the tick reaches it; counted, one event, status not among accepted."""
    flooder, owner = _sock(), _sock()
    port = ("127.0.0.1", loop.cmd.port)
    for i in range(2 * BURST):
        flooder.sendto(_tokenless(i), port)
    owner.sendto(json.dumps({"cmd": "status", "id": 1, "token": loop.cmd.token}).encode(), port)
    loop._commands(0.0, 0)
    assert loop.commands["unauthorized"] == CMD_DROP_PER_TICK and loop._cmd_n == 0   # the cap, and no budget spent
    ticks = 1
    while loop.commands["status"] == 0:
        assert ticks < 2 * BURST, "the owner's status was never served"
        loop._commands(ticks * loop.T, ticks)
        assert loop._cmd_n <= CMD_PER_TICK
        ticks += 1
    assert ticks == -(-2 * BURST // CMD_DROP_PER_TICK) + (2 * BURST % CMD_DROP_PER_TICK == 0)  # counted ticks
    owner.settimeout(2.0)
    rep = json.loads(owner.recvfrom(65536)[0])
    assert rep["ok"] and rep["id"] == 1 and rep["commands"]["unauthorized"] == 2 * BURST
    assert _nothing_received(flooder)
    c = loop.commands
    assert c["unauthorized"] == 2 * BURST and c["malformed"] == 0 and c["status"] == 1 and c["accepted"] == 0
    ev = [e for e in loop.events if e["event"] == "command_dropped"]
    assert len(ev) == 1 and ev[0]["kind"] == "unauthorized" and ev[0]["count"] == CMD_DROP_PER_TICK  # the first tick's
    assert ev[0]["cause"].startswith("unauthorized (") and ev[0]["sender"] == f"127.0.0.1:{flooder.getsockname()[1]}"
    flooder.close()
    owner.close()


def test_malformed_requests_are_counted_the_owners_answered_the_rest_dropped(loop):
    """The owner's malformed request gets its refusal (malformed); the same bytes without the token are dropped,
    counted as unauthorized, unanswered; a "token" string that is a value, not the key, is no token."""
    s = _sock()
    port = ("127.0.0.1", loop.cmd.port)
    tok = loop.cmd.token
    for data in (b'{"token": "%s", not json' % tok.encode(), b'{"cmd": 3, "token": "%s"}' % tok.encode()):
        s.sendto(data, port)
    for data in (b'{"token": "%s", not json' % (b"1" * 32), b'{"cmd": 3}', b'{"cmd": "stop", "x": "token"}',
                 b'{"cmd": "stop", "x": ["token", "%s"]}' % tok.encode(), b"\xff" * 4096):
        s.sendto(data, port)
    for k in range(4):
        loop._commands(k * loop.T, k)
    s.settimeout(2.0)
    reps = [json.loads(s.recvfrom(65536)[0]) for _ in range(2)]
    assert all(not r["ok"] for r in reps) and "not JSON" in reps[0]["error"] and "JSON object" in reps[1]["error"]
    assert _nothing_received(s)
    s.close()
    assert loop.commands["malformed"] == 2 and loop.commands["unauthorized"] == 5 and loop._stop is None
    assert loop.faults.counts["internal"] == 0


def test_a_tokenless_flood_does_not_stop_the_owner_nor_send_the_loop_safe(lib, tmp_path, monkeypatch):
    """A whole run on the virtual clock: 2,000 datagrams without the token in bursts, the owner's status after each
    burst and a set in the middle. Every owner request answered in order, the flooder receives nothing, every
    datagram counted, the events throttled, the loop in RUN throughout with no fault."""
    cfg = LoopConfig()
    lp = ControlLoop(lib, cfg, SimRig(cfg, lib, RigConfig(), ForceSchedule.parse("none")), VirtualClock(),
                     tmp_path / "loop", 2.5, command_port=0)
    flooder, owner = _sock(), _sock()
    port = ("127.0.0.1", lp.cmd.port)
    n_bursts, sent = 40, 0
    every = 50                                         # ticks between bursts, from t = 0.3 s (armed, moving)
    inner = lp._commands

    def commands(t, k):                                # the flood arrives before the tick that reads it
        nonlocal sent
        j, r = divmod(k - 300, every)
        if r == 0 and 0 <= j < n_bursts:
            for i in range(BURST):
                flooder.sendto(_tokenless(sent + i), port)
            sent += BURST
            req = {"cmd": "set", "K_clx": 2000.0} if j == n_bursts // 2 else {"cmd": "status"}
            owner.sendto(json.dumps({**req, "id": j, "token": lp.cmd.token}).encode(), port)
        inner(t, k)

    monkeypatch.setattr(lp, "_commands", commands)
    rep = lp.run()
    owner.settimeout(2.0)
    replies = [json.loads(owner.recvfrom(65536)[0]) for _ in range(n_bursts)]
    assert [r["id"] for r in replies] == list(range(n_bursts)) and all(r["ok"] for r in replies)
    assert replies[n_bursts // 2]["applied"]["K_clx"] == 2000.0
    assert _nothing_received(flooder)
    c = rep["commands"]
    assert sent == n_bursts * BURST and c["unauthorized"] == sent
    assert c["accepted"] == 1 and c["status"] == n_bursts - 1 and c["malformed"] == 0 and c["refused"] == 0
    L = ticklog.read(tmp_path / "loop")
    assert L["n_cmd"].max() <= CMD_PER_TICK and int(L["n_cmd"].sum()) == n_bursts
    assert rep["faults"] == {} and rep["state_ticks"]["safe"] == 0 and np.all(L["state"][L["t"] >= 0.3] == 1)
    ev = [e for e in ticklog.read_events(tmp_path / "loop") if e.get("event") == "command_dropped"]
    assert 1 <= len(ev) <= 3 and 0 < sum(e["count"] for e in ev) <= sent     # at most one a second, with the count
    assert np.all(np.diff([e["t"] for e in ev]) >= 1.0)
    flooder.close()
    owner.close()


# --------------------------------------------------------------------------- the C engine, real time
def test_c_engine_a_tokenless_flood_costs_no_reply_and_the_owner_is_answered(tmp_path, procs):
    """The C engine's supervisor reads the channel as the Python loop does: bursts without the token dropped
    unanswered and counted, the owner's status after each burst answered; status not among accepted."""
    rig, port = start_rig(tmp_path)
    procs.append(rig)
    loop = subprocess.Popen(loop_cmd(tmp_path, port, "--engine", "c", "--command-port", "0",
                                     "--set", "auto_recover=0.1"),
                            stderr=open(tmp_path / "loop.stderr", "w"), stdout=subprocess.DEVNULL)
    procs.append(loop)
    pf = tmp_path / "loop.port"
    cport = json.loads(_wait_file(pf, loop))["command_port"]
    token = command.read_token(port_file=pf)
    flooder = _sock()
    n_bursts, sent, answered = 20, 0, []
    for j in range(n_bursts):
        for i in range(BURST):
            flooder.sendto(_tokenless(sent + i), ("127.0.0.1", cport))
        sent += BURST
        r = command.request(cport, {"cmd": "status", "id": j}, timeout=10.0, token=token)   # behind the burst
        answered.append(r["ok"] and r["id"] == j)
    last = command.request(cport, {"cmd": "status"}, timeout=10.0, token=token)
    assert _nothing_received(flooder)
    flooder.close()
    assert stop(loop) == 0, _stderr(tmp_path, "loop")[-3000:]
    assert all(answered) and len(answered) == n_bursts
    assert last["commands"]["unauthorized"] == sent                   # each burst read before the status behind it
    rep = ticklog.read_report(tmp_path / "loop")
    c = rep["commands"]
    assert c["unauthorized"] == sent and c["status"] == n_bursts + 1 and c["accepted"] == 0 and c["malformed"] == 0
    assert set(rep["faults"]) <= STALL_FAULTS, rep["faults"]          # nothing the flood could cause
    assert rep["stop_reason"] == "SIGTERM"
    ev = [e for e in ticklog.read_events(tmp_path / "loop") if e.get("event") == "command_dropped"]
    assert ev and ev[0]["kind"] == "unauthorized" and 0 < sum(e["count"] for e in ev) <= sent
