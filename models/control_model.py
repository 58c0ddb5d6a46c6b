"""The control model of section 4: eqs. (13)-(21).

Assumptions of section 4: polytropic chambers of constant temperature T without heat
exchange and without dead volume (13); the A-T transform (14); F_pneu and K_pneu as
states (15, 16); the reduced mechanics (17, 18); no external force.  The result is the
strict-feedback form (21) with

    X = (x1..x8) = (y2, v2, F_pneu2, K_pneu2, y1, v1, F_pneu1, K_pneu1)
    U = (u1..u4) = (q_mA2, q_mT2, q_mA1, q_mT1)                    (eqs. 19, 20)

The pneumatic part of (16) is *derived* here from (13)-(15) by the chain rule (the
pressures are recovered from (F_pneu, K_pneu), which is a linear map); the paper's
printed (16) is checked against it by the verifier.  The mechanics is eq. (18) as
printed: the paper states it as a modelling simplification, not as a derivation.
"""
from __future__ import annotations

import functools

import casadi as ca
import sympy as sp

from . import dynamics
from . import kinematics as kin
from . import layout
from ._sym import ParamView, smooth_sign

_X = layout.CM_STATE
_M = layout.MEAS


def chamber_lengths(y, l, dead=None):
    """L_pi(y_i) = l_i/2 + y_i and L_ni(y_i) = l_i/2 - y_i (below eq. 13).

    ``dead`` = (a_p, a_n), the dead lengths V0_p/S_p, V0_n/S_n of the full-model
    controller (:mod:`control_model_full`), adds them: the effective lengths of chambers
    with dead volumes.  None (the paper's control model): no dead volume.
    """
    if dead is None:
        return l / 2 + y, l / 2 - y
    return l / 2 + y + dead[0], l / 2 - y + dead[1]


def at_transform(y, q_p, q_n, l, dead=None):
    """A-T transform, eq. (14): chamber flows -> (q_mA, q_mT) (on the effective lengths with ``dead``)."""
    Lp, Ln = chamber_lengths(y, l, dead)
    return l / 2 * (q_p / Lp - q_n / Ln), l / 2 * (q_p / Lp + q_n / Ln)


def at_inverse(y, q_A, q_T, l, dead=None):
    """Inverse of eq. (14): (q_mA, q_mT) -> chamber flows (q_mp, q_mn)."""
    Lp, Ln = chamber_lengths(y, l, dead)
    return Lp * (q_A + q_T) / l, Ln * (q_T - q_A) / l


def f_pneu(P_p, P_n, S_p, S_n):
    """F_pneu_i = P_pi S_pi - P_ni S_ni, eq. (8)."""
    return P_p * S_p - P_n * S_n


def k_pneu(y, P_p, P_n, S_p, S_n, l, k, dead=None):
    """K_pneu_i = k (P_pi S_pi / L_pi + P_ni S_ni / L_ni), eq. (15)."""
    Lp, Ln = chamber_lengths(y, l, dead)
    return k * (P_p * S_p / Lp + P_n * S_n / Ln)


def pressures_from_FK(y, F, K, S_p, S_n, l, k, dead=None):
    """The chamber pressures that give (F_pneu, K_pneu): eqs. (8), (15) solved for (P_p, P_n)."""
    Lp, Ln = chamber_lengths(y, l, dead)
    # F = S_p P_p - S_n P_n ;  K / k = S_p P_p / Lp + S_n P_n / Ln
    det = S_p * S_n * (1 / Ln + 1 / Lp)
    P_p = (F * S_n / Ln + S_n * K / k) / det
    P_n = (S_p * K / k - F * S_p / Lp) / det
    return P_p, P_n


def polytropic_rates(y, v, P_p, P_n, q_p, q_n, S_p, S_n, l, k, rT, dead=None):
    """dP_p/dt, dP_n/dt of eq. (13)."""
    Lp, Ln = chamber_lengths(y, l, dead)
    return (k / (S_p * Lp) * (rT * q_p - P_p * S_p * v),
            k / (S_n * Ln) * (rT * q_n + P_n * S_n * v))


@functools.lru_cache(maxsize=2)
def _pneumatic_rates_exact(with_dead: bool = False):
    """dF/dt, dK/dt derived with SymPy from (8), (13)-(15) and the inverse of (14), simplified.

    Exact algebra matters here: the dependence of dF/dt on q_mT cancels only after
    simplification, and the backstepping derivation relies on that structure (21).
    Returns a function of (y, v, F, K, q_A, q_T, S_p, S_n, l, k, rT) usable on CasADi SX,
    and with ``with_dead`` of (..., a_p, a_n), the dead lengths of :func:`chamber_lengths`.
    """
    y, v, F, K, qA, qT, Sp, Sn, l, k, rT = sp.symbols("y v F K q_A q_T S_p S_n l k rT", real=True)
    extra = sp.symbols("a_p a_n", real=True) if with_dead else ()
    dead = extra or None
    P_p, P_n = pressures_from_FK(y, F, K, Sp, Sn, l, k, dead)
    q_p, q_n = at_inverse(y, qA, qT, l, dead)
    dPp, dPn = polytropic_rates(y, v, P_p, P_n, q_p, q_n, Sp, Sn, l, k, rT, dead)
    yy, pp, nn = sp.symbols("yy pp nn", real=True)
    Kfun = k_pneu(yy, pp, nn, Sp, Sn, l, k, dead)
    at = {yy: y, pp: P_p, nn: P_n}
    dF = sp.simplify(Sp * dPp - Sn * dPn)
    dK = sp.simplify((sp.diff(Kfun, yy) * v + sp.diff(Kfun, pp) * dPp + sp.diff(Kfun, nn) * dPn).subs(at))
    return sp.lambdify((y, v, F, K, qA, qT, Sp, Sn, l, k, rT, *extra), (dF, dK), modules=[{}])


def pneumatic_FK_rates(y, v, F, K, q_A, q_T, S_p, S_n, l, k, rT, dead=None):
    """dF_pneu/dt and dK_pneu/dt: eq. (16), derived.

    Chain rule of (8) and (15) along (13), with the flows from the inverse A-T transform
    and the pressures recovered from (F, K); simplified exactly (SymPy) to
    dF/dt = 2 k r T q_mA / l - K v and a dK/dt affine in (q_mA, q_mT).  With ``dead``
    (the dead lengths of :func:`chamber_lengths`) the same derivation on the effective
    lengths.
    """
    if dead is None:
        return _pneumatic_rates_exact()(y, v, F, K, q_A, q_T, S_p, S_n, l, k, rT)
    return _pneumatic_rates_exact(True)(y, v, F, K, q_A, q_T, S_p, S_n, l, k, rT, *dead)


def coulomb_direction(X, P: ParamView):
    """(sgn v1, sgn v2) of the friction model, smoothed: tanh(v_i / ctl_v_sgn)."""
    return ca.vertcat(smooth_sign(X[_X["v1"]], P.ctl_v_sgn), smooth_sign(X[_X["v2"]], P.ctl_v_sgn))


def inertia_cyl1(q, P: ParamView):
    """m1 = M (y2 + k2)^2 / (d6^2 cos theta5): the cylinder-1 inertia M11 of eq. (18).

    Also the factor of the tuning equations (60), (62)-(64).
    """
    _, c5 = kin.cos_terms(q, P)
    return P.M * (q[1] + P.k2) ** 2 / (P.d6**2 * c5)


def reduced_mechanics(X, P: ParamView, sgn=None):
    """dv2/dt and dv1/dt of the control model: eq. (5) with the M, C, G of eq. (18), F_e = 0.

    Eq. (18): M11 = M r2^2 / (d6^2 cos th5), M22 = M, C1 = 2 M r2 r2dot r4dot / (d6^2 cos th5),
    C2 = 0, G1 = -M g r2 sin th1 / (d6 cos th5), G2 = 0; sin theta1 and cos theta5 from
    eqs. (2), (7), algebraic (:func:`kinematics.theta1_sin_cos`; exact in y1).  Friction as in
    eq. (9); ``sgn`` = (sgn v1, sgn v2), by default :func:`coulomb_direction`.  The controllers
    pass it as a separate signal so that its time derivative is taken as zero (see
    :mod:`backstepping`).
    """
    if sgn is None:
        sgn = coulomb_direction(X, P)
    y2, v2, F2, y1, v1, F1 = (X[_X[n]] for n in ("y2", "v2", "F_pneu2", "y1", "v1", "F_pneu1"))
    q = ca.vertcat(y1, y2)
    r2 = y2 + P.k2
    sin1, _ = kin.theta1_sin_cos(q, P)          # sin theta1 of eq. (2), algebraic
    _, c5 = kin.cos_terms(q, P)
    Fext1, Fext2 = dynamics.rod_atmosphere_forces(P)
    Ff1, Ff2 = dynamics.friction_forces((v1, v2), sgn, P)
    M11 = inertia_cyl1(q, P)
    C1 = 2 * P.M * r2 * v2 * v1 / (P.d6**2 * c5)
    G1 = -P.M * P.g * r2 * sin1 / (P.d6 * c5)
    dv1 = (F1 - Fext1 - Ff1 - C1 - G1) / M11
    dv2 = (F2 - Fext2 - Ff2) / P.M
    return dv2, dv1


def rhs(X, U, P: ParamView, sgn=None):
    """dX/dt of the strict-feedback form (21)."""
    dv2, dv1 = reduced_mechanics(X, P, sgn)
    rT = P.r * P.ctl_T
    u = layout.CM_INPUT
    dF2, dK2 = pneumatic_FK_rates(*(X[_X[n]] for n in ("y2", "v2", "F_pneu2", "K_pneu2")),
                                  U[u["q_mA2"]], U[u["q_mT2"]], P.S_p2, P.S_n2, P.l2, P.ctl_k, rT)
    dF1, dK1 = pneumatic_FK_rates(*(X[_X[n]] for n in ("y1", "v1", "F_pneu1", "K_pneu1")),
                                  U[u["q_mA1"]], U[u["q_mT1"]], P.S_p1, P.S_n1, P.l1, P.ctl_k, rT)
    rates = {"y2": X[_X["v2"]], "v2": dv2, "F_pneu2": dF2, "K_pneu2": dK2,
             "y1": X[_X["v1"]], "v1": dv1, "F_pneu1": dF1, "K_pneu1": dK1}
    return ca.vertcat(*(rates[n] for n in _X.names))


def state_from_measurements(meas, P: ParamView):
    """X of eq. (20) from what a rig measures (layout ``meas``)."""
    y1, y2, v1, v2, Pp1, Pn1, Pp2, Pn2 = (meas[_M[n]] for n in _M.names)
    F1 = f_pneu(Pp1, Pn1, P.S_p1, P.S_n1)
    F2 = f_pneu(Pp2, Pn2, P.S_p2, P.S_n2)
    K1 = k_pneu(y1, Pp1, Pn1, P.S_p1, P.S_n1, P.l1, P.ctl_k)
    K2 = k_pneu(y2, Pp2, Pn2, P.S_p2, P.S_n2, P.l2, P.ctl_k)
    X = {"y2": y2, "v2": v2, "F_pneu2": F2, "K_pneu2": K2, "y1": y1, "v1": v1, "F_pneu1": F1, "K_pneu1": K1}
    return ca.vertcat(*(X[n] for n in _X.names))
