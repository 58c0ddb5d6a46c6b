"""``python -m birthsim.audit.lyapunov_run``: the full-model design's V along the implemented loop.

What the verifier proves (``full.lyapunov``, ``models/backstepping_full.py`` (b)) is a statement
about the nominal control model: along ``models/control_model_full.py`` closed by the laws, with
the Coulomb direction ``sgn`` held constant and the controls applied continuously, dV/dt =
-de^T B_cart de - z_F^T C_F z_F - z_K^T C_K z_K <= 0.  The implemented loop differs in three ways:

- the plant is not the control model (heat exchange and gamma = 1.4 against a polytropic k at
  constant T; the valves' flows; the end stops);
- the controller re-evaluates sgn = tanh(v / ctl_v_sgn) at every period, which moves F*, hence
  z_F and V, by a step the held-sign derivative does not see;
- the controls are held over each 1 ms period (zero-order hold), not continuous.

This measures V of the laws (``models/backstepping_full.py`` lyapunov, the same expression the
product's ``full_laws`` returns) at every control period of a simulated run, from what the
controller saw (the logged ``meas``, its integrators ``xi``, the run's reference and schedule),
and counts the periods over which V increased: ``V[k+1] > V[k]``.  It splits each increase into
the part with the sign held at its value of period k and the part of the sign's re-evaluation
(V[k+1] with sgn[k+1] against V[k+1] with sgn[k]), and gives the nominal rate (b) at the same
samples (never positive).

    python -m birthsim.audit.lyapunov_run                      # tracking (7.1) and disturbance (7.2)
    python -m birthsim.audit.lyapunov_run --scenario tracking --set ctl_params.ctl_full_Ki=1500

Needs the compiled library for the runs (``make codegen``).  Convergence along the nominal model
is LaSalle's (V is negative semi-definite in e and xi); tracking a moving reference makes the
closed loop time-varying, which LaSalle's invariance principle does not cover (Barbalat's lemma
gives de, z_F, z_K -> 0 on the nominal model; nothing here is a statement about the plant).
"""
from __future__ import annotations

import argparse
import functools
import sys

import numpy as np

SCENARIOS = ("tracking", "disturbance")
CONTROLLER = "backstepping_full"


@functools.lru_cache(maxsize=1)
def _function():
    """CasADi (meas, ref, sched, xi, sgn, p) -> (V, V_dot_claimed, sgn_measured) of the full-model laws."""
    import casadi as ca

    from birthsim_models import backstepping_full as bsf, control_model_full as cmf, layout
    from birthsim_models._sym import ParamView, p_sym

    p = p_sym()
    P = ParamView(p)
    meas = ca.SX.sym("meas", layout.MEAS.size)
    ref, sched = ca.SX.sym("ref", layout.REF.size), ca.SX.sym("sched", layout.SCHED.size)
    xi, sgn = ca.SX.sym("xi", layout.XI.size), ca.SX.sym("sgn", 2)
    X, U = ca.SX.sym("X", layout.CMF_STATE.size), ca.SX.sym("U", layout.CM_INPUT.size)
    d = bsf.derive(X, U, ref, sched, xi, sgn, P)
    laws = ca.Function("V_of_X", [X, ref, sched, xi, sgn, p], [bsf.lyapunov(d, P), bsf.lyapunov_rate_claimed(d)])
    Xm = cmf.state_from_measurements(meas, P)
    V, Vd = laws(Xm, ref, sched, xi, sgn, p)
    return ca.Function("V_along_run", [meas, ref, sched, xi, sgn, p], [V, Vd, cmf.coulomb_direction(Xm, P)],
                       ["meas", "ref", "sched", "xi", "sgn", "p"], ["V", "V_dot_claimed", "sgn_measured"])


def along(res) -> dict:
    """V at every control period of a run ``res`` (:class:`birthsim.sim.Result` of the full-model controller) and
    the counts of the module docstring."""
    f = _function()
    n = res.n
    meas, xi = res.cols("meas"), res.cols("xi")
    ref, sched = res.inputs.ref[:n], res.inputs.sched[:n]
    p = res.scenario.p_ctl()
    fm = f.map(n)
    _, _, sgn = (np.asarray(a) for a in fm(meas.T, ref.T, sched.T, xi.T, np.zeros((2, n)), np.tile(p, (n, 1)).T))
    V, Vd, _ = (np.asarray(a).ravel() for a in fm(meas.T, ref.T, sched.T, xi.T, sgn, np.tile(p, (n, 1)).T))
    # V[k+1] with the sign of period k: the change with the sign held
    V_held = np.asarray(f.map(n - 1)(meas[1:].T, ref[1:].T, sched[1:].T, xi[1:].T, sgn[:, :-1],
                                     np.tile(p, (n - 1, 1)).T)[0]).ravel()
    dV = np.diff(V)
    held, sign = V_held - V[:-1], V[1:] - V_held
    up = dV > 0
    return {"samples": int(dV.size), "increasing": int(up.sum()), "share_increasing": float(up.mean()),
            "share_increasing_sign_held": float((held > 0).mean()),
            "share_sign_part_positive_where_increasing": float((sign[up] > 0).mean()) if up.any() else 0.0,
            "nominal_rate_max": float(Vd.max()), "V_max": float(V.max()), "V_end": float(V[-1]),
            "dt_control": float(res.scenario.dt_control)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", action="append", help="scenario name or path (repeatable; default: "
                    + " and ".join(SCENARIOS) + ")")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override")
    a = ap.parse_args(argv)
    import birthsim
    from birthsim import scenario, sim
    from birthsim.errors import DivergenceError, InfeasibleGainsError, ScenarioError

    lib = birthsim.load()
    if not lib.generated:
        print("lyapunov_run: needs the compiled library (make codegen)", file=sys.stderr)
        return 2
    for name in a.scenario or SCENARIOS:
        try:
            sc = scenario.load(name, a.set)
            r = sim.simulate(lib, sc, CONTROLLER, progress=False)
        except (ScenarioError, InfeasibleGainsError, DivergenceError) as exc:
            print(f"lyapunov_run: {exc}", file=sys.stderr)
            return 2
        m = along(r)
        print(f"{sc.name} / {CONTROLLER} ({m['samples']} periods of {1e3 * m['dt_control']:g} ms): V increased over "
              f"{100 * m['share_increasing']:.1f} % of them ({100 * m['share_increasing_sign_held']:.1f} % with the "
              f"sign held; where it increased, the sign's re-evaluation added to it in "
              f"{100 * m['share_sign_part_positive_where_increasing']:.1f} %); the nominal rate (b) at the same "
              f"samples is at most {m['nominal_rate_max']:.3g} (never positive); V at most {m['V_max']:.4g}, at "
              f"the end {m['V_end']:.4g}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
