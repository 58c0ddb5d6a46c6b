"""Wall-time numbers of issue 13: the tag's cost per datagram, and the loop's ticks under a command flood.

    .venv/bin/python benchmarks/rt_flood.py [--out runs/rt_flood] [--flood 20000] [--seconds 2]

1. **Tag cost**: one HMAC-SHA256 (truncated to 16 bytes) over a SENSOR datagram's 88 and a
   COMMAND datagram's 64 bytes, and a whole ``decode`` with and without its tag check
   (median of repeats, microseconds).
2. **Flood**: the rig and the loop on loopback in real time (ephemeral ports), 2 s of
   quiet, then ``--flood`` requests to the command port in ``--seconds`` s from another
   process (half the owner's own ``set`` -- the costliest request, eq. (64) along the path --
   half without the token), then quiet again.  From the loop's log, per window: the time a
   tick spent on commands (``cmd_time``, p99 / max over ticks that served any), requests
   per tick (max), the release lateness (p99, p99.9, max), ticks whose work overran the
   period, deadlines missed; the same run, so the windows compare on the same machine.

Speed belongs here, not in the test suite (a shared machine's timing is noisy).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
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


FLOOD_SENDER = r"""
import json, socket, sys, time
port, n, seconds, token = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setblocking(False)
reqs = [json.dumps({"cmd": "set", "K_clx": 1500.0 + (i // 2) % 2, **({"token": token} if i % 2 == 0 else {})}).encode()
        for i in range(n)]
t0 = time.monotonic()
sent = 0
for i, r in enumerate(reqs):
    lag = t0 + seconds * i / n - time.monotonic()
    if lag > 0:
        time.sleep(lag)
    try:
        s.sendto(r, ("127.0.0.1", port))
        sent += 1
    except OSError:
        pass
print(json.dumps({"sent": sent, "wall_s": time.monotonic() - t0}))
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


def _window(L, lo, hi, T) -> dict:
    w = (L["t"] >= lo) & (L["t"] < hi)
    cmd = L["cmd_time"][w & (L["n_cmd"] > 0)] * 1e6
    late = L["lateness"][w] * 1e6
    k = L["k"][w]
    q = lambda a, p: round(float(np.percentile(a, p)), 1) if a.size else None
    return {"ticks": int(w.sum()), "requests": int(L["n_cmd"][w].sum()),
            "max_requests_per_tick": int(L["n_cmd"][w].max()),
            "cmd_time_us_p99": q(cmd, 99), "cmd_time_us_max": round(float(cmd.max()), 1) if cmd.size else None,
            "lateness_us_p99": q(late, 99), "lateness_us_p99.9": q(late, 99.9), "lateness_us_max": q(late, 100),
            "overran_period": int((L["busy"][w] > T).sum()),
            "missed_deadlines": int(np.sum(np.diff(k) - 1)) if k.size > 1 else 0}


def flood_run(out: Path, n: int, seconds: float, quiet: float = 2.0) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out))
    rig = subprocess.Popen([PY, "-m", "birthsim.rig", "--port", "0", "--port-file", str(tmp / "rig.port"),
                            "--session-file", str(tmp / "rig.session"), "--log", str(tmp / "rig")],
                           stderr=open(tmp / "rig.stderr", "w"), stdout=subprocess.DEVNULL)
    try:
        port = int(_wait(tmp / "rig.port", rig))
        duration = 1.0 + 2 * quiet + seconds
        loop = subprocess.Popen([PY, "-m", "birthsim.loop", "--rig", f"127.0.0.1:{port}", "--command-port", "0",
                                 "--port-file", str(tmp / "loop.port"), "--session-file", str(tmp / "rig.session"),
                                 "--duration", str(duration), "--log", str(tmp / "loop"), "--set", "auto_recover=0.1"],
                                stderr=open(tmp / "loop.stderr", "w"), stdout=subprocess.DEVNULL)
        ports = json.loads(_wait(tmp / "loop.port", loop))
        token = command.read_token(port_file=tmp / "loop.port")
        st = command.request(ports["command_port"], {"cmd": "status"}, token=token)
        t_flood = st["t"] + max(0.0, 1.0 + quiet - st["t"])
        time.sleep(max(0.0, t_flood - st["t"]))
        t0 = command.request(ports["command_port"], {"cmd": "status"}, token=token)["t"]
        sender = subprocess.run([PY, "-c", FLOOD_SENDER, str(ports["command_port"]), str(n), str(seconds), token],
                                capture_output=True, text=True, timeout=60)
        loop.wait(timeout=120)
    finally:
        for p in (rig,):
            p.terminate()
            p.wait(timeout=30)
    L = ticklog.read(tmp / "loop")
    rep = ticklog.read_report(tmp / "loop")
    T = rep["timing"]["period_us"] * 1e-6
    t1 = t0 + seconds
    return {"flood": {"requests": n, "seconds": seconds, **json.loads(sender.stdout or "{}")},
            "window_s": {"before": [1.0, t0], "flood": [t0, t1], "after": [t1, L["t"][-1]]},
            "before": _window(L, 1.0, t0, T), "flood_window": _window(L, t0, t1 + 0.5, T),
            "after": _window(L, t1 + 0.5, L["t"][-1] + T, T),
            "commands": rep["commands"], "command_budget": rep["command_budget"], "faults": rep["faults"],
            "timing": rep["timing"], "log": str(tmp / "loop")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/rt_flood"))
    ap.add_argument("--flood", type=int, default=20000)
    ap.add_argument("--seconds", type=float, default=2.0)
    a = ap.parse_args(argv)
    res = {"tag": tag_cost(), "session_key_bytes": session.KEY_BYTES, "tag_bytes": protocol.TAG_SIZE}
    res["flood_run"] = flood_run(a.out, a.flood, a.seconds)
    print(json.dumps(res, indent=1))
    (a.out / "results.json").write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
