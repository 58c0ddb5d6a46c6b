"""The real-time loop in C (``build/bin/birthsim-rt``, docs/deploy.md) against its Python twins.

- the link's C protocol (``birthsim_rt_proto.c``, compiled into the library): SHA-256 and
  HMAC-SHA256 on the RFC 4231 vectors and on random inputs against :mod:`hashlib`/:mod:`hmac`,
  CRC-32 against :func:`zlib.crc32`, datagrams encoded by either side and decoded by the
  other bit for bit, every rejection kind in :func:`birthsim.rt.protocol.decode`'s order on
  mutated datagrams, the replay rules of :class:`~birthsim.rt.protocol.SeqGuard`;
- the program itself against the simulated rig (short real-time runs; no timing is asserted).
"""
import ctypes
import hashlib
import hmac
import json
import signal
import socket
import subprocess
import sys
import time
import zlib

import numpy as np
import pytest

import birthsim
from birthsim import settings
from birthsim.rt import protocol, session, ticklog
from birthsim.rt.command import request
from birthsim.rt.config import LoopConfig
from birthsim.rt.control_loop import COLUMNS

from test_loop_rig import _silent_port, _stderr, _wait_file, check_no_rig, loop_cmd, start_rig, stop

SLACK = 0.1         # s added to a stated detection bound: a shared two-core machine
T = LoopConfig().period


@pytest.fixture(scope="module")
def c():
    """The library's protocol functions, bound once."""
    so = ctypes.CDLL(str(birthsim.load().path))
    sz = ctypes.c_size_t
    buf = ctypes.c_char_p
    for name, args, res in (("birthsim_sha256", [buf, sz, buf], None),
                            ("birthsim_hmac_sha256", [buf, sz, buf, sz, buf], None),
                            ("birthsim_ct_equal", [buf, buf, sz], ctypes.c_int),
                            ("birthsim_crc32", [buf, sz], ctypes.c_uint32),
                            ("birthsim_rt_encode_sensor", [buf, ctypes.c_void_p, buf], sz),
                            ("birthsim_rt_encode_command", [buf, ctypes.c_void_p, buf], sz),
                            ("birthsim_rt_decode_sensor", [buf, buf, sz, ctypes.c_void_p], ctypes.c_int),
                            ("birthsim_rt_decode_command", [buf, buf, sz, ctypes.c_void_p], ctypes.c_int),
                            ("birthsim_rt_error_name", [ctypes.c_int], ctypes.c_char_p),
                            ("birthsim_rt_seq_check", [ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint32],
                             ctypes.c_int),
                            ("birthsim_rt_seq_accept", [ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint32], None),
                            ("birthsim_rt_next_seq", [ctypes.c_uint32], ctypes.c_uint32)):
        f = getattr(so, name)
        f.argtypes, f.restype = args, res
    return so


class CSensor(ctypes.Structure):
    _fields_ = [("seq", ctypes.c_uint32), ("t_send", ctypes.c_double), ("flags", ctypes.c_uint16),
                ("volts", ctypes.c_double * 4), ("pose", ctypes.c_double * 2), ("tracker_age", ctypes.c_double),
                ("tracker_seq", ctypes.c_uint32), ("echo_seq", ctypes.c_uint32)]


class CCommand(ctypes.Structure):
    _fields_ = [("seq", ctypes.c_uint32), ("t_send", ctypes.c_double), ("flags", ctypes.c_uint16),
                ("U", ctypes.c_double * 4), ("echo_seq", ctypes.c_uint32), ("loop_state", ctypes.c_uint32)]


class CGuard(ctypes.Structure):
    _fields_ = [("last", ctypes.c_uint32), ("has_last", ctypes.c_int), ("echoed", ctypes.c_int)]


def _hmac(c, key, msg):
    out = ctypes.create_string_buffer(32)
    c.birthsim_hmac_sha256(key, len(key), msg, len(msg), out)
    return out.raw


# RFC 4231 section 4: test cases 1-4, 6, 7 (case 5 checks a truncation to 128 bits: the tag's own)
RFC4231 = [
    (b"\x0b" * 20, b"Hi There", "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"),
    (b"Jefe", b"what do ya want for nothing?", "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"),
    (b"\xaa" * 20, b"\xdd" * 50, "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe"),
    (bytes(range(1, 26)), b"\xcd" * 50, "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b"),
    (b"\xaa" * 131, b"Test Using Larger Than Block-Size Key - Hash Key First",
     "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54"),
    (b"\xaa" * 131, b"This is a test using a larger than block-size key and a larger than block-size data. The key "
     b"needs to be hashed before being used by the HMAC algorithm.",
     "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2"),
]


@pytest.mark.parametrize("key, msg, want", RFC4231)
def test_hmac_sha256_rfc4231(c, key, msg, want):
    assert _hmac(c, key, msg).hex() == want


def test_hmac_rfc4231_case5_truncated(c):
    # RFC 4231 4.6: truncation to 128 bits, the tag size of the link
    tag = _hmac(c, b"\x0c" * 20, b"Test With Truncation")[:protocol.TAG_SIZE]
    assert tag.hex() == "a3b6167473100ee06e0c796c2955552b"


def test_sha256_hmac_crc_against_python_on_random_inputs(c, rng):
    out = ctypes.create_string_buffer(32)
    for n in [0, 1, 55, 56, 57, 63, 64, 65, 119, 120, 127, 128, 129, 1000, *rng.integers(0, 3000, 40)]:
        msg = rng.bytes(int(n))
        key = rng.bytes(int(rng.integers(0, 200)))
        c.birthsim_sha256(msg, len(msg), out)
        assert out.raw == hashlib.sha256(msg).digest(), n
        assert _hmac(c, key, msg) == hmac.digest(key, msg, "sha256"), (n, len(key))
        assert c.birthsim_crc32(msg, len(msg)) == zlib.crc32(msg), n


def test_tag_comparison_sees_every_byte(c, rng):
    a = rng.bytes(16)
    assert c.birthsim_ct_equal(a, a, 16) == 1
    for i in range(16):
        b = bytearray(a)
        b[i] ^= 1 << int(rng.integers(0, 8))
        assert c.birthsim_ct_equal(a, bytes(b), 16) == 0, i


def _sensor_fields(rng, seq):
    return dict(seq=seq, t_send=float(rng.uniform(0, 1e5)), flags=int(rng.integers(0, 32)),
                volts=rng.uniform(0, 5, 4), pose=rng.normal(0, 0.3, 2), tracker_age=float(rng.uniform(0, 0.1)),
                tracker_seq=int(rng.integers(0, 2**32)), echo_seq=int(rng.integers(0, 2**32)))


def test_datagrams_are_the_python_codecs_bit_for_bit(c, rng):
    key = rng.bytes(32)
    buf = ctypes.create_string_buffer(256)
    for _ in range(50):
        f = _sensor_fields(rng, int(rng.integers(1, 2**32)))
        py = protocol.encode_sensor(key, f["seq"], f["t_send"], f["flags"], f["volts"], f["pose"], f["tracker_age"],
                                    f["tracker_seq"], f["echo_seq"])
        s = CSensor()
        assert c.birthsim_rt_decode_sensor(key, py, len(py), ctypes.byref(s)) == 0
        assert (s.seq, s.t_send, s.flags, s.tracker_age, s.tracker_seq, s.echo_seq) == \
            (f["seq"], f["t_send"], f["flags"], f["tracker_age"], f["tracker_seq"], f["echo_seq"])
        assert list(s.volts) == f["volts"].tolist() and list(s.pose) == f["pose"].tolist()
        n = c.birthsim_rt_encode_sensor(key, ctypes.byref(s), buf)
        assert buf.raw[:n] == py
        U = rng.uniform(0, 10, 4)
        cmd = CCommand(int(rng.integers(1, 2**32)), float(rng.uniform(0, 1e5)), protocol.CMD_SAFE,
                       (ctypes.c_double * 4)(*U), int(rng.integers(0, 2**32)), 2)
        n = c.birthsim_rt_encode_command(key, ctypes.byref(cmd), buf)
        m = protocol.decode(buf.raw[:n], key, expect=protocol.TYPE_COMMAND)
        assert (m.seq, m.t_send, m.flags, m.echo_seq, m.loop_state) == (cmd.seq, cmd.t_send, cmd.flags, cmd.echo_seq, 2)
        assert m.U.tolist() == U.tolist()
        back = CCommand()
        assert c.birthsim_rt_decode_command(key, buf.raw[:n], n, ctypes.byref(back)) == 0
        assert list(back.U) == U.tolist()


def _python_kind(data, key):
    try:
        protocol.decode(data, key, expect=protocol.TYPE_SENSOR)
    except protocol.ProtocolError as exc:
        return exc.kind
    return "ok"


def test_rejections_are_the_python_decoders_in_its_order(c, rng):
    """Every kind of protocol.decode, on datagrams broken one way (or several: the first check names it)."""
    key, other = rng.bytes(32), rng.bytes(32)
    f = _sensor_fields(rng, 5)
    good = protocol.encode_sensor(key, 5, f["t_send"], 0, f["volts"], f["pose"], 0.01, 3, 2)

    def crc_fixed(b):
        b = bytearray(b[:-20])
        return bytes(b) + zlib.crc32(bytes(b)).to_bytes(4, "little")

    cases = {"short": good[:39], "magic": b"XS" + good[2:], "version": good[:2] + b"\x01" + good[3:],
             "type": good[:3] + b"\x02" + good[4:], "length": good[:16] + b"\x28\x00" + good[18:],
             "truncated": good[:-1], "oversize": good + b"\0", "crc": good[:30] + bytes([good[30] ^ 1]) + good[31:],
             "auth": protocol.encode_sensor(other, 5, f["t_send"], 0, f["volts"], f["pose"], 0.01, 3, 2),
             "ok": good}
    cases["crc+auth"] = cases["crc"][:-1] + b"\0"               # two faults: the CRC's is named
    cases["auth (tag)"] = good[:-1] + bytes([good[-1] ^ 0x80])
    cases["auth (resigned crc)"] = crc_fixed(good[:40] + b"\1" + good[41:]) + good[-16:]
    for _ in range(200):                                          # random single-byte corruption
        b = bytearray(good)
        b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
        cases[f"random {len(cases)}"] = bytes(b)
    s = CSensor()
    for name, data in cases.items():
        for k in (key, None):
            want = _python_kind(data, k)
            got = c.birthsim_rt_error_name(c.birthsim_rt_decode_sensor(k, data, len(data), ctypes.byref(s))).decode()
            assert got == want, (name, k is None)
    assert {_python_kind(d, key) for d in cases.values()} >= set(protocol.ERROR_KINDS) | {"auth", "ok"}


def test_replay_rules_are_seqguard(c, rng):
    py, cg = protocol.SeqGuard(), CGuard()
    seqs = [(1, 0), (2, 0), (2, 0), (1, 1), (3, 1), (4, 0), (3, 2), (10, 5), (9, 6), (11, 0), (12, 7)]
    seqs += [(int(a), int(b)) for a, b in zip(rng.integers(5, 40, 200), rng.integers(0, 3, 200), strict=True)]
    for seq, echo in seqs:
        why = py.check(seq, echo)
        code = c.birthsim_rt_seq_check(ctypes.byref(cg), seq, echo)
        assert (code != 0) == bool(why), (seq, echo, why, code)
        assert code != 1 or "not after" in why
        assert code != 2 or "echoes 0" in why
        if not why:
            py.accept(seq, echo)
            c.birthsim_rt_seq_accept(ctypes.byref(cg), seq, echo)
    assert [c.birthsim_rt_next_seq(s) for s in (0, 7, 2**32 - 2, 2**32 - 1)] == \
        [protocol.next_seq(s) for s in (0, 7, 2**32 - 2, 2**32 - 1)]



# --------------------------------------------------------------------------- the program against a rig
# Short real-time runs (a separate process shares no virtual clock); no timing is asserted (a shared
# machine).  auto_recover: a stall of the machine longer than the 20 ms watchdog must not end a test.
def c_loop(tmp, port, *args, name="loop"):
    return [*loop_cmd(tmp, port, "--engine", "c", "--command-port", "0", *args, name=name)]


def test_c_loop_controls_the_rig_and_logs_what_the_python_loop_logs(tmp_path, procs):
    rig, port = start_rig(tmp_path, "--forces", "steps:1.2=-50,0;2.2=0,0")
    procs.append(rig)
    res = subprocess.run(c_loop(tmp_path, port, "--duration", "2.5", "--set", "auto_recover=0.1"),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-3000:]
    time.sleep(0.1)
    assert stop(rig) == 0, _stderr(tmp_path, "rig")[-2000:]
    rep = ticklog.read_report(tmp_path / "loop")
    assert rep["engine"] == "c" and rep["exit_status"] == 0 and rep["final_state"] == "stop"
    assert rep["ticks"] == 2500 and rep["stop_reason"] == "duration" and rep["columns_unfilled"] == []
    assert set(rep["timing"]) >= {"lateness_us", "compute_us", "busy_us", "overruns", "missed_deadlines"}
    # the same log as the Python loop's: its columns, read back by rtlog and ticklog
    assert ticklog.read_meta(tmp_path / "loop")["columns"] == [c[0] for c in COLUMNS]
    out = subprocess.run([sys.executable, "-m", "birthsim.rtlog", str(tmp_path / "loop")], capture_output=True,
                         text=True, timeout=60)
    L, R = ticklog.read(tmp_path / "loop"), ticklog.read(tmp_path / "rig")
    n = len(L["k"])                 # one record per tick run: a deadline skipped under load has none
    assert n == rep["ticks"] - rep["timing"]["missed_deadlines"] and n > 2000
    assert out.returncode == 0 and f"{n} records x {len(COLUMNS)} columns" in out.stdout, out.stdout + out.stderr
    assert L["k"][0] == 0 and np.all(np.diff(L["k"]) >= 1) and np.all(np.diff(L["mono"]) > 0)
    assert np.array_equal(L["t"], L["k"] * T)
    run = L["state"] == 1
    assert run.sum() > 1500
    assert np.all((L["U_p1"][run] >= 0) & (L["U_p1"][run] <= 10)) and np.ptp(L["U_p1"][run]) > 0.1
    assert np.all(L["U_p1"][~run] == 5.0)           # the safe state outside RUN
    ev = [e["event"] for e in ticklog.read_events(tmp_path / "loop")]
    assert ev[0] == "start" and "arm" in ev and ev[-1] == "exit"
    # the rig applied what the loop sent (its log: the commands, authenticated, echoed)
    assert np.nanmax(np.abs(R["U_app_p1"] - 5.0)) > 0.1
    # it holds the reference (0.350, -0.005) m before the force: within 5 mm (NOTES 3 noise, friction)
    before = (R["t"] > 0.8) & (R["t"] < 1.2)
    assert abs(np.mean(R["x_c"][before]) - 0.350) < 5e-3 and abs(np.mean(R["y_c"][before]) + 0.005) < 5e-3
    # after its last tick the loop's goodbye holds the rig in the safe state
    after = R["mono"] > L["mono"][-1] + 0.01
    assert after.sum() > 5 and np.all(R["U_app_p1"][after] == 5.0)


def test_c_loop_without_a_rig_never_arms_and_reports_the_timeout(tmp_path):
    check_no_rig(tmp_path, "--engine", "c")


def test_c_loop_goes_safe_when_the_rig_dies(tmp_path, procs):
    rig, port = start_rig(tmp_path)
    procs.append(rig)
    loop = subprocess.Popen(c_loop(tmp_path, port, "--duration", "3", "--set", "auto_recover=0.1"),
                            stderr=open(tmp_path / "loop.stderr", "w"), stdout=subprocess.DEVNULL)
    procs.append(loop)
    cport = json.loads(_wait_file(tmp_path / "loop.port", loop))["command_port"]
    t_end = time.monotonic() + 20
    while request(cport, {"cmd": "status"}, port_file=tmp_path / "loop.port")["state"] != "run":
        assert time.monotonic() < t_end
        time.sleep(0.05)
    time.sleep(0.5)
    rig.kill()
    t_kill = time.monotonic()
    assert loop.wait(timeout=30) == 0, _stderr(tmp_path, "loop")[-3000:]
    L = ticklog.read(tmp_path / "loop")
    # the first fault after the kill (a stall of the machine before it may have made, and recovered from, others)
    faults = [e for e in ticklog.read_events(tmp_path / "loop") if e.get("event") == "fault"
              and np.interp(e["t"], L["t"], L["mono"]) > t_kill - SLACK]
    assert faults and faults[0]["kind"] == "timeout" and "no valid sensor datagram" in faults[0]["cause"]
    i = int(np.searchsorted(L["t"], faults[0]["t"]))
    # detected within the timeout of the last datagram: the tick before the detection started within the bound
    # of the kill (with slack for the datagrams still queued); the detecting tick itself may be late
    assert L["mono"][i - 1] - t_kill < LoopConfig().sensor_timeout + SLACK
    assert np.all(L["U_p1"][i:] == 5.0) and np.all(L["U_n2"][i:] == 5.0) and np.all(L["state"][i:] == 2)
    assert ticklog.read_report(tmp_path / "loop")["faults"]["timeout"] >= 1


def test_c_loop_set_applied_infeasible_refused_with_its_bound(tmp_path, procs):
    rig, port = start_rig(tmp_path)
    procs.append(rig)
    loop = subprocess.Popen(c_loop(tmp_path, port, "--set", "auto_recover=0.1"),
                            stderr=open(tmp_path / "loop.stderr", "w"), stdout=subprocess.DEVNULL)
    procs.append(loop)
    pf = tmp_path / "loop.port"
    cport = json.loads(_wait_file(pf, loop))["command_port"]
    assert request(cport, {"cmd": "status"}, port_file=pf)["ok"]
    bad = request(cport, {"cmd": "set", "B_cl2": 40.0}, port_file=pf)
    assert not bad["ok"] and "eq. (64)" in bad["error"] and "bound" in bad["error"] and "B_cl2" in bad["error"]
    assert not request(cport, {"cmd": "set", "K_clq": 1.0}, port_file=pf)["ok"]
    # a negative stiffness: the value and its bound, worded as the --set refusal (LoopConfig's bounds)
    bad = request(cport, {"cmd": "set", "K_clx": -5.0}, port_file=pf)
    b = {e.key: e for e in settings.describe(LoopConfig)}["K_clx"]
    assert not bad["ok"] and bad["error"] == f"set: K_clx = -5 N/m is outside {b.bounds} N/m", bad
    # a move out of the workspace names the first failing point along its path, and says so
    t_end = time.monotonic() + 20.0                          # not while the arming move runs
    while (bad := request(cport, {"cmd": "ref", "x": 0.9}, port_file=pf))["error"].startswith("a reference move"):
        assert time.monotonic() < t_end, bad
        time.sleep(0.05)
    assert not bad["ok"] and "the first failing point along the path" in bad["error"], bad
    with pytest.raises(TimeoutError):            # without the token: dropped unread, no reply (issue 22)
        request(cport, {"cmd": "set", "K_clx": 2000.0}, timeout=0.5, token="")
    good = request(cport, {"cmd": "set", "K_clx": 2000.0, "id": 3}, port_file=pf)
    assert good["ok"] and good["id"] == 3 and good["applied"]["K_clx"] == 2000.0
    time.sleep(0.2)
    assert stop(loop, signal.SIGINT) == 0                    # forwarded: safe state, log flushed, clean exit
    rep = ticklog.read_report(tmp_path / "loop")
    assert rep["stop_reason"] == "SIGINT" and rep["commands"]["unauthorized"] == 1
    L = ticklog.read(tmp_path / "loop")
    i = int(np.searchsorted(L["k"], good["k"]))
    assert np.all(L["K_clx"][:i] == 1500.0) and np.all(L["K_clx"][i:] == 2000.0)   # from the tick that applied it
    assert np.all(L["B_cl2"] == 500.0)
    assert not ticklog.missing_units(ticklog.read_events(tmp_path / "loop"))     # status, set, refusals: units


class FakeRig:
    """The rig's end of a session by hand: reads the loop's session file, sends SENSOR datagrams."""

    def __init__(self, path, loop_proc):
        _wait_file(path, loop_proc)
        self.s = session.load(path)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(self.s.rig)
        self.sock.connect(self.s.loop)
        self.sock.setblocking(False)
        self.seq, self.tseq, self.echo = 0, 0, 0
        self.commands = []

    def sensor(self, key=None, seq=None, echo=None):
        self.tseq += 1
        volts = [0.5] * 4                  # 0 gauge on the 40PC100G2A line: the chambers at P_atm
        return protocol.encode_sensor(key or self.s.key, self.seq if seq is None else seq, time.monotonic(), 0,
                                      volts, (0.350, -0.005), 1e-3, self.tseq, self.echo if echo is None else echo)

    def receive(self):
        while True:
            try:
                data = self.sock.recv(2048)
            except (BlockingIOError, ConnectionRefusedError):
                return
            m = protocol.decode(data, self.s.key, expect=protocol.TYPE_COMMAND)   # raises if not the key's
            self.commands.append(m)
            self.echo = m.seq


def test_c_loop_drops_datagrams_of_another_key_sender_or_a_replay(tmp_path, procs):
    """A rig by hand on the session's address: valid datagrams, and among them others signed with another key,
    replays of an earlier one, and datagrams from another port; only the malformed one is a fault."""
    port = _silent_port()                                    # the rig's port named in the session file (free now)
    sf = tmp_path / "rig.session"
    loop = subprocess.Popen([*loop_cmd(tmp_path, port, "--engine", "c", "--command-port", "0", "--duration", "2.5")],
                            stderr=open(tmp_path / "loop.stderr", "w"), stdout=subprocess.DEVNULL)
    procs.append(loop)
    rig = FakeRig(sf, loop)
    _wait_file(tmp_path / "loop.port", loop)                 # the program runs (its control file follows its start)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other_key, sent = bytes(32), {"auth": 0, "replay": 0, "peer": 0}
    t_end = time.monotonic() + 1.8
    old = None
    while time.monotonic() < t_end:
        rig.seq += 1
        data = rig.sensor()
        rig.sock.send(data)
        if rig.seq % 10 == 0:
            rig.sock.send(rig.sensor(key=other_key, seq=rig.seq + 1))         # not the key's: auth
            sent["auth"] += 1
            if old is not None:
                rig.sock.send(old)                                          # an earlier datagram again: replay
                sent["replay"] += 1
            old = data
            stranger.sendto(rig.sensor(seq=rig.seq + 1), rig.s.loop)          # another sender: the kernel drops it
            sent["peer"] += 1
        rig.receive()
        time.sleep(2e-3)
    assert loop.wait(timeout=30) == 0, _stderr(tmp_path, "loop")[-3000:]
    rep = ticklog.read_report(tmp_path / "loop")
    assert rep["rx_dropped"]["auth"] == sent["auth"] and rep["rx_dropped"]["replay"] == sent["replay"]
    assert rep["rx_dropped"]["peer"] == 0 and rep["packet_errors"] == {}     # the connected socket: the kernel's
    assert "packet" not in rep["faults"] and "auth" not in json.dumps(rep["faults"])
    # the program's commands are the session key's (decoded above) and echo what it accepted
    assert len(rig.commands) > 100 and rig.commands[-1].echo_seq <= rig.seq
    assert {m.echo_seq for m in rig.commands} <= set(range(rig.seq + 1))
    ev = [e for e in ticklog.read_events(tmp_path / "loop") if e.get("event") == "rx_dropped"]
    assert {e["kind"] for e in ev} == {"auth", "replay"}


def test_timer_floor_reports_its_ticks_and_refuses_bad_input():
    prog = birthsim.load().path.resolve().parent.parent / "bin" / "birthsim-timer-floor"
    res = subprocess.run([str(prog), "--duration", "0.2", "--priority", "0"], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    rep = json.loads(res.stdout)
    # every deadline of the 0.2 s is a tick or a missed one (a skip at the end, on a loaded machine, may also count
    # deadlines past the duration)
    assert rep["ticks"] <= 200 and rep["ticks"] + rep["timing"]["missed_deadlines"] >= 200
    assert rep["timing"]["lateness_us"]["n"] == rep["ticks"]
    assert "default scheduler (rt_priority = 0)" in rep["realtime"]
    bad = subprocess.run([str(prog), "--rate", "50"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--rate 50 is outside [100, 20000]" in bad.stderr


def test_engine_c_refuses_what_it_cannot_run(tmp_path):
    from birthsim.rt import engine_c
    lib = birthsim.load()
    with pytest.raises(engine_c.EngineError, match="make rt"):
        engine_c.describe(tmp_path / "birthsim-rt", lib)
    res = subprocess.run([sys.executable, "-m", "birthsim.loop", "--engine", "c", "--backend", "sim", "--duration",
                          "1"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "--engine c talks to a rig over UDP" in res.stderr
    # the program alone, without its supervisor: a one-line refusal
    res = subprocess.run([str(engine_c.program_path(lib))], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "--udp-fd and --ctl-fd are required" in res.stderr


def test_c_loop_reports_end_stop_contact_and_the_force_readout(tmp_path, procs):
    """The C engine: the push onto y1's end stop of test_loop_sim gives end_stop events by the tick's contact
    rule, and its status reply carries the observer's F_hat (N) as the Python loop's does."""
    from test_loop_sim import STOP_FORCES, STOP_POSE, STOP_RIG, check_end_stop_events
    rig, port = start_rig(tmp_path, "--forces", STOP_FORCES, *(a for s in STOP_RIG for a in ("--set", s)))
    procs.append(rig)
    loop = subprocess.Popen(c_loop(tmp_path, port, "--duration", "3.0", "--set", "auto_recover=0.1",
                                   *(a for s in STOP_POSE for a in ("--set", s))),
                            stderr=open(tmp_path / "loop.stderr", "w"), stdout=subprocess.DEVNULL)
    procs.append(loop)
    pf = tmp_path / "loop.port"
    cport = json.loads(_wait_file(pf, loop))["command_port"]
    time.sleep(0.8)                                       # armed (about 0.55 s), before the push
    st = request(cport, {"cmd": "status"}, port_file=pf)
    assert st["ok"] and st["engine"] == "c" and {"F_hat_x", "F_hat_y"} <= set(st)
    assert all(v is None or np.isfinite(v) for v in (st["F_hat_x"], st["F_hat_y"]))
    assert loop.wait(timeout=60) == 0, _stderr(tmp_path, "loop")[-3000:]
    time.sleep(0.1)
    assert stop(rig) == 0
    events = ticklog.read_events(tmp_path / "loop")
    # Whether the piston reaches the stop in real time depends on the ticks' timing (the stroke fault at
    # stroke_margin comes first; how far the push carries it before SAFE's closed chambers push it back varies
    # with a late tick): the outcome asserted is that the events follow the tick's own contact rule on the
    # estimate it logged (a begin at y1 >= l1/2 - ctl_aw_stop_margin; begin-end pairs on the virtual clock in
    # test_loop_sim, where the push always reaches the stop).
    from birthsim_models import params as _params
    from test_loop_sim import end_stop_events
    p = _params.defaults()
    on_stop = p[_params.INDEX["l1"]] / 2 - p[_params.INDEX["ctl_aw_stop_margin"]]
    touched = bool(np.nanmax(ticklog.read(tmp_path / "loop")["y1"]) >= on_stop)
    top = [e for e in end_stop_events(events) if e["cylinder"] == 1 and e["stop"] == "top"]
    assert bool(top) == touched, (touched, end_stop_events(events))
    if touched:
        check_end_stop_events(events, pairs=0)            # real time: the contact may last to the end of the run
    assert not ticklog.missing_units(events)
