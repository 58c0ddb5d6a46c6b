"""The tables of docs/integrators.md: the imex integrator against RK4, accuracy and speed.

    python benchmarks/imex_distances.py accuracy [--steps 1e-3,5e-4]   # the paper's scenarios
    python benchmarks/imex_distances.py small-m11 [--y2 -0.05,-0.10]    # the disturbance run moved to y2
    python benchmarks/imex_distances.py speed [--rounds 5]              # 60 s disturbance, back to back
    python benchmarks/imex_distances.py start [--steps 1e-3,5e-4]       # the start transient, against RK4 at 10 us
    python benchmarks/imex_distances.py start --at 0.30,0.03 --at 0.28,-0.03  # the disturbance run moved there (10 s)

accuracy: per scenario, controller and step, the largest distance of the Table 4 entries (%)
and of the tracking rms/max errors (mm) from RK4 at 0.1 ms (the acceptance rule of
tests/test_imex.py).  small-m11: the same against RK4 at 10 us, three starts 1e-7 m apart,
for imex at 1 and 0.5 ms and RK4 at 0.1 ms (the friction-step check refuses imex where
h lambda > 25: run here with that check bypassed).  speed: median wall time over alternating
rounds, with the load average.  start: per scenario and controller, the largest distance of the
end-effector position from RK4 at 10 us over the first START_S seconds and after them (mm), for imex
at each step and for RK4 at 0.1 ms, and when it occurs.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

import birthsim
from birthsim import metrics, scenario, sim
from birthsim_models import controller_table

IMEX = ['sim.integrator="imex"']


def distances(lib, r0, r1):
    """(max |dK| / K in %, max |d tracking error| in mm) of run r1 from r0."""
    dK = [100 * abs(b[f"K_meas_{ax}"] - a[f"K_meas_{ax}"]) / abs(a[f"K_meas_{ax}"])
          for a, b in zip(metrics.stiffness(r0), metrics.stiffness(r1), strict=True) for ax in "xy"
          if a[f"K_meas_{ax}"] is not None]
    t0, t1 = metrics.tracking(lib, r0), metrics.tracking(lib, r1)
    return (max(dK) if dK else float("nan")), max(abs(t1[k] - t0[k]) for k in t0 if k.endswith("_mm"))


def accuracy(lib, steps):
    print(f"{'scenario':12s} {'controller':18s} {'step':>8s} {'Table 4 %':>10s} {'tracking mm':>12s}")
    for name in ("disturbance", "tracking"):
        for c in controller_table.NAMES:
            r0 = sim.simulate(lib, scenario.load(name), c, progress=False)
            for h in steps:
                r1 = sim.simulate(lib, scenario.load(name, IMEX + [f"sim.imex_step={h}"]), c, progress=False)
                dK, dT = distances(lib, r0, r1)
                print(f"{name:12s} {c:18s} {h:8.1e} {dK:10.5f} {dT:12.5f}", flush=True)


def small_m11(lib, y2s):
    base = scenario.load("disturbance")
    p = base.p_plant()
    y1 = lib.ikm(pos=[0.35, -0.005], p=p)[0]
    check, sim.check_integrator = sim.check_integrator, lambda *a: None     # measure beyond the refusal
    try:
        for y2 in y2s:
            for dy in (0.0, 1e-7, 3e-7):
                q = np.array([y1, y2 + dy])
                xc, yc = lib.fkm(q=q, p=p)
                sets = [f"reference.x={xc}", f"reference.y={yc}", f"initial.x_c={xc}", f"initial.y_c={yc}",
                        "duration=10"]
                fine = sim.simulate(lib, scenario.load("disturbance", sets + ["scenario.dt_plant=1e-5"]),
                                    "backstepping", progress=False)
                lam = sim.friction_rate(lib, q, p)[0]
                row = [f"y2={y2 + dy:+.7f} M11={lib.mass_matrix(q=q, p=p)[0, 0]:.3f} lambda={lam:.4g}"]
                for label, extra in (("imex 1 ms", IMEX), ("imex 0.5 ms", IMEX + ["sim.imex_step=5e-4"]),
                                     ("RK4 0.1 ms", [])):
                    r = sim.simulate(lib, scenario.load("disturbance", sets + extra), "backstepping", progress=False)
                    dK, dT = distances(lib, fine, r)
                    row.append(f"{label}: {dK:.4f} % {dT:.4f} mm")
                print(" | ".join(row), flush=True)
    finally:
        sim.check_integrator = check


START_S = 0.3     # s: the start transient's window (the chambers from P_atm, the pistons' first move)


def start(lib, steps, poses=()):
    """The start-transient table; with ``poses`` the disturbance run moved to each (x, y) instead (10 s)."""
    from birthsim.errors import DivergenceError

    cases = [(name, name, []) for name in ("tracking", "disturbance", "circle")]
    if poses:
        cases = [(f"dist@{x:g},{y:g}", "disturbance", [f"reference.x={x}", f"reference.y={y}", f"initial.x_c={x}",
                                                       f"initial.y_c={y}", "duration=10"]) for x, y in poses]
    print(f"{'scenario':16s} {'controller':18s} {'run':12s} {'first 0.3 s mm':>15s} {'at s':>7s} {'after mm':>9s}")
    for label0, name, base in cases:
        for c in controller_table.NAMES:
            try:
                fine = sim.simulate(lib, scenario.load(name, base + ["scenario.dt_plant=1e-5"]), c, progress=False)
            except DivergenceError as exc:
                print(f"{label0:16s} {c:18s} RK4 10 us: {exc}"[:300], flush=True)
                continue
            runs = [(f"imex {1e3 * h:g} ms", IMEX + [f"sim.imex_step={h}"]) for h in steps] + [("RK4 0.1 ms", [])]
            for label, sets in runs:
                try:
                    r = sim.simulate(lib, scenario.load(name, base + sets), c, progress=False)
                except DivergenceError as exc:       # stopped: compare what was logged
                    r = exc.log
                    label += " (stopped)"
                n = r.n
                d = 1e3 * np.linalg.norm(r.pos - fine.pos[:n], axis=1)
                w = fine.t[:n] < START_S
                k = int(np.argmax(np.where(w, d, -1.0)))
                print(f"{label0:16s} {c:18s} {label:12s} {d[w].max():15.4f} {fine.t[k]:7.3f} "
                      f"{d[~w].max() if (~w).any() else float('nan'):9.4f}", flush=True)


def speed(lib, rounds):
    rk4, imex = scenario.load("disturbance"), scenario.load("disturbance", IMEX)
    for c in controller_table.NAMES:
        inp = sim.prepare(lib, rk4, rk4.p_ctl(), [c])
        load0 = os.getloadavg()[0]
        tr, ti = [], []
        for _ in range(rounds):
            for sc, acc in ((rk4, tr), (imex, ti)):
                t0 = time.perf_counter()
                sim.simulate(lib, sc, c, progress=False, inputs=inp)
                acc.append(time.perf_counter() - t0)
        mr, mi = statistics.median(tr), statistics.median(ti)
        ratio = statistics.median([a / b for a, b in zip(tr, ti, strict=True)])
        print(f"{c:18s} rk4 {mr:.3f} s ({rk4.duration / mr:.0f}x real time)  imex {mi:.3f} s "
              f"({rk4.duration / mi:.0f}x)  rk4/imex {ratio:.2f}  load avg {load0:.2f} -> {os.getloadavg()[0]:.2f}",
              flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("accuracy", "small-m11", "speed", "start"))
    ap.add_argument("--steps", default="1e-3,5e-4", help="accuracy, start: imex steps (s)")
    ap.add_argument("--y2", default="-0.02,-0.05,-0.08,-0.10,-0.12", help="small-m11: positions of cylinder 2 (m)")
    ap.add_argument("--rounds", type=int, default=5, help="speed: alternating rounds")
    ap.add_argument("--at", action="append", default=[], metavar="X,Y",
                    help="start: the disturbance run moved to this reference (m; repeatable)")
    a = ap.parse_args(argv)
    lib = birthsim.load()
    if a.what == "accuracy":
        accuracy(lib, [float(s) for s in a.steps.split(",")])
    elif a.what == "start":
        start(lib, [float(s) for s in a.steps.split(",")], [tuple(map(float, p.split(","))) for p in a.at])
    elif a.what == "small-m11":
        small_m11(lib, [float(s) for s in a.y2.split(",")])
    else:
        speed(lib, a.rounds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
