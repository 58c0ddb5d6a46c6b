"""Random admissible points for the numerical comparisons (seeded by the caller's generator).

A point assigns every base symbol of :mod:`.notation`, consistently:

- joints over the whole strokes, |y1| <= l1/2 = 0.1 m, |y2| <= l2/2 = 0.2 m (Table 3), which
  keeps the three arcsin arguments of (2) inside (-1, 1) (checked at every point);
  speeds |v_i| <= 0.5 m/s, accelerations |v_i dot| <= 5 m/s^2, sgn_i = sgn(v_i);
- chamber pressures 1-7 bar absolute; F_pneui and K_pneui from them by (8) and (15);
- references inside the strokes with moderate rates, K_pneud in 500-5000 N/m;
- gains: C3, C4, C7, C8, K_i3, K_i7 around the section-7 values; C1, C2, C5, C6 from a
  feasible request (K_clx, K_cly in 1000-3000 N/m; B_cl 1.05 to 2 times the bound of (64))
  at the reference position, through the derived (67) and the roots of (60), (62) — so
  they satisfy (64);
- x_c, y_c and the Jacobian entries at the joint position (derived from Table 2's chain);
  a Cartesian jet (velocity, acceleration, jerk) of moderate size.
"""
from __future__ import annotations

import functools

import numpy as np
import sympy as sp

from . import derivations as D
from . import notation as n
from .engine import Sample, evaluate
from .paper_forms import FORMS as STATED

T_END = 30.0      # s, time span drawn for t


@functools.lru_cache(maxsize=1)
def _kinematic_exprs():
    Kj, J = D.joint_stiffness_matrix()
    th = D.angles()
    pos = D.end_effector(th[n.th1], n.y2 + n.k2)
    b = D.geometry_bindings()
    m1 = D.bind(n.M * n.r2**2 / (n.d6**2 * sp.cos(n.th5)), b)
    s1 = (n.r4**2 - n.d3**2 - n.d6**2) / (2 * n.d3 * n.d6)
    s3 = (n.r4**2 + n.d3**2 - n.d6**2) / (2 * n.r4 * n.d3)
    s5 = (n.r4**2 + n.d6**2 - n.d3**2) / (2 * n.r4 * n.d6)
    args = [a.xreplace({n.r4: n.y1 + n.k1}) for a in (s1, s3, s5)]
    return {"Kcl1": Kj[0, 0], "Kcl2": Kj[1, 1], "J": J, "pos": pos, "m1": m1, "arcsin": args}


def roots(m, K, B):
    """The two gains of (60)/(62) for inertia m, stiffness K, damping B: C C' = K/m - 1, C + C' = B/m."""
    sq = np.sqrt(np.maximum(B**2 - 4 * m * (K - m), 0.0))
    return (B + sq) / (2 * m), (B - sq) / (2 * m)


def tuning(values: Sample, q1, q2) -> Sample:
    """Joint stiffness (67), inertia m1 and gains (63) at the joint position (q1, q2) for the
    Cartesian stiffness and joint dampings in ``values``; returns the new entries."""
    ex = _kinematic_exprs()
    pv = n.PARAM_VALUES
    pt = {**values, n.y1: q1, n.y2: q2}
    K1, K2 = evaluate(ex["Kcl1"], pt, pv), evaluate(ex["Kcl2"], pt, pv)
    m1 = evaluate(ex["m1"], pt, pv)
    C1, C2 = roots(pv[n.M], K2, values[n.B_cl2])
    C5, C6 = roots(m1, K1, values[n.B_cl1])
    return {n.K_cl1: K1, n.K_cl2: K2, n.C1: C1, n.C2: C2, n.C5: C5, n.C6: C6}


def draw(rng: np.random.Generator, size: int) -> Sample:
    """``size`` admissible points (see the module docstring)."""
    U = lambda lo, hi: rng.uniform(lo, hi, size)
    pv = n.PARAM_VALUES
    s: Sample = {n.y1: U(-pv[n.l1] / 2, pv[n.l1] / 2), n.y2: U(-pv[n.l2] / 2, pv[n.l2] / 2),
                 n.v1: U(-0.5, 0.5), n.v2: U(-0.5, 0.5), n.dv1: U(-5, 5), n.dv2: U(-5, 5)}
    s[n.sgn1], s[n.sgn2] = np.sign(s[n.v1]), np.sign(s[n.v2])
    ex = _kinematic_exprs()
    for a in ex["arcsin"]:
        if np.any(np.abs(evaluate(a, s, pv)) >= 1):
            raise ValueError("a drawn joint position is outside the arcsin domains of (2)")
    for i in (1, 2):
        c = n.CYL[i]
        s[c["P_p"]], s[c["P_n"]] = U(1e5, 7e5), U(1e5, 7e5)
        s[c["F"]] = evaluate(STATED.eq8(i)["F_pneu"], s, pv)
        s[c["K"]] = evaluate(STATED.eq15(i)["K_pneu"], s, pv)
        s[c["q_p"]], s[c["q_n"]] = U(-3e-3, 3e-3), U(-3e-3, 3e-3)
        s[c["q_A"]], s[c["q_T"]] = U(-2e-3, 2e-3), U(-2e-3, 2e-3)
        s[c["K_d"]], s[c["dK_d"]] = U(500, 5000), U(-2000, 2000)
    s[n.y_d1] = U(-0.9 * pv[n.l1] / 2, 0.9 * pv[n.l1] / 2)
    s[n.y_d2] = U(-0.9 * pv[n.l2] / 2, 0.9 * pv[n.l2] / 2)
    for sym, half in ((n.v_d1, 0.3), (n.v_d2, 0.3), (n.a_d1, 3.0), (n.a_d2, 3.0), (n.j_d1, 30.0), (n.j_d2, 30.0)):
        s[sym] = U(-half, half)
    for sym in (n.dF_pneu1, n.dF_pneu2, n.dF_pneu1_star):
        s[sym] = U(-1e4, 1e4)
    s[n.dK_pneu1], s[n.dK_pneu2] = U(-2000, 2000), U(-2000, 2000)
    s[n.z3i], s[n.z7i] = U(-0.5, 0.5), U(-0.5, 0.5)
    for sym in (n.C3, n.C4, n.C7, n.C8):
        s[sym] = U(50, 300)
    s[n.K_i3], s[n.K_i7] = U(500, 3000), U(500, 3000)
    s[n.K_clx], s[n.K_cly] = U(1000, 3000), U(1000, 3000)
    # feasible dampings: 1.05 to 2 times the bound of (64) at the reference position
    s[n.B_cl1], s[n.B_cl2] = np.zeros(size), np.zeros(size)
    t0 = tuning(s, s[n.y_d1], s[n.y_d2])
    m1 = evaluate(ex["m1"], {**s, n.y1: s[n.y_d1], n.y2: s[n.y_d2]}, pv)
    s[n.B_cl1] = 2 * np.sqrt(m1 * (t0[n.K_cl1] - m1)) * U(1.05, 2.0)
    s[n.B_cl2] = 2 * np.sqrt(pv[n.M] * (t0[n.K_cl2] - pv[n.M])) * U(1.05, 2.0)
    s.update(tuning(s, s[n.y_d1], s[n.y_d2]))
    s[n.x_c], s[n.y_c] = (evaluate(e, s, pv) for e in ex["pos"])
    J = ex["J"]
    for sym, (a, b) in ((n.J11, (0, 0)), (n.J12, (0, 1)), (n.J21, (1, 0)), (n.J22, (1, 1))):
        s[sym] = evaluate(J[a, b], s, pv)
    for sym, half in ((n.vx_c, 0.2), (n.vy_c, 0.2), (n.ax_c, 2.0), (n.ay_c, 2.0), (n.jx_c, 20.0), (n.jy_c, 20.0)):
        s[sym] = U(-half, half)
    s[n.t] = U(0, T_END)
    return s


def straddle_feasibility(values: Sample, rng: np.random.Generator) -> Sample:
    """Stiffness and damping requests on both sides of the bounds of (64) (for its check).

    K_cl/m log-uniform in [0.5, 1000] (so a few points have K_cl < m), B_cl between 0.5 and
    1.5 times 2 sqrt(m |K_cl - m|); m is M for cylinder 2 and m1 at the joint position for
    cylinder 1.
    """
    size = len(values[n.y1])
    pv = n.PARAM_VALUES
    out = dict(values)
    m1 = evaluate(_kinematic_exprs()["m1"], values, pv)
    for K, B, m in ((n.K_cl1, n.B_cl1, m1), (n.K_cl2, n.B_cl2, np.full(size, pv[n.M]))):
        out[K] = m * np.exp(rng.uniform(np.log(0.5), np.log(1000.0), size))
        out[B] = 2 * np.sqrt(m * np.abs(out[K] - m)) * rng.uniform(0.5, 1.5, size)
    return out
