"""The loop against the rig process over UDP loopback, in real time (ephemeral ports).

Each test starts ``python -m birthsim.rig`` (and usually ``python -m birthsim.loop``) as
subprocesses, bounded in time, and judges the logs they leave.  The machine is shared and
has two cores: timing is noisy, so these tests assert correctness (the right fault, the
safe state, the stiffness) with generous slack, never tight timing.

Rig time (plant time since its first command) and loop time are aligned through the
``mono`` column both logs carry: on one machine both processes read the same
CLOCK_MONOTONIC (a test-only assumption; the protocol itself never compares clocks).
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

from birthsim import settings
from birthsim.rt import config, protocol, session, ticklog
from birthsim.rt.analysis import stiffness
from birthsim.rt.command import read_token, request
from birthsim.rt.config import LoopConfig, RigConfig

PY = sys.executable
SLACK = 0.05        # s added to every stated detection bound: scheduling on a shared 2-core machine
T = LoopConfig().period


def _wait_file(path, proc, timeout=30.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if os.path.exists(path) and os.path.getsize(path) > 0:
            return open(path).read()
        if proc.poll() is not None:
            raise RuntimeError(f"{proc.args} exited with {proc.returncode} before writing {path}")
        time.sleep(0.02)
    raise TimeoutError(f"{path} did not appear within {timeout} s")


def start_rig(tmp, *args, name="rig"):
    pf = tmp / f"{name}.port"
    err = open(tmp / f"{name}.stderr", "w")
    proc = subprocess.Popen([PY, "-m", "birthsim.rig", "--port", "0", "--port-file", str(pf),
                             "--session-file", str(tmp / f"{name}.session"), "--log", str(tmp / name), *args],
                            stderr=err, stdout=subprocess.DEVNULL)
    port = int(_wait_file(pf, proc))
    return proc, port


def loop_cmd(tmp, port, *args, name="loop", rig="rig"):
    return [PY, "-m", "birthsim.loop", "--rig", f"127.0.0.1:{port}", "--log", str(tmp / name),
            "--port-file", str(tmp / f"{name}.port"), "--session-file", str(tmp / f"{rig}.session"), *args]


def stop(proc, sig=signal.SIGTERM, timeout=20.0):
    if proc.poll() is None:
        proc.send_signal(sig)
    return proc.wait(timeout=timeout)


def _stderr(tmp, name):
    return (tmp / f"{name}.stderr").read_text() if (tmp / f"{name}.stderr").exists() else ""


# --------------------------------------------------------------------------- closed loop
def test_runs_the_plateaus_over_udp_and_ends_in_the_safe_state(tmp_path, procs):
    """Disturbance-like plateaus (NOTES 5): F_ex = -50 N, then F_ey = +50 N; K_cl = 1500 N/m requested.

    In real time, over UDP, the outcomes only: the loop runs its ticks, commands valid voltages, the
    plateaus are measured on both axes, and the rig holds the safe state after the loop's goodbye.  What
    the plateaus read depends on how late the ticks of a shared machine were, so the rendered stiffness and
    the hold of the reference are asserted on the virtual clock, where a tick is never late
    (tests/test_loop_sim.py, the same rig and loop code), and measured in real time by ``make bench-rt``.
    """
    rig, port = start_rig(tmp_path, "--forces", "steps:1.5=-50,0;3.0=0,0;3.5=0,50;5.0=0,0")
    procs.append(rig)
    # auto_recover: a stall of the shared machine longer than the 20 ms watchdog must not end the test
    res = subprocess.run(loop_cmd(tmp_path, port, "--duration", "5.3", "--command-port", "0",
                                  "--set", "auto_recover=0.1"),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-3000:]
    assert stop(rig) == 0, _stderr(tmp_path, "rig")[-2000:]
    r = ticklog.read(tmp_path / "rig")
    K = {s["axis"]: s["K"] for s in stiffness(r) if s["direction"] == s["axis"]}
    assert set(K) == {"x", "y"} and all(np.isfinite(v) for v in K.values()), K
    rep = ticklog.read_report(tmp_path / "loop")
    assert rep["final_state"] == "stop" and rep["ticks"] >= 5000
    U = np.c_[r["U_cmd_p1"], r["U_cmd_n1"], r["U_cmd_p2"], r["U_cmd_n2"]]
    assert np.nanmin(U) >= 0.0 and np.nanmax(U) <= 10.0
    # after the loop's last tick (its goodbye: the safe state) the rig holds the safe state
    after = r["mono"] > ticklog.read(tmp_path / "loop")["mono"][-1] + 2 * T
    assert after.sum() > 5
    assert np.all(r["U_app_p1"][after] == 5.0) and np.all(r["flags"][after].astype(int) & protocol.RIG_SAFE)


# --------------------------------------------------------------------------- no rig at all
def _silent_port():
    """A loopback UDP port where nothing listens (bound once to draw it, then closed)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def check_no_rig(tmp, *args):
    """A loop (``args`` choose the engine) pointed at a port where nothing listens: it never arms, and says why."""
    res = subprocess.run(loop_cmd(tmp, _silent_port(), "--duration", "0.6", "--command-port", "0", *args),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-3000:]
    L, ev = ticklog.read(tmp / "loop"), ticklog.read_events(tmp / "loop")
    assert len(L["k"]) and not np.any(L["state"] == 1) and np.all(L["U_p1"] == 5.0)     # never RUN, the safe state
    assert not [e for e in ev if e.get("event") == "arm" or (e.get("event") == "state" and e.get("new") == "run")]
    faults = [e for e in ev if e.get("event") == "fault"]
    assert faults and {e["kind"] for e in faults} == {"timeout"}, faults                   # never a controller fault
    assert faults[0]["cause"].startswith("no sensor datagram received since the loop started")
    assert f"(bound {LoopConfig().sensor_timeout * 1e3:g} ms)" in faults[0]["cause"]
    rep = ticklog.read_report(tmp / "loop")
    assert rep["faults"]["timeout"] >= 1 and rep["faults"].get("controller", 0) == 0
    assert {"start", "fault", "exit"} <= {e.get("event") for e in ev} and not ticklog.missing_units(ev)
    assert rep["state_ticks"]["run"] == 0 and rep["state_ticks"]["wait"] > 0


def test_a_loop_without_a_rig_never_arms_and_reports_the_timeout(tmp_path):
    check_no_rig(tmp_path)


# --------------------------------------------------------------------------- fault injection
# (kind, rig time of onset, duration[, arg]) -> expected loop fault kind, cause fragment, detection bound (s)
INJECTIONS = [
    ("silence", 1.00, 0.15, None, "timeout", "no valid sensor datagram", LoopConfig().sensor_timeout + T),
    ("nan", 1.60, 0.05, None, "nan", "non-finite", 2 * T),
    ("garbage", 2.10, 0.03, None, "packet", "", 2 * T),
    ("truncate", 2.60, 0.03, None, "packet", "", 2 * T),
    ("version", 3.10, 0.03, None, "packet", "version 1", 2 * T),
    ("crc", 3.60, 0.03, None, "packet", "CRC", 2 * T),
    ("delay", 4.10, 0.10, 0.05, "timeout", "", LoopConfig().sensor_timeout + T),
    ("freeze", 4.80, 0.15, None, "tracker_stale", "tracker sample", LoopConfig().tracker_timeout + T),
    ("range", 5.50, 0.03, None, "sensor_range", "outside", 2 * T),
]


def test_faults_go_safe_within_their_bound_are_counted_and_never_crash(tmp_path, procs):
    inj = [f"{k}@{t0}+{d}" + (f":{a}" if a else "") for k, t0, d, a, *_ in INJECTIONS]
    rig, port = start_rig(tmp_path, *sum((["--inject", s] for s in inj), []))
    procs.append(rig)
    res = subprocess.run(loop_cmd(tmp_path, port, "--duration", "6.2", "--command-port", "0",
                                  "--set", "auto_recover=0.2"), capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-3000:]          # never crashes
    assert stop(rig) == 0
    L, R = ticklog.read(tmp_path / "loop"), ticklog.read(tmp_path / "rig")
    ev = [e for e in ticklog.read_events(tmp_path / "loop") if e.get("event") == "fault"]
    # rig time -> monotonic clock -> loop time
    mono_of_rig = lambda tr: np.interp(tr, R["t"], R["mono"])
    loop_of_mono = lambda m: np.interp(m, L["mono"], L["t"])
    U = np.c_[L["U_p1"], L["U_n1"], L["U_p2"], L["U_n2"]]
    states = [e for e in ticklog.read_events(tmp_path / "loop") if e.get("event") == "state"]
    found = []
    for kind, t0, _dur, _arg, fault, cause, bound in INJECTIONS:
        m0 = float(mono_of_rig(t0))
        tl = float(loop_of_mono(m0))
        # the window in the loop's own ticks: from 2 ticks before the onset to the first tick that started
        # bound + SLACK after it (a late tick moves both ends; a tick run after that without the fault is a miss)
        k_lo = L["k"][max(int(np.searchsorted(L["mono"], m0)) - 2, 0)]
        k_hi = L["k"][min(int(np.searchsorted(L["mono"], m0 + bound + SLACK)), len(L["k"]) - 1)]
        hits = [e for e in ev if e["kind"] == fault and k_lo <= e["k"] <= k_hi and cause in e["cause"]]
        assert hits, f"{kind}: no {fault!r} fault in ticks [{k_lo}, {k_hi}] (t = {tl:.3f} s + " \
                     f"{bound + SLACK:.3f} s); faults: {[(e['t'], e['kind']) for e in ev]}"
        k = hits[0]["k"]
        i = int(np.searchsorted(L["k"], k))
        # the tick that detects the fault sends the safe state, and the log says why
        assert L["state"][i] == 2 and np.all(U[i] == 5.0), (kind, L["state"][i], U[i])
        assert int(L["faults"][i]) & (1 << ["timeout", "packet", "delayed", "tracker_stale", "nan", "sensor_range",
                                              "pressure", "stroke", "workspace", "rig", "controller", "internal",
                                              "operator"].index(fault))
        found.append((kind, hits[0]["t"] - tl))
        # and it recovered (auto_recover): a later return to RUN
        assert any(e["k"] > k and e["new"] == "run" for e in states), (kind, k)
    assert not ticklog.missing_units(ticklog.read_events(tmp_path / "rig"))      # the rig's events say their units
    # the delayed datagrams, once they arrive, are recognised as such (echo age bound)
    assert any(e["kind"] == "delayed" for e in ev)
    rep = ticklog.read_report(tmp_path / "loop")
    for kind in ("timeout", "nan", "packet", "delayed", "tracker_stale", "sensor_range"):
        assert rep["faults"].get(kind, 0) >= 1, rep["faults"]
    # one episode per injected burst (packet_fault_hold), every bad datagram counted
    assert rep["faults"]["packet"] == sum(1 for k, *_ in INJECTIONS if k in ("garbage", "truncate", "version", "crc"))
    assert {"version", "crc"} <= set(rep["packet_errors"])
    assert sum(rep["packet_errors"].values()) >= 4             # each burst's datagrams counted (30 ms at 1 kHz
    # each, fewer if the rig's ticks stalled)
    assert rep["packet_errors"].get("truncated", 0) + rep["packet_errors"].get("short", 0) >= 1
    # (no final state is asserted: a stall of a loaded machine at the end may leave it in SAFE)
    print("detection delays (s):", {k: round(d, 4) for k, d in found})


# --------------------------------------------------------------------------- the rig alone
def test_rig_without_commands_goes_safe_by_itself(tmp_path, procs):
    rig, port = start_rig(tmp_path)
    procs.append(rig)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(1.0)
    # this test is the loop: it opens the session the rig reads
    key = session.create(tmp_path / "rig.session", s.getsockname(), ("127.0.0.1", port)).key
    time.sleep(3 * session.SESSION_POLL)
    seq = 0

    def send(U, flags=0, raw=None):
        nonlocal seq
        seq += 1
        s.sendto(raw if raw is not None else protocol.encode_command(key, seq, time.monotonic(), flags, U, 0, 1),
                 ("127.0.0.1", port))

    def recv_latest():
        s.setblocking(False)
        m = None
        try:
            while True:
                m = protocol.decode(s.recvfrom(2048)[0], key, expect=protocol.TYPE_SENSOR)
        except BlockingIOError:
            pass
        s.settimeout(1.0)
        return m

    # commanded: 0.1 s with U_p1 = 12 V (clamped to 10 V), then 0.3 s at the mid position (valid, not "safe"
    # flagged); an open-loop command longer than that drives a piston onto its end-of-stroke switch
    for U, dur in (([12.0, 5.0, 5.0, 5.0], 0.1), ([5.0] * 4, 0.3)):
        t_end = time.monotonic() + dur
        while time.monotonic() < t_end:
            send(U)
            send(None, raw=b"garbage!")                   # malformed commands are dropped, counted
            time.sleep(0.002)
    assert recv_latest() is not None                      # the rig answers the address it was commanded from
    t_last = time.monotonic()
    seen = None
    while time.monotonic() < t_last + 2.0:                # now silence: the rig must go safe by itself
        time.sleep(0.005)
        m = recv_latest()
        if m is not None and m.flags & protocol.RIG_CMD_TIMEOUT:
            assert m.flags & protocol.RIG_SAFE
            seen = time.monotonic() - t_last
            break
    assert seen is not None, "no datagram flagged RIG_CMD_TIMEOUT within 2 s of silence"
    send(None, raw=protocol.encode_command(key, seq + 1, 0.0, 0, [math.nan, 5, 5, 5], 0, 1))   # NaN: refused
    time.sleep(0.05)
    assert stop(rig) == 0
    last = recv_latest()                                  # its goodbye: safe state, flagged RIG_EXIT
    assert last is not None and last.flags & protocol.RIG_EXIT and last.flags & protocol.RIG_SAFE
    s.close()
    r = ticklog.read(tmp_path / "rig")
    over = r["U_cmd_p1"] == 12.0
    assert over.any() and np.all(r["U_app_p1"][over] <= 10.0) and (r["U_app_p1"][over] == 10.0).any()  # clamped
    # judged on the rig's own clock (the test client's pacing is not real time): the first tick flagged
    # as timed out saw the last command command_timeout ago, within a tick and the slack
    timed_out = (r["flags"].astype(int) & protocol.RIG_CMD_TIMEOUT) != 0
    edges = np.flatnonzero(timed_out[1:] & ~timed_out[:-1]) + 1     # the last episode: after our silence
    assert edges.size
    first = int(edges[-1])
    bound = RigConfig().command_timeout
    # the rule, not the timing: the tick before was within the bound, the first flagged one beyond it
    assert r["cmd_age"][first - 1] <= bound < r["cmd_age"][first], r["cmd_age"][first - 1:first + 1]
    assert np.all(r["U_app_p1"][first:] == 5.0) and np.all(r["U_app_n2"][first:] == 5.0)
    rep = ticklog.read_report(tmp_path / "rig")
    assert rep["guard"]["cmd_timeout"] >= 1 and rep["rx_errors"]["short"] + rep["rx_errors"]["magic"] >= 50
    assert rep["stop_reason"] == "SIGTERM"


# --------------------------------------------------------------------------- live retuning
def wait_state(cport, state, timeout=20.0):
    """Poll ``status`` until the loop is in ``state`` (a loaded machine may take longer, never forever)."""
    t_end = time.monotonic() + timeout
    while (st := request(cport, {"cmd": "status"}))["state"] != state:
        assert time.monotonic() < t_end, f"state {st['state']!r}, not {state!r}, after {timeout} s"
        time.sleep(0.02)
    return st



def test_retuning_refuses_infeasible_and_applies_feasible(tmp_path, procs):
    # two F_ex = -50 N plateaus; K_clx retuned from 1500 to 3000 N/m between them
    rig, port = start_rig(tmp_path, "--forces", "steps:1.2=-50,0;2.5=0,0;4.0=-50,0;5.3=0,0")
    procs.append(rig)
    # auto_recover against a stall of the shared machine; an operator "safe" still latches until "reset"
    loop = subprocess.Popen(loop_cmd(tmp_path, port, "--command-port", "0", "--set", "auto_recover=0.1"),
                            stderr=open(tmp_path / "loop.stderr", "w"), stdout=subprocess.DEVNULL)
    procs.append(loop)
    cport = json.loads(_wait_file(tmp_path / "loop.port", loop))["command_port"]

    def wait_until(t_loop):
        while True:
            st = request(cport, {"cmd": "status"})
            if st["t"] >= t_loop:
                return st
            time.sleep(0.05)

    st = wait_until(0.2)
    assert st["ok"]
    wait_state(cport, "run")
    # refused, each with a reason
    bad = request(cport, {"cmd": "set", "B_cl2": 50.0})     # B_cl2 >= 2 sqrt(M (K_cl2 - M)) ~ 110 N s/m
    assert not bad["ok"] and "eq. (64)" in bad["error"] and "B_cl2" in bad["error"]
    bad = request(cport, {"cmd": "set", "K_clx": 1.0})      # K_cl2 > M violated
    assert not bad["ok"] and "eq. (64)" in bad["error"]
    assert not request(cport, {"cmd": "set", "K_clq": 1.0})["ok"]
    assert not request(cport, {"cmd": "ref", "x": 0.9})["ok"]          # outside the workspace (or still moving)
    bad = request(cport, {"cmd": "set", "K_clx": -5.0})                  # the value and its bound, as --set words it
    b = {e.key: e for e in settings.describe(LoopConfig)}["K_clx"]
    assert not bad["ok"] and bad["error"] == f"set: K_clx = -5 N/m is outside {b.bounds} N/m", bad
    with pytest.raises(config.ConfigError) as exc:
        config.override(LoopConfig(), ["K_clx=-5"])
    assert str(exc.value).endswith(bad["error"].removeprefix("set: "))
    assert not request(cport, {"cmd": "warp"})["ok"]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:       # not JSON (the owner's: it has the token)
        s.settimeout(2.0)
        s.sendto(b'{"token": "%s", not json' % read_token(cport).encode(), ("127.0.0.1", cport))
        assert not json.loads(s.recvfrom(4096)[0])["ok"]
    wait_until(2.9)
    good = request(cport, {"cmd": "set", "K_clx": 3000.0, "id": 7})
    assert good["ok"] and good["id"] == 7 and good["applied"]["K_clx"] == 3000.0
    k_applied = good["k"]
    wait_until(5.6)
    mv = request(cport, {"cmd": "ref", "x": 0.36})
    assert mv["ok"], mv
    wait_until(5.6 + mv["duration"] + 0.5)
    bad = request(cport, {"cmd": "ref", "x": 0.9})                       # outside the workspace, no move running
    assert not bad["ok"] and bad["error"].startswith("ref: the first failing point along the path, (x_c, y_c) = ")
    x_fail = float(bad["error"].split("(x_c, y_c) = (")[1].split(",")[0])
    assert 0.36 < x_fail < 0.9                                            # a point on the way, not the target
    t_safe = time.monotonic()                               # the move ended 0.5 s (of loop time) ago
    assert request(cport, {"cmd": "safe"})["ok"]
    time.sleep(0.1)
    assert request(cport, {"cmd": "status"})["state"] == "safe"
    assert request(cport, {"cmd": "reset"})["ok"]
    wait_state(cport, "run")                                # re-armed (a stall may first time out: auto_recover)
    assert stop(loop, signal.SIGINT) == 0                   # SIGINT: safe state, log flushed, clean exit
    time.sleep(0.1)
    assert stop(rig) == 0
    L, R = ticklog.read(tmp_path / "loop"), ticklog.read(tmp_path / "rig")
    i = int(np.searchsorted(L["k"], k_applied))
    assert np.all(L["K_clx"][:i] == 1500.0) and np.all(L["K_clx"][i:] == 3000.0)   # takes effect at that tick
    run_after = (L["k"] > k_applied) & (L["state"] == 1)
    K_cl2_before = np.nanmedian(L["K_cl2"][(L["k"] < k_applied) & (L["state"] == 1)])
    assert np.nanmedian(L["K_cl2"][run_after]) == pytest.approx(2 * K_cl2_before, rel=0.05)  # eq. (67): ~ J22^2 K_clx
    K = [s["K"] for s in stiffness(R) if s["axis"] == "x"]
    assert len(K) == 2
    # the retune reaches what the hand feels: the plateau after it is stiffer (its values, which late ticks of a
    # shared machine move, are asserted on the virtual clock: tests/test_loop_sim.py)
    assert np.all(np.isfinite(K)) and K[1] > 1.3 * K[0], K
    # the reference move reached x = 0.36 m
    after = (R["mono"] > t_safe - 0.4) & (R["mono"] < t_safe)
    assert abs(R["x_c"][after].mean() - 0.36) < 5e-3
    ev = ticklog.read_events(tmp_path / "loop")
    assert any(e.get("event") == "exit" and e.get("reason") == "SIGINT" for e in ev)
    assert not ticklog.missing_units(ev)                  # commands, replies (status too) with their units
    rep = ticklog.read_report(tmp_path / "loop")
    assert rep["commands"]["refused"] >= 5 and rep["commands"]["malformed"] >= 1 and rep["commands"]["accepted"] >= 4
    # the rig saw the loop's goodbye: the safe state right after the loop's last tick
    last = R["mono"] > L["mono"][-1] + 0.01
    assert np.all(R["U_app_p1"][last] == 5.0)
