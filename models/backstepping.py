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
dV/dt = -sum C_i z_i^2 (eq. 56).  The gains C1, C2, C5, C6 come from the tuning of
section 6 and are inputs here, held constant in the derivatives (as in Appendix A).

The real controls go through the inverse A-T transform (14) to chamber flows and
through the inverse valve map to the four voltages.
"""
from __future__ import annotations

import casadi as ca

from . import control_model as cm
from ._sym import ParamView

REF_NAMES = ("y_d1", "v_d1", "a_d1", "j_d1", "y_d2", "v_d2", "a_d2", "j_d2",
             "K_pneud1", "dK_pneud1", "K_pneud2", "dK_pneud2")
N_REF = len(REF_NAMES)
Z_NAMES = tuple(f"z{i}" for i in range(1, 9))


def ref_rate(ref):
    """d(ref)/dt as far as the laws need it; the entries whose rates are not in ref are 0.

    The derivation checks that nothing it differentiates depends on those entries.
    """
    z = ca.SX(1, 1)
    return ca.vertcat(ref[1], ref[2], ref[3], z, ref[5], ref[6], ref[7], z, ref[9], z, ref[11], z)


def affine(expr, var):
    """expr = a + b var: return (a, b), checking that b does not depend on var."""
    b = ca.jacobian(expr, var)
    if ca.depends_on(b, var):
        raise ValueError("expression is not affine in the variable it is solved for")
    return ca.substitute(expr, var, ca.SX.zeros(var.shape)), b


def _dt(expr, X, Xdot, ref, refdot):
    """Total time derivative of expr(X, ref) along the control model and the references."""
    return ca.jtimes(expr, X, Xdot) + ca.jtimes(expr, ref, refdot)


def derive(X, U, ref, C, xi, sgn, P: ParamView) -> dict:
    """The laws of section 5 as expressions in symbols X (8), U (4), ref (12), C (4), xi (2), sgn (2).

    ``C = (C1, C2, C5, C6)``; ``xi = (z3i, z7i)``; ``sgn`` = (sgn v1, sgn v2) of the
    Coulomb friction, held constant in the derivatives.  X, U, ref must be pure symbols.
    Returns a dict with z1..z8, the virtual controls and their derivatives, and the real
    controls u = (q_mA2, q_mT2, q_mA1, q_mT1) as functions of (X, ref, C, xi).
    """
    C1, C2, C5, C6 = C[0], C[1], C[2], C[3]
    y2, v2, F2, K2, y1, v1, F1, K1 = (X[i] for i in range(8))
    yd1, vd1, ad1, yd2, vd2, ad2 = ref[0], ref[1], ref[2], ref[4], ref[5], ref[6]
    Kd1, dKd1, Kd2, dKd2 = ref[8], ref[9], ref[10], ref[11]
    Xdot = cm.rhs(X, U, P, sgn)
    refdot = ref_rate(ref)
    not_differentiated = ca.vertcat(ref[3], ref[7], ref[9], ref[11])

    # --- cylinder 2, position (steps 1-3) ---
    z1 = y2 - yd2
    z2 = v2 - (vd2 - C1 * z1)
    f2, g2 = affine(Xdot[1], F2)
    dz1 = v2 - vd2
    F2s = (ad2 - C1 * dz1 - z1 - C2 * z2 - f2) / g2
    dF2s = _dt(F2s, X, Xdot, ref, refdot)
    z3 = F2 - F2s
    a, b = affine(Xdot[2], U[0])
    qA2 = (dF2s - P.C3 * z3 - P.Ki3 * xi[0] - g2 * z2 - a) / b
    # --- cylinder 2, stiffness (step 4) ---
    z4 = K2 - Kd2
    a, b = affine(ca.substitute(Xdot[3], U[0], qA2), U[1])
    qT2 = (dKd2 - P.C4 * z4 - a) / b
    # --- cylinder 1, position (steps 5-7) ---
    z5 = y1 - yd1
    z6 = v1 - (vd1 - C5 * z5)
    f6, g6 = affine(Xdot[5], F1)
    dz5 = v1 - vd1
    F1s = (ad1 - C5 * dz5 - z5 - C6 * z6 - f6) / g6
    dF1s = _dt(F1s, X, Xdot, ref, refdot)
    z7 = F1 - F1s
    a, b = affine(Xdot[6], U[2])
    qA1 = (dF1s - P.C7 * z7 - P.Ki7 * xi[1] - g6 * z6 - a) / b
    # --- cylinder 1, stiffness (step 8) ---
    z8 = K1 - Kd1
    a, b = affine(ca.substitute(Xdot[7], U[2], qA1), U[3])
    qT1 = (dKd1 - P.C8 * z8 - a) / b

    for name, e in (("dF*_pneu2", dF2s), ("dF*_pneu1", dF1s)):
        if ca.depends_on(e, U):
            raise AssertionError(f"{name} depends on the controls: the model is not in strict-feedback form")
    for name, e in (("F*_pneu2", F2s), ("F*_pneu1", F1s)):
        if ca.depends_on(e, not_differentiated):
            raise AssertionError(f"{name} depends on a reference whose rate is not supplied")
    u = ca.vertcat(qA2, qT2, qA1, qT1)
    if ca.depends_on(u, U):
        raise AssertionError("a real control depends on a control not yet designed")
    return dict(z=ca.vertcat(z1, z2, z3, z4, z5, z6, z7, z8), F2s=F2s, dF2s=dF2s, F1s=F1s, dF1s=dF1s,
                u=u, g2=g2, g6=g6, Xdot=Xdot)


def lyapunov(z, xi, P: ParamView):
    """V = V1 + V2 + V3 + V4 with unit weights on z_i^2/2 and K_i z_i,int^2/2 (eqs. 32, 37, 53, 55)."""
    return 0.5 * ca.sumsqr(z) + 0.5 * P.Ki3 * xi[0] ** 2 + 0.5 * P.Ki7 * xi[1] ** 2
