"""Wall-time numbers of issues 13 and 22: the tag's cost per datagram, and both engines under command floods.

    .venv/bin/python benchmarks/rt_flood.py [--out runs/rt_flood] [--engine python c] [--flood 20000]
                                            [--owner-flood 10000] [--seconds 2]

1. **Tag cost**: one HMAC-SHA256 (truncated to 16 bytes) over a SENSOR datagram's 88 and a
   COMMAND datagram's 64 bytes, and a whole ``decode`` with and without its tag check
   (median of repeats, microseconds).  **Command cost** (:func:`command_cost`): the tick's
   compiled check of a ``set`` and a ``ref``, and a whole Python tick with and without one
   owner's ``set``.
2. **Floods**, for each engine (``--engine c``: ``build/bin/birthsim-rt``, ``make rt``), in
   one real-time run of the rig and the loop on loopback (ephemeral ports), windows of
   ``--seconds`` s in turn, 0.5 s apart:

   - ``quiet``: nothing but the owner's ``status`` every 50 ms;
   - ``control_tokenless``: ``--flood`` requests without the token (``set``) sent by another
     process to a socket nobody reads, the owner's ``status`` to the loop meanwhile: the
     sender's own load on the machine;
   - ``tokenless``: the same flood to the loop's command port; the owner's ``status``
     meanwhile (answered %, p50 / p99 latency), what the flooding socket received (should
     be nothing);
   - ``control_owner``: ``--owner-flood`` of the owner's own ``set`` (with the token) to an
     unread socket;
   - ``owner``: the same to the loop; the sender counts its replies (ok / busy / other), the
     log its applied commands (the value of ``K_clx`` alternates, so each one applied is a
     change in the log's column) and its ``command`` events.

   Per window, from the loop's log (its ``mono`` column is ``time.monotonic``, the clock of
   the windows; ``span_s`` from the log's first tick): ticks, late ticks (released more than
   one period late), lateness p99 / max, the time a tick spent on the channel (``cmd_time``,
   Python engine), ticks in SAFE; each entry into SAFE with the window it fell in
   (``between``: a gap between windows); from the report, faults, missed deadlines and
   ``messages_lost`` (C).

The machine is shared: compare windows of the same run, never numbers of different runs.
Speed belongs here, not in the test suite (a shared machine's timing is noisy).
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from birthsim.rt import command, protocol, session, ticklog

PY = sys.executable


def tag_cost(repeats: int = 7, n: int = 20000) -> dict:
    key = os.urandom(32)
    sensor = protocol.encode_sensor(key, 7, 1.0, 0, [1.0] * 4, [0.35, -0.005], 0.0, 3, 5)
    cmd = protocol.encode_command(key, 7, 1.0, 0, [5.0] * 4, 3, 1)
    body_s, body_c = sensor[:-protocol.TAG_SIZE], cmd[:-protocol.TAG_SIZE]

    def med(f):
        out = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(n):
                f()
            out.append((time.perf_counter() - t0) / n * 1e6)
        return round(statistics.median(out), 2)

    return {"tag_sensor_88B_us": med(lambda: protocol.tag(key, body_s)),
            "tag_command_64B_us": med(lambda: protocol.tag(key, body_c)),
            "decode_sensor_us": med(lambda: protocol.decode(sensor, key, protocol.TYPE_SENSOR)),
            "encode_sensor_us": med(lambda: protocol.encode_sensor(key, 7, 1.0, 0, [1.0] * 4, [0.35, -0.005], 0.0,
                                                                   3, 5))}


def command_cost(n: int = 2000) -> dict:
    """What one ``set`` costs a Python tick, in process (virtual clock, the real command socket):

    the tick's compiled check alone (``birthsim_tick_command``: eq. (64) along the path), and a
    whole tick (``ControlLoop._tick``) without a command and with one owner's ``set`` queued
    before it (read, parsed, checked by the C tick, answered, logged), also with the ``command``
    event's line written to a log file as stderr had it before issue 22; p50 / p99 in us.
    """
    import birthsim
    from birthsim.rt.config import LoopConfig, RigConfig
    from birthsim.rt.control_loop import ControlLoop
    from birthsim.rt.rig_io import SimRig
    from birthsim.rt.rigsim import ForceSchedule
    from birthsim.rt.tick import pack_command
    from birthsim.rt.timing import Ticker, VirtualClock
    lib, cfg = birthsim.load(), LoopConfig()
    with tempfile.TemporaryDirectory() as tmp:
        lp = ControlLoop(lib, cfg, SimRig(cfg, lib, RigConfig(), ForceSchedule.parse("none")), VirtualClock(),
                         Path(tmp) / "loop", command_port=0)
        lp.ticker = Ticker(lp.T, lp.clock)
        lp.ticker.start()
        lp._prev_start = None
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        q = lambda a: {"p50": round(float(np.percentile(a, 50)), 1), "p99": round(float(np.percentile(a, 99)), 1)}

        lg = logging.getLogger("birthsim.loop")
        h = logging.FileHandler(Path(tmp) / "stderr.txt")
        h.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
        level = lg.level

        def ticks(modes):
            """Ticks in turn of each mode (interleaved: the same load for all): none, a set, a set whose
            command event is also a line of the log in a file, as stderr had it before issue 22."""
            out = {m: [] for m in modes}
            for i in range(n * len(modes)):
                mode = modes[i % len(modes)]
                if mode != "none":
                    s.sendto(json.dumps({"cmd": "set", "K_clx": 1500.0 + i % 2, "token": lp.cmd.token}).encode(),
                             ("127.0.0.1", lp.cmd.port))
                if mode == "set_line":
                    lg.addHandler(h)
                    lg.setLevel(logging.DEBUG)
                k, d, late = lp.ticker.next()
                row = lp.writer.next_row()
                t0 = time.perf_counter()
                lp._tick(k, d, late, row)
                out[mode].append((time.perf_counter() - t0) * 1e6)
                if mode == "set_line":
                    lg.removeHandler(h)
                    lg.setLevel(level)
                lp.writer.tick()
            return {m: q(v) for m, v in out.items()}

        def check(kind, values):
            out = []
            for i in range(n):
                pack_command(lp.ctick.cmd, kind, values(i))
                t0 = time.perf_counter()
                lp.ctick.command(1000.0 * i)
                out.append((time.perf_counter() - t0) * 1e6)
            lp.ctick.cmd[:] = 0.0
            return q(out)

        ticks(["none"])                                # past the arming move
        t = ticks(["none", "set", "set_line"])
        h.close()
        res = {"tick_us_no_command": t["none"], "tick_us_one_set": t["set"],
               "tick_us_one_set_with_stderr_line": t["set_line"]}
        res.update({
               "c_check_us_set": check("set", lambda i: {"K_clx": 1500.0 + i % 2}),
               "c_check_us_ref": check("ref", lambda i: {"x": 0.35 + 0.001 * (i % 2)})})
        s.close()
        lp.cmd.close()
        lp.writer.close()
    return res


FLOOD_SENDER = r"""
import json, socket, sys, time
port, n, seconds, token = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
s.bind(("127.0.0.1", 0))
s.setblocking(False)
reqs = [json.dumps({"cmd": "set", "K_clx": 1500.0 + i % 2, "id": i, **({"token": token} if token else {})}).encode()
        for i in range(n)]
got = {}
def drain():
    while True:
        try:
            r = json.loads(s.recv(65536))
        except (BlockingIOError, ConnectionRefusedError):
            return
        kind = "ok" if r.get("ok") else "busy" if "busy" in str(r.get("error", "")) else "other"
        got[kind] = got.get(kind, 0) + 1
t0 = time.monotonic()
sent = 0
for i, r in enumerate(reqs):
    lag = t0 + seconds * i / n - time.monotonic()
    if lag > 0:
        drain()
        time.sleep(max(0.0, t0 + seconds * i / n - time.monotonic()))
    try:
        s.sendto(r, ("127.0.0.1", port))
        sent += 1
    except OSError:
        pass
t1 = time.monotonic()
while time.monotonic() < t1 + 1.5:     # the replies still coming
    drain()
    time.sleep(0.01)
print(json.dumps({"sent": sent, "wall_s": t1 - t0, "replies": got, "t0": t0, "t1": t1}))
"""


def _wait(path: Path, proc, timeout=30.0) -> str:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if path.exists() and path.stat().st_size:
            return path.read_text()
        if proc.poll() is not None:
            raise RuntimeError(f"{proc.args[:3]} exited with {proc.returncode}")
        time.sleep(0.02)
    raise TimeoutError(path)


class StatusProbe:
    """The owner's ``status`` every ``interval`` s from a thread: (t_sent, latency s or None) of each."""

    def __init__(self, port: int, token: str, interval: float = 0.05, timeout: float = 2.0):
        self.port, self.token, self.interval, self.timeout = port, token, interval, timeout
        self.samples, self._stop = [], threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                r = command.request(self.port, {"cmd": "status"}, timeout=self.timeout, token=self.token)
                lat = time.monotonic() - t0 if r.get("ok") else None
            except (OSError, ValueError):
                lat = None
            self.samples.append((t0, lat))
            self._stop.wait(max(0.0, t0 + self.interval - time.monotonic()))

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=self.timeout + 1)

    def window(self, lo, hi) -> dict:
        lats = [lat for t, lat in self.samples if lo <= t < hi]
        ok = np.array([x for x in lats if x is not None]) * 1e3
        q = lambda p: round(float(np.percentile(ok, p)), 2) if ok.size else None
        return {"status_sent": len(lats), "status_answered": int(ok.size),
                "status_answered_pct": round(100.0 * ok.size / len(lats), 1) if lats else None,
                "status_ms_p50": q(50), "status_ms_p99": q(99), "status_ms_max": q(100)}


def _window(L, lo, hi, T) -> dict:
    """From the log, the ticks whose start (``mono``) lies in [lo, hi)."""
    w = (L["mono"] >= lo) & (L["mono"] < hi)
    late = L["lateness"][w] * 1e6
    ct = L["cmd_time"][w] * 1e6
    ct = ct[np.isfinite(ct) & (ct > 0)]
    q = lambda a, p: round(float(np.percentile(a, p)), 1) if a.size else None
    return {"ticks": int(w.sum()), "late_ticks": int((L["lateness"][w] > T).sum()),
            "lateness_us_p99": q(late, 99), "lateness_us_max": q(late, 100),
            "cmd_time_ticks": int(ct.size), "cmd_time_us_p99": q(ct, 99), "cmd_time_us_max": q(ct, 100),
            "safe_ticks": int((L["state"][w] == 2).sum()), "commands_served": int(np.nansum(L["n_cmd"][w]))}


def _empty(sock):
    sock.setblocking(False)
    try:
        while True:
            sock.recv(65536)
    except BlockingIOError:
        pass


def _send_flood(port, n, seconds, token) -> dict:
    out = subprocess.run([PY, "-c", FLOOD_SENDER, str(port), str(n), str(seconds), token],
                         capture_output=True, text=True, timeout=seconds + 60)
    return json.loads(out.stdout or "{}")


def engine_run(out: Path, engine: str, n: int, n_owner: int, seconds: float, quiet: float = 2.0,
               gap: float = 0.5) -> dict:
    """One real-time run of the rig and the loop (``engine``) through the five windows (module docstring)."""
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out, prefix=f"{engine}-"))
    rig = subprocess.Popen([PY, "-m", "birthsim.rig", "--port", "0", "--port-file", str(tmp / "rig.port"),
                            "--session-file", str(tmp / "rig.session"), "--log", str(tmp / "rig")],
                           stderr=open(tmp / "rig.stderr", "w"), stdout=subprocess.DEVNULL)
    unread = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)      # the control floods' target, never read
    unread.bind(("127.0.0.1", 0))
    loop = None
    plan = [("quiet", None, 0), ("control_tokenless", "unread", n), ("tokenless", "loop", n),
            ("control_owner", "unread", n_owner), ("owner", "loop", n_owner)]
    try:
        port = int(_wait(tmp / "rig.port", rig))
        duration = 1.5 + quiet + len(plan) * (seconds + 2.0 + gap) + 2.0
        loop = subprocess.Popen([PY, "-m", "birthsim.loop", "--engine", engine, "--rig", f"127.0.0.1:{port}",
                                 "--command-port", "0", "--port-file", str(tmp / "loop.port"),
                                 "--session-file", str(tmp / "rig.session"), "--duration", str(duration),
                                 "--log", str(tmp / "loop"), "--set", "auto_recover=0.1"],
                                stderr=open(tmp / "loop.stderr", "w"), stdout=subprocess.DEVNULL)
        ports = json.loads(_wait(tmp / "loop.port", loop))
        cport = ports["command_port"]
        token = command.read_token(port_file=tmp / "loop.port")
        t_end = time.monotonic() + 20
        while command.request(cport, {"cmd": "status"}, token=token)["state"] != "run":
            if time.monotonic() > t_end:
                raise RuntimeError("the loop never armed")
            time.sleep(0.05)
        time.sleep(1.0)                                   # past the arming move
        probe = StatusProbe(cport, token).start()
        windows = {}
        for name, target, count in plan:
            lo = time.monotonic()
            if target is None:
                time.sleep(quiet)
                res = {}
            else:
                dest = cport if target == "loop" else unread.getsockname()[1]
                res = _send_flood(dest, count, seconds, token if name.endswith("owner") else "")
                lo = res.get("t0", lo)
            hi = lo + (quiet if target is None else seconds)
            windows[name] = {"span": [lo, hi], "sender": res}
            time.sleep(gap)
            _empty(unread)                 # unread during a window; emptied between them
        probe.stop()
        loop.wait(timeout=duration + 60)
    finally:
        unread.close()
        for p in (loop, rig):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=30)
    L = ticklog.read(tmp / "loop")
    rep = ticklog.read_report(tmp / "loop")
    ev = ticklog.read_events(tmp / "loop")
    T = rep["timing"]["period_us"] * 1e-6 if rep.get("timing") else 1e-3
    res = {"engine": engine, "log": str(tmp / "loop"), "commands": rep.get("commands"), "faults": rep.get("faults"),
           "final_state": rep.get("final_state"), "stop_reason": rep.get("stop_reason"),
           "messages_lost": rep.get("messages_lost"), "windows": {}}
    # every entry into SAFE, with the window it fell in ("between": a gap, a sender starting) and the loop's
    # missed deadlines at that tick (a stall of the machine shows there)
    mono_of = lambda t: float(np.interp(t, L["t"], L["mono"]))
    where = lambda m: next((n for n, w in windows.items() if w["span"][0] <= m < w["span"][1]), "between")
    res["safe_entries"] = [{"t": e["t"], "window": where(mono_of(e["t"])), "why": e.get("why")}
                           for e in ev if e.get("event") == "state" and e.get("new") == "safe"]
    res["went_safe"] = bool(res["safe_entries"])
    res["went_safe_in_a_flood"] = any(e["window"] not in ("quiet", "between") for e in res["safe_entries"])
    res["missed_deadlines"] = (rep.get("timing") or {}).get("missed_deadlines")
    for name, w in windows.items():
        lo, hi = w["span"]
        row = {"span_s": [round(lo - L["mono"][0], 3), round(hi - L["mono"][0], 3)],
               **_window(L, lo, hi, T), **probe.window(lo, hi)}
        snd = w["sender"]
        if snd:
            row["sent"] = snd.get("sent")
            row["replies_to_sender"] = snd.get("replies", {})
        if name == "owner":
            # applied: K_clx alternates 1500/1501 request by request, so each applied set is a change in the log
            # (a lower bound: two sets of the same value in a row, when the kernel dropped one between, are one change)
            # and the requests the ticks served (the Python loop's include the probe's status), both until the
            # sender stopped listening
            w = (L["mono"] >= lo) & (L["mono"] < hi + 1.5)
            kc = L["K_clx"][w]
            row["applied_changes"] = int(np.sum(np.diff(kc[np.isfinite(kc)]) != 0))
            row["tick_commands"] = int(np.nansum(L["n_cmd"][w]))
            row["command_events"] = sum(1 for e in ev if e.get("event") == "command"
                                        and (e.get("request") or {}).get("cmd") == "set"
                                        and "id" in (e.get("request") or {}))
        res["windows"][name] = row
    q = res["windows"]["quiet"]
    res["targets"] = {
        "tokenless_status_answered_pct": res["windows"]["tokenless"]["status_answered_pct"],
        "tokenless_status_ms_p99": res["windows"]["tokenless"]["status_ms_p99"],
        "tokenless_replies_to_flooder": sum(res["windows"]["tokenless"].get("replies_to_sender", {}).values()),
        "owner_late_ticks": res["windows"]["owner"]["late_ticks"], "quiet_late_ticks": q["late_ticks"],
        "went_safe_in_a_flood": res["went_safe_in_a_flood"]}
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/rt_flood"))
    ap.add_argument("--engine", nargs="+", choices=("python", "c"), default=["python", "c"])
    ap.add_argument("--flood", type=int, default=20000, help="requests without the token per flood window")
    ap.add_argument("--owner-flood", type=int, default=10000, help="the owner's own sets per flood window")
    ap.add_argument("--seconds", type=float, default=2.0, help="length of each window, s")
    a = ap.parse_args(argv)
    res = {"tag": tag_cost(), "command_cost": command_cost(), "session_key_bytes": session.KEY_BYTES,
           "tag_bytes": protocol.TAG_SIZE, "load_average": os.getloadavg(), "cpus": os.cpu_count()}
    res["runs"] = [engine_run(a.out, e, a.flood, a.owner_flood, a.seconds) for e in a.engine]
    res["load_average_after"] = os.getloadavg()
    print(json.dumps(res, indent=1))
    (a.out / "results.json").write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
