"""The timing of the UDP link, one cause at a time, on the virtual clock: what each does to the rendered stiffness.

    .venv/bin/python benchmarks/rt_gap.py [CASE,CASE,...] [--seeds 0,1] [--duration 60] [--out runs/rt_gap]

Over UDP in real time the rig (``python -m birthsim.rig``) and the loop each tick on their own
clock, and every timing effect of the link happens at once: the loop's tick phase against the
rig's, a command that misses the rig's tick, the sensor data's age, the loop's and the rig's
late releases, their stalls.  Here each is put in alone, reproducibly, into the loop on the
virtual clock (the same :class:`~birthsim.rt.control_loop.ControlLoop`, the same C tick), and
the rendered stiffness of every single-axis plateau is measured as ``make bench-rt`` measures
it (eq. (B.1), the rig's true positions, the plateaus of section 7.2 with a period of 4 s).

:class:`LinkRig` is the rig process's tick structure (``rt/rig_server.py``) in the loop's
process on virtual time: rig tick j starts at ``phase + j T + rig_late()``; it takes the newest
command that arrived by then, advances the plant one tick and makes its sample available
``busy`` later (the state at the end of the tick's interval, as the rig sends it; ``board``:
the state at the tick's start, as an I/O board that samples and then writes its outputs).  A
command written at loop time ``now`` arrives at ``now + compute()``.  :class:`JitterClock` is
the virtual clock whose sleeps end late by a drawn lateness (the loop's release jitter).

Cases (:data:`CASES`): ``sim`` the in-process rig (the virtual clock's reference);
``link_ideal`` the rig's tick half a period after the loop's (what the rig's ``sync_phase``
keeps); ``link_race`` the phase measured over UDP (the loop's deadline 0.1 ms before the
rig's) with the measured jitters, so that a fifth of the rig's ticks take no new command and
as many take two; ``link_board`` one tick of
delay more; ``sim_jitter`` the loop released late by 0.1 ms on average (exponential);
``link_stall`` / ``loop_stall`` a 5 ms stall of the rig / the loop every 500 ticks on average;
``sim_noage`` the tracker's latency not compensated (every sample taken as fresh);
``noise_off_sim`` / ``noise_off_race`` ``sim`` / ``link_race`` without the sensors' noise
(nothing random left: a difference is the timing's alone).

Printed per case: the mean error of the single-axis plateaus from K_set per axis, with its
standard error, over every plateau of every seed (the rig seed, which also seeds the jitter);
``OUT/CASE.json`` keeps every plateau.  Results and the commands: docs/realtime.md, "The
stiffness over UDP in real time".
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

import birthsim
from birthsim.rt import protocol
from birthsim.rt.analysis import stiffness
from birthsim.rt.config import LoopConfig, RigConfig, override
from birthsim.rt.control_loop import ControlLoop
from birthsim.rt.rig_io import ReadResult, RigInterface, SensorSample, SimRig
from birthsim.rt.rigsim import ForceSchedule, SimulatedRig
from birthsim.rt.safety import RigGuard
from birthsim.rt.timing import VirtualClock
from birthsim_models import layout as L

REPO = Path(__file__).resolve().parents[1]
FORCES = "plateaus:F=50,period=4,n={n},start=2"     # the forces of make bench-rt (benchmarks/rt_loop.py)
PHASE_IDEAL = 0.5e-3      # s, the rig's tick after the loop's: half a period
PHASE_RACE = 0.15e-3      # s, the loop's deadline 0.1 ms before the rig's, as measured over UDP (+ the tick's compute)
RIG_BUSY = 0.2e-3         # s, rig tick start to its datagram sent (the rig's busy p50, 0.26-0.36 ms, less its log)
COMPUTE = 0.1e-3          # s, the loop's tick start to its command sent
STALL = 5e-3              # s, one stall
STALL_RATE = 2e-3         # stalls per tick (the rig's logs: 0.17 % of its ticks advance more than one tick)
NOISE_OFF = ["tracker.noise_rms=0", "pressure.noise_v_rms=0"]


class JitterClock(VirtualClock):
    """A virtual clock whose sleeps end late by ``draw()`` seconds."""

    def __init__(self, draw):
        super().__init__(0.0)
        self.draw = draw

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t + self.draw())


class LinkRig(RigInterface):
    """The rig process's tick structure against the loop's, on virtual time (see the module docstring)."""

    name = "link"
    LOG_COLUMNS = SimRig.LOG_COLUMNS

    def __init__(self, cfg, lib, rig_cfg, forces, phase=PHASE_IDEAL, busy=RIG_BUSY, compute=lambda: COMPUTE,
                 rig_late=lambda: 0.0, board=False, p=None):
        super().__init__(cfg)
        self.sim = SimulatedRig(lib, rig_cfg, forces, p)
        self.guard = RigGuard(rig_cfg, self.sim.l, cfg.u_min, cfg.u_max, cfg.u_safe)
        self.T = rig_cfg.period
        self.phase, self.busy, self.compute, self.rig_late, self.board = phase, busy, compute, rig_late, board
        self.cmds = []                  # (arrival, U, safe), in order
        self.U, self.cmd_safe = self.safe_U.copy(), True
        self.j = 0
        self.s_prev = -math.inf
        self.t0 = None
        self.samples = []               # (available at, seq, sent at, volts, pose, age, tracker seq)
        self.taken = {}                 # new commands per rig tick -> rig ticks
        self.flags = protocol.RIG_SAFE

    def _rig_tick(self, s):
        n = 0
        while self.cmds and self.cmds[0][0] <= s:
            _, self.U, self.cmd_safe = self.cmds.pop(0)
            n += 1
        self.taken[n] = self.taken.get(n, 0) + 1
        sample = self.sim.sense() if self.board else None
        P_meas = self.sim.cfg.pressure.pascal(self.sim.pressure_volts(), self.sim.P_atm)
        U, self.flags, _ = self.guard.decide(self.sim.t, self.U, self.cmd_safe, 0.0, P_meas,
                                             self.sim.x[L.STATE["q"]], self.sim.diverged)
        self.sim.advance(U, 1)
        self.j += 1
        self.samples.append((s + self.busy, self.j, s, *(sample or self.sim.sense())))

    def read(self, now):
        if self.t0 is None:
            self.t0 = now
        while True:
            s = max(self.t0 + self.phase + self.j * self.T + self.rig_late(), self.s_prev)
            if s > now:
                break
            self.s_prev = s
            self._rig_tick(s)
        newest = None
        while self.samples and self.samples[0][0] <= now:
            newest = self.samples.pop(0)
        if newest is None:
            return ReadResult(None)
        _, seq, sent, volts, pose, age, tseq = newest
        P = self.cfg.pressure.pascal(volts, self.sim.P_atm)
        return ReadResult(SensorSample(now, seq, sent, volts, P, pose, age, tseq, math.nan, self.flags), [], 1)

    def write(self, U, safe, now, echo_seq, loop_state):
        self.cmds.append((now + self.compute(), np.array(U, float), bool(safe)))

    def log_columns(self):
        return self.LOG_COLUMNS

    def log_values(self, row):
        row[0:2] = self.sim.F
        row[2:4] = self.sim.true_cartesian()


def _exp(mean):
    return lambda r: r.exponential(mean)


def _stall(r):
    return STALL if r.random() < STALL_RATE else 0.0


RACE = {"kind": "link", "phase": PHASE_RACE, "compute": lambda r: COMPUTE + r.exponential(5e-5),
        "rig_late": _exp(1e-4), "late": _exp(4e-5)}
CASES = {
    "sim": {"kind": "sim"},
    "link_ideal": {"kind": "link"},
    "link_race": RACE,
    "link_board": {"kind": "link", "board": True},
    "sim_jitter": {"kind": "sim", "late": _exp(1e-4)},
    "link_stall": {"kind": "link", "rig_late": _stall},
    "loop_stall": {"kind": "link", "late": _stall},
    "sim_noage": {"kind": "sim", "noage": True},
    "noise_off_sim": {"kind": "sim", "rig_set": NOISE_OFF},
    "noise_off_race": {**RACE, "rig_set": NOISE_OFF},
}


def run(lib, case: dict, seed: int, base: Path, duration: float, controller: str = "backstepping"):
    """One run of ``case``: its single-axis plateaus' errors (%) per axis, rig ticks per commands taken, states."""
    cfg = override(LoopConfig(), [f"controller={controller}"])
    rc = override(RigConfig(), [f"seed={seed}", *case.get("rig_set", [])])
    forces = ForceSchedule.parse(FORCES.format(n=max(1, int((duration - 2.5) // 4))))
    rng = np.random.default_rng(1000 + seed)
    late = case.get("late")
    clock = JitterClock(lambda: late(rng)) if late else VirtualClock()
    if case["kind"] == "sim":
        rig = SimRig(cfg, lib, rc, forces)
        if case.get("noage"):
            sense = rig.sim.sense
            rig.sim.sense = lambda: (lambda v: (v[0], v[1], 0.0, v[3]))(sense())
    else:
        comp, rl = case.get("compute"), case.get("rig_late", lambda r: 0.0)
        rig = LinkRig(cfg, lib, rc, forces, phase=case.get("phase", PHASE_IDEAL),
                      compute=(lambda: comp(rng)) if comp else (lambda: COMPUTE), rig_late=lambda: rl(rng),
                      board=case.get("board", False))
    loop = ControlLoop(lib, cfg, rig, clock, str(base), duration, None)
    loop.run()
    out = {"x": [], "y": []}
    for s in stiffness(str(base)):
        if s["direction"] == s["axis"]:
            out[s["axis"]].append(round(float(s["err_pct"]), 2))
    return out, getattr(rig, "taken", None), loop.state_ticks


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks/rt_gap.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("cases", nargs="?", default=",".join(CASES), help="comma-separated (default: all)")
    ap.add_argument("--seeds", default="0,1", help="rig seeds (default 0,1)")
    ap.add_argument("--duration", type=float, default=60.0, help="s per run (default 60; [10, 3600])")
    ap.add_argument("--controller", default="backstepping")
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "rt_gap")
    a = ap.parse_args(argv)
    names = a.cases.split(",")
    try:
        bad = [n for n in names if n not in CASES]
        if bad:
            raise ValueError(f"unknown case(s) {', '.join(bad)}; known: {', '.join(CASES)}")
        seeds = [int(s) for s in a.seeds.split(",")]
        if not 10.0 <= a.duration <= 3600.0:
            raise ValueError(f"--duration {a.duration:g} s is outside [10, 3600] s")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    logging.disable(logging.WARNING)
    lib = birthsim.load()
    out = a.out / time.strftime("%Y%m%dT%H%M%S")
    out.mkdir(parents=True, exist_ok=False)
    for name in names:
        errs = {"x": [], "y": []}
        for seed in seeds:
            e, taken, states = run(lib, CASES[name], seed, out / f"{name}_seed{seed}", a.duration, a.controller)
            errs["x"] += e["x"]
            errs["y"] += e["y"]
            print(f"  {name} seed {seed}: y median {np.median(e['y']):+.1f}, x median {np.median(e['x']):+.1f} %; "
                  f"rig ticks per commands taken {taken}; states {states}", file=sys.stderr, flush=True)
        (out / f"{name}.json").write_text(json.dumps({"seeds": seeds, "duration": a.duration, **errs}))
        y, x = np.array(errs["y"]), np.array(errs["x"])
        print(f"{name:15s} y {y.mean():+5.2f} +/- {y.std() / np.sqrt(y.size):4.2f}   x {x.mean():+5.2f} +/- "
              f"{x.std() / np.sqrt(x.size):4.2f}   (% of K_set, mean +/- standard error, {y.size} + {x.size} plateaus)",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
