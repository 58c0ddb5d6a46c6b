"""``python -m birthsim.loads``: the static loads of a scenario, predicted before a run and, with --simulate,
against the run (:func:`birthsim.feasibility.check_load`; docs/scenarios.md, the load check).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from birthsim_models import controller_table

from .errors import InfeasibleGainsError
from .feasibility import CHAMBERS, predict_load, pressure_bounds


SIM_WINDOW_S = 0.1    # s: --simulate averages each plateau's last 0.1 s (100 control periods), its rest   [own]


def main(argv=None) -> int:
    """``python -m birthsim.loads``: a scenario's static loads, predicted (and with --simulate, simulated).

    Per controller and load point of the scenario (:func:`birthsim.sim.load_points`): the force, the loaded
    pose, the chamber pressures (kPa) and the verdict; with ``--simulate`` the simulated chamber pressures
    over the last SIM_WINDOW_S of each plateau and their difference from the prediction.
    """
    from . import load, scenario, signals, sim
    from .errors import DivergenceError, ScenarioError
    from .loader import StaleLibraryError

    ap = argparse.ArgumentParser(prog="python -m birthsim.loads", description=main.__doc__)
    ap.add_argument("--scenario", default="disturbance", help="scenario name or file (default: %(default)s)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override")
    ap.add_argument("--controller", choices=(*controller_table.NAMES, "all"), default="all")
    ap.add_argument("--simulate", action="store_true", help="also simulate and compare each plateau's pressures")
    args = ap.parse_args(argv)
    try:
        sc = scenario.load(args.scenario, [*args.set, "load.check=warn"])
        lib = load()
        p = sc.p_ctl()
        n = sc.n_periods
        t = np.arange(n) * sc.dt_control
        jet = signals.cartesian_jet(sc, t)
        q_d = lib.ikm.batch(pos=jet[:, :, 0], p=p)
        sched = signals.schedule(sc, t)
        K_pneud, _ = signals.kpneu_reference(sc, t)
        F, plateaus = signals.force(sc, t)
        pts = sim.load_points(sc, t, q_d, sched, K_pneud, F, plateaus)
        lo, hi, _, _ = pressure_bounds(lib, p, sc.load.margin, sc.valve_map("controller"), sc.load.margin_atm)
        for ctl in controller_table.select(args.controller):
            res = None
            if args.simulate:
                try:
                    res = sim.simulate(lib, sc, ctl, progress=False)
                except DivergenceError as exc:
                    res = exc.log
            print(f"\n{ctl}: pressure bounds [{lo / 1e3:.1f}, {hi / 1e3:.1f}] kPa ({', '.join(CHAMBERS)}, kPa)")
            for k, Fk in pts:
                (pr,) = predict_load(lib, q_d[k], sched[k], K_pneud[k], Fk, p, ctl, (lo, hi))
                line = f"  t = {t[k]:7.3f} s  F = ({Fk[0]:7.2f}, {Fk[1]:7.2f}) N  "
                if pr.P is None:
                    print(line + "; ".join(pr.problems))
                    continue
                line += (f"y = ({pr.q[0]:+.4f}, {pr.q[1]:+.4f}) m  predicted "
                         + " ".join(f"{v / 1e3:6.1f}" for v in pr.P)
                         + ("  ok" if pr.ok else "  INFEASIBLE: " + "; ".join(pr.problems)))
                if res is not None and k < res.n:
                    w = np.flatnonzero((t[: res.n] > t[k] - SIM_WINDOW_S) & (t[: res.n] <= t[k]))
                    Ps = res.state("P")[w].mean(axis=0)
                    line += "  simulated " + " ".join(f"{v / 1e3:6.1f}" for v in Ps) + "  difference " + " ".join(
                        f"{(a - b) / 1e3:+5.2f}" for a, b in zip(Ps, pr.P, strict=True))
                print(line)
    except (ScenarioError, InfeasibleGainsError, StaleLibraryError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
