"""The cost of one control tick: the C call alone, and the Python loop's compute time around it.

    .venv/bin/python benchmarks/tick_cost.py [--seconds 10] [--controller backstepping] [--estimator kalman]

The loop runs in-process on the simulated rig with the virtual clock (``--backend sim
--virtual-clock``), the forces of section 7.2 stepping on and off, with a ``set`` and a
``ref`` on the command channel.  Reported as JSON (microseconds, percentiles over ticks):

- ``c_tick_us``: the foreign call ``birthsim_tick`` (ctypes overhead included), every tick;
- ``c_tick_cmd_us``: the same, on the ticks that carried a ``set`` or ``ref`` (the path
  check: 11 points of IKM, workspace margins and eq. (64));
- ``compute_us``: the loop's compute time per tick (read to write: the C call plus the
  Python shell, its input, its events and its log record), as in the loop's report.

Speed belongs here, not in the test suite (a shared machine's timing is noisy): report the
numbers with the machine's load (``uptime``).
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

import birthsim
from birthsim.rt import ticklog
from birthsim.rt.config import LoopConfig, RigConfig, override
from birthsim.rt.control_loop import ControlLoop
from birthsim.rt.rig_io import SimRig
from birthsim.rt.rigsim import ForceSchedule
from birthsim.rt.timing import VirtualClock


def _pct(x) -> dict:
    x = np.asarray(x, float) * 1e6
    if not x.size:
        return {"n": 0}
    return {"n": int(x.size), "p50": round(float(np.percentile(x, 50)), 2),
            "p99": round(float(np.percentile(x, 99)), 2), "max": round(float(x.max()), 2),
            "mean": round(float(x.mean()), 2)}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--controller", default="backstepping")
    ap.add_argument("--estimator", default="kalman")
    a = ap.parse_args(argv)
    lib = birthsim.load()
    cfg = override(LoopConfig(), [f"controller={a.controller}", f"estimator.kind={a.estimator!r}"])
    rig = SimRig(cfg, lib, override(RigConfig(), []), ForceSchedule.parse("plateaus:F=50,period=4,n=2,start=1"))
    with tempfile.TemporaryDirectory() as tmp:
        loop = ControlLoop(lib, cfg, rig, VirtualClock(), Path(tmp) / "loop", a.seconds, None)
        ct = loop.ctick
        raw = ct.tick
        times, with_cmd = [], []

        def timed():
            had = ct.cmd[0] != 0
            t0 = time.perf_counter()
            r = raw()
            dt = time.perf_counter() - t0
            times.append(dt)
            if had:
                with_cmd.append(dt)
            return r
        ct.tick = timed
        serve = loop._commands
        plan = {1500: {"cmd": "set", "K_clx": 2000.0}, 2500: {"cmd": "ref", "x": 0.355}}

        def commands(t, k):
            serve(t, k)
            if k in plan:                    # decoded as the channel would, into this tick's C call
                loop._defer = True
                try:
                    loop._handle(dict(plan[k]), t, k)
                finally:
                    loop._defer = False
                loop._pending = (*loop._pending, None, dict(plan[k]))
        loop._commands = commands
        rep = loop.run()
        log = ticklog.read(Path(tmp) / "loop")
    out = {"seconds": a.seconds, "controller": a.controller, "estimator": a.estimator,
           "load_average": os.getloadavg(), "c_tick_us": _pct(times), "c_tick_cmd_us": _pct(with_cmd),
           "compute_us": _pct(log["compute"]), "final_state": rep["final_state"], "faults": rep["faults"]}
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
