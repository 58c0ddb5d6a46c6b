"""The C loop and the Python loop against the simulated rig, each beside the timer floor of its own window.

    .venv/bin/python benchmarks/rt_loop.py [--duration 60] [--out runs/rt_loop] [--set KEY=VALUE ...] [--cpu N]
                                           [--engines c,python] [--controllers backstepping,impedance,...]
    make bench-rt

One **phase** per engine and controller, each ``--duration`` long (60 s by default; a shorter one,
down to 3 s, for a development run), one after the other.  In each phase, on loopback with
ephemeral ports:

- ``python -m birthsim.rig`` with the disturbance plateaus of section 7.2 (a period of 4 s: y
  alone, both, x alone, rest; :func:`forces`);
- ``python -m birthsim.loop --engine ENGINE --set controller=CONTROLLER`` against it;
- ``build/bin/birthsim-timer-floor`` **at the same time**, started when the loop writes its port
  file and run for the loop's duration: the C loop's own ticker releasing ticks that do no work,
  what this machine's timer and scheduler cost during that same window and under that same load
  (a VM's timer sets a floor, and another job on the cores moves it from one minute to the next).

Then, for each controller, the same scenario on the **virtual clock**
(``python -m birthsim.loop --backend sim --virtual-clock``: the in-process rig, the same rig
seed, the same forces and duration, no real time), the reference the real-time stiffness is
judged against, and with the next ``--virtual-seeds - 1`` rig seeds: the range of their
medians is what the sensors' noise alone moves a median by (the stiffness's own floor, as the
timer floor is the lateness's).

Printed as two tables (also ``OUT/results.json``, which keeps every plateau, and
``OUT/results.txt``), with the machine's 1-minute load average at each phase's start:

1. **timing**, per phase, the loop beside its floor: release lateness p50 / p99 / max (us) and
   ``late>T`` (ticks released more than a period late plus the deadlines skipped), the loop's
   compute time per tick p50 / p99 (us, read done to write start), its state counts;
2. **stiffness**, per controller and axis: the rendered stiffness's error from K_set on every
   single-axis plateau (eq. (B.1), :func:`birthsim.rt.analysis.stiffness`, from the rig's true
   positions), as the median over the plateaus with their interquartile range, for each engine
   over UDP in real time and for the virtual clock, and the difference in points.  A plateau
   during which the loop was not in RUN (a fault under load, or the loop already stopped) is
   left out and counted.

Targets (issue 22): each engine's median within 2 points of the virtual clock's for the same
controller and axis (where not, the measured reason, docs/realtime.md "The stiffness over UDP
in real time"); the C loop's lateness p99 within 10 us of its window's floor and its late>T no
more than the floor's.  The ``verdict`` lines say which hold in this run.  Speed belongs here,
never in the test suite.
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
from birthsim.rt.config import LoopConfig, RigConfig, override
from birthsim.rt.safety import RUN
from birthsim_models.controller_table import NAMES as CONTROLLERS

PY = sys.executable
REPO = Path(__file__).resolve().parents[1]
STARTUP = 30.0          # s for a process to write its port file
FORCE_PERIOD = 4.0      # s, one period of the plateaus (NOTES 5, section 7.2): y, both, x, rest
FORCE_START = 2.0       # s: the loop has armed and settled by then
DURATION = (3.0, 3600.0)    # s, --duration: one plateau period after the start at least; an hour at most
K_TOL = 2.0             # points: the target on the median plateau error, real time against the virtual clock
LATE_TOL = 10.0         # us: the target on the C loop's lateness p99 above its window's floor
WINDOW_LEAD = 1.0       # s before a plateau's measured part: its settling (SETTLE) and rest (REST) windows
VIRTUAL_SEEDS = 3       # rig seeds on the virtual clock (the real-time rig's and the next ones): the spread of
#                         their medians is what the noise alone moves a median by (the stiffness's floor)


def forces(seconds: float) -> str:
    n = max(1, int((seconds - FORCE_START - 0.5) // FORCE_PERIOD))
    return f"plateaus:F=50,period={FORCE_PERIOD:g},n={n},start={FORCE_START:g}"


def _wait_file(path: Path, proc, timeout=STARTUP) -> str:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if path.exists() and path.stat().st_size > 0:
            return path.read_text()
        if proc.poll() is not None:
            raise RuntimeError(f"{' '.join(map(str, proc.args))} exited with {proc.returncode}")
        time.sleep(0.05)
    raise TimeoutError(f"{path} did not appear")


def rig_priority(loop_priority: int) -> int:
    """The simulated rig's SCHED_FIFO priority: the loop's (0: the loop asks for none, nor does the rig).

    One below the loop's would keep the rig's Python tick (0.2-0.5 ms) from delaying a loop released on its CPU
    (SCHED_FIFO does not preempt at equal priority), but on a machine shared with other real-time jobs at the
    loop's priority the rig then starves: one of two 15 s runs so went SAFE on a 29 ms rig stall (sensor
    timeout), and the other's lateness p99 was no better (docs/realtime.md).  ``--rig-priority`` chooses."""
    return loop_priority


def start_rig(out: Path, name: str, seconds: float, priority: int, cpu=None):
    err = open(out / f"{name}.stderr", "w")
    proc = subprocess.Popen([PY, "-m", "birthsim.rig", "--port", "0", "--port-file", str(out / f"{name}.port"),
                             "--session-file", str(out / f"{name}.session"), "--log", str(out / name),
                             "--forces", forces(seconds), "--rt-priority", str(priority)],
                            stderr=err, stdout=subprocess.DEVNULL, preexec_fn=_elsewhere(cpu))
    port = int(_wait_file(out / f"{name}.port", proc))
    return proc, port


def stop(proc, timeout=30.0) -> int:
    if proc.poll() is None:
        proc.terminate()
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait(timeout=timeout)


def _pinned(cpu):
    """A ``preexec_fn`` that runs the child on ``cpu`` (None: wherever the scheduler likes)."""
    return None if cpu is None else (lambda: os.sched_setaffinity(0, {cpu}))


def _elsewhere(cpu):
    """A ``preexec_fn`` that keeps the child off ``cpu`` (None, or no other CPU: wherever the scheduler likes)."""
    rest = sorted(os.sched_getaffinity(0) - {cpu}) if cpu is not None else []
    return (lambda: os.sched_setaffinity(0, rest)) if rest else None


def start_floor(seconds: float, cfg: LoopConfig, cpu=None):
    """The timer floor for ``seconds``, started now (its JSON report on its stdout)."""
    return subprocess.Popen([str(REPO / "build" / "bin" / "birthsim-timer-floor"), "--rate", f"{cfg.rate_hz:g}",
                             "--duration", f"{seconds:g}", "--priority", str(cfg.rt_priority), "--spin",
                             f"{cfg.spin:g}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_pinned(cpu))


def floor_result(proc, seconds: float) -> dict:
    out, err = proc.communicate(timeout=seconds + 60)
    if proc.returncode != 0:
        raise RuntimeError(f"birthsim-timer-floor exited with {proc.returncode}: {err[-2000:]}")
    rep = json.loads(out)
    tm = rep["timing"]
    return {"lateness_us": tm["lateness_us"], "late_T": tm["late_over_period"] + tm["missed_deadlines"],
            "ticks": rep["ticks"], "realtime": rep["realtime"]}


def loop_phase(out: Path, seconds: float, engine: str, controller: str, sets, cpu=None, rig_prio=None) -> dict:
    """One phase: the rig, the loop over UDP in real time, the floor in the same window."""
    name = f"{engine}_{controller}"
    load = os.getloadavg()[0]
    cfg = override(LoopConfig(), sets)
    rig_prio = rig_priority(cfg.rt_priority) if rig_prio is None else rig_prio
    rig, port = start_rig(out, f"{name}_rig", seconds, rig_prio, cpu)
    floor = loop = None
    try:
        cmd = [PY, "-m", "birthsim.loop", "--engine", engine, "--rig", f"127.0.0.1:{port}", "--command-port", "0",
               "--port-file", str(out / f"{name}_loop.port"), "--session-file", str(out / f"{name}_rig.session"),
               "--log", str(out / f"{name}_loop"), "--duration", f"{seconds:g}",
               *sum((["--set", s] for s in [*sets, f"controller={controller}"]), [])]
        err = open(out / f"{name}_loop.stderr", "w")
        loop = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, preexec_fn=_pinned(cpu))
        _wait_file(out / f"{name}_loop.port", loop)         # the loop ticks from now on
        floor = start_floor(seconds, cfg, cpu)
        rc = loop.wait(timeout=seconds + 120)
        if rc != 0:
            raise RuntimeError(f"{' '.join(cmd)} exited with {rc}: {(out / f'{name}_loop.stderr').read_text()[-2000:]}")
        fl = floor_result(floor, seconds)
        time.sleep(0.2)
    finally:
        for p in (loop, floor):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=10)
        stop(rig)
    rep = ticklog.read_report(out / f"{name}_loop")
    L = ticklog.read(out / f"{name}_loop")
    R = ticklog.read(out / f"{name}_rig")
    T = rep["timing"]["period_us"] * 1e-6
    return {"engine": engine, "controller": controller, "load": load, "priority": [cfg.rt_priority, rig_prio],
            "loop": {"lateness_us": rep["timing"]["lateness_us"],
                     "late_T": int(np.sum(L["lateness"] > T)) + rep["timing"]["missed_deadlines"],
                     "compute_us": rep["timing"]["compute_us"], "realtime": rep.get("realtime"), "ticks": rep["ticks"],
                     "faults": rep.get("faults"), "state_ticks": rep.get("state_ticks")},
            "floor": fl, "link": link(R, L), **quality(R, L)}


def link(R, L) -> dict:
    """The link's timing while the loop ran, from both logs (one machine, one CLOCK_MONOTONIC: ``mono``).

    ``no_cmd_pct``, ``two_cmd_pct``: the rig's ticks that took no new command, or two or more (a command that
    reached the rig just after the tick it was meant for: the loop's tick phase against the rig's);
    ``age_us``: how old the newest sensor datagram was when the loop's tick used it (loop tick start - the rig's
    tick start), p50 and p99; ``phase_us``: the loop's deadlines after the rig's, modulo a period (median)."""
    ran = (R["mono"] > L["mono"][0] + 0.1) & (R["mono"] < L["mono"][-1])
    dc = np.diff(R["cmd_seq"])[ran[1:]]
    age = (L["mono"] - L["t_rig"])[L["state"] == RUN]
    T = float(np.median(np.diff(L["t"])))
    dl, dr = L["mono"] - L["lateness"], R["mono"] - R["lateness"]      # the deadlines (the rig's move: sync)
    i = np.clip(np.searchsorted(dr, dl, side="right") - 1, 0, len(dr) - 1)
    phase = (dl - dr[i]) % T
    return {"no_cmd_pct": float(100 * np.mean(dc == 0)) if dc.size else float("nan"),
            "two_cmd_pct": float(100 * np.mean(dc >= 2)) if dc.size else float("nan"),
            "age_us": {q: float(np.percentile(age, int(q[1:])) * 1e6) if age.size else float("nan")
                       for q in ("p50", "p99")},
            "phase_us": float(np.median(phase) * 1e6)}


def virtual_phase(out: Path, seconds: float, controller: str, sets, seed: int) -> dict:
    """The same scenario on the virtual clock: the in-process rig with rig seed ``seed``, no real time."""
    name = f"virtual_{controller}_seed{seed}"
    cmd = [PY, "-m", "birthsim.loop", "--backend", "sim", "--virtual-clock", "--forces", forces(seconds),
           "--rig-set", f"seed={seed}", "--command-port", "-1", "--log", str(out / name), "--duration", f"{seconds:g}",
           *sum((["--set", s] for s in [*sets, f"controller={controller}"]), [])]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=30 * seconds + 120)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited with {res.returncode}: {res.stderr[-2000:]}")
    L = ticklog.read(out / name)
    return {"engine": "virtual", "controller": controller, "seed": seed, **quality(None, L)}


def plateaus(R, L) -> dict:
    """The error from K_set (%) of every single-axis plateau, per axis (eq. B.1, the rig's true positions), and
    the number of plateaus left out because the loop was not in RUN from ``WINDOW_LEAD`` before the plateau's
    measured part to its end (a fault, or the loop already stopped: not a stiffness the loop rendered)."""
    out = {"x": [], "y": [], "not_run": 0}
    if R is None:                                   # a virtual-clock run: the loop's log holds the rig's truth
        entries, loop_t = stiffness(L), (lambda t: t)
    else:                                           # rig time -> monotonic -> loop time (one machine, one clock)
        entries = stiffness(R, loop=L)
        loop_t = lambda t: np.interp(np.interp(t, R["t"], R["mono"]), L["mono"], L["t"])   # noqa: E731
    for s in entries:
        if s["direction"] != s["axis"] or s["err_pct"] is None:
            continue
        a, b = loop_t(s["t_on"] - WINDOW_LEAD), loop_t(s["t_off"])
        span = (L["t"] >= a) & (L["t"] <= b)
        if not (span.any() and np.all(L["state"][span] == RUN) and b < L["t"][-1]):
            out["not_run"] += 1
            continue
        out[s["axis"]].append(round(float(s["err_pct"]), 2))
    return out


def quality(R, L) -> dict:
    """The plateaus' errors and the tracking error (RMS distance from the reference at rest while the loop runs)."""
    P = plateaus(R, L)
    if R is None:                                   # a virtual-clock run: the loop's log holds the rig's truth
        R, t_loop = L, L["t"]
    else:                                           # rig time -> monotonic -> loop time (one machine, one clock)
        t_loop = np.interp(R["mono"], L["mono"], L["t"])
    state = np.interp(t_loop, L["t"], L["state"])
    cfg = LoopConfig()
    quiet = (np.abs(R["F_ex"]) < 1e-6) & (np.abs(R["F_ey"]) < 1e-6) & (state == 1) & (t_loop > 1.0)
    err = np.hypot(R["x_c"][quiet] - cfg.x_cd, R["y_c"][quiet] - cfg.y_cd)
    return {"plateaus": P, "track_rms_mm": float(np.sqrt(np.mean(err ** 2)) * 1e3) if err.size else float("nan")}


def _med(v):
    return (float(np.median(v)), float(np.percentile(v, 75) - np.percentile(v, 25))) if len(v) else (np.nan, np.nan)


def timing_table(rows) -> list[str]:
    lines = ["timing: the loop beside the timer floor run in the same window (lateness in us; late>T = ticks "
             "released more than a period late + deadlines skipped; cpu = compute per tick, us);",
             "the link (us, %): phase = the loop's deadlines after the rig's; age = the sensor datagram's age at use; "
             "0 cmd / 2 cmd = the rig's ticks that took no new command / two or more",
             f"{'engine':7s} {'controller':18s} {'load':>5s} | {'loop p50':>8s} {'p99':>7s} {'max':>8s} {'late>T':>6s}"
             f" | {'floor p50':>9s} {'p99':>7s} {'max':>8s} {'late>T':>6s} | {'cpu p50':>7s} {'p99':>6s} | "
             f"{'phase':>5s} {'age p50':>7s} {'p99':>6s} {'0 cmd':>5s} {'2 cmd':>5s} | states"]
    for r in rows:
        lo, fl, k = r["loop"], r["floor"], r["link"]
        a, b, c = lo["lateness_us"], fl["lateness_us"], lo["compute_us"]
        st = ", ".join(f"{k} {v}" for k, v in (lo["state_ticks"] or {}).items() if v)
        lines.append(f"{r['engine']:7s} {r['controller']:18s} {r['load']:5.2f} | {a['p50']:8.1f} {a['p99']:7.1f} "
                     f"{a['max']:8.1f} {lo['late_T']:6d} | {b['p50']:9.1f} {b['p99']:7.1f} {b['max']:8.1f} "
                     f"{fl['late_T']:6d} | {c['p50']:7.1f} {c['p99']:6.1f} | {k['phase_us']:5.0f} "
                     f"{k['age_us']['p50']:7.0f} {k['age_us']['p99']:6.0f} {k['no_cmd_pct']:4.1f}% "
                     f"{k['two_cmd_pct']:4.1f}% | {st}")
    return lines


def stiffness_table(rows, virtual) -> list[str]:
    seeds = ", ".join(str(v["seed"]) for v in next(iter(virtual.values())))
    lines = ["stiffness: error of the rendered stiffness from K_set on the single-axis plateaus (%, eq. B.1, the rig's "
             "true positions): median (interquartile range) over n plateaus in RUN (left out: not in RUN);",
             f"virtual = the virtual clock with the real-time rig's seed; seeds = the range of the medians over rig "
             f"seeds {seeds} (what the noise alone moves a median by); d = real time - virtual (points)",
             f"{'controller':18s} {'axis':4s} {'virtual':>14s} {'seeds':>13s} | {'engine':7s} {'real time':>14s} "
             f"{'d':>6s} {'n':>3s} {'left out':>8s} {'track mm':>8s}"]
    for ctl, vs in virtual.items():
        for axis in ("x", "y"):
            mv, iv = _med(vs[0]["plateaus"][axis])
            meds = [_med(v["plateaus"][axis])[0] for v in vs]
            for r in (r for r in rows if r["controller"] == ctl):
                m, i = _med(r["plateaus"][axis])
                lines.append(f"{ctl:18s} {axis:4s} {mv:+6.1f} ({iv:4.1f}) {min(meds):+5.1f}..{max(meds):+5.1f} | "
                             f"{r['engine']:7s} {m:+6.1f} ({i:4.1f}) {m - mv:+6.1f} {len(r['plateaus'][axis]):3d} "
                             f"{r['plateaus']['not_run']:8d} {r['track_rms_mm']:8.2f}")
    return lines


def verdicts(rows, virtual) -> list[str]:
    out = []
    for r in rows:
        vs = virtual.get(r["controller"])
        if vs:
            v = vs[0]
            d = {a: _med(r["plateaus"][a])[0] - _med(v["plateaus"][a])[0] for a in ("x", "y")}
            ok = all(abs(x) <= K_TOL for x in d.values())
            out.append(f"verdict {r['engine']:7s} {r['controller']:18s} stiffness within {K_TOL:g} points of the "
                       f"virtual clock: {'yes' if ok else 'no'} (x {d['x']:+.1f}, y {d['y']:+.1f})")
        if r["engine"] == "c":
            lo, fl = r["loop"], r["floor"]
            dp = lo["lateness_us"]["p99"] - fl["lateness_us"]["p99"]
            out.append(f"verdict c       {r['controller']:18s} lateness p99 within {LATE_TOL:g} us of the floor: "
                       f"{'yes' if dp <= LATE_TOL else 'no'} ({dp:+.1f} us); late>T no more than the floor's: "
                       f"{'yes' if lo['late_T'] <= fl['late_T'] else 'no'} ({lo['late_T']} vs {fl['late_T']})")
    return out


def _names(text, allowed, flag):
    names = [s for s in text.split(",") if s]
    bad = [s for s in names if s not in allowed]
    if bad or not names:
        raise ValueError(f"{flag} {text!r}: each must be one of {', '.join(allowed)}")
    return names


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks/rt_loop.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", "--seconds", dest="duration", type=float, default=60.0,
                    help=f"length of each phase, s (default 60; [{DURATION[0]:g}, {DURATION[1]:g}]; shorter for a "
                         f"development run)")
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "rt_loop")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="LoopConfig override (every loop)")
    ap.add_argument("--engines", default="c,python", help="the engines, in order (default c,python)")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS), help="the controllers (default: all)")
    ap.add_argument("--virtual-seeds", type=int, default=VIRTUAL_SEEDS,
                    help=f"rig seeds on the virtual clock, from the real-time rig's (default {VIRTUAL_SEEDS}; [1, 20])")
    ap.add_argument("--rig-priority", type=int, help="the rig's SCHED_FIFO priority (default: the loop's "
                                                        "rt_priority, see rig_priority)")
    ap.add_argument("--cpu", type=int, help="run the floor and the loops on this CPU (an isolated core), the rig "
                                            "on the others")
    a = ap.parse_args(argv)
    try:
        if not DURATION[0] <= a.duration <= DURATION[1]:
            raise ValueError(f"--duration {a.duration:g} s is outside [{DURATION[0]:g}, {DURATION[1]:g}] s")
        if a.cpu is not None and a.cpu not in os.sched_getaffinity(0):
            raise ValueError(f"--cpu {a.cpu} is not one of this process's CPUs {sorted(os.sched_getaffinity(0))}")
        if a.rig_priority is not None and not 0 <= a.rig_priority <= 99:
            raise ValueError(f"--rig-priority {a.rig_priority} is outside [0, 99]")
        if not 1 <= a.virtual_seeds <= 20:
            raise ValueError(f"--virtual-seeds {a.virtual_seeds} is outside [1, 20]")
        engines = _names(a.engines, ("c", "python"), "--engines")
        controllers = _names(a.controllers, CONTROLLERS, "--controllers")
        override(LoopConfig(), a.set)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = a.out / time.strftime("%Y%m%dT%H%M%S")
    out.mkdir(parents=True, exist_ok=False)
    rows = []
    for engine in engines:
        for ctl in controllers:
            rows.append(loop_phase(out, a.duration, engine, ctl, a.set, a.cpu, a.rig_priority))
            print(f"{engine} {ctl}: done (load {os.getloadavg()[0]:.2f})", file=sys.stderr)
    seed = RigConfig().seed                       # the real-time rig's (python -m birthsim.rig's default)
    virtual = {ctl: [virtual_phase(out, a.duration, ctl, a.set, seed + i) for i in range(a.virtual_seeds)]
               for ctl in controllers}
    head = [f"rt_loop: {a.duration:g} s per phase against python -m birthsim.rig over UDP, forces "
            f"{forces(a.duration)}; load = the 1-minute load average at the phase's start (at the end: "
            f"{os.getloadavg()[0]:.2f}); SCHED_FIFO priority of the loop and the floor {rows[0]['priority'][0]}, "
            f"of the rig {rows[0]['priority'][1]} (0: none asked)", ""]
    text = "\n".join(head + timing_table(rows) + [""] + stiffness_table(rows, virtual) + [""] +
                     verdicts(rows, virtual))
    print(text)
    (out / "results.txt").write_text(text + "\n")
    (out / "results.json").write_text(json.dumps({"duration": a.duration, "forces": forces(a.duration), "rows": rows,
                                                  "virtual": virtual}, indent=1, default=float))
    print(f"wrote {out}/results.txt, results.json", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
