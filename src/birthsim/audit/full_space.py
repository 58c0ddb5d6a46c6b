"""Sample points for the full-model design's checks: a point of :func:`.space.draw` completed.

:func:`full_point` (a check's ``resample``) adds, drawn after the paper's symbols from the check's
seeded generator (the paper's symbols keep the values :func:`.space.draw` gives them):

- a symmetric positive definite K_cart: the off-diagonal K_clxy = s sqrt(K_clx K_cly), |s| <= 0.5;
- an external Cartesian force |F_cx|, |F_cy| <= 50 N (the disturbance of section 7.2);
- the force-loop integral gain K_iF in 500-6000 1/s^2 (the product's default is 3000) and the
  named rates dF*_1, dF*_2 in +-1e4 N/s (as the paper's dF_pneu1_star);

and computes, so that every quantity is the one the product would see at that state:

- the mechanism at (q, qdot): pos, J, dJ/dt, C, G (:func:`.full_derivations.mechanism`);
- the Cartesian reference from the joint reference, as the product forms it: p_d = fkm(q_d),
  pdot_d = J(q_d) v_d, pddot_d = J(q_d) a_d + dJ/dt(q_d, v_d) v_d;
- B_cart = J(q_d)^-T diag(B_cl1, B_cl2) J(q_d)^-1 (the design's damping schedule).

The error coordinates e, de, z_F, z_K of the Lyapunov check (:func:`.full_derivations.error_coordinates`)
are independent variables of its identities (the change of coordinates is invertible; the state
variables it replaces do not occur there), so they are drawn, not computed from the state: at sizes
where the terms of (b) -- de^T B_cart de (B_cart of a few hundred N s/m), z_F^T C_F z_F, z_K^T C_K z_K
(C of 50-300 1/s) -- and the cross term M de^T G_F z_F of step 3 (M G_F = J^-T, of order 1) are all
visible: |e| <= 2 cm, |de| <= 0.1 m/s, |z_F| <= 0.2 N, |z_K| <= 0.2 N/m.  The cross term is the
smallest: at most |J^-T| / (2 sqrt(B C)) of the dissipation it sits between (a few 1e-3 at these
gains, whatever the sizes), and dropping it still changes dV/dt by about 2e-2 of its size at the
worst of the default 400 points -- above the engine's counterexample threshold (1e-3), so the
symbolic method shows the disagreement without the (slower) exact test.

:func:`product_point` is the same with K_clxy = 0 (the product's schedule is diag(K_clx, K_cly)) and
with the rates dF*/dt needs: dJ/dq, d(dJ/dt)/dq qdot, dC/dq qdot, dC/dqdot, dG/dq qdot at (q, qdot)
(:func:`.full_derivations.mechanism_rate_symbols`), the jerk of the Cartesian reference
d/dt pddot_d (through j_d) and dB_cart/dt = d/dt (J(q_d)^-T diag(B_cl) J(q_d)^-1) along v_d; there
the named rates dF*_1, dF*_2 are the derived dF*/dt (:func:`.full_derivations.virtual_force_rate`),
so that the real controls are those of the product's state.
"""
from __future__ import annotations

import functools

import numpy as np
import sympy as sp

from . import derivations as D
from . import full_derivations as FD
from . import full_notation as f
from . import notation as n
from .engine import Sample, evaluate
from .full_claims import CLAIMS

PARAM_VALUES = {**n.PARAM_VALUES, **f.PARAM_VALUES}
F_CART_MAX = 50.0        # N, the disturbance of section 7.2 (NOTES 5)
K_OFFDIAG = 0.5          # |K_clxy| <= K_OFFDIAG sqrt(K_clx K_cly): K_cart stays positive definite
K_IF_RANGE = (500.0, 6000.0)
DFS_MAX = 1e4            # N/s, as the paper's dF_pneu1_star in space.draw
ERROR_HALF_RANGES = {"e": 0.02, "de": 0.1, "z_F": 0.2, "z_K": 0.2}     # m, m/s, N, N/m (module docstring)

_AT_REF = {n.y1: n.y_d1, n.y2: n.y_d2, n.v1: n.v_d1, n.v2: n.v_d2}


@functools.lru_cache(maxsize=1)
def _exprs() -> dict:
    """The expressions a point is completed with, the parameters substituted once (they are evaluated at
    every check's points; ``evaluate`` then finds them in its cache)."""
    m = FD.mechanism()
    J_d, dJ_d = m["J"].xreplace(_AT_REF), m["dJ"].xreplace(_AT_REF)
    v_d, a_d = sp.Matrix([n.v_d1, n.v_d2]), sp.Matrix([n.a_d1, n.a_d2])
    pddot_d = J_d * a_d + dJ_d * v_d
    ref_rates = {n.y_d1: n.v_d1, n.y_d2: n.v_d2, n.v_d1: n.a_d1, n.v_d2: n.a_d2, n.a_d1: n.j_d1, n.a_d2: n.j_d2}
    ex = {"mech": FD.mechanism_symbols(), "p_d": m["pos"].xreplace(_AT_REF), "pdot_d": J_d * v_d,
          "pddot_d": pddot_d, "J_d": J_d, "dJ_d": dJ_d, "rates": FD.mechanism_rate_symbols(),
          "jerk_d": pddot_d.applyfunc(lambda x: D.ddt(x, ref_rates)), "dF*": FD.virtual_force_rate(CLAIMS)}
    sub = lambda e: e.xreplace(PARAM_VALUES)
    return {k: ({s_: sub(e) for s_, e in v.items()} if isinstance(v, dict) else v.applyfunc(sub))
            for k, v in ex.items()}


def _matrices(ex: sp.Matrix, s: Sample, pv: dict) -> np.ndarray:
    """A 2x2 expression at every point: (size, 2, 2)."""
    return np.stack([np.stack([evaluate(ex[a, b], s, pv) for b in (0, 1)], -1) for a in (0, 1)], -2)


def full_point(values: Sample, rng: np.random.Generator, diagonal: bool = False, rates: bool = False) -> Sample:
    """The point completed for the full design (see the module docstring)."""
    size = len(values[n.y1])
    pv = PARAM_VALUES
    s = dict(values)
    U = lambda lo, hi: rng.uniform(lo, hi, size)
    s[f.K_clxy] = U(-K_OFFDIAG, K_OFFDIAG) * np.sqrt(s[n.K_clx] * s[n.K_cly])
    s[f.F_cx], s[f.F_cy] = U(-F_CART_MAX, F_CART_MAX), U(-F_CART_MAX, F_CART_MAX)
    s[f.K_iF] = U(*K_IF_RANGE)
    s[f.dFs1], s[f.dFs2] = U(-DFS_MAX, DFS_MAX), U(-DFS_MAX, DFS_MAX)
    for name, syms in (("e", (f.e_x, f.e_y)), ("de", (f.de_x, f.de_y)), ("z_F", (f.zF1, f.zF2)),
                       ("z_K", (f.zK1, f.zK2))):
        for sym in syms:
            s[sym] = U(-ERROR_HALF_RANGES[name], ERROR_HALF_RANGES[name])
    if diagonal:
        s[f.K_clxy] = np.zeros(size)
    ex = _exprs()
    for sym, e in ex["mech"].items():
        s[sym] = evaluate(e, s, pv)
    for syms, key in (((f.x_d, f.y_d), "p_d"), ((f.vx_d, f.vy_d), "pdot_d"), ((f.ax_d, f.ay_d), "pddot_d")):
        for j, sym in enumerate(syms):
            s[sym] = evaluate(ex[key][j], s, pv)
    Jinv = np.linalg.inv(_matrices(ex["J_d"], s, pv))                   # (size, 2, 2)
    Bj = np.zeros((size, 2, 2))
    Bj[:, 0, 0], Bj[:, 1, 1] = s[n.B_cl1], s[n.B_cl2]
    T = lambda A: np.transpose(A, (0, 2, 1))
    B = T(Jinv) @ Bj @ Jinv
    s[f.B_xx], s[f.B_xy], s[f.B_yy] = B[:, 0, 0], B[:, 0, 1], B[:, 1, 1]
    if rates:
        for sym, e in ex["rates"].items():
            s[sym] = evaluate(e, s, pv)
        s[f.jx_d], s[f.jy_d] = (evaluate(ex["jerk_d"][j], s, pv) for j in (0, 1))
        dJinv = -Jinv @ _matrices(ex["dJ_d"], s, pv) @ Jinv                # d(J^-1)/dt = -J^-1 dJ/dt J^-1
        dB = T(dJinv) @ Bj @ Jinv + T(Jinv) @ Bj @ dJinv
        s[f.dB_xx], s[f.dB_xy], s[f.dB_yy] = dB[:, 0, 0], dB[:, 0, 1], dB[:, 1, 1]
        s[f.dFs1], s[f.dFs2] = (evaluate(ex["dF*"][j], s, pv) for j in (0, 1))
    return s


def product_point(values: Sample, rng: np.random.Generator) -> Sample:
    """:func:`full_point` at the product's schedule (K_cart diagonal), with the rates dF*/dt needs."""
    return full_point(values, rng, diagonal=True, rates=True)
