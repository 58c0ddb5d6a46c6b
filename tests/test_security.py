"""Issue 13: the link admits only its session's peer, the command channel only its owner, within a budget.

Each test is a row of the issue's fault table turned into a check that can fail:

- spoofed SENSOR datagrams from another local port (valid CRC, ``echo_seq = 0``, pose
  +10 mm) and hijacking COMMAND datagrams to the rig from another port: the kernel drops
  them (the sockets are connected to the session's peer; counted in /proc/net/snmp
  ``Udp NoPorts`` and answered by ICMP, which the sender sees as ECONNREFUSED) and the
  loop's state and the rig's applied voltages are those of the run without them;
- what reaches a socket from the peer's address is checked again (the sender, the tag,
  the replay rules) and dropped and counted by kind: in-process tests of both ends;
- requests without the token, malformed and deeply nested requests, ``ref`` durations,
  the per-tick budget (counted work, never wall time: the machine is shared) and a
  20,000-request flood over 2 s of loop time.

The real-time tests start the rig and the loop as subprocesses on ephemeral ports and judge
their logs, with the slack of ``test_loop_rig`` (a shared two-core machine).
"""
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

import birthsim
from birthsim.rt import command, protocol, session, ticklog
from birthsim.rt.config import (CMD_BUDGET_FRACTION, CMD_PER_TICK, CMD_QUEUE_MAX, REF_DURATION_MAX, LoopConfig,
                                RigConfig)
from birthsim.rt.control_loop import ControlLoop
from birthsim.rt.rig_io import SimRig, UdpRig
from birthsim.rt.rig_server import RigServer
from birthsim.rt.rigsim import ForceSchedule
from birthsim.rt.timing import Ticker, VirtualClock

from test_loop_rig import _stderr, _wait_file, loop_cmd, start_rig, stop

SPOOF_POSE = (0.360, -0.005)          # m: the reference (0.350, -0.005) + 10 mm along x, bit-exact in the log
HIJACK_U = (9.875, 0.125, 9.875, 0.125)   # V: close to the 10/0/10/0, and never a clamped output


@pytest.fixture(scope="module")
def lib():
    return birthsim.load()


def _udp_noports():
    """The kernel's count of UDP datagrams with no socket to take them (``Udp: NoPorts``), or None."""
    try:
        lines = [ln.split() for ln in open("/proc/net/snmp") if ln.startswith("Udp:")]
    except OSError:
        return None
    head, vals = lines[0], lines[1]
    return int(vals[head.index("NoPorts")])


def _flood(sock, datagrams, seconds):
    """Send ``datagrams`` spread over ``seconds`` from a socket connected to the target; (sent, refused)."""
    sent = refused = 0
    t0 = time.monotonic()
    for i, d in enumerate(datagrams):
        lag = t0 + seconds * i / len(datagrams) - time.monotonic()
        if lag > 0:
            time.sleep(lag)
        try:
            sock.send(d)
            sent += 1
        except ConnectionRefusedError:       # the kernel's ICMP answer to the previous one
            refused += 1
    return sent, refused


# --------------------------------------------------------------------------- the attacked run
@pytest.fixture(scope="module")
def attacked(tmp_path_factory):
    """One rig + loop run (5 s) under three attacks from other local ports, in turn once the loop runs:

    1 s  1,000 SENSOR datagrams to the loop's port from another port: valid CRC,
         ``echo_seq = 0``, pose +10 mm, tagged with a key of the attacker's;
    1 s  2,000 COMMAND datagrams to the rig from another port (9.875/0.125 V): the
         issue's hijack, half with the attacker's key and half with the session's own
         key (read from the session file: still not the peer);
    then ``set``, ``reset``, ``stop`` and ``safe`` to the command port without the token.
    """
    tmp = tmp_path_factory.mktemp("attacked")
    started = []
    try:
        rig, port = start_rig(tmp)
        started.append(rig)
        loop = subprocess.Popen(loop_cmd(tmp, port, "--duration", "5.0", "--command-port", "0",
                                         "--set", "auto_recover=0.1"),
                                stderr=open(tmp / "loop.stderr", "w"), stdout=subprocess.DEVNULL)
        started.append(loop)
        ports = json.loads(_wait_file(tmp / "loop.port", loop))
        key = session.load(tmp / "rig.session").key
        wait_run = time.monotonic() + 20
        while command.request(ports["command_port"], {"cmd": "status"})["state"] != "run":
            assert time.monotonic() < wait_run, "the loop never armed"
            time.sleep(0.05)
        t_start = time.monotonic()
        noports0 = _udp_noports()
        evil = os.urandom(32)
        out = {}
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            s.connect(("127.0.0.1", ports["local_port"]))
            spoof = [protocol.encode_sensor(evil, 10**6 + i, time.monotonic(), 0, [1.0, 1.0, 1.0, 1.0], SPOOF_POSE,
                                            0.0, 10**6 + i, 0) for i in range(1000)]
            out["sensor"] = _flood(s, spoof, 1.0)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            s.connect(("127.0.0.1", port))
            hijack = [protocol.encode_command(evil if i % 2 else key, 10**6 + i, time.monotonic(), 0, HIJACK_U, 0, 1)
                      for i in range(2000)]
            out["command"] = _flood(s, hijack, 1.0)
        noports1 = _udp_noports()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:    # no token: dropped unread, no reply
            s.bind(("127.0.0.1", 0))
            for req in ({"cmd": "set", "K_clx": 2250.0}, {"cmd": "reset"}, {"cmd": "stop"},
                        {"cmd": "safe", "token": "0" * 32}):
                s.sendto(json.dumps(req).encode(), ("127.0.0.1", ports["command_port"]))
            s.settimeout(1.0)
            replies = []
            try:
                replies.append(s.recvfrom(65536)[0])
            except TimeoutError:
                pass
        out.update(replies=replies, noports=None if noports0 is None else noports1 - noports0, t_attack=t_start)
        assert loop.wait(timeout=60) == 0, _stderr(tmp, "loop")[-3000:]
        time.sleep(4 * session.SESSION_POLL)              # the rig sees the session file go
        assert stop(rig) == 0, _stderr(tmp, "rig")[-3000:]
        out.update(L=ticklog.read(tmp / "loop"), R=ticklog.read(tmp / "rig"), Lrep=ticklog.read_report(tmp / "loop"),
                   Rrep=ticklog.read_report(tmp / "rig"), Lev=ticklog.read_events(tmp / "loop"),
                   Rev=ticklog.read_events(tmp / "rig"), tmp=tmp)
        yield out
    finally:
        for p in started:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)


def test_spoofed_sensor_datagrams_from_another_port_never_reach_the_loop(attacked):
    """Row 1: valid CRC, echo_seq = 0, pose +10 mm from another port: dropped, the loop's state unaffected."""
    L, rep = attacked["L"], attacked["Lrep"]
    sent, refused = attacked["sensor"]
    assert sent + refused == 1000 and refused > 0          # the kernel answered: no socket takes them
    assert not np.any(L["x_m"] == SPOOF_POSE[0])           # the spoofed pose was never the loop's measurement
    assert np.nanmax(L["rx_seq"]) < 10**6                  # every sample the loop took was the rig's
    # no fault the spoofed data could cause (a stall of the shared machine may still time out: not asserted)
    assert not set(rep["faults"]) & {"packet", "delayed", "nan", "sensor_range", "pressure", "stroke", "workspace",
                                     "rig", "controller", "internal", "operator"}, rep["faults"]
    assert rep["final_state"] == "stop" and np.any(L["state"] == 1)   # (its last tick may follow a stall: SAFE)
    # counted: by the kernel (what never reached the socket), and by the loop (what did: none here)
    if attacked["noports"] is not None:
        assert attacked["noports"] >= sent
    assert set(rep["rx_dropped"]) == {"peer", "auth", "replay"} and sum(rep["rx_dropped"].values()) == 0
    print(f"spoofed sensor datagrams: {sent} sent, {refused} refused by ICMP; kernel NoPorts +{attacked['noports']}; "
          f"loop faults {rep['faults']}, dropped {rep['rx_dropped']}")


def test_commands_to_the_rig_from_another_port_are_never_applied(attacked):
    """Row 2: 2,000 commands from another port in 1 s, half with the session's own key: the rig keeps its peer."""
    R, rrep = attacked["R"], attacked["Rrep"]
    sent, refused = attacked["command"]
    assert sent + refused == 2000 and refused > 0
    assert not np.any(R["U_cmd_p1"] == HIJACK_U[0]) and not np.any(R["U_app_p1"] == HIJACK_U[0])
    assert rrep["sessions"] == 1                            # one peer, from the session file, all run long
    assert not any(e.get("event") == "peer" for e in attacked["Rev"])
    assert sum(rrep["rx_dropped"].values()) == rrep["rx_dropped"]["auth"]  # only the loop's first, before the file
    if attacked["noports"] is not None:
        assert attacked["noports"] >= attacked["sensor"][0] + sent
    print(f"hijack commands: {sent} sent, {refused} refused by ICMP; rig sessions {rrep['sessions']}, "
          f"dropped {rrep['rx_dropped']}, rx_errors {sum(rrep['rx_errors'].values())}")


def test_command_port_requests_without_the_token_are_refused_and_counted(attacked):
    """Row 3: set, reset, stop (and a wrong token) from an unrelated socket: dropped unanswered, counted,
    nothing changed (issue 22: no reply, none of the owner's budget)."""
    assert attacked["replies"] == []                        # the sender received nothing
    L, rep = attacked["L"], attacked["Lrep"]
    assert rep["commands"]["unauthorized"] == 4 and rep["commands"]["status"] >= 1   # the fixture's own status
    assert rep["commands"]["accepted"] == 0                 # status is not counted among them
    assert np.all(L["K_clx"] == 1500.0)                     # the set was not applied
    assert rep["stop_reason"] == "duration"                 # the stop was not obeyed
    assert "operator" not in rep["faults"]                  # nor the safe
    ev = [e for e in attacked["Lev"] if e.get("event") == "command_dropped"]
    assert ev and ev[0]["kind"] == "unauthorized" and sum(e["count"] for e in ev) <= 4


def test_the_session_and_control_files_are_the_owners_alone(attacked):
    tmp = attacked["tmp"]
    assert os.stat(tmp / "loop.port").st_mode & 0o777 == 0o600
    assert "token" in json.loads((tmp / "loop.port").read_text())
    assert not (tmp / "rig.session").exists()               # removed at the loop's exit: the session ended
    ev = [e for e in attacked["Rev"] if e.get("event") == "session"]
    assert [e["state"] for e in ev] == ["start", "end"]


# --------------------------------------------------------------------------- both ends, in process
class _Queue:
    """A socket stand-in that returns queued (data, addr) pairs, then would block."""

    def __init__(self, items):
        self.items = list(items)

    def recvfrom(self, n):
        if not self.items:
            raise BlockingIOError
        return self.items.pop(0)


@pytest.fixture
def udp_rig(tmp_path):
    """A UdpRig (the loop's end) whose target is a socket of this test, with the session's key."""
    target = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target.bind(("127.0.0.1", 0))
    cfg = LoopConfig()
    rig = UdpRig(cfg, "127.0.0.1", target.getsockname()[1], 1.0e5, session_file=tmp_path / "s.session")
    key = session.load(tmp_path / "s.session").key
    yield rig, target, key
    rig.close()
    target.close()


def _sensor(key, seq, echo, pose=(0.35, -0.005)):
    return protocol.encode_sensor(key, seq, 0.0, 0, [1.0, 1.0, 1.0, 1.0], pose, 0.0, seq, echo)


def test_session_file_is_owner_only_and_names_both_ends(udp_rig, tmp_path):
    rig, target, key = udp_rig
    st = os.stat(tmp_path / "s.session")
    assert st.st_mode & 0o777 == 0o600 and len(key) == session.KEY_BYTES
    s = session.load(tmp_path / "s.session")
    assert s.rig == target.getsockname() and s.loop == rig.sock.getsockname()
    os.chmod(tmp_path / "s.session", 0o640)
    with pytest.raises(session.SessionError, match="mode 640"):
        session.load(tmp_path / "s.session")
    os.symlink(tmp_path / "s.session", tmp_path / "link")
    with pytest.raises(session.SessionError, match="symbolic link"):
        session.load(tmp_path / "link")


def test_replayed_and_forged_sensor_datagrams_are_dropped_by_the_loop_end(udp_rig):
    """Row 6: replays (old seq, echo 0 after the start), a foreign key, another sender: dropped and counted."""
    rig, target, key = udp_rig
    addr = rig.sock.getsockname()
    old = [_sensor(key, s, 0) for s in range(1, 11)]
    for d in old:
        target.sendto(d, addr)
    time.sleep(0.05)
    r = rig.read(0.0)
    assert r.sample is not None and r.sample.seq == 10 and not r.dropped
    target.sendto(_sensor(key, 11, 7), addr)
    time.sleep(0.05)
    assert rig.read(0.0).sample.seq == 11
    for d in old:                                            # the 1,000 replays of the issue, in small
        target.sendto(d, addr)
    target.sendto(_sensor(key, 12, 0), addr)                 # newer, but echoes 0 after the start
    target.sendto(_sensor(os.urandom(32), 13, 7, (0.36, -0.005)), addr)   # valid CRC, not the session's key
    time.sleep(0.05)
    r = rig.read(0.0)
    assert r.sample is None and not r.errors
    assert [k for k, _ in r.dropped] == ["replay"] * 11 + ["auth"]
    assert rig.dropped == {"peer": 0, "auth": 1, "replay": 11}
    # the explicit sender check, for what reaches the socket before it is connected or past the kernel
    real = rig.sock
    rig.sock = _Queue([(_sensor(key, 14, 7), ("127.0.0.1", 9))])
    try:
        r = rig.read(0.0)
    finally:
        rig.sock = real
    assert r.sample is None and r.dropped[0][0] == "peer" and rig.dropped["peer"] == 1
    target.sendto(_sensor(key, 15, 8), addr)                 # the session goes on
    time.sleep(0.05)
    assert rig.read(0.0).sample.seq == 15


@pytest.fixture
def rig_server(lib, tmp_path):
    srv = RigServer(lib, RigConfig(), ForceSchedule.parse("none"), 0, session_file=tmp_path / "r.session")
    loop_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    loop_sock.bind(("127.0.0.1", 0))
    key = session.create(tmp_path / "r.session", loop_sock.getsockname(), ("127.0.0.1", srv.port)).key
    srv._session(0.0)
    yield srv, loop_sock, key
    loop_sock.close()
    srv.sock.close()


def _cmd(key, seq, U, echo=0, flags=0):
    return protocol.encode_command(key, seq, 0.0, flags, U, echo, 1)


def test_the_rig_takes_its_peer_from_the_session_file_only(rig_server):
    """Row 2 in process: the session's key from another address, a foreign key, replays: dropped, U unchanged."""
    srv, loop_sock, key = rig_server
    me = loop_sock.getsockname()
    assert srv.peer == me and srv.key == key and srv.sessions == 1
    assert srv.accept(_cmd(key, 1, [6.0, 4.0, 6.0, 4.0]), me, 0.0, 0.0)
    assert srv.accept(_cmd(key, 2, [6.5, 4.0, 6.0, 4.0], echo=3), me, 0.0, 0.0)
    evil = os.urandom(32)
    for seq in range(3, 2003):
        srv.accept(_cmd(key if seq % 2 else evil, seq, HIJACK_U, echo=3), ("127.0.0.1", 40000 + seq % 7), 0.0, 0.0)
    assert not srv.accept(_cmd(evil, 2003, HIJACK_U, echo=3), me, 0.0, 0.0)         # the peer's address, no key
    assert not srv.accept(_cmd(key, 2, HIJACK_U, echo=3), me, 0.0, 0.0)            # replayed seq
    assert not srv.accept(_cmd(key, 1, HIJACK_U, echo=3), me, 0.0, 0.0)
    assert not srv.accept(_cmd(key, 2004, HIJACK_U, echo=0), me, 0.0, 0.0)         # echo 0 after the start
    assert srv.peer == me                                                          # never adopted
    np.testing.assert_array_equal(srv.cmd, [6.5, 4.0, 6.0, 4.0])                  # the applied command
    assert srv.dropped == {"peer": 2000, "auth": 1, "replay": 3}
    assert sum(srv.rx_errors.values()) == 0                                       # dropped, not malformed
    assert srv.accept(_cmd(key, 2005, [5.5] * 4, echo=4), me, 0.0, 0.0)           # the session goes on


def test_a_new_session_file_is_a_new_session_and_a_removed_one_ends_it(rig_server, tmp_path):
    srv, loop_sock, key = rig_server
    me = loop_sock.getsockname()
    assert srv.accept(_cmd(key, 5, [6.0] * 4, echo=1), me, 0.0, 0.0)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
        other.bind(("127.0.0.1", 0))
        key2 = session.create(tmp_path / "r.session", other.getsockname(), ("127.0.0.1", srv.port)).key
        srv.watch._next = -math.inf
        srv._session(0.0)
        assert srv.peer == other.getsockname() and srv.key == key2 and srv.sessions == 2 and srv.cmd_safe
        assert not srv.accept(_cmd(key, 6, [6.0] * 4, echo=1), me, 0.0, 0.0)       # the old loop: not the peer
        assert not srv.accept(_cmd(key, 6, [6.0] * 4, echo=1), other.getsockname(), 0.0, 0.0)   # old key: auth
        assert srv.accept(_cmd(key2, 1, [6.0] * 4), other.getsockname(), 0.0, 0.0)  # seq anew
    os.unlink(tmp_path / "r.session")
    srv.watch._next = -math.inf
    srv._session(0.0)
    assert srv.key is None and srv.peer is None and srv.cmd_safe


# --------------------------------------------------------------------------- the command channel
@pytest.fixture
def loop(lib, tmp_path):
    cfg = LoopConfig()
    lp = ControlLoop(lib, cfg, SimRig(cfg, lib, RigConfig(), ForceSchedule.parse("none")), VirtualClock(),
                     command_port=0)
    lp.ticker = Ticker(lp.T, lp.clock)
    yield lp
    lp.cmd.close()


def _send(port, reqs, raw=False):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    for r in reqs:
        s.sendto(r if raw else json.dumps(r).encode(), ("127.0.0.1", port))
    time.sleep(0.05)
    return s


def _serve_all(loop, ticks=1000):
    """Run the command step of ``ticks`` ticks (each within its budget): everything waiting gets served."""
    served = []
    for k in range(ticks):
        loop._commands(0.0, k)
        served.append(loop._cmd_n)
    return served


def _replies(s, n):
    s.settimeout(2.0)
    return [json.loads(s.recvfrom(65536)[0]) for _ in range(n)]


def test_requests_without_the_token_change_nothing(loop):
    tok = loop.cmd.token
    s = _send(loop.cmd.port, [{"cmd": "set", "K_clx": 2250.0}, {"cmd": "reset"}, {"cmd": "stop"},
                              {"cmd": "stop", "token": tok[:-1] + ("0" if tok[-1] != "0" else "1")},
                              {"cmd": "status", "token": 12}])
    _serve_all(loop)
    s.settimeout(0.2)
    with pytest.raises(TimeoutError):             # dropped unread: no reply (issue 22)
        s.recvfrom(65536)
    assert loop.commands["unauthorized"] == 5 and loop.commands["accepted"] == 0 and sum(_serve_all(loop, 1)) == 0
    assert loop.sched[0] == 1500.0 and loop._stop is None
    s.sendto(json.dumps({"cmd": "set", "K_clx": 2250.0, "token": tok}).encode(), ("127.0.0.1", loop.cmd.port))
    time.sleep(0.05)
    _serve_all(loop, 1)
    assert _replies(s, 1)[0]["ok"] and loop.sched[0] == 2250.0
    s.close()


@pytest.mark.parametrize("payload, reason", [
    (b'"token": "TOKEN"' + b"[" * 4000, "brackets"),              # the RecursionError
    (b'{"cmd": "status", "token": "TOKEN", "x": ' + b"[" * 4000 + b"]" * 4000 + b"}", "longer than"),
    (b'{"cmd": "status", "token": "TOKEN", "x": [[[[[[[[[1]]]]]]]]]}', "brackets"),
    (b'{"token": "TOKEN", \xff\xfe', "not JSON"),
    (b'{"token": "TOKEN", not json', "not JSON"),
    (b'["cmd", {"token": "TOKEN"}]', "JSON object"),
    (b'{"cmd": 3, "token": "TOKEN"}', "JSON object"),
], ids=["deep", "long", "nested_field", "not_utf8", "not_json", "list", "cmd_not_string"])
def test_malformed_and_deeply_nested_requests_are_refusals_not_faults(loop, payload, reason):
    """The owner's malformed request (it carries the token) is refused with its reason; the same without the
    token is dropped unread and unanswered (issue 22)."""
    s = _send(loop.cmd.port, [payload.replace(b"TOKEN", loop.cmd.token.encode())], raw=True)
    loop._commands(0.0, 0)
    r = _replies(s, 1)[0]
    assert not r["ok"] and reason in r["error"], r
    assert loop.commands["malformed"] == 1 and loop.faults.counts["internal"] == 0
    s.sendto(payload.replace(b"TOKEN", b"0" * 32), ("127.0.0.1", loop.cmd.port))
    s.sendto(payload.replace(b'"token": "TOKEN"', b'"x": 1'), ("127.0.0.1", loop.cmd.port))
    time.sleep(0.05)
    loop._commands(0.0, 1)
    s.settimeout(0.2)
    with pytest.raises(TimeoutError):
        s.recvfrom(65536)
    s.close()
    assert loop.commands["malformed"] == 1 and loop.commands["unauthorized"] == 2


def test_ref_durations_are_bounded_and_a_refused_one_blocks_nothing(loop):
    tok = loop.cmd.token
    ask = lambda **f: (_send(loop.cmd.port, [{"cmd": "ref", "token": tok, **f}]), loop._commands(0.0, 0))[0]
    for dur in (1e300, REF_DURATION_MAX * 1.01, -1.0, math.inf):
        r = _replies(ask(x=0.352, duration=dur), 1)[0]
        assert not r["ok"] and "REF_DURATION_MAX" in r["error"] and f"{REF_DURATION_MAX:g}" in r["error"], r
    r = _replies(ask(x=0.352, duration=2.0), 1)[0]                  # the next one is served
    assert r["ok"] and r["duration"] == 2.0


def test_a_tick_serves_at_most_the_budget_of_requests(loop):
    """300 requests at once (the issue's 25.9 ms tick): at most CMD_PER_TICK per tick, all answered in order."""
    tok = loop.cmd.token
    n = 120                                   # within the socket's default receive queue
    s = _send(loop.cmd.port, [{"cmd": "set", "K_clx": 1500.0 + i, "id": i, "token": tok} for i in range(n)])
    served = _serve_all(loop, n)
    assert 1 <= max(served) <= CMD_PER_TICK and sum(served) == n
    assert [r["id"] for r in _replies(s, n)] == list(range(n))
    assert loop.sched[0] == 1500.0 + n - 1
    s.close()


def test_the_time_budget_stops_a_tick_from_starting_more_requests(loop, monkeypatch):
    """Counted work: with each request costing 0.06 ms (a fake clock) and room for four by count, a 1 kHz
    tick starts two (0, 0.06 ms), then stops at the 0.1 ms budget."""
    from birthsim.rt import control_loop
    now = [0.0]
    monkeypatch.setattr(control_loop, "CMD_PER_TICK", 4)
    monkeypatch.setattr(control_loop.time, "perf_counter", lambda: now[0])
    monkeypatch.setattr(loop, "_command", lambda item, t, k: now.__setitem__(0, now[0] + 0.06e-3))
    s = _send(loop.cmd.port, [{"cmd": "status", "token": loop.cmd.token}] * 6)
    loop._commands(0.0, 0)
    assert CMD_BUDGET_FRACTION * loop.T == pytest.approx(0.1e-3)
    assert loop._cmd_n == 2 and loop.commands["budget_ticks"] == 1
    s.close()


class _FloodChannel:
    """A command channel receiving ``n`` requests evenly over ``seconds`` of the loop's (virtual) clock: half
    the owner's own sets, half without the token (dropped unread by :meth:`drain`, as CommandChannel does)."""

    drop_report = command.CommandChannel.drop_report

    def __init__(self, clock, token, n=20_000, seconds=2.0, t0=0.5):
        self.clock, self.token = clock, token
        self.arrivals = t0 + seconds * np.arange(n) / n
        self.next = 0
        self.replies = 0
        self.port = 0
        self.queue = []
        self.dropped, self._drop_reported, self._drop_next, self._drop_last = 0, 0, -math.inf, ("no token", None)

    def drain(self, cap):
        n = 0
        while (n < cap and len(self.queue) < CMD_QUEUE_MAX and self.next < len(self.arrivals)
               and self.arrivals[self.next] <= self.clock.now()):
            i = self.next
            self.next += 1
            n += 1
            if i % 2:
                self.dropped += 1
            else:
                self.queue.append({"cmd": "set", "K_clx": 1500.0 + (i % 3), "token": self.token})
        return n

    def read(self):
        return (command.REQUEST, ("127.0.0.1", 1), self.queue.pop(0), "") if self.queue else None

    def reply(self, addr, obj):
        self.replies += 1

    def close(self):
        pass


def test_a_flood_of_20000_requests_in_2_s_is_served_within_the_budget(lib, tmp_path):
    """Rows 4-5: 20,000 requests over 2 s of loop time (10 a tick): never more than CMD_PER_TICK of the owner's
    a tick, those without the token dropped unanswered and counted, the loop runs throughout, the rest stays
    queued; judged on counted work (the virtual clock)."""
    cfg = LoopConfig()
    clock = VirtualClock()
    lp = ControlLoop(lib, cfg, SimRig(cfg, lib, RigConfig(), ForceSchedule.parse("none")), clock,
                     tmp_path / "flood", 3.0, command_port=0)
    lp.cmd.close()
    lp.cmd = flood = _FloodChannel(clock, lp.cmd.token)
    rep = lp.run()
    L = ticklog.read(tmp_path / "flood")
    during = (L["t"] >= 0.5) & (L["t"] < 2.5)
    # the counted bound: never more than CMD_PER_TICK a tick (fewer when a tick's time budget ran out first)
    assert L["n_cmd"].max() <= CMD_PER_TICK and np.all(L["n_cmd"][during] >= 1)
    served = int(L["n_cmd"].sum())
    assert served == flood.replies == sum(rep["commands"][k] for k in ("accepted", "refused", "malformed"))
    assert rep["commands"]["unauthorized"] == flood.dropped > 0           # counted, never answered
    assert served <= CMD_PER_TICK * int((L["t"] >= 0.5).sum()) < 10_000   # the rest stays queued
    assert rep["faults"] == {} and np.all(L["state"][L["t"] > 0.1] == 1)
    assert rep["timing"]["missed_deadlines"] == 0 and rep["commands"]["budget_ticks"] >= during.sum()
    ev = [e for e in ticklog.read_events(tmp_path / "flood") if e.get("event") == "command_dropped"]
    assert 1 <= len(ev) <= 4                              # one event a second, with its count
    assert 0 < sum(e["count"] for e in ev) <= rep["commands"]["unauthorized"]   # the last second unreported


# --------------------------------------------------------------------------- processes
def _children(pid):
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = open(f"/proc/{d}/stat").read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d))
    return out


def _alive(pid):
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_sweep_workers_and_the_resource_tracker_die_with_a_killed_sweep(tmp_path):
    """Row: kill -9 of a sweep left its 2 workers and the resource tracker running."""
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    proc = subprocess.Popen([sys.executable, "-m", "birthsim.sweep", "monte_carlo", "--out", str(tmp_path / "s"),
                             "--jobs", "2", "--quiet", "--no-figures"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, cwd=repo, start_new_session=True)
    kids = []
    try:
        t_end = time.monotonic() + 60
        while time.monotonic() < t_end and len(kids) < 3:         # 2 workers + the resource tracker
            kids = _children(proc.pid)
            time.sleep(0.05)
        assert len(kids) >= 3, kids
        time.sleep(0.5)                                           # the workers past their initializer
        kids = _children(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        t_end = time.monotonic() + 10
        while time.monotonic() < t_end and any(_alive(k) for k in kids):
            time.sleep(0.05)
        assert not [k for k in kids if _alive(k)], "processes outlived the killed sweep"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        for k in kids:                                            # never leave one behind, even on failure
            if _alive(k):
                os.kill(k, signal.SIGKILL)
