"""How much of the rendered-stiffness error under rig sensing the tracker's static-accuracy field must cause.

    python benchmarks/tracker_field_bias.py [--controller backstepping_full] [--seeds 1,2,3,4,5] [--set KEY=VALUE ...]

The disturbance scenario (7.2) under rig sensing (``sensors.mode = "rig"``, the datasheet
models of ``src/birthsim/sensing.py``), per settled single-axis plateau.  A controller that
renders K on the tracker's pose holds the *measured* deflection at F / K; the true one is
then F / K - e_a(p), e_a the field's error along the loaded axis at the loaded pose p (the
field is a function of the position, ``RigSensors.field``, the same seed and settings give
the same field).  Table 4's eq. (B.1) from the reference then reads

    err = (F / K) / (F / K - e_a(p)) - 1,

which this prints beside the measured error (``metrics.stiffness``, ``err_<axis>_pct``)
and their difference, the part the field does not explain (the pressure sensors, the
noise, the controller's own error with the exact state).
"""
from __future__ import annotations

import argparse

import numpy as np

import birthsim
from birthsim import metrics, scenario, sensing, sim
from birthsim_models import layout as L


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default="backstepping_full")
    ap.add_argument("--seeds", default="1,2,3,4,5")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override")
    a = ap.parse_args(argv)
    lib = birthsim.load()
    rows = []
    for seed in (int(s) for s in a.seeds.split(",")):
        sc = scenario.load("disturbance", ['sensors.mode="rig"', f"seed={seed}", *a.set])
        r = sim.simulate(lib, sc, a.controller, progress=False)
        x0 = np.ascontiguousarray(r.log[0, :L.STATE.size])                 # the run's first state (layout log: x first)
        rig = sensing.RigSensors(lib, sensing.pack_sensors(sc.sensors), sc.seed, sc.p_plant(), x0)
        for e in metrics.stiffness(r):
            if e["direction"] == "xy" or not e["settled"]:
                continue
            ax = e["direction"]
            i = "xy".index(ax)
            w = (r.t >= e["t_start"]) & (r.t < e["t_end"])
            err = float(rig.field(r.pos[w].mean(0))[i])          # the field at the loaded pose (true positions)
            d_req = e[f"F_{ax}"] / e[f"K_set_{ax}"]
            pred = 100.0 * (d_req / (d_req - err) - 1.0)
            rows.append((seed, ax, e[f"K_set_{ax}"], e[f"err_{ax}_pct"], pred, 1e3 * err, 1e3 * d_req))
    print(f"{a.controller}, disturbance (7.2), rig sensing {' '.join(a.set)}")
    print("seed axis  K N/m  measured %  field-predicted %  difference   e(p) mm   F/K mm")
    for s, ax, K, m, p, e, d in rows:
        print(f"{s:4d}  {ax:>3}  {K:5.0f}   {m:+8.2f}      {p:+8.2f}        {m - p:+7.2f}    {e:+6.3f}  {d:+7.2f}")
    m = np.array([r[3] for r in rows])
    p = np.array([r[4] for r in rows])
    e = np.array([r[5] for r in rows])
    dm = m - p
    print(f"measured: bias {m.mean():+.2f} %, worst {np.abs(m).max():.2f} %;  field-predicted: bias {p.mean():+.2f} %, "
          f"worst {np.abs(p).max():.2f} %;  difference: mean {dm.mean():+.2f}, rms {np.sqrt(np.mean(dm ** 2)):.2f}, "
          f"worst {np.abs(dm).max():.2f} %;  e(p) rms {np.sqrt(np.mean(e ** 2)):.3f} mm over {len(rows)} plateaus")


if __name__ == "__main__":
    main()
