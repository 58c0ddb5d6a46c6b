"""``python -m birthsim.bench`` (``make bench``): simulator speed, measured side by side.

The 60 s disturbance scenario (section 7.2) with one controller, through the compiled
library and through CasADi, in one process on one machine; medians over repeats.
Writes ``bench/simulator.json`` and prints a table.  Ratios are taken within this run.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from . import scenario, sim
from .loader import load
from .provenance import REPO


def _time(fn, repeats):
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out), out


def per_call(f, kwargs, n=20000):
    """Median per-call time (s) of a library function called from Python."""
    t0 = time.perf_counter()
    for _ in range(n):
        f(**kwargs)
    return (time.perf_counter() - t0) / n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m birthsim.bench", description=__doc__)
    ap.add_argument("--controller", default="backstepping", choices=sim.CONTROLLERS)
    ap.add_argument("--repeats", type=int, default=5, help="repeats of the compiled run (median)")
    ap.add_argument("--casadi-repeats", type=int, default=1, help="repeats of the CasADi run")
    ap.add_argument("--out", type=Path, default=REPO / "bench")
    args = ap.parse_args(argv)
    lib, sym = load(), load(generated=False)
    sc = scenario.load("disturbance")
    inp = sim.prepare(lib, sc, sc.p_ctl())
    run = lambda L: sim.simulate(L, sc, args.controller, progress=False, inputs=inp)
    run(lib)                                                     # warm-up (page-in, bindings)
    t_c, all_c = _time(lambda: run(lib), args.repeats)
    t_s, all_s = _time(lambda: run(sym), args.casadi_repeats)
    meas = np.r_[-0.016, 0.1, 0, 0, [3e5] * 4]
    ref = np.zeros(12)
    ref[[0, 4, 8, 10]] = [-0.016, 0.1, 6000, 3000]
    kw = dict(meas=meas, ref=ref, sched=[1500, 1500, 250, 500], xi=[0, 0])
    calls = {"ctypes": per_call(getattr(lib, args.controller), kw),
             "casadi": per_call(getattr(sym, args.controller), kw, n=2000)}
    res = {
        "scenario": "disturbance", "controller": args.controller, "sim_time_s": sc.duration,
        "compiled": {"wall_s": t_c, "runs_s": all_c, "real_time_factor": sc.duration / t_c},
        "casadi": {"wall_s": t_s, "runs_s": all_s, "real_time_factor": sc.duration / t_s},
        "speedup_compiled_over_casadi": t_s / t_c,
        "controller_call_us": {k: 1e6 * v for k, v in calls.items()},
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "simulator.json").write_text(json.dumps(res, indent=1) + "\n")
    print(f"60 s disturbance, {args.controller}:")
    print(f"  compiled library  {t_c:8.3f} s  {sc.duration / t_c:8.1f}x real time (median of {args.repeats})")
    print(f"  CasADi            {t_s:8.3f} s  {sc.duration / t_s:8.1f}x real time")
    print(f"  compiled / CasADi speed-up: {t_s / t_c:.1f}x")
    print(f"  one controller call from Python: ctypes {1e6 * calls['ctypes']:.1f} us, CasADi {1e6 * calls['casadi']:.1f} us")
    print(f"wrote {args.out / 'simulator.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
