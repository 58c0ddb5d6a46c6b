"""The timer floor, the C loop and the Python loop side by side, in one run, each against the simulated rig.

    .venv/bin/python benchmarks/rt_loop.py [--seconds 60] [--out runs/rt_loop] [--set KEY=VALUE ...] [--cpu N]
    make bench-rt

Three phases, one after the other, each ``--seconds`` long (60 s by default), each with a
``python -m birthsim.rig`` running on loopback (ephemeral ports, the disturbance plateaus of
section 7.2, so the load on the machine is the same in every phase):

1. **floor**: ``build/bin/birthsim-timer-floor``, the C loop's own ticker releasing ticks that
   do no work: what this machine's timer and scheduler cost (a VM's timer sets a floor);
2. **c**: ``python -m birthsim.loop --engine c`` (``build/bin/birthsim-rt``);
3. **python**: ``python -m birthsim.loop`` (the default engine).

Printed as one table (also ``OUT/results.json`` and ``OUT/results.txt``): release lateness
p50 / p99 / p99.9 / max (us), ticks released more than a period late plus the deadlines
skipped (``late>T``), compute time per tick p50 / p99 / max (us: read done to write start,
the tick's work), and from the rig's log (:func:`birthsim.rt.analysis.stiffness`, eq. (B.1))
the stiffness of each loaded axis per window (median over the windows, with its spread) and
the tracking error (RMS distance of the end effector from the reference while no force acts
and the loop runs).  The machine's load average is printed with it: the numbers hold for
that load only.  Speed belongs here, never in the test suite.

Targets (issue 14): the C loop's lateness p99 <= 10 us; its late>T count and maximum lateness no
worse than the floor's of the same run; its stiffness and tracking equal to the Python loop's
within noise.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from birthsim.rt import ticklog
from birthsim.rt.analysis import stiffness
from birthsim.rt.config import LoopConfig, override

PY = sys.executable
REPO = Path(__file__).resolve().parents[1]
STARTUP = 30.0          # s for a process to write its port file
FORCE_PERIOD = 4.0      # s, one period of the plateaus (NOTES 5, section 7.2): y, both, x, rest
FORCE_START = 2.0       # s: the loop has armed and settled by then


def forces(seconds: float) -> str:
    n = max(1, int((seconds - FORCE_START - 0.5) // FORCE_PERIOD))
    return f"plateaus:F=50,period={FORCE_PERIOD:g},n={n},start={FORCE_START:g}"


def _wait_file(path: Path, proc, timeout=STARTUP) -> str:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if path.exists() and path.stat().st_size > 0:
            return path.read_text()
        if proc.poll() is not None:
            raise RuntimeError(f"{proc.args} exited with {proc.returncode}")
        time.sleep(0.05)
    raise TimeoutError(f"{path} did not appear")


def start_rig(out: Path, name: str, seconds: float):
    err = open(out / f"{name}.stderr", "w")
    proc = subprocess.Popen([PY, "-m", "birthsim.rig", "--port", "0", "--port-file", str(out / f"{name}.port"),
                             "--session-file", str(out / f"{name}.session"), "--log", str(out / name),
                             "--forces", forces(seconds)], stderr=err, stdout=subprocess.DEVNULL)
    port = int(_wait_file(out / f"{name}.port", proc))
    return proc, port


def stop(proc, timeout=30.0) -> int:
    if proc.poll() is None:
        proc.terminate()
    return proc.wait(timeout=timeout)


def _pinned(cpu):
    """A ``preexec_fn`` that runs the child on ``cpu`` (None: wherever the scheduler likes)."""
    return None if cpu is None else (lambda: os.sched_setaffinity(0, {cpu}))


def floor_phase(out: Path, seconds: float, cfg: LoopConfig, cpu=None) -> dict:
    rig, _ = start_rig(out, "floor_rig", seconds)
    try:
        res = subprocess.run([str(REPO / "build" / "bin" / "birthsim-timer-floor"), "--rate", f"{cfg.rate_hz:g}",
                              "--duration", f"{seconds:g}", "--priority", str(cfg.rt_priority), "--spin",
                              f"{cfg.spin:g}"], capture_output=True, text=True, check=True, timeout=seconds + 60,
                             preexec_fn=_pinned(cpu))
    finally:
        stop(rig)
    rep = json.loads(res.stdout)
    tm = rep["timing"]
    return {"engine": "floor", "lateness_us": tm["lateness_us"], "late_over_period": tm["late_over_period"],
            "missed": tm["missed_deadlines"], "compute_us": None, "realtime": rep["realtime"], "ticks": rep["ticks"]}


def loop_phase(out: Path, seconds: float, engine: str, sets, cpu=None) -> dict:
    name = f"{engine}_loop"
    rig, port = start_rig(out, f"{engine}_rig", seconds)
    try:
        cmd = [PY, "-m", "birthsim.loop", "--engine", engine, "--rig", f"127.0.0.1:{port}", "--command-port", "0",
               "--session-file", str(out / f"{engine}_rig.session"), "--log", str(out / name), "--duration",
               f"{seconds:g}", *sum((["--set", s] for s in sets), [])]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 120, preexec_fn=_pinned(cpu))
        if res.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} exited with {res.returncode}: {res.stderr[-2000:]}")
        time.sleep(0.2)
    finally:
        stop(rig)
    rep = ticklog.read_report(out / name)
    L = ticklog.read(out / name)
    R = ticklog.read(out / f"{engine}_rig")
    T = rep["timing"]["period_us"] * 1e-6
    late_T = int(np.sum(L["lateness"] > T))
    return {"engine": engine, "lateness_us": rep["timing"]["lateness_us"], "late_over_period": late_T,
            "missed": rep["timing"]["missed_deadlines"], "compute_us": rep["timing"]["compute_us"],
            "realtime": rep.get("realtime"), "ticks": rep["ticks"], "faults": rep.get("faults"),
            "state_ticks": rep.get("state_ticks"), **quality(R, L)}


def quality(R, L) -> dict:
    """Stiffness per loaded axis (eq. B.1, median and spread over the windows) and the tracking error."""
    K = {}
    for s in stiffness(R, loop=L):
        if s["direction"] == s["axis"]:
            K.setdefault(s["axis"], []).append(s["K"])
    Kx, Ky = (np.array(K.get(a, [np.nan])) for a in ("x", "y"))
    # tracking: the end effector against the target while no force acts and the loop runs (rig time
    # -> monotonic -> loop time, as tests/test_loop_rig.py aligns the two logs)
    t_loop = np.interp(R["mono"], L["mono"], L["t"])
    state = np.interp(t_loop, L["t"], L["state"])
    cfg = LoopConfig()
    quiet = (np.abs(R["F_ex"]) < 1e-6) & (np.abs(R["F_ey"]) < 1e-6) & (state == 1) & (t_loop > 1.0)
    err = np.hypot(R["x_c"][quiet] - cfg.x_cd, R["y_c"][quiet] - cfg.y_cd)
    return {"K_x": float(np.median(Kx)), "K_x_spread": float(np.ptp(Kx)), "K_y": float(np.median(Ky)),
            "K_y_spread": float(np.ptp(Ky)), "n_windows": int(len(Kx) + len(Ky)),
            "track_rms_mm": float(np.sqrt(np.mean(err ** 2)) * 1e3) if err.size else float("nan")}


def table(rows, seconds, load) -> str:
    head = (f"{'':8s} {'late p50':>9s} {'p99':>7s} {'p99.9':>7s} {'max':>8s} {'late>T':>7s} {'cpu p50':>8s} "
            f"{'p99':>6s} {'max':>7s} {'K_x (+/-)':>11s} {'K_y (+/-)':>11s} {'track':>6s}")
    lines = [f"rt_loop: {seconds:g} s per phase, against python -m birthsim.rig; load average {load}",
             "lateness and compute in us; late>T = ticks released more than a period late + deadlines skipped; "
             "K in N/m (eq. B.1, median over windows +/- half their range);",
             "track = RMS distance from the reference at rest (mm)", head]
    for r in rows:
        la, cu = r["lateness_us"], r["compute_us"]
        cpu = f"{cu['p50']:8.1f} {cu['p99']:6.1f} {cu['max']:7.1f}" if cu else f"{'-':>8s} {'-':>6s} {'-':>7s}"
        q = (f"{r['K_x']:6.0f} +/-{r['K_x_spread'] / 2:3.0f} {r['K_y']:6.0f} +/-{r['K_y_spread'] / 2:3.0f} "
             f"{r['track_rms_mm']:6.2f}" if "K_x" in r else f"{'-':>11s} {'-':>11s} {'-':>6s}")
        lines.append(f"{r['engine']:8s} {la['p50']:9.1f} {la['p99']:7.1f} {la['p99.9']:7.1f} {la['max']:8.1f} "
                     f"{r['late_over_period'] + r['missed']:7d} {cpu} {q}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks/rt_loop.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="length of each phase (s)")
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "rt_loop")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="LoopConfig override (both loops)")
    ap.add_argument("--phases", default="floor,c,python", help="which phases, in order")
    ap.add_argument("--cpu", type=int, help="run the floor and the loops on this CPU (an isolated core); the rig "
                                            "stays where the scheduler puts it")
    a = ap.parse_args(argv)
    if not 3.0 <= a.seconds <= 3600.0:
        print(f"error: --seconds {a.seconds:g} is outside [3, 3600] s", file=sys.stderr)
        return 2
    cfg = override(LoopConfig(), a.set)
    out = a.out / time.strftime("%Y%m%dT%H%M%S")
    out.mkdir(parents=True, exist_ok=False)
    rows = []
    loads = []
    for phase in a.phases.split(","):
        loads.append(os.getloadavg())
        rows.append(floor_phase(out, a.seconds, cfg, a.cpu) if phase == "floor" else
                    loop_phase(out, a.seconds, phase, a.set, a.cpu))
        print(f"{phase}: done", file=sys.stderr)
    loads.append(os.getloadavg())
    load = " / ".join(f"{x[0]:.2f}" for x in loads)
    text = table(rows, a.seconds, f"{load} (1-min, at each phase's start and at the end)")
    print(text)
    (out / "results.txt").write_text(text + "\n")
    (out / "results.json").write_text(json.dumps({"seconds": a.seconds, "load": loads, "rows": rows}, indent=1,
                                                 default=float))
    print(f"wrote {out}/results.txt, results.json", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
