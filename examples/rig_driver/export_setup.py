"""Write the worked example's setup file (docs/deploy.md, "Putting the controller on a rig").

What the tick needs on any rig, packed exactly as ``python -m birthsim.loop --engine c`` packs it for
``birthsim-rt`` (``rt/engine_c.py``: ``tick_cfg`` from the loop's settings, the estimator's ``sense``
vector, the controller's parameters and valve map), then the simulated board's world: the rig's settings
(``rt/config.py RigConfig``: sensors, rate, command timeout, seed), the plant's parameters and valve map,
its initial state (``rt/rigsim.py SimulatedRig``) and the external force per board tick
(``rigsim.ForceSchedule``, held over each tick at its mid-interval value).

    python examples/rig_driver/export_setup.py OUT [--set KEY=VALUE ...] [--forces SPEC] [--duration S]
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

SETUP_VERSION = 1.0              # main.c SETUP_VERSION: the layout of the file


def setup_array(cfg, rig_cfg, forces, duration: float, lib, p) -> np.ndarray:
    """The setup file's values (main.c's header comment), float64."""
    from birthsim import sensing
    from birthsim.rt.rigsim import SimulatedRig
    from birthsim.rt.tick import pack_cfg

    tick_cfg = pack_cfg(cfg, lib)
    sense = sensing.pack(sensing.PressureSensor(), sensing.Tracker(), cfg.estimator)
    vmap = np.asarray(lib.driver.valve_map("map_ctl", None), float)
    sim = SimulatedRig(lib, rig_cfg, forces, p)                  # the plant's initial state and sensors
    rig_sense = sim.sensors.cfg
    map_plant = np.asarray(sim.sensors.valve_map, float)
    n_force = int(np.ceil(duration / rig_cfg.period)) + 1
    force = np.zeros((n_force, 2))
    t = 0.0
    for i in range(n_force):               # the rig's clock as SimulatedRig.advance keeps it: a sum of periods
        force[i] = forces(t + 0.5 * rig_cfg.period)
        t += rig_cfg.period
    head = [SETUP_VERSION, tick_cfg.size, sense.size, p.size, vmap.size, rig_sense.size, map_plant.size,
            sim.x.size, rig_cfg.period, rig_cfg.n_sub, rig_cfg.plant_step, rig_cfg.command_timeout,
            float(rig_cfg.seed), n_force]
    return np.concatenate([np.array(head, float), tick_cfg, sense, p, vmap, rig_sense, map_plant, sim.x,
                           force.ravel()])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="loop setting override, as python -m birthsim.loop --set (e.g. K_clx=1500)")
    ap.add_argument("--rig-set", action="append", default=[], metavar="KEY=VALUE",
                    help="simulated rig setting override (RigConfig), as python -m birthsim.rig")
    ap.add_argument("--forces", default="none", help="external force schedule (rigsim.ForceSchedule)")
    ap.add_argument("--duration", type=float, default=10.0, help="s of force table (the longest run)")
    a = ap.parse_args(argv)
    import birthsim
    from birthsim.feasibility import check as check_gains
    from birthsim.rt.config import LoopConfig, RigConfig, check_forces, check_loop, override
    from birthsim.rt.rigsim import ForceSchedule
    from birthsim.workspace import check_cartesian
    from birthsim_models import layout as L
    from birthsim_models import params

    try:
        cfg = override(LoopConfig(), a.set)
        check_loop(cfg)
        rig_cfg = override(RigConfig(), a.rig_set, "--rig-set")
        forces = ForceSchedule.parse(a.forces)
        check_forces(forces)
        if not (0.0 < a.duration <= 3600.0):
            raise ValueError(f"--duration {a.duration!r} s must be in (0, 3600]")
        lib = birthsim.load()
        p = params.defaults()
        # the starting request must be feasible, as for python -m birthsim.loop
        q = check_cartesian(lib, np.array([cfg.x_cd, cfg.y_cd]), p, what="reference")
        check_gains(lib, q, L.SCHED.pack({n: getattr(cfg, n) for n in L.SCHED.names}), p, what="schedule",
                    controller=cfg.controller)
        v = setup_array(cfg, rig_cfg, forces, a.duration, lib, p)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    v.astype("<f8").tofile(a.out)
    print(f"{a.out}: {v.size} values (controller {cfg.controller}, K_clx {cfg.K_clx:g} N/m, K_cly {cfg.K_cly:g} N/m, "
          f"reference ({cfg.x_cd:g}, {cfg.y_cd:g}) m, forces {a.forces!r})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
