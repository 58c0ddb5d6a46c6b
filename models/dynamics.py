"""Rigid-body dynamics of the robot, eq. (5), derived from a Lagrangian (section 3.2).

Assumptions of section 3.2: rigid links, no friction in the revolute joints, only the
end-effector mass M as a point mass at O2 (no inertia).  Then with ``pos = fkm(q)``

    T = M/2 |d pos/dt|^2 = 1/2 qdot^T M(q) qdot,     M(q) = M J^T J,
    V = M g y_c,

and Lagrange's equations give eq. (5)

    M(q) qddot + C(q, qdot) + D(qdot) + G(q) = f_pneu + f_e,

with ``C = (dM/dt) qdot - 1/2 d(qdot^T M qdot)/dq`` and ``G = dV/dq``.  Nothing of
eq. (6) or the G of eq. (9) is typed here: the tests compare these derivations with the
paper's closed forms.  Joint order: (cylinder 1, cylinder 2) = (y1, y2).
"""
from __future__ import annotations

import casadi as ca

from . import kinematics as kin
from ._sym import ParamView, smooth_sign


def mass_matrix(q, P: ParamView):
    """M(q) = M J^T J of the point mass at O2 (2x2, kg for y1 and y2 in m)."""
    J = kin.jacobian(q, P)
    return P.M * (J.T @ J)


def coriolis(q, qdot, P: ParamView):
    """Centrifugal and Coriolis vector C(q, qdot) of eq. (5) (N), from the Lagrangian."""
    Mq = mass_matrix(q, P)
    Mdot_qdot = ca.jtimes(Mq @ qdot, q, qdot)          # (dM/dt) qdot
    kinetic = 0.5 * qdot.T @ Mq @ qdot
    return Mdot_qdot - ca.gradient(kinetic, q)


def potential(q, P: ParamView):
    """Gravity potential M g y_c (J)."""
    return P.M * P.g * kin.fkm(q, P)[1]


def gravity(q, P: ParamView):
    """G(q) = dV/dq of eq. (5) (N)."""
    return ca.gradient(potential(q, P), q)


def friction_forces(qdot, sgn, P: ParamView):
    """F_f1, F_f2 of eq. (9) for a given Coulomb direction ``sgn`` = (sgn v1, sgn v2) (N).

    The one friction law of the project: the plant (:func:`friction`), the control model
    and the controllers call it, each with the sign it uses (the controllers hold theirs
    constant when they differentiate, see :mod:`backstepping`).
    """
    return (P.F_c1 * sgn[0] + P.F_v1 * qdot[0],
            P.F_c2 * sgn[1] + P.F_v2 * qdot[1])


def friction(qdot, P: ParamView):
    """D(qdot) of eq. (9): Coulomb + viscous friction of the pistons (N).

    sgn(v) is replaced by tanh(v / v_sgn): the force is continuous and zero at rest, so a
    fixed-step integrator does not chatter; for |v| >> v_sgn it is the paper's model.
    Stiction is not modelled (the paper's model has none either): the plant's LuGre
    option (:func:`plant_friction`) has it.
    """
    sgn = (smooth_sign(qdot[0], P.v_sgn), smooth_sign(qdot[1], P.v_sgn))
    return ca.vertcat(*friction_forces(qdot, sgn, P))


# --- LuGre friction (plant only, parameter friction_lugre = 1; NOTES 6) ------------------
# C. Canudas de Wit, H. Olsson, K. J. Astrom, P. Lischinsky, "A new model for control of
# systems with friction", IEEE Trans. Automatic Control 40(3) (1995) 419-425, eqs. (1)-(3),
# per piston i, with the bristle deflection z_i (state zb_i, m):
#
#     dz/dt = v - sigma0 |v| z / g(v),     g(v) = F_c + (F_s - F_c) exp(-(v / v_s)^2),
#     F_f   = sigma0 z + sigma1 dz/dt + sigma2 v.
#
# F_c = F_ci and sigma2 = F_vi are eq. (9)'s parameters (models/params.py says why); F_si,
# v_s, sigma0, sigma1 are NOTES 6's estimates.  At rest the pistons stick until the force
# on them exceeds about F_si; at steady sliding F_f = g(v) sgn(v) + F_vi v (eq. 9 for
# |v| >> v_s).  The bristle equation is stiff at speed (time constant g / (sigma0 |v|),
# 75 us at 1 m/s): the plant step integrates it exactly (lugre_bristle_update), not by RK4.

def _lugre_cylinders(P: ParamView):
    """(F_c, F_s, sigma2) of each cylinder: eq. (9)'s F_ci, LuGre's F_si, eq. (9)'s F_vi."""
    return ((P.F_c1, P.F_s1, P.F_v1), (P.F_c2, P.F_s2, P.F_v2))


def lugre_stribeck(v, F_c, F_s, P: ParamView):
    """g(v) = F_c + (F_s - F_c) exp(-(v / v_s)^2) of LuGre (N): the steady-sliding friction level."""
    return F_c + (F_s - F_c) * ca.exp(-(v / P.v_s) ** 2)


def lugre_bristle_rate(qdot, zb, P: ParamView):
    """dz_i/dt = v_i - sigma0 |v_i| z_i / g_i(v_i) of LuGre (m/s), both cylinders."""
    return ca.vertcat(*[qdot[i] - P.sigma0 * ca.fabs(qdot[i]) * zb[i] / lugre_stribeck(qdot[i], Fc, Fs, P)
                        for i, (Fc, Fs, _) in enumerate(_lugre_cylinders(P))])


def lugre_friction(qdot, zb, P: ParamView):
    """F_f_i = sigma0 z_i + sigma1 dz_i/dt + sigma2 v_i of LuGre (N), sigma2 = F_vi."""
    dz = lugre_bristle_rate(qdot, zb, P)
    return ca.vertcat(*[P.sigma0 * zb[i] + P.sigma1 * dz[i] + s2 * qdot[i]
                        for i, (_, _, s2) in enumerate(_lugre_cylinders(P))])


_PHI1_SERIES = 1e-4     # below: the series of (1 - e^-s)/s (truncation s^4/120 < 1e-18)


def _phi1(s):
    """(1 - exp(-s)) / s for s >= 0, 1 at s = 0; no 0/0 in either branch (nor in its derivative)."""
    series = 1 - s / 2 + s**2 / 6 - s**3 / 24
    s_ = ca.fmax(s, _PHI1_SERIES)
    return ca.if_else(s < _PHI1_SERIES, series, -ca.expm1(-s_) / s_)


def lugre_bristle_update(qdot, zb, tau, P: ParamView, law: str | None = None):
    """The bristle states after a time ``tau`` at constant velocity ``qdot``: the exact solution of LuGre's dz/dt.

    For constant v the bristle equation is linear in z, dz/dt = v - a z with
    a = sigma0 |v| / g(v) >= 0, so (NOTES 6)

        z(tau) = z_ss + (z - z_ss) exp(-a tau),   z_ss = v / a = g(v) sgn(v) / sigma0,

    written as z e^-s + v tau phi1(s), s = a tau, phi1(s) = (1 - e^-s) / s: the same
    number without the 0/0 of z_ss e^-s at v = 0 (where it is z + v tau).  Stable for any
    step: |z(tau)| <= max(|z|, |z_ss|).  Under eq. (9) (friction_lugre = 0) the bristles
    are not part of the model and stay as they are.  ``law`` as in :func:`plant_friction`.
    """
    if law == "eq9":
        return zb
    out = []
    for i, (Fc, Fs, _) in enumerate(_lugre_cylinders(P)):
        v = qdot[i]
        s = P.sigma0 * ca.fabs(v) * tau / lugre_stribeck(v, Fc, Fs, P)
        out.append(zb[i] * ca.exp(-s) + v * tau * _phi1(s))
    if law == "lugre":
        return ca.vertcat(*out)
    return ca.if_else(P.friction_lugre > 0.5, ca.vertcat(*out), zb)


# The plant's friction laws by name, the values of ``law`` below; None: chosen by friction_lugre.
FRICTION_LAWS = {"eq9": 0.0, "lugre": 1.0}


def check_law(law: str | None) -> None:
    """ValueError unless ``law`` is None or a key of :data:`FRICTION_LAWS`."""
    if law is not None and law not in FRICTION_LAWS:
        raise ValueError(f"friction law {law!r}: must be one of {sorted(FRICTION_LAWS)} or None")


def plant_friction(qdot, zb, P: ParamView, law: str | None = None):
    """The plant's friction forces (N): eq. (9) (:func:`friction`) or LuGre, as ``friction_lugre`` selects.

    ``law`` None: both laws are evaluated and the parameter picks one (CasADi's if_else:
    an expression of the parameter vector); "eq9" or "lugre": that law only, for a
    function generated per law, which the C driver picks once per run from the parameter
    (birthsim_plant_step_fn).  Either way the same numbers: the if_else adds the unpicked
    branch as an exact 0.  The controllers never call this: they keep eq. (9)
    (:func:`friction_forces`).
    """
    check_law(law)
    if law == "eq9":
        return friction(qdot, P)
    if law == "lugre":
        return lugre_friction(qdot, zb, P)
    return ca.if_else(P.friction_lugre > 0.5, lugre_friction(qdot, zb, P), friction(qdot, P))


def rod_atmosphere_forces(P: ParamView):
    """F_pext1, F_pext2 of eq. (8): the atmosphere on the rod side areas (N)."""
    return P.P_atm * (P.S_p1 - P.S_n1), P.P_atm * (P.S_p2 - P.S_n2)


def pneumatic_forces(Pch, P: ParamView):
    """F_pneu_i and F_pext_i of eq. (8), Pch = (P_p1, P_n1, P_p2, P_n2) absolute (Pa)."""
    F1 = Pch[0] * P.S_p1 - Pch[1] * P.S_n1
    F2 = Pch[2] * P.S_p2 - Pch[3] * P.S_n2
    return ca.vertcat(F1, F2), ca.vertcat(*rod_atmosphere_forces(P))


def f_pneu(Pch, P: ParamView):
    """f_pneu of eq. (9): F_pneu_i - F_pext_i (N)."""
    F, Fext = pneumatic_forces(Pch, P)
    return F - Fext


def external_joint_forces(q, F_cart, P: ParamView):
    """f_e = J^T (F_ex, F_ey) of eq. (66) (N)."""
    return kin.jacobian(q, P).T @ F_cart


def end_stop_forces(q, qdot, P: ParamView):
    """Stroke end stops: a penalty spring-damper beyond y_i = +/- l_i/2 (N).

    Not in the paper (its simulations stay inside the stroke); it keeps the state
    finite when a controller drives a piston into its cap.
    """
    out = []
    for y, v, l in ((q[0], qdot[0], P.l1), (q[1], qdot[1], P.l2)):
        over = ca.fmax(y - l / 2, 0)
        under = ca.fmin(y + l / 2, 0)
        pen = over + under                                  # signed penetration
        contact = ca.if_else(pen != 0, 1, 0)
        out.append(-P.k_stop * pen - P.b_stop * v * contact)
    return ca.vertcat(*out)


def cartesian_bias(q, qdot, P: ParamView):
    """Jdot qdot (m/s^2): the end effector's acceleration at qddot = 0, d/dt (J qdot) with qddot held.

    The directional derivative of J(q) qdot along qdot (CasADi's ``jtimes``): the velocity-product
    part of d^2 pos/dt^2 = J qddot + Jdot qdot of the FKM (eq. 3)."""
    return ca.jtimes(kin.jacobian(q, P) @ qdot, q, qdot)


def _solve2(A, b, det):
    """A^-1 b for a 2x2 ``A`` with determinant ``det`` (Cramer's rule)."""
    return ca.vertcat(A[1, 1] * b[0] - A[0, 1] * b[1], A[0, 0] * b[1] - A[1, 0] * b[0]) / det


def forward_dynamics(q, qdot, f_joint, P: ParamView, F_cart=None):
    """qddot of eq. (5), M(q) qddot + C(q, qdot) + G(q) = f_joint + J^T F_cart, in the point-mass form.

    ``f_joint``: every joint force but inertia and gravity (N): f_pneu (eq. 9), minus friction,
    plus the end stops; ``F_cart``: a force on the end effector (f_e of eq. 66), or None.

    The Lagrangian of section 3.2 has the point mass M at O2 only, so its terms are those of
    one particle seen through the FKM: M(q) = M J^T J (:func:`mass_matrix`), C = M J^T Jdot qdot
    (:func:`coriolis`: d/dt(dT/dqdot) - dT/dq with T = M/2 |J qdot|^2) and G = M g J^T e_y
    (:func:`gravity`).  Eq. (5) is then J^T (M (J qddot + Jdot qdot + g e_y) - F_cart) = f_joint,
    and with J invertible (wherever M(q) is: inside the workspace)

        qddot = J^-1 (J^-T f_joint / M + F_cart / M - Jdot qdot - g e_y).

    The same acceleration as M^-1 (f_joint + J^T F_cart - C - G) to rounding (checked against
    the Lagrangian's M, C, G in tests/test_physics.py), in a third of the operations: two 2x2
    solves with J (one determinant; cond J where M has cond J^2), the FKM's second directional
    derivative, and no second derivative of the kinetic energy.
    """
    J = kin.jacobian(q, P)
    det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
    a = _solve2(J.T, f_joint, det) / P.M - cartesian_bias(q, qdot, P) - ca.vertcat(0, P.g)
    if F_cart is not None:
        a = a + F_cart / P.M
    return _solve2(J, a, det)


def acceleration(q, qdot, Pch, F_cart, zb, P: ParamView, law: str | None = None):
    """qddot from eq. (5) with f_pneu (9), f_e (66), the end stops and the plant's friction law.

    ``zb`` = the bristle states (read only under LuGre, :func:`plant_friction`); ``law`` as there.
    Solved by :func:`forward_dynamics`.
    """
    f_joint = f_pneu(Pch, P) + end_stop_forces(q, qdot, P) - plant_friction(qdot, zb, P, law)
    return forward_dynamics(q, qdot, f_joint, P, F_cart)
