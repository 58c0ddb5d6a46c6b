"""The backstepping position and stiffness controller of section 5, derived.

Nothing of eqs. (25)-(54) or Appendix A is typed here.  Each step states what the
paper's step requires of the closed loop and solves the control model (21) for the
virtual or real control that achieves it; the time derivatives of the virtual controls
F*_pneu2 and F*_pneu1 are taken by the chain rule along the control model and the
reference derivatives.  The verifier compares the results with the printed equations.

Step by step (cylinder 2, then cylinder 1; X, U as in :mod:`control_model`):

1. z1 = y2 - y_d2,  v2* = v_d2 - C1 z1                              (23)-(25)
2. z2 = v2 - v2*;   F*_pneu2 solves  dz2/dt = -z1 - C2 z2  at F_pneu2 = F*_pneu2   (26)-(28)
3. z3 = F_pneu2 - F*_pneu2;  q_mA2 solves
   dz3/dt = -C3 z3 - K_i3 z3i - g2 z2     (g2 = d(dv2/dt)/dF_pneu2 = 1/M)    (29)-(31)
   so that V1 = (z1^2 + z2^2 + z3^2)/2 + K_i3 z3i^2/2 has dV1/dt = -C1 z1^2 - C2 z2^2 - C3 z3^2
4. z4 = K_pneu2 - K_pneud2;  q_mT2 solves  dz4/dt = -C4 z4          (34)-(38)
5. z5 = y1 - y_d1,  v1* = v_d1 - C5 z5                              (39)-(42)
6. z6 = v1 - v1*;   F*_pneu1 solves  dz6/dt = -z5 - C6 z6  at F_pneu1 = F*_pneu1   (43), (44)
7. z7 = F_pneu1 - F*_pneu1;  q_mA1 solves
   dz7/dt = -C7 z7 - K_i7 z7i - g6 z6     (g6 = d(dv1/dt)/dF_pneu1)           (45)-(49)
8. z8 = K_pneu1 - K_pneud1;  q_mT1 solves  dz8/dt = -C8 z8          (50)-(54)

Coulomb friction.  The friction compensation contains F_ci sgn(v_i); its time derivative
is a Dirac pulse at v_i = 0 (or, smoothed, a gain F_ci / v_sgn that amplifies every
acceleration).  As the paper does (b_2 = F_v2 in eq. 31, NOTES 1), the sign is held
constant when differentiating: it enters the derivation as a separate input ``sgn`` =
(sgn v1, sgn v2), evaluated (smoothed by tanh(v / ctl_v_sgn)) from the measured
velocities.  Differentiating the smoothed sign instead destabilises cylinder 1 under the
disturbance scenario (measured: |z5| grows to the end stop within 2 s).

The Lyapunov weights are all 1 (as V1 of eq. 32); with them the sum V of eq. (55) has
dV/dt = -sum C_i z_i^2 (eq. 56) along the nominal closed loop: the control model (21) closed
by these laws, applied continuously, with sgn held and the gains constant.  That is what the
verifier and the tests prove; it says nothing of the plant (the implemented loop also
re-evaluates sgn every period and holds its controls over the 1 ms period), and with a
moving reference the loop is time-varying, which LaSalle's invariance principle does not
cover.  The gains C1, C2, C5, C6 come from the tuning of
section 6 and are inputs here, held constant in the derivatives (as in Appendix A).

The real controls go through the inverse A-T transform (14) to chamber flows and
through the inverse valve map to the four voltages.
"""
from __future__ import annotations

import casadi as ca

from . import control_model as cm
from . import layout
from ._sym import ParamView



# d/dt of each reference entry, where ref itself carries it (eq. 22); the others are not
# supplied (the jerk's and the stiffness rates' own rates).
_RATE_OF = {"y_d1": "v_d1", "v_d1": "a_d1", "a_d1": "j_d1", "y_d2": "v_d2", "v_d2": "a_d2", "a_d2": "j_d2",
            "K_pneud1": "dK_pneud1", "K_pneud2": "dK_pneud2"}
NOT_DIFFERENTIATED = tuple(n for n in layout.REF.names if n not in _RATE_OF)


def ref_rate(ref):
    """d(ref)/dt as far as the laws need it; the entries whose rates are not in ref are 0.

    The derivation checks that nothing it differentiates depends on those entries.
    """
    z = ca.SX(1, 1)
    return ca.vertcat(*(ref[layout.REF[_RATE_OF[n]]] if n in _RATE_OF else z for n in layout.REF.names))


def affine(expr, var):
    """expr = a + b var: return (a, b), checking that b does not depend on var."""
    b = ca.jacobian(expr, var)
    if ca.depends_on(b, var):
        raise ValueError("expression is not affine in the variable it is solved for")
    return ca.substitute(expr, var, ca.SX.zeros(var.shape)), b


def _dt(expr, X, Xdot, ref, refdot):
    """Total time derivative of expr(X, ref) along the control model and the references."""
    return ca.jtimes(expr, X, Xdot) + ca.jtimes(expr, ref, refdot)


# Where each cylinder's quantities sit in X (eq. 20), U and ref, and its gains.
_X, _U, _R = layout.CM_STATE, layout.CM_INPUT, layout.REF
_CYL2 = dict(X=_X["y2", "v2", "F_pneu2", "K_pneu2"], U=_U["q_mA2", "q_mT2"],
             ref=_R["y_d2", "v_d2", "a_d2", "K_pneud2", "dK_pneud2"], gains=("C3", "Ki3", "C4"), steps="1-4")
_CYL1 = dict(X=_X["y1", "v1", "F_pneu1", "K_pneu1"], U=_U["q_mA1", "q_mT1"],
             ref=_R["y_d1", "v_d1", "a_d1", "K_pneud1", "dK_pneud1"], gains=("C7", "Ki7", "C8"), steps="5-8")


def _cylinder(cyl, X, U, Xdot, ref, refdot, C_pos, C_vel, xi_i, P: ParamView, f_e_i=None) -> dict:
    """Four backstepping steps for one cylinder (steps 1-4 for cylinder 2, 5-8 for cylinder 1).

    C_pos, C_vel are (C1, C2) or (C5, C6); the F and K gains are (C3, K_i3, C4) or
    (C7, K_i7, C8).  ``f_e_i``: the external joint force of this cylinder (eq. 66) the model
    is given (None: none, as section 4); see :func:`derive`.
    """
    iy, iv, iF, iK = cyl["X"]
    iA, iT = cyl["U"]
    ry, rv, ra, rK, rdK = cyl["ref"]
    C_F, K_iF, C_K = (getattr(P, n) for n in cyl["gains"])
    y, v, F, K = X[iy], X[iv], X[iF], X[iK]
    # position and velocity errors, virtual control v* (23)-(26), (39)-(41)
    z_pos = y - ref[ry]
    z_vel = v - (ref[rv] - C_pos * z_pos)
    # F*_pneu solves dz_vel/dt = -z_pos - C_vel z_vel (28), (44)
    f, g = affine(Xdot[iv], F)
    F_star = (ref[ra] - C_pos * (v - ref[rv]) - z_pos - C_vel * z_vel - f) / g
    Xdot_e = Xdot
    if f_e_i is not None:                       # the force enters the acceleration as F_pneu does: g f_e
        Xdot_e = ca.vertcat(*(Xdot[k] + (g * f_e_i if k == iv else 0) for k in range(Xdot.shape[0])))
    dF_star = _dt(F_star, X, Xdot_e, ref, refdot)
    # q_mA solves dz_F/dt = -C_F z_F - K_iF int z_F - g z_vel (31), (47)
    z_F = F - F_star
    a, b = affine(Xdot[iF], U[iA])
    q_A = (dF_star - C_F * z_F - K_iF * xi_i - g * z_vel - a) / b
    # q_mT solves dz_K/dt = -C_K z_K (36), (52)
    z_K = K - ref[rK]
    a, b = affine(ca.substitute(Xdot[iK], U[iA], q_A), U[iT])
    q_T = (ref[rdK] - C_K * z_K - a) / b
    for name, e in ((f"dF* (steps {cyl['steps']})", dF_star),):
        if ca.depends_on(e, U):
            raise AssertionError(f"{name} depends on the controls: the model is not in strict-feedback form")
    return dict(z=(z_pos, z_vel, z_F, z_K), F_star=F_star, dF_star=dF_star, q_A=q_A, q_T=q_T, g=g)


def derive(X, U, ref, C, xi, sgn, P: ParamView, f_e=None) -> dict:
    """The laws of section 5 as expressions in symbols X (8), U (4), ref (12), C (4), xi (2), sgn (2).

    ``C = (C1, C2, C5, C6)``; ``xi = (z3i, z7i)``; ``sgn`` = (sgn v1, sgn v2) of the
    Coulomb friction, held constant in the derivatives.  X, U, ref must be pure symbols.
    Returns a dict with z1..z8, the virtual controls and their derivatives, and the real
    controls u = (q_mA2, q_mT2, q_mA1, q_mT1) as functions of (X, ref, C, xi, sgn).

    ``f_e`` (N, joint order (1, 2)): an external joint force (J^T F_hat of the observer,
    :mod:`observer`; an option of the paper's design, ``ctl_bs_obs``), held constant in the
    derivatives.  The paper's model (21) has none ("disturbances ... not measured"); given
    one, it enters each acceleration as F_pneu does (the coefficient g of eqs. 27, 43), so
    F*_pneu (28), (44), which cancels the model's own forces only, does not change -- the law
    still renders the stiffness of eq. (60) -- and only dF*/dt is taken along the model with
    the force (the feedforward of eqs. 31, 47 then no longer sees a spurious acceleration
    -g f_e under a push).
    """
    Xdot = cm.rhs(X, U, P, sgn)
    refdot = ref_rate(ref)
    fe1, fe2 = (None, None) if f_e is None else (f_e[0], f_e[1])
    c2 = _cylinder(_CYL2, X, U, Xdot, ref, refdot, C[0], C[1], xi[0], P, fe2)
    c1 = _cylinder(_CYL1, X, U, Xdot, ref, refdot, C[2], C[3], xi[1], P, fe1)
    not_differentiated = ca.vertcat(*(ref[_R[n]] for n in NOT_DIFFERENTIATED))
    for name, e in (("F*_pneu2", c2["F_star"]), ("F*_pneu1", c1["F_star"])):
        if ca.depends_on(e, not_differentiated):
            raise AssertionError(f"{name} depends on a reference whose rate is not supplied")
    u = ca.vertcat(c2["q_A"], c2["q_T"], c1["q_A"], c1["q_T"])
    if ca.depends_on(u, U):
        raise AssertionError("a real control depends on a control not yet designed")
    return dict(z=ca.vertcat(*c2["z"], *c1["z"]), F2s=c2["F_star"], dF2s=c2["dF_star"],
                F1s=c1["F_star"], dF1s=c1["dF_star"], u=u, g2=c2["g"], g6=c1["g"], Xdot=Xdot)


def lyapunov(z, xi, P: ParamView):
    """V = V1 + V2 + V3 + V4 with unit weights on z_i^2/2 and K_i z_i,int^2/2 (eqs. 32, 37, 53, 55)."""
    return 0.5 * ca.sumsqr(z) + 0.5 * P.Ki3 * xi[0] ** 2 + 0.5 * P.Ki7 * xi[1] ** 2
